"""
Fitting the baseline (value function) to its targets, apart from the policy step: the loss,
the two fits (L-BFGS on the full batch, Adam over minibatches) and :class:`CriticFit`, which
builds the critic's optimizer and fits one batch.
"""

import math
from dataclasses import dataclass, fields
from typing import Any

import torch as th
import torch.nn.functional as F
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.type_aliases import PyTorchObs, Schedule
from stable_baselines3.common.utils import update_learning_rate

from sb3_pg.common.flat import assign_flat_parameters, flat_parameters
from sb3_pg.common.kfac_critic import KroneckerFactoredGaussNewton, fit_full_batch_kfac
from sb3_pg.common.policy_parts import critic_parameters, n_observations, observation_rows, predict_values_for_fit
from sb3_pg.common.schedules import as_schedule

#: The Adam critic's learning rate when none is given (sb3-contrib's TRPO default)
ADAM_CRITIC_LEARNING_RATE = 1e-3
#: The K-FAC critic's largest step when none is given (the trust region sets smaller ones)
KFAC_CRITIC_MAX_STEP = 1.0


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


def shuffled_orders(n: int, n_epochs: int, device: th.device | str = "cpu") -> list[th.Tensor]:
    """
    :return: one random permutation of ``range(n)`` per epoch of the Adam fit, drawn from torch's
        global generator in epoch order (the fit draws nothing else, so drawing them all first
        consumes the generator exactly as drawing each at its epoch's start)
    """
    return [th.randperm(n, device=device) for _ in range(n_epochs)]


def fit_minibatch_adam(
    policy: ActorCriticPolicy, optimizer: th.optim.Optimizer, obs: PyTorchObs, targets: th.Tensor, n_epochs: int,
    batch_size: int, time_feature: th.Tensor | None = None, orders: list[th.Tensor] | None = None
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
    :param orders: Each epoch's shuffle (:func:`shuffled_orders`) of the observations (of the sequences, for
        a recurrent critic: its minibatches are whole sequences, ``batch_size`` steps on average); ``None``: drawn here
    """
    n = len(targets)
    if orders is None:
        orders = shuffled_orders(n_observations(obs), n_epochs, targets.device)
    if len(orders) != n_epochs:
        raise ValueError(f"fit_minibatch_adam needs one order per epoch: {n_epochs} epochs, {len(orders)} orders")
    for order in orders:
        if hasattr(obs, "minibatches"):  # a recurrent critic's batch: minibatches of whole sequences, in the order drawn
            for minibatch_obs, minibatch_targets in obs.minibatches(targets, order, batch_size):
                optimizer.zero_grad()
                value_loss(policy, minibatch_obs, minibatch_targets).backward()
                optimizer.step()
            continue
        # Shuffled once per epoch, so that each minibatch is a slice (a view, no gather)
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


@dataclass
class CriticBatch:
    """
    Everything one fit reads, gathered (and the Adam fit's shuffles drawn) before it starts: a fit
    run in another process then needs nothing else, and draws no random numbers.
    The arguments of :meth:`CriticFit.fit`.
    """

    observations: PyTorchObs
    targets: th.Tensor
    old_values: th.Tensor
    n_updates: int
    batch_size: int
    progress_remaining: float
    time_feature: th.Tensor | None
    orders: list[th.Tensor] | None


class CriticFit:
    """
    The critic's optimizer and the fit of one batch (thesis sec. 2.3.2): L-BFGS on the whole
    batch (a unit initial step: its strong-Wolfe line search scales each step), or Adam over
    minibatches with a learning rate that follows its schedule. A fit that ends non-finite
    restores the critic and clears the optimizer's state.

    :param policy: The actor-critic policy; the fit moves :func:`~sb3_pg.common.policy_parts.critic_parameters` only
    :param value_fitter: ``"lbfgs"`` or ``"adam"``
    :param learning_rate: The Adam fit's learning rate, float or schedule (``None``: 1e-3), or the K-FAC
        fit's largest step (``None``: 1); none for L-BFGS
    :param n_updates: L-BFGS iterations (the optimizer's ``max_iter`` until :meth:`fit` sets another)
    :param max_kl: The K-FAC fit's trust region per step (:func:`~sb3_pg.common.kfac_critic.fit_full_batch_kfac`)
    """

    def __init__(self, policy: ActorCriticPolicy, value_fitter: str, learning_rate: float | Schedule | None, n_updates: int,
                 max_kl: float = 0.01):
        self.policy = policy
        self.value_fitter = value_fitter
        self.n_updates = n_updates
        self.max_kl = max_kl
        self.params = critic_parameters(policy)
        self.optimizer: Any
        if value_fitter == "lbfgs":
            self.learning_rate_schedule: Schedule | None = None
            self.optimizer = th.optim.LBFGS(self.params, lr=1.0, max_iter=n_updates, line_search_fn="strong_wolfe")
        elif value_fitter == "kfac":
            self.learning_rate_schedule = as_schedule(KFAC_CRITIC_MAX_STEP if learning_rate is None else learning_rate)
            # The factors stand where an optimizer's state does: saved with the model as critic_optimizer
            self.optimizer = KroneckerFactoredGaussNewton(policy, self.params)
        else:
            rate = ADAM_CRITIC_LEARNING_RATE if learning_rate is None else learning_rate
            self.learning_rate_schedule = as_schedule(rate)
            self.optimizer = make_adam(self.params, lr=self.learning_rate_schedule(1.0))

    def fit_batch(self, batch: CriticBatch) -> dict[str, Any]:
        """:meth:`fit` on a :class:`CriticBatch`"""
        return self.fit(**{field.name: getattr(batch, field.name) for field in fields(batch)})

    def fit(self, observations: PyTorchObs, targets: th.Tensor, old_values: th.Tensor, n_updates: int, batch_size: int,
            progress_remaining: float, time_feature: th.Tensor | None = None,
            orders: list[th.Tensor] | None = None) -> dict[str, Any]:
        """
        Fit the critic to ``targets``.

        :param observations: The batch's observations
        :param targets: Its regression targets
        :param old_values: The critic's predictions before the fit (the rollout's values)
        :param n_updates: L-BFGS iterations, or Adam epochs
        :param batch_size: Adam's minibatch size
        :param progress_remaining: SB3's remaining progress, for the learning-rate schedule
        :param time_feature: ``t / T`` of each observation, for a critic that reads it
        :param orders: The Adam fit's shuffle of each epoch (:func:`shuffled_orders`); ``None``:
            drawn during the fit. L-BFGS uses none
        :return: the logs (``value_loss_before``, ``value_loss``, the Adam rate as
            ``critic_learning_rate``) and ``"skipped": True`` where the fit was undone
        """
        logs: dict[str, Any] = {}
        if self.learning_rate_schedule is not None:
            rate = self.learning_rate_schedule(progress_remaining)
            if self.value_fitter == "adam":
                update_learning_rate(self.optimizer, rate)
            logs["critic_learning_rate"] = rate
        else:
            # Read at every fit, so a changed n_critic_updates applies (max_eval as L-BFGS's default)
            group = self.optimizer.param_groups[0]
            group["max_iter"], group["max_eval"] = n_updates, n_updates * 5 // 4
        # The rollout's values are the critic's predictions now: no pass to recompute them
        loss_before = F.mse_loss(old_values, targets).item()
        phi_k = flat_parameters(self.params)
        if self.value_fitter == "lbfgs":
            fit_full_batch_lbfgs(self.policy, self.optimizer, observations, targets, time_feature)
        elif self.value_fitter == "kfac":
            logs.update(fit_full_batch_kfac(self.policy, self.optimizer, observations, targets, n_updates,
                                            logs["critic_learning_rate"], self.max_kl, time_feature))
        else:
            fit_minibatch_adam(self.policy, self.optimizer, observations, targets, n_updates, batch_size, time_feature,
                               orders)
        with th.no_grad():
            loss_after = value_loss(self.policy, observations, targets, time_feature).item()
        if not math.isfinite(loss_after) or not bool(th.isfinite(flat_parameters(self.params)).all()):
            assign_flat_parameters(self.params, phi_k)
            if self.value_fitter != "kfac":  # the K-FAC factors hold statistics of states, not of the steps
                self.optimizer.state.clear()
            logs["skipped"] = True
            loss_after = loss_before
        return {**logs, "value_loss_before": loss_before, "value_loss": loss_after}
