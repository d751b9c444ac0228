"""Fitting the baseline (value function) to its targets, apart from the policy step."""

import torch as th
import torch.nn.functional as F
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.type_aliases import PyTorchObs

from sb3_pg.common.policy_parts import observation_rows, predict_values_for_fit

VALUE_FITTERS = ("lbfgs", "adam")


def value_loss(
    policy: ActorCriticPolicy, obs: PyTorchObs, targets: th.Tensor, time_feature: th.Tensor | None = None
) -> th.Tensor:
    """
    :param policy: The actor-critic policy
    :param obs: Observations
    :param targets: Regression targets
    :param time_feature: ``t / T`` of each observation, for a critic that reads it
        (:func:`~sb3_pg.common.policy_parts.widen_critic_input`); else ``None``
    :return: Mean squared error of the value predictions (graph only through the critic)
    """
    return F.mse_loss(predict_values_for_fit(policy, obs, time_feature), targets)


def fit_full_batch_lbfgs(
    policy: ActorCriticPolicy, optimizer: th.optim.LBFGS, obs: PyTorchObs, targets: th.Tensor,
    time_feature: th.Tensor | None = None
) -> None:
    """
    One ``LBFGS.step`` on the whole batch (the thesis's sec. 2.3.2 choice); the optimizer's
    ``max_iter`` bounds the iterations. The curvature history is cleared first: each batch
    is a new regression problem.

    :param policy: The actor-critic policy
    :param optimizer: L-BFGS over the critic's parameters
    :param obs: All observations of the batch
    :param targets: All targets of the batch
    :param time_feature: ``t / T`` of each observation, or ``None`` (see :func:`value_loss`)
    """
    optimizer.state.clear()

    def closure() -> th.Tensor:
        optimizer.zero_grad()
        loss = value_loss(policy, obs, targets, time_feature)
        loss.backward()
        return loss

    optimizer.step(closure)


def make_adam(params: list[th.nn.Parameter], lr: float) -> th.optim.Adam:
    """
    :return: Adam over ``params``, fused (one kernel for all parameters) where this torch build
        supports it: the same update, at a fraction of the per-step overhead of small critics
    """
    try:
        return th.optim.Adam(params, lr=lr, fused=True)
    except (RuntimeError, TypeError):
        return th.optim.Adam(params, lr=lr)


def fit_minibatch_adam(
    policy: ActorCriticPolicy, optimizer: th.optim.Optimizer, obs: PyTorchObs, targets: th.Tensor, n_epochs: int,
    batch_size: int, time_feature: th.Tensor | None = None
) -> None:
    """
    ``n_epochs`` passes over the batch in shuffled minibatches of ``batch_size`` (the last one
    may be smaller), one optimizer step each: how sb3-contrib's TRPO fits its critic. The batch
    is indexed as tensors, not re-read from the rollout buffer for every minibatch.

    :param policy: The actor-critic policy
    :param optimizer: Optimizer over the critic's parameters
    :param obs: All observations of the batch
    :param targets: All targets of the batch
    :param n_epochs: Passes over the batch
    :param batch_size: Minibatch size
    :param time_feature: ``t / T`` of each observation, or ``None`` (see :func:`value_loss`)
    """
    n = len(targets)
    for _ in range(n_epochs):
        # Shuffled once per epoch, so that each minibatch is a slice (a view, no gather)
        order = th.randperm(n, device=targets.device)
        shuffled_obs, shuffled_targets = observation_rows(obs, order), targets[order]
        shuffled_time = time_feature[order] if time_feature is not None else None
        for start in range(0, n, batch_size):
            end = start + batch_size
            optimizer.zero_grad()
            minibatch_time = shuffled_time[start:end] if shuffled_time is not None else None
            value_loss(
                policy, observation_rows(shuffled_obs, slice(start, end)), shuffled_targets[start:end], minibatch_time
            ).backward()
            optimizer.step()
