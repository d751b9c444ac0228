"""Step-size schedules indexed by the iteration ``k``, as the thesis uses them."""

from stable_baselines3.common.type_aliases import Schedule
from stable_baselines3.common.utils import FloatSchedule

from sb3_pg.common.arguments import check_step_schedule


def as_schedule(value: float | Schedule) -> FloatSchedule:
    """:return: SB3's schedule of a rate given as a number (Python or numpy) or a schedule"""
    return FloatSchedule(value if callable(value) else float(value))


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
        check_step_schedule(learning_rate, step_schedule, schedule_delta)
        self.base = as_schedule(learning_rate)
        self.step_schedule = step_schedule
        self.schedule_delta = schedule_delta

    def __call__(self, iteration: int, progress_remaining: float) -> float:
        factor = harmonic_factor(iteration, self.schedule_delta) if self.step_schedule == "harmonic" else 1.0
        return self.base(progress_remaining) * factor

    def __repr__(self) -> str:
        return f"StepSizeSchedule({self.base!r}, {self.step_schedule!r}, schedule_delta={self.schedule_delta})"
