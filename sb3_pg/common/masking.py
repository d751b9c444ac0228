"""
Invalid-action masking on the policy's side: what a maskable policy's actor reads (the
observations with their action masks), the actor as one module whose outputs are the masked
logits, and the batch's log-probabilities under the masked distributions.

The masks act where the logits are made, so every distribution built from the actor's outputs
(the policy gradient's, the surrogate's, the KL's, the Fisher-vector products', the line
search's) is the masked one, with no mask argument anywhere else: sb3-contrib's rule
(``MaskableCategorical.apply_masking``), an invalid action's logit set to ``-1e8``, whose
probability is then exactly 0 in float32 and float64.
"""

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from sb3_contrib.common.maskable.buffers import MaskableDictRolloutBuffer, MaskableRolloutBuffer
from sb3_contrib.common.maskable.distributions import MaskableCategoricalDistribution
from sb3_contrib.common.maskable.policies import MaskableActorCriticPolicy
from sb3_contrib.ppo_mask import MaskablePPO
from stable_baselines3.common.buffers import RolloutBuffer
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm
from stable_baselines3.common.type_aliases import PyTorchObs
from stable_baselines3.common.vec_env import VecEnv

from sb3_pg.common.policy_parts import (
    ActorModule,
    actor_module,
    critic_values,
    distribution_inputs,
    observation_rows,
    register_actor_module,
)
from sb3_pg.common.rollout import ActionSampler, PlainMlpActor, buffer_tensors, write_values_and_log_probs

#: The logit of an invalid action (sb3-contrib's ``HUGE_NEG``)
MASKED_LOGIT = -1e8


@dataclass(frozen=True)
class MaskedObservations:
    """A batch of observations with each one's action masks: what a maskable policy's actor reads."""

    observations: PyTorchObs
    #: ``(n, mask_size)`` booleans, ``True`` where the action is valid
    action_masks: th.Tensor

    def rows(self, index: th.Tensor | slice) -> "MaskedObservations":
        """:return: the observations and masks of rows ``index``"""
        return MaskedObservations(observation_rows(self.observations, index), self.action_masks[index])

    def __len__(self) -> int:
        return len(self.action_masks)


def mask_size(action_space: spaces.Space) -> int:
    """
    :param action_space: A ``Discrete``, ``MultiDiscrete`` or ``MultiBinary`` space
    :return: the length of one action mask (sb3-contrib's: one entry per choice of each sub-action)
    """
    if isinstance(action_space, spaces.Discrete):
        return int(action_space.n)
    if isinstance(action_space, spaces.MultiDiscrete):
        return int(np.sum(action_space.nvec))
    if isinstance(action_space, spaces.MultiBinary):
        return 2 * int(np.prod(action_space.shape))
    raise TypeError(f"no action masks for {action_space}")


def masked_observations(obs: PyTorchObs, action_masks: Any) -> MaskedObservations:
    """:return: ``obs`` with ``action_masks`` (any array of ``n * mask_size`` values, 0/1 or booleans) as booleans"""
    obs_device = next(iter(obs.values())).device if isinstance(obs, dict) else obs.device
    masks = th.as_tensor(action_masks, device=obs_device)
    return MaskedObservations(obs, masks.reshape(masks.shape[0], -1).bool())


class MaskedActorModule(ActorModule):
    """
    :class:`~sb3_pg.common.policy_parts.ActorModule` of an sb3-contrib
    ``MaskableActorCriticPolicy``: it reads :class:`MaskedObservations` and outputs the masked
    logits (all of a MultiCategorical's or MultiBinary's sub-actions, concatenated as the
    masks are). The same parameters as the unmasked actor: the masks only select.
    """

    def forward(self, obs: MaskedObservations) -> tuple[th.Tensor, ...]:  # type: ignore[override]
        """
        :param obs: Observations and their action masks
        :return: ``(masked_logits,)``, what the policy's masked distribution takes
        """
        (logits,) = super().forward(obs.observations)
        return (_masked(logits, obs.action_masks),)


register_actor_module(MaskableActorCriticPolicy, MaskedActorModule)


def _masked(logits: th.Tensor, masks: th.Tensor) -> th.Tensor:
    return th.where(masks, logits, th.tensor(MASKED_LOGIT, dtype=logits.dtype, device=logits.device))


class MaskedPlainMlpActor(PlainMlpActor):
    """
    :class:`~sb3_pg.common.rollout.PlainMlpActor` of a maskable policy with ``Discrete`` actions:
    reads :class:`MaskedObservations`, outputs the masked logits (the rollout's fast path).
    """

    distributions = (MaskableCategoricalDistribution,)

    def __call__(self, obs: MaskedObservations) -> tuple[th.Tensor, ...]:  # type: ignore[override]
        (logits,) = super().__call__(obs.observations)
        return (_masked(logits, obs.action_masks),)


def masked_action_sampler(policy: MaskableActorCriticPolicy) -> ActionSampler:
    """
    :return: the rollout's sampler for a maskable policy: it reads :class:`MaskedObservations`;
        for ``Discrete`` actions the masked logits are sampled as torch's ``Categorical`` (what
        sb3-contrib's ``MaskableCategorical`` samples, op for op), by :class:`MaskedPlainMlpActor`
        where it applies; other actions through sb3-contrib's distribution
    """
    categorical = isinstance(policy.action_dist, MaskableCategoricalDistribution)
    actor = MaskedPlainMlpActor(policy) if MaskedPlainMlpActor.applies(policy) else actor_module(policy)  # type: ignore[arg-type]
    return ActionSampler(policy, actor, categorical=categorical)  # type: ignore[arg-type]


def buffer_action_masks(buffer: MaskableRolloutBuffer | MaskableDictRolloutBuffer) -> np.ndarray:
    """:return: a full maskable buffer's action masks, flat in the order of its transitions (before ``get()``)"""
    masks = buffer.action_masks[: buffer.buffer_size]
    return masks.reshape(-1, masks.shape[-1])


@th.no_grad()
def fill_masked_values_and_log_probs(
    policy: MaskableActorCriticPolicy, buffer: RolloutBuffer, action_space: spaces.Space
) -> None:
    """
    :func:`~sb3_pg.common.rollout.fill_values_and_log_probs` for a maskable buffer: the
    log-probabilities under the masked distributions of the stored masks.

    :param policy: The policy that collected the buffer, unchanged since
    :param buffer: A full maskable rollout buffer, not yet flattened by ``get()``
    :param action_space: The env's action space
    """
    obs_tensor, actions, time = buffer_tensors(policy, buffer, action_space)  # type: ignore[arg-type]
    values = critic_values(policy, obs_tensor, time)  # type: ignore[arg-type]
    inputs = distribution_inputs(policy, masked_observations(obs_tensor, buffer_action_masks(buffer)))  # type: ignore[arg-type]
    log_probs = policy.action_dist.proba_distribution(*inputs).log_prob(actions)
    write_values_and_log_probs(buffer, values, log_probs)


def maskable_ppo_rollout(algorithm: OnPolicyAlgorithm, env: VecEnv, callback: BaseCallback, rollout_buffer: RolloutBuffer,
                         n_rollout_steps: int, use_masking: bool) -> bool:
    """
    sb3-contrib's own per-step rollout with masks, run for one of our maskable algorithms
    (``batched_rollout=False``): the adapter for the one place sb3-pg calls a library's method
    on an object of another class.

    sb3-contrib has no public function for it: the masked rollout is ``MaskablePPO.collect_rollouts``,
    a method. It reads only what every ``OnPolicyAlgorithm`` with a maskable policy and buffer has
    (the policy, env, ``_last_obs``, ``num_timesteps``, the info buffer), so it is called with our
    algorithm as its ``self`` rather than copied. Our classes are not ``MaskablePPO``s (their
    ``train`` is another): inheriting from it would bring PPO's arguments and update.

    :return: whether the rollout completed (as ``collect_rollouts``)
    """
    return MaskablePPO.collect_rollouts(algorithm, env, callback, rollout_buffer, n_rollout_steps,  # type: ignore[arg-type]
                                        use_masking=use_masking)
