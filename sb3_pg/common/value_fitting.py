"""Fitting the baseline (value function) to its targets, apart from the policy step."""

import torch as th
import torch.nn.functional as F
from stable_baselines3.common.buffers import RolloutBuffer
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.type_aliases import PyTorchObs

from sb3_pg.common.policy_parts import predict_values_for_fit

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


def fit_minibatch_adam(
    policy: ActorCriticPolicy, optimizer: th.optim.Optimizer, rollout_buffer: RolloutBuffer, n_epochs: int, batch_size: int
) -> None:
    """
    ``n_epochs`` passes of minibatch gradient steps (as sb3-contrib's TRPO fits its critic).

    :param policy: The actor-critic policy
    :param optimizer: Optimizer over the critic's parameters
    :param rollout_buffer: Buffer holding the batch, with its ``returns`` as targets
    :param n_epochs: Passes over the batch
    :param batch_size: Minibatch size
    """
    for _ in range(n_epochs):
        for data in rollout_buffer.get(batch_size):
            optimizer.zero_grad()
            value_loss(policy, data.observations, data.returns).backward()
            optimizer.step()
