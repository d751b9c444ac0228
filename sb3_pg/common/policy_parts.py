"""
Structure of an SB3 ``ActorCriticPolicy`` as the policy-gradient algorithms see it:
the actor's and the critic's parameters (selected by module, never by name), the tensors
that define the action distribution, and the mean KL divergence between two policies.
"""

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import partial
from typing import Any

import numpy as np
import torch as th
from stable_baselines3.common.distributions import DiagGaussianDistribution, StateDependentNoiseDistribution
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.preprocessing import preprocess_obs
from stable_baselines3.common.torch_layers import MlpExtractor
from stable_baselines3.common.type_aliases import PyTorchObs
from torch import nn

from sb3_pg.common.arguments import InvalidArgumentError


def _unique_parameters(modules: Sequence[nn.Module | nn.Parameter], exclude: set[int] | None = None) -> list[nn.Parameter]:
    seen = set() if exclude is None else set(exclude)
    params = []
    for item in modules:
        candidates = [item] if isinstance(item, nn.Parameter) else list(item.parameters())
        for param in candidates:
            if id(param) not in seen:
                seen.add(id(param))
                params.append(param)
    return params


def actor_parameters(policy: ActorCriticPolicy) -> list[nn.Parameter]:
    """
    Parameters that define the action distribution: those of :class:`ActorModule`.

    A features extractor shared with the critic belongs to the actor: the critic fit must
    not move what the policy outputs.

    :param policy: The actor-critic policy
    :return: The actor's parameters, each once, in a fixed order
    """
    return list(actor_module(policy).parameters())


@dataclass(frozen=True)
class CriticParts:
    """
    A policy class's critic where it is not SB3's (registered by :mod:`sb3_pg.common.recurrent` for
    sb3-contrib's recurrent policies: a critic that reads sequences).
    """

    #: ``policy -> [module, ...]``: the modules the critic's parameters are in (the actor's left out after)
    modules: Callable[[ActorCriticPolicy], list[nn.Module]]
    #: ``(policy, obs) -> values``: as :func:`predict_values_for_fit`, the graph through the critic's parameters only
    values_for_fit: Callable[[ActorCriticPolicy, Any], th.Tensor]


_CRITIC_PARTS: dict[type, CriticParts] = {}


def register_critic_parts(policy_class: type, parts: CriticParts) -> None:
    """Make :func:`critic_parameters` and :func:`predict_values_for_fit` use ``parts`` for ``policy_class`` and its subclasses."""
    _CRITIC_PARTS[policy_class] = parts


def _registered_for(registry: dict[type, Any], policy: ActorCriticPolicy) -> Any:
    """:return: what ``registry`` holds for the policy's class or its nearest base class, or ``None``"""
    return next((registry[cls] for cls in type(policy).__mro__ if cls in registry), None)


def _critic_parts(policy: ActorCriticPolicy) -> CriticParts | None:
    return _registered_for(_CRITIC_PARTS, policy)


def critic_parameters(policy: ActorCriticPolicy) -> list[nn.Parameter]:
    """
    Parameters of the value function that no action distribution depends on.

    :param policy: The actor-critic policy
    :return: The critic's parameters, each once, in a fixed order
    """
    parts = _critic_parts(policy)
    modules: list[nn.Module | nn.Parameter]
    if parts is not None:
        modules = list(parts.modules(policy))
    else:
        modules = [policy.mlp_extractor.value_net, policy.value_net]
        if not policy.share_features_extractor:
            modules.insert(0, policy.vf_features_extractor)
    return _unique_parameters(modules, exclude={id(p) for p in actor_parameters(policy)})


def observation_rows(obs: Any, index: th.Tensor | slice) -> Any:
    """
    :param obs: A batch of observations (a tensor, or a dict of tensors), or an actor input that
        carries more with them and slices itself with a ``rows(index)`` method (the masked actor's)
    :return: its rows ``index``
    """
    if isinstance(obs, th.Tensor):
        return obs[index]
    if isinstance(obs, dict):
        return {key: value[index] for key, value in obs.items()}
    return obs.rows(index)


def n_observations(obs: Any) -> int:
    """:return: how many observations a batch holds (as :func:`observation_rows` takes it)"""
    if isinstance(obs, th.Tensor):
        return len(obs)
    if isinstance(obs, dict):
        return len(obs[next(iter(obs))])
    return len(obs)


def _features(policy: ActorCriticPolicy, obs: PyTorchObs, extractor: nn.Module) -> th.Tensor:
    # ActorCriticPolicy.extract_features ignores the extractor it is given when not shared
    return extractor(preprocess_obs(obs, policy.observation_space, normalize_images=policy.normalize_images))


def critic_forward(policy: ActorCriticPolicy, features: th.Tensor, time_feature: th.Tensor | None = None) -> th.Tensor:
    """
    The critic after the features extractor.

    :param policy: The actor-critic policy
    :param features: The critic's features
    :param time_feature: ``t / T`` of each observation, for a critic widened by
        :func:`widen_critic_input`; ``None`` for SB3's critic
    :return: Flat tensor of values
    """
    if time_feature is not None:
        features = th.cat([features, time_feature.reshape(-1, 1).to(features.dtype)], dim=1)
    return policy.value_net(policy.mlp_extractor.forward_critic(features)).flatten()


def predict_values_for_fit(policy: ActorCriticPolicy, obs: PyTorchObs, time_feature: th.Tensor | None = None) -> th.Tensor:
    """
    Value predictions whose graph reaches the critic's parameters only.

    With a shared features extractor the features are computed without a graph, so fitting
    the critic neither moves nor even differentiates through the actor's trunk.

    :param policy: The actor-critic policy
    :param obs: Observations
    :param time_feature: ``t / T`` of each observation (see :func:`critic_forward`)
    :return: Flat tensor of values
    """
    parts = _critic_parts(policy)
    if parts is not None:
        if time_feature is not None:
            raise InvalidArgumentError(f"{type(policy).__name__}'s critic reads no time feature")
        return parts.values_for_fit(policy, obs)
    if policy.share_features_extractor:
        with th.no_grad():
            features = _features(policy, obs, policy.features_extractor)
    else:
        features = _features(policy, obs, policy.vf_features_extractor)
    return critic_forward(policy, features, time_feature)


@th.no_grad()
def critic_values(policy: ActorCriticPolicy, obs: PyTorchObs, time_feature: th.Tensor | None = None) -> th.Tensor:
    """
    :param policy: The actor-critic policy
    :param obs: Observations
    :param time_feature: ``t / T`` of each observation (see :func:`critic_forward`); ``None``:
        SB3's own ``policy.predict_values``
    :return: Flat tensor of values, without a graph
    """
    if time_feature is None:
        return policy.predict_values(obs).flatten()
    return critic_forward(policy, _features(policy, obs, policy.vf_features_extractor), time_feature)


def widen_critic_input(policy: ActorCriticPolicy, n_extra_inputs: int) -> None:
    """
    Rebuild the critic's MLP (``mlp_extractor.value_net``, ``value_net``) to read the features
    and ``n_extra_inputs`` more numbers, initialised as SB3 initialises it; the actor and the
    features extractors are untouched. The policy's ``predict_values``, ``evaluate_actions``
    and ``forward`` then no longer apply (they pass the features alone): values come from
    :func:`critic_values` and :func:`predict_values_for_fit` with the extra inputs.

    :param policy: An ``ActorCriticPolicy`` with SB3's ``MlpExtractor``
    :param n_extra_inputs: How many inputs to add
    :raises InvalidArgumentError: for another ``mlp_extractor`` (a custom ``_build_mlp_extractor``)
    """
    if type(policy.mlp_extractor) is not MlpExtractor:
        raise InvalidArgumentError(
            f"a critic with extra inputs is built from SB3's MlpExtractor; this policy's mlp_extractor is a "
            f"{type(policy.mlp_extractor).__name__}"
        )
    wider = MlpExtractor(policy.features_dim + n_extra_inputs, net_arch=policy.net_arch, activation_fn=policy.activation_fn,
                         device=policy.device)
    policy.mlp_extractor.value_net = wider.value_net
    policy.mlp_extractor.latent_dim_vf = wider.latent_dim_vf
    policy.value_net = th.nn.Linear(wider.latent_dim_vf, 1).to(policy.device)
    if policy.ortho_init:
        # SB3's gains (ActorCriticPolicy._build)
        policy.mlp_extractor.value_net.apply(partial(policy.init_weights, gain=np.sqrt(2)))
        policy.value_net.apply(partial(policy.init_weights, gain=1))


class ActorModule(nn.Module):
    """
    The actor of an ``ActorCriticPolicy`` as one module that holds each of its parts once and
    nothing of the critic: the features extractor the actor reads, ``mlp_extractor.policy_net``,
    ``action_net`` and, for Gaussian actions, ``log_std``. Its parameters are the policy's own
    ``nn.Parameter`` objects (no copies).

    SB3 registers a shared features extractor under two names (``features_extractor`` and
    ``pi_features_extractor``). ``torch.func.functional_call`` over a module in which one
    submodule is reachable by two paths puts the wrong tensors back when it restores the
    originals, so ``torch.func`` is given this module, never the policy.

    :param policy: The actor-critic policy
    """

    _policy: ActorCriticPolicy
    log_std: th.Tensor | None

    def __init__(self, policy: ActorCriticPolicy):
        super().__init__()
        self.features_extractor = policy.pi_features_extractor
        self.policy_net = policy.mlp_extractor.policy_net
        self.action_net = policy.action_net
        # A Parameter, or a plain tensor while torch.func substitutes the policy's own
        log_std = getattr(policy, "log_std", None)
        self.log_std = log_std if isinstance(log_std, th.Tensor) else None
        # Plain attributes, not submodules: the policy would bring the critic along
        self.__dict__["_policy"] = policy

    def trunk(self, obs: PyTorchObs) -> th.Tensor:
        """
        :param obs: Observations
        :return: What the actor's MLP (``mlp_extractor.policy_net``) reads: the features (a recurrent
            actor's LSTM outputs, :mod:`sb3_pg.common.recurrent`)
        """
        return _features(self._policy, obs, self.features_extractor)

    def forward(self, obs: PyTorchObs) -> tuple[th.Tensor, ...]:
        """
        :param obs: Observations
        :return: The tensors that ``policy.action_dist.proba_distribution`` takes, in its
            argument order: logits for Categorical, MultiCategorical and Bernoulli;
            ``(mean, log_std)`` for a diagonal Gaussian; ``(mean, log_std, latent_sde)`` for gSDE
        """
        return self.head(self.trunk(obs))

    def head(self, trunk_output: th.Tensor) -> tuple[th.Tensor, ...]:
        """:return: :meth:`forward`'s output from the trunk's (what ``mlp_extractor.policy_net`` reads)"""
        policy = self._policy
        # forward_actor runs through self.policy_net: the same module object
        latent_pi = policy.mlp_extractor.forward_actor(trunk_output)
        mean_actions = self.action_net(latent_pi)
        # log_std is read from this module, where torch.func substitutes it
        if isinstance(policy.action_dist, (StateDependentNoiseDistribution, DiagGaussianDistribution)):
            assert self.log_std is not None  # both Gaussians have one
            if isinstance(policy.action_dist, StateDependentNoiseDistribution):
                return (mean_actions, self.log_std, latent_pi)
            return (mean_actions, self.log_std)
        return (mean_actions,)


#: Actor modules of policy classes whose actor reads more than the observations (registered by
#: :mod:`sb3_pg.common.masking` for sb3-contrib's maskable policies); any other policy: ActorModule
_ACTOR_MODULES: dict[type, type[ActorModule]] = {}


def register_actor_module(policy_class: type, module_class: type[ActorModule]) -> None:
    """Make :func:`actor_module` build ``module_class`` for ``policy_class`` and its subclasses."""
    _ACTOR_MODULES[policy_class] = module_class


def actor_module(policy: ActorCriticPolicy) -> ActorModule:
    """:return: the actor of ``policy`` as one module (:class:`ActorModule`, or the one registered for its class)"""
    module_class = _registered_for(_ACTOR_MODULES, policy) or ActorModule
    return module_class(policy)


def distribution_inputs(policy: ActorCriticPolicy, obs: Any) -> tuple[th.Tensor, ...]:
    """
    The tensors that ``policy.action_dist.proba_distribution`` takes (see :class:`ActorModule`).

    :param policy: The actor-critic policy
    :param obs: Observations (with their action masks for a maskable policy: what its actor module reads)
    :return: Tuple of tensors
    """
    return actor_module(policy)(obs)


def torch_distribution(policy: ActorCriticPolicy, inputs: Sequence[th.Tensor]) -> th.distributions.Distribution | list:
    """
    A fresh torch distribution (a list of them for MultiCategorical) from ``inputs``.

    SB3 reuses one ``Distribution`` object per policy and overwrites it at every call, so the
    object it holds is taken out at once: a later call cannot change it.

    :param policy: The actor-critic policy
    :param inputs: As returned by :func:`distribution_inputs`
    :return: The torch distribution(s)
    """
    return held_distribution(policy.action_dist.proba_distribution(*inputs))


def held_distribution(distribution: Any) -> th.distributions.Distribution | list:
    """:return: the torch distribution(s) an SB3 (or sb3-contrib) ``Distribution`` holds now"""
    # sb3-contrib's MaskableMultiCategoricalDistribution holds its list as ``distributions`` (its ``distribution`` is None)
    parts = getattr(distribution, "distributions", None)
    return distribution.distribution if parts is None else parts


def kl_per_state(old: th.distributions.Distribution | list, new: th.distributions.Distribution | list) -> th.Tensor:
    """
    KL(old || new) for each state, summed over independent action dimensions.

    :param old: Distribution(s) of the policy before the step
    :param new: Distribution(s) of the policy after the step
    :return: Tensor of shape (n_states,)
    """
    if isinstance(old, list) or isinstance(new, list):
        assert isinstance(old, list) and isinstance(new, list), "both or neither MultiCategorical"
        return th.stack([th.distributions.kl_divergence(o, n) for o, n in zip(old, new, strict=True)], dim=1).sum(dim=1)
    return summed_per_state(th.distributions.kl_divergence(old, new))


def summed_per_state(values: th.Tensor) -> th.Tensor:
    """Sum a torch distribution's per-state values over the action dimensions.

    Categorical gives ``(n,)``, Normal and Bernoulli ``(n, action_dim)``.

    :param values: per-state (and maybe per-dimension) values, such as log-probabilities
    :return: one value a state, shape ``(n,)``
    """
    return values.flatten(start_dim=1).sum(dim=1) if values.dim() > 1 else values
