"""Fitting the baseline (value function) to its targets, apart from the policy step."""

import torch as th
import torch.nn.functional as F
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.type_aliases import PyTorchObs

from sb3_pg.common.policy_parts import observation_rows, predict_values_for_fit

VALUE_FITTERS = ("lbfgs", "adam")


def value_loss(policy: ActorCriticPolicy, obs: PyTorchObs, targets: th.Tensor) -> th.Tensor:
    """
    :param policy: The actor-critic policy
    :param obs: Observations
    :param targets: Regression targets
    :return: Mean squared error of the value predictions (graph only through the critic)
    """
    return F.mse_loss(predict_values_for_fit(policy, obs), targets)


def fit_full_batch_lbfgs(policy: ActorCriticPolicy, optimizer: th.optim.LBFGS, obs: PyTorchObs, targets: th.Tensor) -> None:
    """
    One ``LBFGS.step`` on the whole batch (the thesis's sec. 2.3.2 choice); the optimizer's
    ``max_iter`` bounds the iterations. The curvature history is cleared first: each batch
    is a new regression problem.

    :param policy: The actor-critic policy
    :param optimizer: L-BFGS over the critic's parameters
    :param obs: All observations of the batch
    :param targets: All targets of the batch
    """
    optimizer.state.clear()

    def closure() -> th.Tensor:
        optimizer.zero_grad()
        loss = value_loss(policy, obs, targets)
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
    batch_size: int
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
    """
    n = len(targets)
    for _ in range(n_epochs):
        # Shuffled once per epoch, so that each minibatch is a slice (a view, no gather)
        order = th.randperm(n, device=targets.device)
        shuffled_obs, shuffled_targets = observation_rows(obs, order), targets[order]
        for start in range(0, n, batch_size):
            end = start + batch_size
            optimizer.zero_grad()
            value_loss(policy, observation_rows(shuffled_obs, slice(start, end)), shuffled_targets[start:end]).backward()
            optimizer.step()
