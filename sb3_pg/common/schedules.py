"""Step-size schedules indexed by the iteration ``k``, as the thesis uses them."""

from stable_baselines3.common.type_aliases import Schedule
from stable_baselines3.common.utils import FloatSchedule

from sb3_pg.common.validation import check_positive_int

STEP_SCHEDULES = ("constant", "harmonic")


def harmonic_factor(iteration: int, delta: int) -> float:
    """
    ``1 / (floor(k / delta) + 1)`` (thesis sec. 2.3.2), with ``k = 0`` at the first update.

    ``delta = 1`` gives the harmonic series ``1, 1/2, 1/3, ...``: the thesis's ``alpha_k = 1/k``
    with its 1-based ``k``.

    :param iteration: Number of updates already made (0 for the first)
    :param delta: How many updates share one step size
    :return: The factor
    """
    return 1.0 / (iteration // delta + 1)


class StepSizeSchedule:
    """
    ``alpha_k = base(progress_remaining) * factor(k)``: SB3's progress schedule (a constant when
    ``learning_rate`` is a float) times an iteration-indexed factor, 1 for ``"constant"`` and
    :func:`harmonic_factor` for ``"harmonic"``.

    :param learning_rate: Base step size ``alpha_0``: a positive float or an SB3 schedule
        (a function of the remaining progress, from 1 to 0)
    :param step_schedule: ``"constant"`` or ``"harmonic"``
    :param schedule_delta: ``delta`` of the harmonic schedule (updates per step size)
    """

    def __init__(self, learning_rate: float | Schedule, step_schedule: str = "constant", schedule_delta: int = 1):
        validate_step_size("learning_rate", learning_rate)
        if step_schedule not in STEP_SCHEDULES:
            raise ValueError(f"step_schedule must be one of {STEP_SCHEDULES}, got {step_schedule!r}")
        check_positive_int("schedule_delta", schedule_delta)
        self.base = FloatSchedule(learning_rate)
        self.step_schedule = step_schedule
        self.schedule_delta = schedule_delta

    def __call__(self, iteration: int, progress_remaining: float) -> float:
        factor = harmonic_factor(iteration, self.schedule_delta) if self.step_schedule == "harmonic" else 1.0
        return self.base(progress_remaining) * factor

    def __repr__(self) -> str:
        return f"StepSizeSchedule({self.base!r}, {self.step_schedule!r}, schedule_delta={self.schedule_delta})"


def validate_step_size(name: str, value: float | Schedule) -> None:
    """
    :param name: Argument name, for the error message
    :param value: A positive finite number, or a callable schedule
    :raises ValueError: if ``value`` is a number that is not positive and finite
    :raises TypeError: if ``value`` is neither a number nor callable
    """
    if callable(value):
        return
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise TypeError(f"{name} must be a positive float or a schedule (callable), got {value!r}")
    if not 0 < value < float("inf"):
        raise ValueError(f"{name} must be positive and finite, got {value!r}")
