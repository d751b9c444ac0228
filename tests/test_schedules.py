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


class RecordingSchedule:
    """A linear schedule that keeps every progress value it was called with."""

    def __init__(self, initial: float):
        self.initial = initial
        self.progress: list[float] = []

    def __call__(self, progress_remaining: float) -> float:
        self.progress.append(progress_remaining)
        return self.initial * progress_remaining


@pytest.mark.parametrize("algo", ["vpg", "trpo"])
def test_schedules_never_see_negative_progress_when_the_last_batch_overshoots(algo):
    # 2 batches of 64 steps for a budget of 100: SB3's remaining progress is 1 - 128/100 < 0 at
    # the second update, where a linear schedule would give a negative learning rate
    from sb3_pg import TRPO, VanillaPG

    policy_step, critic_step = RecordingSchedule(1e-2), RecordingSchedule(1e-3)
    if algo == "vpg":
        model = VanillaPG("MlpPolicy", "CartPole-v1", n_steps=64, learning_rate=policy_step,
                          value_fitter="adam", critic_learning_rate=critic_step, seed=0)
        schedules = [policy_step, critic_step]
    else:
        model = TRPO("MlpPolicy", "CartPole-v1", n_steps=64, learning_rate=critic_step, value_fitter="adam", seed=0)
        schedules = [critic_step]
    model.learn(100)
    assert model._n_updates == 2
    for schedule in schedules:
        during_training = schedule.progress[1:]  # the first call builds the optimizer (progress 1)
        assert len(during_training) >= 2 and min(during_training) == 0.0
        assert all(0.0 <= p <= 1.0 for p in schedule.progress)
    assert model.critic_optimizer.param_groups[0]["lr"] == 0.0
