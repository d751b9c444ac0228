"""Options the thesis's own code used: raw actions, time limits as terminal, a random Fisher subsample."""

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3.common.env_util import make_vec_env

from sb3_pg import NPG, TRPO, VanillaPG
from tests.helpers import collect_one_rollout
from tests.oracles import fisher_oracle


class RecordingEnv(gym.Env):
    """1-d Box actions in [-1, 1], reward 1 a step, ``length``-step episodes cut by a time limit;
    keeps every action it was sent."""

    observation_space = gym.spaces.Box(-1, 1, (2,), dtype=np.float32)
    action_space = gym.spaces.Box(-1, 1, (1,), dtype=np.float32)

    def __init__(self):
        self.received = []

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        return self.np_random.uniform(-1, 1, 2).astype(np.float32), {}

    def step(self, action):
        self.received.append(np.array(action, copy=True))
        return self.np_random.uniform(-1, 1, 2).astype(np.float32), 1.0, False, False, {}


def _env(length=5):
    return make_vec_env(lambda: gym.wrappers.TimeLimit(RecordingEnv(), max_episode_steps=length), n_envs=1, seed=0)


def _wide_policy():
    # log std 1: most samples fall outside [-1, 1]
    return dict(net_arch=[8], log_std_init=1.0)


@pytest.mark.parametrize("clip", [True, False])
def test_clip_actions_false_sends_the_raw_sample_to_the_env(clip):
    env = _env()
    model = collect_one_rollout(VanillaPG("MlpPolicy", env, n_steps=64, seed=0, clip_actions=clip, policy_kwargs=_wide_policy()))
    received = np.concatenate(env.envs[0].unwrapped.received).reshape(-1)
    stored = model.rollout_buffer.actions.reshape(-1)
    assert np.abs(stored).max() > 1.5  # the buffer holds the raw sample either way
    if clip:
        np.testing.assert_array_equal(received, np.clip(stored, -1, 1))
    else:
        np.testing.assert_array_equal(received, stored)
    # predict clips, as SB3's always does
    actions, _ = model.predict(np.zeros((50, 2), dtype=np.float32))
    assert np.abs(actions).max() <= 1.0


def _monte_carlo_returns(length, gamma):
    return np.array([sum(gamma**k for k in range(length - t)) for t in range(length)], dtype=np.float32)


@pytest.mark.parametrize("episodes", [False, True], ids=["step_batches", "episode_batches"])
@pytest.mark.parametrize("bootstrap", [True, False])
def test_time_limits_as_terminal(bootstrap, episodes):
    gamma, length = 0.9, 5
    kwargs = dict(batch_episodes=4) if episodes else dict(n_steps=4 * length)
    model = collect_one_rollout(VanillaPG("MlpPolicy", _env(length), seed=0, gamma=gamma, gae_lambda=1.0,
                                          bootstrap_time_limits=bootstrap, policy_kwargs=dict(net_arch=[8]), **kwargs))
    returns = model.rollout_buffer.returns.reshape(-1)
    monte_carlo = np.tile(_monte_carlo_returns(length, gamma), 4)
    assert len(returns) == len(monte_carlo)
    if bootstrap:
        # SB3's bootstrap adds gamma * V(s_T) (a random critic: not 0) after each cut episode
        assert not np.allclose(returns, monte_carlo, atol=1e-3)
    else:
        # A time limit is terminal: the plain discounted Monte-Carlo return
        np.testing.assert_allclose(returns, monte_carlo, rtol=1e-5)


def test_thesis_options_need_the_batched_rollout():
    for kwargs in (dict(clip_actions=False), dict(bootstrap_time_limits=False)):
        with pytest.raises(ValueError, match="batched rollout"):
            TRPO("MlpPolicy", "Pendulum-v1", batched_rollout=False, **kwargs)


@pytest.mark.parametrize("algo", [NPG, TRPO])
def test_fisher_products_on_a_random_fraction_of_the_batch(algo):
    model = collect_one_rollout(algo("MlpPolicy", "CartPole-v1", n_steps=100, seed=0, fisher_sample_fraction=0.4,
                                     cg_damping=0.0, policy_kwargs=dict(net_arch=[4])))
    batch = model._policy_batch(next(model.rollout_buffer.get(batch_size=None)))[0]
    th.manual_seed(11)
    fvp, _ = model._natural_direction(batch)
    th.manual_seed(11)
    chosen = th.randperm(100)[:40]
    names = {id(p): name for name, p in model.policy.named_parameters()}
    _, fisher = fisher_oracle(model.policy, [names[id(p)] for p in batch.params], batch.observations[chosen])
    _, full = fisher_oracle(model.policy, [names[id(p)] for p in batch.params], batch.observations)
    columns = th.stack([fvp(e) for e in th.eye(fisher.shape[0])], dim=1)
    th.testing.assert_close(columns, fisher, atol=1e-5, rtol=1e-4)
    assert not th.allclose(fisher, full, atol=1e-4)  # the subsample is not the whole batch


@pytest.mark.parametrize("kwargs", [dict(fisher_sample_fraction=0.0), dict(fisher_sample_fraction=1.5),
                                    dict(fisher_sample_fraction=0.5, sub_sampling_factor=2)])
def test_bad_fisher_sample_fraction(kwargs):
    with pytest.raises(ValueError, match="fisher_sample_fraction"):
        NPG("MlpPolicy", "CartPole-v1", **kwargs)


@pytest.mark.parametrize("value_fitter", ["lbfgs", "adam"])
@pytest.mark.parametrize("mixing", [0.0, 0.1])
def test_value_target_mixing_fits_the_critic_to_the_mixed_target(monkeypatch, value_fitter, mixing):
    import sb3_pg.common.policy_gradient as module

    captured = {}
    name = "fit_full_batch_lbfgs" if value_fitter == "lbfgs" else "fit_minibatch_adam"
    original = getattr(module, name)

    def spy(policy, optimizer, obs, targets, *args):
        captured["targets"] = targets.clone()
        return original(policy, optimizer, obs, targets, *args)

    monkeypatch.setattr(module, name, spy)
    model = collect_one_rollout(VanillaPG("MlpPolicy", "Pendulum-v1", n_steps=64, seed=0, value_target_mixing=mixing,
                                          value_fitter=value_fitter, policy_kwargs=dict(net_arch=[8])))
    buffer = model.rollout_buffer
    returns, old_values = buffer.returns.flatten().copy(), buffer.values.flatten().copy()
    model._fit_value_function()
    # get() shuffles the batch: compare as multisets of (target) with the hand-mixed values
    expected = np.sort((1 - mixing) * returns + mixing * old_values)
    np.testing.assert_allclose(np.sort(captured["targets"].numpy()), expected, rtol=1e-5, atol=1e-5)
    assert (mixing == 0.0) == np.allclose(np.sort(captured["targets"].numpy()), np.sort(returns))


def test_bad_value_target_mixing():
    with pytest.raises(ValueError, match="value_target_mixing"):
        VanillaPG("MlpPolicy", "CartPole-v1", value_target_mixing=1.0)
