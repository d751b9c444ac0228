"""NPG's direction and step, TRPO's trust region."""

import pytest
import torch as th

from sb3_pg import NPG, TRPO
from sb3_pg.common.flat import flat_parameters
from sb3_pg.common.policy_parts import actor_parameters
from tests.helpers import collect_one_rollout, recording_logger
from tests.oracles import explicit_fisher


def _batch(model):
    collect_one_rollout(model)
    return model._policy_batch(next(model.rollout_buffer.get(batch_size=None)))[0]


@pytest.mark.parametrize("env_id", ["CartPole-v1", "Pendulum-v1"])
def test_npg_direction_equals_damped_fisher_solve(env_id):
    kwargs = dict(n_steps=32, seed=0, cg_damping=0.1, cg_max_steps=200, cg_residual_tol=1e-14, policy_kwargs=dict(net_arch=[4]))
    model = NPG("MlpPolicy", env_id, **kwargs)
    batch = _batch(model)
    _, cg, _ = model._natural_direction(batch)
    fisher = explicit_fisher(model.policy, batch.params, batch.observations)
    expected = th.linalg.solve(fisher + 0.1 * th.eye(len(batch.gradient)), batch.gradient)
    th.testing.assert_close(cg.solution, expected, atol=1e-4, rtol=1e-3)


@pytest.mark.parametrize("updates_done, progress", [(0, 1.0), (2, 0.5), (5, 0.25)])
def test_npg_step_is_the_scheduled_alpha_k_times_the_damped_fisher_solve(updates_done, progress):
    # beta(progress) = 0.3 * progress (an SB3 schedule), harmonic over iterations with delta 2:
    # alpha_k = 0.3 * progress / (floor(k / 2) + 1)
    model = NPG("MlpPolicy", "CartPole-v1", n_steps=32, seed=0, learning_rate=lambda p: 0.3 * p, step_schedule="harmonic",
                schedule_delta=2, cg_max_steps=200, cg_residual_tol=1e-14, cg_damping=0.1, policy_kwargs=dict(net_arch=[4]))
    batch = _batch(model)
    model._n_updates, model._current_progress_remaining = updates_done, progress
    alpha_k = 0.3 * progress / (updates_done // 2 + 1)
    fisher = explicit_fisher(model.policy, batch.params, batch.observations)
    direction = th.linalg.solve(fisher + 0.1 * th.eye(len(batch.gradient)), batch.gradient)
    before = flat_parameters(batch.params)
    logs = model._policy_step(batch)
    assert logs["step_size"] == pytest.approx(alpha_k)
    th.testing.assert_close(flat_parameters(batch.params), before + alpha_k * direction, atol=1e-5, rtol=1e-4)


def test_npg_kl_normalised_step_has_quadratic_kl_equal_to_target():
    model = NPG("MlpPolicy", "CartPole-v1", n_steps=64, seed=0, target_kl=0.004, cg_damping=0.1, policy_kwargs=dict(net_arch=[8]))
    batch = _batch(model)
    # The oracle's Fisher at theta_k
    damped = explicit_fisher(model.policy, batch.params, batch.observations) + 0.1 * th.eye(len(batch.gradient))
    before = flat_parameters(batch.params)
    logs = model._policy_step(batch)
    step = flat_parameters(batch.params) - before
    # The scale makes the damped quadratic model of the KL equal target_kl (thesis eq. 4.13)
    assert 0.5 * float(step @ damped @ step) == pytest.approx(0.004, rel=1e-3)
    assert logs["step_size"] > 0
    # No learning rate and no step schedule are built for the KL-normalised step
    assert model.learning_rate is None and model.step_schedule is None and not hasattr(model, "step_size_schedule")


@pytest.mark.parametrize("env_id", ["CartPole-v1", "Pendulum-v1"])
def test_every_accepted_trpo_step_is_inside_the_trust_region(env_id):
    model = TRPO("MlpPolicy", env_id, n_steps=128, seed=1, target_kl=0.002, policy_kwargs=dict(net_arch=[16]))
    logger, output = recording_logger()
    model.set_logger(logger)
    model.learn(6 * 128)
    updates = [row for row in output.rows if "train/line_search_success" in row]
    assert len(updates) == 6
    accepted = 0
    for logs in updates:
        if logs["train/line_search_success"]:
            accepted += 1
            assert logs["train/kl_divergence"] <= 0.002
            assert logs["train/surrogate_improvement"] >= 0.1 * logs["train/expected_improvement"] > 0
        else:
            assert logs["train/kl_divergence"] == 0.0 and logs["train/improvement_ratio"] == 0.0
    assert accepted > 0


def test_trpo_restores_policy_when_line_search_fails():
    model = TRPO("MlpPolicy", "CartPole-v1", n_steps=64, seed=0, policy_kwargs=dict(net_arch=[8]))
    batch = _batch(model)
    fvp, cg, _ = model._natural_direction(batch)
    before = [p.detach().clone() for p in batch.params]
    logs = model._step_along(batch, -cg.solution, fvp)  # uphill for the loss: cannot improve
    assert logs["line_search_success"] == 0.0 and logs["step_size"] == 0.0
    # Of the step taken, none: no improvement expected, no KL, every backtrack tried
    assert logs["expected_improvement"] == logs["surrogate_improvement"] == logs["kl_divergence"] == 0.0
    assert logs["line_search_backtracks"] == model.line_search_max_iter - 1
    assert all(th.equal(p, q) for p, q in zip(batch.params, before, strict=True))


def test_trpo_learning_rate_is_the_critics():
    model = TRPO("MlpPolicy", "CartPole-v1", learning_rate=3e-4, value_fitter="adam")
    assert model.critic_optimizer.param_groups[0]["lr"] == 3e-4
    assert TRPO("MlpPolicy", "CartPole-v1").critic_optimizer.param_groups[0]["lr"] == 1.0


@pytest.mark.parametrize(
    "algo, kwargs, match",
    [
        (NPG, dict(target_kl=0.0), "target_kl"),
        (NPG, dict(cg_max_steps=0), "cg_max_steps"),
        (NPG, dict(cg_damping=-1.0), "cg_damping"),
        (NPG, dict(sub_sampling_factor=0), "sub_sampling_factor"),
        (NPG, dict(learning_rate=-0.1), "learning_rate"),
        (TRPO, dict(target_kl=-0.01), "target_kl"),
        (TRPO, dict(target_kl=None), "target_kl"),
        (TRPO, dict(line_search_shrinking_factor=1.0), "line_search_shrinking_factor"),
        (TRPO, dict(accept_ratio=0.0), "accept_ratio"),
        (TRPO, dict(line_search_max_iter=0), "line_search_max_iter"),
        (TRPO, dict(learning_rate=0.0), "learning_rate"),
        (NPG, dict(fisher_sample_fraction=0.0), r"fisher_sample_fraction must be a number in \(0, 1\], got 0.0"),
        (NPG, dict(fisher_sample_fraction=1.5), r"fisher_sample_fraction must be a number in \(0, 1\], got 1.5"),
        (NPG, dict(target_kl=0.01, learning_rate=0.5), "target_kl=0.01 takes the KL-normalised step.*learning_rate=0.5"),
        (NPG, dict(target_kl=0.01, step_schedule="constant"), "leave learning_rate and step_schedule unset"),
    ],
)
def test_bad_arguments(algo, kwargs, match):
    with pytest.raises(ValueError, match=match):
        algo("MlpPolicy", "CartPole-v1", **kwargs)


def test_translated_settings_give_sb3_contribs_update():
    # docs/trpo.md: with target_kl and cg_damping x action dimension (and the rest of the
    # translation) one update of ours moves the actor where sb3-contrib's does
    import copy

    from sb3_contrib import TRPO as ContribTRPO

    from sb3_pg.experiments.speed.phases import build_pair

    ours, theirs = build_pair("LunarLanderContinuous-v3", 256, [16])
    assert ours.target_kl == pytest.approx(0.02) and ours.cg_damping == pytest.approx(0.2)
    ours.accept_ratio = 0.0  # sb3-contrib accepts any gain
    ours.n_critic_updates = theirs.n_critic_updates = 0
    collect_one_rollout(ours)
    theirs._setup_learn(10**6, None)
    theirs.rollout_buffer = copy.deepcopy(ours.rollout_buffer)
    assert isinstance(theirs, ContribTRPO)
    ours.train()
    theirs.train()
    assert theirs.logger.name_to_value["train/is_line_search_success"] == 1.0
    for mine, contrib in zip(actor_parameters(ours.policy), actor_parameters(theirs.policy), strict=True):
        assert th.allclose(mine, contrib, rtol=1e-4, atol=1e-6)
    moved = [not th.equal(p, q) for p, q in zip(actor_parameters(ours.policy), actor_parameters(build_pair(
        "LunarLanderContinuous-v3", 256, [16])[0].policy), strict=True)]
    assert any(moved)
