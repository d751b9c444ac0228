"""
The batched rollout's pieces: per step, the actor alone samples the action; after the last
step, the critic's values (timeout bootstraps and the last observation included) and the
log-probabilities of the taken actions come from one pass over the whole batch. Values and
log-probabilities under an unchanged policy do not depend on when they are computed.
"""

from typing import Any

import numpy as np
import torch as th
import torch.nn.functional as F
from gymnasium import spaces
from stable_baselines3.common.buffers import DictRolloutBuffer, RolloutBuffer
from stable_baselines3.common.distributions import CategoricalDistribution, DiagGaussianDistribution
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.preprocessing import is_image_space
from stable_baselines3.common.torch_layers import FlattenExtractor, MlpExtractor
from stable_baselines3.common.type_aliases import PyTorchObs
from stable_baselines3.common.utils import obs_as_tensor
from torch import nn

from sb3_pg.common.policy_parts import ActorModule, actor_module, critic_values, distribution_inputs


def _hooked(module: nn.Module) -> bool:
    """Whether a forward hook is registered on ``module`` or any of its submodules, or globally."""
    global_hooks = getattr(nn.modules.module, "_global_forward_hooks", {}), getattr(
        nn.modules.module, "_global_forward_pre_hooks", {})
    return any(global_hooks) or any(m._forward_hooks or m._forward_pre_hooks for m in module.modules())


class PlainMlpActor:
    """
    The actor of SB3's default MLP policy on vector observations (``FlattenExtractor``, SB3's
    ``MlpExtractor``, no forward hooks), called layer by layer through each module's ``forward``:
    the operations :class:`~sb3_pg.common.policy_parts.ActorModule` runs, bit for bit, without
    ``nn.Module.__call__``'s per-module dispatch (about half of the actor's time at batch 16).

    :param policy: The actor-critic policy (see :meth:`applies`)
    """

    #: The action distributions it serves: its outputs are what they take
    distributions: tuple[type, ...] = (DiagGaussianDistribution, CategoricalDistribution)

    def __init__(self, policy: ActorCriticPolicy):
        self.layers: list[nn.Module] = [*policy.mlp_extractor.policy_net, policy.action_net]
        extractor = policy.pi_features_extractor
        assert isinstance(extractor, FlattenExtractor)
        self.flatten = extractor.flatten
        self.policy = policy

    @classmethod
    def applies(cls, policy: ActorCriticPolicy) -> bool:
        """:return: whether ``policy``'s actor is the default MLP on vector observations, for one of :attr:`distributions`"""
        space = policy.observation_space
        return (type(policy.pi_features_extractor) is FlattenExtractor and type(policy.mlp_extractor) is MlpExtractor
                and isinstance(space, spaces.Box) and not is_image_space(space)
                and isinstance(policy.action_dist, cls.distributions) and not _hooked(policy))

    def __call__(self, obs: PyTorchObs) -> tuple[th.Tensor, ...]:
        assert isinstance(obs, th.Tensor), "Box observations"
        # preprocess_obs of a Box is obs.float(); FlattenExtractor is nn.Flatten
        x = self.flatten.forward(obs.float())
        for layer in self.layers:
            x = layer.forward(x)
        if isinstance(self.policy.action_dist, DiagGaussianDistribution):
            return (x, self.policy.log_std)
        return (x,)


class ActionSampler:
    """
    ``obs -> actions`` with the actor alone: what ``policy(obs)`` samples, drawing the same
    random numbers in the same order, without the critic, the log-probability or (for diagonal
    Gaussian and Categorical actions) SB3's distribution object. Other distributions (gSDE,
    squashed Gaussians, MultiCategorical, Bernoulli) sample through SB3's own distribution.
    SB3's default MLP actor runs as a :class:`PlainMlpActor`.

    :param policy: The actor-critic policy
    :param actor: What gives the distribution's inputs (default: a :class:`PlainMlpActor` where it
        applies, else the policy's actor module); the sampler reads what it reads
    :param categorical: Sample the actor's outputs as torch's ``Categorical(logits=...)`` (the
        default for SB3's Categorical distribution; a maskable policy's masked logits are also one)
    """

    def __init__(self, policy: ActorCriticPolicy, actor: ActorModule | PlainMlpActor | None = None,
                 categorical: bool | None = None):
        self.policy = policy
        if actor is None:
            actor = PlainMlpActor(policy) if PlainMlpActor.applies(policy) else actor_module(policy)
        self.actor = actor
        distribution = policy.action_dist
        # Exact types: subclasses (gSDE's squashed variants) sample differently
        if categorical is None:
            categorical = type(distribution) is CategoricalDistribution
        if type(distribution) is DiagGaussianDistribution and not policy.squash_output:
            self.kind = "diag_gaussian"
        elif categorical:
            self.kind = "categorical"
        else:
            self.kind = "sb3"

    @th.no_grad()
    def __call__(self, obs: PyTorchObs) -> th.Tensor:
        """
        :param obs: Observations (a batch, as tensors)
        :return: Sampled actions, shaped as ``policy(obs)`` shapes them
        """
        inputs = self.actor(obs)
        if self.kind == "diag_gaussian":
            mean, log_std = inputs
            # torch's Normal(mean, std).rsample(), op for op
            std = th.ones_like(mean) * log_std.exp()
            return mean + th.empty_like(mean).normal_() * std
        if self.kind == "categorical":
            # torch's Categorical(logits=...).sample(), op for op
            logits = inputs[0] - inputs[0].logsumexp(dim=-1, keepdim=True)
            return th.multinomial(F.softmax(logits, dim=-1), 1, True).T.reshape(-1)
        actions = self.policy.action_dist.proba_distribution(*inputs).get_actions()
        return actions.reshape((-1, *self.policy.action_space.shape))  # type: ignore[misc]


def env_actions(policy: ActorCriticPolicy, action_space: spaces.Space, actions: np.ndarray, clip: bool = True) -> np.ndarray:
    """
    What SB3's rollout sends to ``env.step``: Box actions unscaled from ``[-1, 1]`` for a squashing
    policy, else clipped to the bounds (unless ``clip`` is off); other actions as sampled.

    :param policy: The policy that sampled ``actions``
    :param action_space: The env's action space
    :param actions: Sampled actions
    :param clip: Clip Box actions to the bounds
    :return: The actions for ``env.step``
    """
    if isinstance(action_space, spaces.Box):
        if policy.squash_output:
            return policy.unscale_action(actions)
        if clip:
            return np.clip(actions, action_space.low, action_space.high)
    return actions


def add_transition(buffer: RolloutBuffer, obs: Any, action: np.ndarray, reward: np.ndarray, episode_start: np.ndarray,
                   extras: dict[str, np.ndarray] | None = None) -> None:
    """
    ``buffer.add`` without the per-step value and log-probability (filled in batch afterwards):
    the same arrays, written in place, without SB3's per-step tensor copies.

    :param buffer: A ``RolloutBuffer`` or ``DictRolloutBuffer``
    :param obs: Observations of all envs (array, or dict of arrays)
    :param action: Actions of all envs
    :param reward: Rewards of all envs
    :param episode_start: Whether each env's observation starts an episode
    :param extras: More per-transition arrays of the buffer, by attribute name (a maskable
        buffer's ``action_masks``)
    """
    pos = buffer.pos
    if isinstance(buffer, DictRolloutBuffer):
        for key, storage in buffer.observations.items():
            storage[pos] = np.reshape(obs[key], storage.shape[1:])
    else:
        buffer.observations[pos] = np.reshape(obs, buffer.observations.shape[1:])
    buffer.actions[pos] = np.reshape(action, buffer.actions.shape[1:])
    buffer.rewards[pos] = reward
    buffer.episode_starts[pos] = episode_start
    for name, value in (extras or {}).items():
        storage = getattr(buffer, name)
        storage[pos] = np.reshape(value, storage.shape[1:])
    buffer.pos += 1
    if buffer.pos == buffer.buffer_size:
        buffer.full = True


def cut_by_time_limit(info: dict[str, Any]) -> bool:
    """:return: whether a done env's episode was ended by a time limit (SB3's test for its bootstrap)"""
    return info.get("terminal_observation") is not None and bool(info.get("TimeLimit.truncated", False))


def _flat(array: np.ndarray, n: int) -> np.ndarray:
    return array[:n].reshape(-1, *array.shape[2:])


def stack_observations(observations: list[Any]) -> np.ndarray | dict[str, np.ndarray]:
    """:return: single observations (arrays, or dicts of arrays) stacked along a new first axis"""
    if isinstance(observations[0], dict):
        return {key: np.stack([obs[key] for obs in observations]) for key in observations[0]}
    return np.stack(observations)


@th.no_grad()
def predict_values(
    policy: ActorCriticPolicy, obs: np.ndarray | dict[str, np.ndarray], device: th.device, time_feature: np.ndarray | None = None
) -> th.Tensor:
    """
    :param time_feature: ``t / T`` of each observation, for a critic that reads it; else ``None``
    :return: the critic's values of a batch of numpy observations, flat
    """
    time = th.as_tensor(time_feature, device=device) if time_feature is not None else None
    return critic_values(policy, obs_as_tensor(obs, device), time)


@th.no_grad()
def fill_values_and_log_probs(policy: ActorCriticPolicy, buffer: RolloutBuffer, action_space: spaces.Space) -> None:
    """
    Write the critic's values and the log-probabilities of the stored actions into a filled
    buffer, with one pass of the policy over all of it: SB3's ``evaluate_actions``, or, for a
    critic that reads the buffer's ``time_features``, the actor and that critic apart.

    :param policy: The policy that collected the buffer, unchanged since
    :param buffer: A full rollout buffer (``buffer.full``), not yet flattened by ``get()``
    :param action_space: The env's action space
    """
    obs_tensor, actions, time = buffer_tensors(policy, buffer, action_space)
    if time is not None:
        values = critic_values(policy, obs_tensor, time)
        log_probs = policy.action_dist.proba_distribution(*distribution_inputs(policy, obs_tensor)).log_prob(actions)
    else:
        values, log_probs, _ = policy.evaluate_actions(obs_tensor, actions)
    write_values_and_log_probs(buffer, values, log_probs)


def buffer_tensors(
    policy: ActorCriticPolicy, buffer: RolloutBuffer, action_space: spaces.Space
) -> tuple[PyTorchObs, th.Tensor, th.Tensor | None]:
    """
    :param policy: The policy that collected the buffer
    :param buffer: A full rollout buffer, not yet flattened by ``get()``
    :param action_space: The env's action space
    :return: its observations and actions as training reads them, flat, and each
        observation's ``t / T`` where the buffer stores it (else ``None``)
    """
    n_steps = buffer.buffer_size
    if isinstance(buffer, DictRolloutBuffer):
        obs: Any = {key: _flat(value, n_steps) for key, value in buffer.observations.items()}
    else:
        obs = _flat(buffer.observations, n_steps)
    # As the buffer's get() hands them to training: float32 (MultiBinary's are stored as int8)
    actions = th.as_tensor(_flat(buffer.actions, n_steps).astype(np.float32, copy=False), device=policy.device)
    if isinstance(action_space, spaces.Discrete):
        actions = actions.long().flatten()
    time = None
    if getattr(buffer, "time_feature", False):
        time = th.as_tensor(buffer.time_features[:n_steps].reshape(-1), device=policy.device)  # type: ignore[attr-defined]
    return obs_as_tensor(obs, policy.device), actions, time


def write_values_and_log_probs(buffer: RolloutBuffer, values: th.Tensor, log_probs: th.Tensor) -> None:
    """Store a whole buffer's values and log-probabilities (flat, in the buffer's order)."""
    n_steps, n_envs = buffer.buffer_size, buffer.n_envs
    buffer.values[:] = values.reshape(n_steps, n_envs).cpu().numpy()
    buffer.log_probs[:] = log_probs.reshape(n_steps, n_envs).cpu().numpy()
