"""
What ``learning_rate`` sets in each algorithm: the policy step's ``alpha_0`` (VanillaPG, NPG,
ACKTR; :class:`~sb3_pg.common.schedules.StepSizeSchedule` gives ``alpha_k``) or the Adam critic's
rate (TRPO, as sb3-contrib's, whose policy step has none), and which argument then sets the critic's.
"""

from typing import Any, ClassVar

from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm

from sb3_pg.common.critic import ADAM_CRITIC_LEARNING_RATE
from sb3_pg.common.schedules import StepSizeSchedule, as_schedule


class LearningRateMixin(OnPolicyAlgorithm):
    """The learning-rate schedules of an algorithm, built at ``_setup_model`` (so that ``load``'s ``custom_objects`` apply)."""

    #: Whether ``learning_rate`` is the Adam critic's rate (TRPO, as sb3-contrib's) rather than the policy step's
    _learning_rate_sets_critic: ClassVar[bool] = False
    critic_learning_rate: Any
    step_schedule: str | None
    schedule_delta: int
    _schedule_progress: float

    def _setup_lr_schedule(self) -> None:
        # SB3's policy needs one, also where learning_rate is None (then: the Adam critic's default)
        self.lr_schedule = as_schedule(ADAM_CRITIC_LEARNING_RATE if self.learning_rate is None else self.learning_rate)

    def _setup_step_size_schedule(self) -> None:
        """``alpha_k`` from ``learning_rate``, where it sets the policy step"""
        if self._learning_rate_sets_policy_step:
            self.step_size_schedule = StepSizeSchedule(self.lr_schedule, self.step_schedule, self.schedule_delta)  # type: ignore[arg-type]

    @property
    def _learning_rate_sets_policy_step(self) -> bool:
        """Whether ``learning_rate`` is the policy step's ``alpha_0`` (then ``step_size_schedule`` gives ``alpha_k``)."""
        return not self._learning_rate_sets_critic

    def _critic_rate(self, learning_rate: Any, critic_learning_rate: Any) -> dict[str, Any]:
        """:return: which argument sets the Adam critic's learning rate, and its value"""
        if self._learning_rate_sets_critic:
            return {"critic_rate_name": "learning_rate", "critic_rate": learning_rate}
        return {"critic_rate_name": "critic_learning_rate", "critic_rate": critic_learning_rate}

    def _step_size(self) -> float:
        """:return: ``alpha_k`` of this update, from ``learning_rate`` and the step schedule"""
        return self.step_size_schedule(self._n_updates, self._schedule_progress)
