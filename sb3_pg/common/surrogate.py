"""
The policy's side of an iteration at ``theta_k``: the batch the policy step works on, with the
policy gradient (thesis eq. 2.2), and the surrogate gain and mean KL of a moved policy (sec. 4.3)
that NPG's and TRPO's steps are measured by.
"""

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import torch as th
from gymnasium import spaces
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.type_aliases import PyTorchObs, RolloutBufferSamples
from torch import nn

from sb3_pg.common.flat import assign_flat_parameters, flat_grad, flat_parameters
from sb3_pg.common.policy_parts import actor_parameters, distribution_inputs, held_distribution, kl_per_state, torch_distribution


@dataclass
class PolicyBatch:
    """One iteration's data for the policy step, with the policy's state at ``theta_k``."""

    observations: PyTorchObs
    actions: th.Tensor
    advantages: th.Tensor
    #: Log-probabilities of the actions under ``theta_k`` (no graph)
    old_log_prob: th.Tensor
    #: Action distribution(s) under ``theta_k`` (no graph)
    old_distribution: Any
    #: Actor's parameters, the ones the step moves
    params: list[nn.Parameter]
    #: Gradient of ``mean(A * log pi)`` over ``params`` at ``theta_k`` (an ascent direction)
    gradient: th.Tensor


def policy_batch(
    policy: ActorCriticPolicy, data: RolloutBufferSamples, action_space: spaces.Space, normalize_advantage: bool
) -> tuple[PolicyBatch, dict[str, Any]]:
    """
    Advantages, the distribution at ``theta_k`` and the policy gradient (thesis eq. 2.2, Algorithm 2 line 12).

    :param policy: The actor-critic policy, at ``theta_k``
    :param data: The whole batch, from the rollout buffer
    :param action_space: The env's action space
    :param normalize_advantage: Normalize the advantages over the batch
    :return: The batch, and its logs (``policy_loss``, ``grad_norm``, ``entropy``)
    """
    actions = data.actions
    if isinstance(action_space, spaces.Discrete):
        actions = actions.long().flatten()
    advantages = data.advantages
    if normalize_advantage and len(advantages) > 1:
        advantages = (advantages - advantages.mean()) / (advantages.std() + 1e-8)

    params = actor_parameters(policy)
    inputs = distribution_inputs(policy, data.observations)
    old_distribution = torch_distribution(policy, tuple(i.detach() for i in inputs))
    distribution = policy.action_dist.proba_distribution(*inputs)
    # The one pass whose graph the gradient needs; its detached log-probabilities are theta_k's
    log_prob = distribution.log_prob(actions)
    entropy = distribution.entropy()
    # Mean over all N transitions, as the thesis (sec. 2.3.2)
    objective = (advantages * log_prob).mean()
    gradient = flat_grad(objective, params)
    batch = PolicyBatch(data.observations, actions, advantages, log_prob.detach(), old_distribution, params, gradient)
    logs: dict[str, Any] = {
        "policy_loss": -objective.item(),
        "grad_norm": gradient.norm().item(),
        "entropy": float("nan") if entropy is None else entropy.mean().item(),
    }
    return batch, logs


def surrogate_and_kl(policy: ActorCriticPolicy, batch: PolicyBatch) -> tuple[float, float]:
    """
    :param policy: The actor-critic policy, at the parameters to measure
    :param batch: The iteration's batch at ``theta_k``
    :return: Surrogate gain ``L(theta) - L(theta_k)`` with ``L = mean(ratio * A)`` (thesis
        sec. 4.3), and the mean ``KL(pi_k || pi_theta)`` summed over action dimensions
    """
    inputs = distribution_inputs(policy, batch.observations)
    distribution = policy.action_dist.proba_distribution(*inputs)
    ratio = th.exp(distribution.log_prob(batch.actions) - batch.old_log_prob)
    gain = ((ratio - 1.0) * batch.advantages).mean()
    kl = kl_per_state(batch.old_distribution, held_distribution(distribution)).mean()
    return gain.item(), kl.item()


def guarded_step(
    batch: PolicyBatch, finite_loss: bool, step: Callable[[PolicyBatch], dict[str, Any]]
) -> tuple[dict[str, Any], bool]:
    """
    A policy step that never leaves the actor corrupted.

    :param batch: The iteration's data and gradient, at ``theta_k``
    :param finite_loss: Whether the batch's loss was finite
    :param step: The step; its logs' ``"skipped": True`` asks for ``theta_k`` back
    :return: the step's logs (``kl_divergence`` 0 where ``theta_k`` was restored), and whether it was:
        where the loss or the gradient is not finite (the step is not taken), the step asked, or
        the parameters it left are not finite
    """
    theta_k = flat_parameters(batch.params)
    finite = finite_loss and bool(th.isfinite(batch.gradient).all())
    logs: dict[str, Any] = step(batch) if finite else {"skipped": True}
    if logs.pop("skipped", False) or not bool(th.isfinite(flat_parameters(batch.params)).all()):
        assign_flat_parameters(batch.params, theta_k)
        logs["kl_divergence"] = 0.0  # back at theta_k
        return logs, True
    return logs, False
