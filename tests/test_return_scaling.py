"""
``return_scaling``: the targets and advantages against Tianshou's formula (the critic's outputs times
``s`` in GAE on the raw rewards, the returns divided by ``s``), computed here from an unscaled batch of
the same seed; the scale in each collector and its update between batches; save/load; the
warnings and errors.
"""

import warnings

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.utils import obs_as_tensor
from stable_baselines3.common.vec_env import VecNormalize

from sb3_pg import NPG, TRPO, VanillaPG
from sb3_pg.common.arguments import InvalidArgumentTypeError
from sb3_pg.common.return_scaling import EPSILON, ReturnScaler, RewardScale
from tests.helpers import collect_one_rollout

GAMMA, LAMBDA = 0.99, 0.95
SMALL = dict(seed=0, policy_kwargs=dict(net_arch=[8]))


def pendulum_model(return_scaling: bool, prior_var: float = 25.0, **kwargs):
    # 150 steps from reset: no Pendulum episode (200 steps) ends within the batch
    env = make_vec_env("Pendulum-v1", n_envs=2, seed=0)
    model = TRPO("MlpPolicy", env, n_steps=150, gamma=GAMMA, gae_lambda=LAMBDA, value_target="lambda_return",
                 value_fitter="adam", return_scaling=return_scaling, **SMALL, **kwargs)
    if return_scaling:
        model.return_scaler.return_rms.var = np.array(prior_var)
    return model


def tianshou_returns(rewards, values, episode_starts, last_values, last_dones, scale):
    """Tianshou's A2C: GAE on the raw rewards with the critic's outputs times ``scale``; :return: returns, advantages"""
    values, last_values = values * scale, last_values * scale
    advantages = np.zeros_like(rewards)
    following = np.zeros(rewards.shape[1])
    for t in reversed(range(len(rewards))):
        if t == len(rewards) - 1:
            not_done, next_values = 1.0 - last_dones, last_values
        else:
            not_done, next_values = 1.0 - episode_starts[t + 1], values[t + 1]
        delta = rewards[t] + GAMMA * next_values * not_done - values[t]
        following = delta + GAMMA * LAMBDA * not_done * following
        advantages[t] = following
    return advantages + values, advantages


def test_targets_and_advantages_are_tianshous_return_scaling():
    plain = collect_one_rollout(pendulum_model(False))
    scaled_model = pendulum_model(True, prior_var=25.0)
    scale = scaled_model.return_scaler.scale
    assert scale == pytest.approx(5.0)
    scaled = collect_one_rollout(scaled_model)
    raw, buffer = plain.rollout_buffer, scaled.rollout_buffer
    # The same actions and critic: only the rewards differ, by the scale
    np.testing.assert_array_equal(buffer.actions, raw.actions)
    np.testing.assert_allclose(buffer.values, raw.values, rtol=1e-6)
    np.testing.assert_allclose(buffer.rewards, raw.rewards / scale, rtol=1e-6)
    with th.no_grad():
        last_values = plain.policy.predict_values(obs_as_tensor(plain._last_obs, "cpu")).numpy().flatten()
    returns, advantages = tianshou_returns(raw.rewards, raw.values, raw.episode_starts, last_values,
                                           plain._last_episode_starts.astype(np.float32), scale)
    np.testing.assert_allclose(buffer.returns, returns / scale, rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(buffer.advantages, advantages / scale, rtol=1e-4, atol=1e-5)
    # Then the variance is of the unscaled returns (the prior's count, 1e-4, weighs nothing)
    assert scaled.return_scaler.return_rms.var == pytest.approx(np.var(returns), rel=1e-3)
    assert scaled.return_scaler.scale == pytest.approx(np.sqrt(np.var(returns) + EPSILON), rel=1e-3)


@pytest.mark.parametrize("collector", [dict(), dict(batched_rollout=False), dict(batch_episodes=3)])
@pytest.mark.parametrize("algo", [VanillaPG, NPG, TRPO])
def test_each_collector_divides_the_rewards_by_the_batch_scale_then_updates_it(algo, collector):
    # CartPole's rewards are all 1, and no episode of a few dozen steps reaches its time limit
    model = algo("MlpPolicy", "CartPole-v1", n_steps=32, return_scaling=True, **SMALL, **collector)
    model.return_scaler.return_rms.var = np.array(16.0)
    collect_one_rollout(model)
    np.testing.assert_allclose(model.rollout_buffer.rewards, 0.25)
    new_scale = model.return_scaler.scale
    assert new_scale != pytest.approx(4.0)
    model.collect_rollouts(model.env, model._init_callback(None), model.rollout_buffer, model.n_steps)
    np.testing.assert_allclose(model.rollout_buffer.rewards, 1.0 / new_scale, rtol=1e-6)


def test_episode_returns_logs_and_evaluation_stay_the_envs_own():
    model = TRPO("MlpPolicy", "CartPole-v1", n_steps=64, return_scaling=True, **SMALL)
    model.return_scaler.return_rms.var = np.array(100.0)
    model.learn(128)
    episodes = list(model.ep_info_buffer)
    assert episodes and all(episode["r"] == episode["l"] for episode in episodes)
    assert isinstance(model.get_env(), RewardScale)
    # SB3's evaluation reads Monitor's episodes, under the wrapper too
    returns, lengths = evaluate_policy(model, model.get_env(), n_eval_episodes=3, return_episode_rewards=True)
    assert returns == [float(length) for length in lengths]


def test_the_scale_is_logged_under_train():
    from tests.helpers import recording_logger

    model = TRPO("MlpPolicy", "CartPole-v1", n_steps=64, return_scaling=True, **SMALL)
    logger, output = recording_logger()
    model.set_logger(logger)
    model.learn(128)
    logged = [row["train/return_scale"] for row in output.rows if "train/return_scale" in row]
    assert logged[0] == pytest.approx(1.0) and logged[1] == pytest.approx(model.get_env().scale)
    assert logged[1] != pytest.approx(1.0)


def test_save_load_keeps_the_statistics_and_wraps_the_new_env_once(tmp_path):
    model = TRPO("MlpPolicy", "CartPole-v1", n_steps=64, return_scaling=True, **SMALL)
    model.learn(128)
    model.save(tmp_path / "model")
    for loaded in (TRPO.load(tmp_path / "model", env=make_vec_env("CartPole-v1")), TRPO.load(tmp_path / "model")):
        if loaded.get_env() is None:
            loaded.set_env(make_vec_env("CartPole-v1"))
        assert loaded.return_scaler.return_rms.var == pytest.approx(model.return_scaler.return_rms.var)
        assert loaded.return_scaler.return_rms.count == model.return_scaler.return_rms.count
        env = loaded.get_env()
        assert isinstance(env, RewardScale) and not isinstance(env.venv, RewardScale)
        loaded.set_env(env)  # its own env again: not wrapped twice
        assert loaded.get_env() is env
        loaded.learn(64, reset_num_timesteps=False)


def test_vecnormalize_reward_scaling_too_warns_and_its_absence_does_not():
    with pytest.warns(UserWarning, match="scaled twice"):
        TRPO("MlpPolicy", VecNormalize(make_vec_env("CartPole-v1")), return_scaling=True, **SMALL)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        model = TRPO("MlpPolicy", VecNormalize(make_vec_env("CartPole-v1"), norm_reward=False), return_scaling=True, **SMALL)
    assert isinstance(model.get_vec_normalize_env(), VecNormalize)


def test_bad_input_is_refused():
    with pytest.raises(InvalidArgumentTypeError, match="return_scaling must be a bool"):
        TRPO("MlpPolicy", "CartPole-v1", return_scaling="yes")
    model = TRPO("MlpPolicy", "CartPole-v1", n_steps=32, return_scaling=True, **SMALL)
    model._setup_learn(10**6, None)
    with pytest.raises(ValueError, match="needs the model's own env"):
        model.collect_rollouts(model.env.venv, model._init_callback(None), model.rollout_buffer, model.n_steps)


def test_a_non_finite_batch_leaves_the_statistics_unchanged():
    scaler = ReturnScaler()
    scaler.update(np.array([1.0, 3.0]), 2.0)
    var, count = float(scaler.return_rms.var), scaler.return_rms.count
    assert var == pytest.approx(4.0, rel=1e-3)  # of 2 and 6
    scaler.update(np.array([1.0, np.nan]), 2.0)
    assert float(scaler.return_rms.var) == var and scaler.return_rms.count == count
