"""
The baseline's fit at each update, as the algorithms call it: :class:`CriticUpdates` builds the
fit's batch from the rollout's samples and runs it at once, or (``overlap_critic_fit``) in an
:class:`~sb3_pg.common.overlapped_fit.OverlappedCriticFit` beside the next rollout where that gives
the same numbers and its worker can run.
"""

import warnings
from typing import Any

from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.type_aliases import RolloutBufferSamples, Schedule

from sb3_pg.common.critic import CriticBatch, CriticFit, shuffled_orders
from sb3_pg.common.overlapped_fit import OverlappedCriticFit, overlap_blocker, worker_blocker


class CriticUpdates:
    """
    Each update's critic fit: its batch (:meth:`batch`), then at once (the caller's
    :meth:`CriticFit.fit_batch`) or beside the next rollout (:meth:`submit`, then :meth:`finish`).

    :param policy: The model's policy
    :param value_fitter: ``"lbfgs"`` or ``"adam"`` (:class:`~sb3_pg.common.critic.CriticFit`)
    :param learning_rate: The Adam fit's learning rate, float or schedule (``None``: its default)
    :param n_updates: L-BFGS iterations, or Adam epochs
    :param batch_size: The Adam fit's minibatch size
    :param value_target_mixing: ``m`` of the damped targets ``(1 - m) * target + m * V_old``
    :param time_feature: Whether the critic reads ``t / T`` (the samples carry it)
    :param overlap: Whether each fit is asked to run beside the next rollout
    :param batched_rollout: Whether the rollout samples with the actor alone
    :param owner: The algorithm's name, for the warnings
    """

    def __init__(self, policy: ActorCriticPolicy, value_fitter: str, learning_rate: float | Schedule | None, n_updates: int,
                 batch_size: int, value_target_mixing: float, time_feature: bool, overlap: bool, batched_rollout: bool,
                 owner: str):
        self.fit = CriticFit(policy, value_fitter, learning_rate, n_updates)
        self.batch_size = batch_size
        self.value_target_mixing = value_target_mixing
        self.time_feature = time_feature
        self.overlapped: OverlappedCriticFit | None = None
        self._warned_off = False
        if overlap:
            blocker = overlap_blocker(policy, batched_rollout)
            if blocker is None:
                self.overlapped = OverlappedCriticFit(policy, self.fit)
            else:  # stacklevel: the algorithm's constructor, as the user's code called it
                warnings.warn(f"overlap_critic_fit=True is off for this {owner}: {blocker}. The critic is fitted before "
                              f"the next rollout; pass overlap_critic_fit=False to say so", UserWarning, stacklevel=5)

    def batch(self, data: RolloutBufferSamples, progress_remaining: float) -> CriticBatch:
        """:return: what the fit of this update reads, its Adam shuffles drawn now (from torch's generator, in this process)"""
        # The thesis's code mixes the old predictions into the targets (a damped fit)
        targets = data.returns
        if self.value_target_mixing > 0:
            targets = (1.0 - self.value_target_mixing) * data.returns + self.value_target_mixing * data.old_values
        time = data.time_features if self.time_feature else None  # type: ignore[attr-defined]
        n_updates = self.fit.n_updates
        orders = shuffled_orders(len(targets), n_updates, targets.device) if self.fit.value_fitter == "adam" else None
        return CriticBatch(data.observations, targets, data.old_values, n_updates, self.batch_size, progress_remaining,
                           time, orders)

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
