"""
The baseline's fit at each update, as the algorithms call it: :class:`CriticUpdates` builds the
fit's batch from the rollout's samples and runs it at once, or (``overlap_critic_fit``) in an
:class:`~sb3_pg.common.overlapped_fit.OverlappedCriticFit` beside the next rollout where that gives
the same numbers and its worker can run; :class:`BaselineFitMixin` is that fit as the algorithm's
methods (the fit now, the wait for the one beside the rollout, its logs).
"""

import warnings
from typing import Any

import torch as th
from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.type_aliases import RolloutBufferSamples, Schedule

from sb3_pg.common.critic import CriticBatch, CriticFit, shuffled_orders
from sb3_pg.common.overlapped_fit import OverlappedCriticFit, overlap_blocker, worker_blocker
from sb3_pg.common.policy_parts import n_observations


class CriticUpdates:
    """
    Each update's critic fit: its batch (:meth:`batch`), then at once (the caller's
    :meth:`CriticFit.fit_batch`) or beside the next rollout (:meth:`submit`, then :meth:`finish`).

    :param policy: The model's policy
    :param value_fitter: ``"lbfgs"`` or ``"adam"`` (:class:`~sb3_pg.common.critic.CriticFit`)
    :param learning_rate: The Adam fit's learning rate, float or schedule (``None``: its default)
    :param n_updates: L-BFGS iterations, or Adam epochs
    :param time_feature: Whether the critic reads ``t / T`` (the samples carry it)
    :param overlap: Whether each fit is asked to run beside the next rollout
    :param batched_rollout: Whether the rollout samples with the actor alone
    :param owner: The algorithm's name, for the warnings
    :param max_kl: The K-FAC fit's trust region per step
    """

    def __init__(self, policy: ActorCriticPolicy, value_fitter: str, learning_rate: float | Schedule | None, n_updates: int,
                 time_feature: bool, overlap: bool, batched_rollout: bool, owner: str, max_kl: float = 0.01):
        self.fit = CriticFit(policy, value_fitter, learning_rate, n_updates, max_kl)
        self.time_feature = time_feature
        self.overlapped: OverlappedCriticFit | None = None
        self._warned_off = False
        if overlap:
            blocker = overlap_blocker(policy, batched_rollout)
            if value_fitter == "kfac":  # its factors change with each fit; the worker protocol sends an optimizer's state
                blocker = "value_fitter='kfac' fits the critic with factors the worker does not keep"
            if blocker is None:
                self.overlapped = OverlappedCriticFit(policy, self.fit)
            else:  # stacklevel: the algorithm's constructor, as the user's code called it
                warnings.warn(f"overlap_critic_fit=True is off for this {owner}: {blocker}. The critic is fitted before "
                              f"the next rollout; pass overlap_critic_fit=False to say so", UserWarning, stacklevel=5)

    def batch(self, data: RolloutBufferSamples, progress_remaining: float, n_updates: int, batch_size: int,
              value_target_mixing: float) -> CriticBatch:
        """
        :param data: The update's samples
        :param progress_remaining: SB3's remaining progress (the Adam fit's learning-rate schedule reads it)
        :param n_updates: L-BFGS iterations, or Adam epochs (the model's, as it is now)
        :param batch_size: The Adam fit's minibatch size
        :param value_target_mixing: ``m`` of the damped targets ``(1 - m) * target + m * V_old``
        :return: what the fit of this update reads, its Adam shuffles drawn now (from torch's generator, in this process)
        """
        # The thesis's code mixes the old predictions into the targets (a damped fit)
        targets = data.returns
        if value_target_mixing > 0:
            targets = (1.0 - value_target_mixing) * data.returns + value_target_mixing * data.old_values
        time = data.time_features if self.time_feature else None  # type: ignore[attr-defined]
        # One permutation per epoch of the observations (of the sequences, for a recurrent critic)
        n = n_observations(data.observations)
        orders = shuffled_orders(n, n_updates, targets.device) if self.fit.value_fitter == "adam" else None
        return CriticBatch(data.observations, targets, data.old_values, n_updates, batch_size, progress_remaining, time, orders)

    def submit(self, batch: CriticBatch) -> bool:
        """:return: whether the fit of ``batch`` started beside the next rollout (else the caller fits it now)"""
        if self.overlapped is None:
            return False
        if self.overlapped.submit(batch):
            return True
        if not self._warned_off:
            warnings.warn(f"overlap_critic_fit=True is off for now: {worker_blocker()}. The critic is fitted before the "
                          f"next rollout", UserWarning, stacklevel=3)
            self._warned_off = True
        return False

    def finish(self) -> dict[str, Any] | None:
        """
        Wait for the fit running beside the rollout, if one is, and put its result in the model.

        :return: its logs; ``None`` where none was running
        """
        if self.overlapped is None or not self.overlapped.pending:
            return None
        return self.overlapped.result()

    def close(self) -> None:
        """Stop the worker, if there is one (:meth:`finish` first: a fit not taken is lost)."""
        if self.overlapped is not None:
            self.overlapped.close()


class BaselineFitMixin(OnPolicyAlgorithm):
    """
    The baseline's fit as the algorithms expose it: each update's :class:`CriticUpdates`
    (``critic_updates``, set up by the algorithm), the fit now (:meth:`_fit_value_function`) or
    the one beside the rollout waited for (:meth:`_finish_critic_fit`, also before ``save`` and
    ``set_parameters``), its logs, and the critic's optimizer under the name the model saves.
    """

    critic_updates: CriticUpdates
    n_critic_updates: int
    batch_size: int
    value_target_mixing: float
    n_skipped_value_fits: int

    @property
    def critic_fit(self) -> CriticFit:
        return self.critic_updates.fit

    @property
    def overlapped_fit(self) -> OverlappedCriticFit | None:
        """The worker that fits the critic beside the next rollout, where ``overlap_critic_fit`` asks and it is exact"""
        return self.critic_updates.overlapped

    @property
    def critic_optimizer(self) -> th.optim.Optimizer:  # saved with the model under this name
        return self.critic_updates.fit.optimizer

    def _finish_critic_fit(self) -> None:
        """Wait for the critic fit running beside the rollout (if one is), take its result and log it."""
        logs = self.critic_updates.finish()
        if logs is not None:
            self._record_critic_fit(logs)

    def save(self, path: Any, exclude: Any = None, include: Any = None) -> None:
        """SB3's ``save``, once the critic fit beside the rollout (if one runs) has ended: as a sequential fit leaves it."""
        self._finish_critic_fit()
        super().save(path, exclude=exclude, include=include)

    def set_parameters(self, load_path_or_dict: Any, exact_match: bool = True, device: th.device | str = "auto") -> None:
        """SB3's ``set_parameters``, after the critic fit running beside the rollout (if one is): it cannot overwrite them."""
        self._finish_critic_fit()
        super().set_parameters(load_path_or_dict, exact_match=exact_match, device=device)

    def _training_samples(self) -> RolloutBufferSamples:
        """:return: the whole rollout buffer as one batch, what the policy step and the critic fit read"""
        return next(self.rollout_buffer.get(batch_size=None))

    def _critic_batch(self, data: RolloutBufferSamples) -> CriticBatch:
        """:return: the critic fit's batch of this update, with the settings as they are now"""
        return self.critic_updates.batch(data, self._schedule_progress, self.n_critic_updates, self.batch_size,
                                         self.value_target_mixing)

    def _fit_value_function(self, batch: CriticBatch | None = None) -> dict[str, Any]:
        """
        Fit the critic to ``batch`` (the rollout buffer's by default) now, and log it; a
        non-finite result restores it.

        :return: the fit's logs
        """
        if batch is None:
            batch = self._critic_batch(self._training_samples())
        return self._record_critic_fit(self.critic_updates.fit.fit_batch(batch))

    def _record_critic_fit(self, logs: dict[str, Any]) -> dict[str, Any]:
        """Log one critic fit's result under ``train/``, counting it where it was undone; :return: its logs"""
        if logs.pop("skipped", False):
            self.n_skipped_value_fits += 1
        self._record_train_values(logs)
        self.logger.record("train/skipped_value_fits", self.n_skipped_value_fits)
        return logs

    @property
    def _schedule_progress(self) -> float:
        """SB3's remaining progress, clipped at 0: the last batch may overshoot ``total_timesteps``, and a
        schedule below 0 (a linear one: a negative learning rate) would step the wrong way."""
        return max(0.0, self._current_progress_remaining)

    def _record_train_values(self, logs: dict[str, Any]) -> None:
        for key, value in logs.items():
            self.logger.record(f"train/{key}", value)
