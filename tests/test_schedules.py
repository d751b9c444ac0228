import pytest

from sb3_pg.common.schedules import StepSizeSchedule, harmonic_factor


def test_harmonic_factor_values():
    assert [harmonic_factor(k, 1) for k in range(4)] == [1.0, 1 / 2, 1 / 3, 1 / 4]
    assert [harmonic_factor(k, 3) for k in range(7)] == [1.0, 1.0, 1.0, 1 / 2, 1 / 2, 1 / 2, 1 / 3]


def test_step_size_schedule_composes_progress_and_iteration():
    assert StepSizeSchedule(0.5)(10, 0.3) == 0.5
    assert StepSizeSchedule(0.5, "harmonic", 2)(4, 1.0) == pytest.approx(0.5 / 3)
    linear = StepSizeSchedule(lambda progress: 2.0 * progress, "harmonic", 1)
    assert linear(1, 0.5) == pytest.approx(0.5)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(learning_rate=-1.0), "learning_rate"),
        (dict(learning_rate=0.0), "learning_rate"),
        (dict(learning_rate=1.0, step_schedule="cosine"), "step_schedule.*constant.*harmonic"),
        (dict(learning_rate=1.0, step_schedule="harmonic", schedule_delta=0), "schedule_delta"),
    ],
)
def test_bad_schedule_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        StepSizeSchedule(**kwargs)


def test_non_numeric_learning_rate_is_a_type_error():
    with pytest.raises(TypeError, match="learning_rate"):
        StepSizeSchedule("fast")
