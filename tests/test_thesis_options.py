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
        self.returned = []  # every observation it returned

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        self.returned.append(self.np_random.uniform(-1, 1, 2).astype(np.float32))
        return self.returned[-1], {}

    def step(self, action):
        self.received.append(np.array(action, copy=True))
        self.returned.append(self.np_random.uniform(-1, 1, 2).astype(np.float32))
        return self.returned[-1], 1.0, False, False, {}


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
    env = _env(length)
    model = collect_one_rollout(VanillaPG("MlpPolicy", env, seed=0, gamma=gamma, gae_lambda=1.0,
                                          bootstrap_time_limits=bootstrap, policy_kwargs=dict(net_arch=[8]), **kwargs))
    returns = model.rollout_buffer.returns.reshape(-1)
    expected = np.tile(_monte_carlo_returns(length, gamma), 4)
    if bootstrap:
        # SB3's bootstrap: gamma * V(s_T) added to each cut episode's last reward, so R_t gains
        # gamma^(T - t) V(s_T); s_T is the observation the env returned at its episode's last step
        # (each episode: a reset and `length` steps), V is SB3's own critic
        terminal = np.stack(env.envs[0].unwrapped.returned)[length :: length + 1][:4]
        with th.no_grad():
            values = model.policy.predict_values(th.as_tensor(terminal)).flatten().numpy()
        discount = gamma ** np.arange(length, 0, -1)
        expected = expected + (discount[None, :] * values[:, None]).reshape(-1)
    np.testing.assert_allclose(returns, expected, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("episodes", [False, True], ids=["sb3_rollout", "episode_batches"])
def test_thesis_options_need_the_batched_rollout_or_episode_batches(episodes):
    # SB3's collect_rollouts always clips and bootstraps; the episode collector applies both options
    for kwargs in (dict(clip_actions=False), dict(bootstrap_time_limits=False)):
        if episodes:
            model = TRPO("MlpPolicy", "Pendulum-v1", batched_rollout=False, batch_episodes=2, **kwargs)
            assert not model.clip_actions or not model.bootstrap_time_limits
        else:
            with pytest.raises(ValueError, match="needs the batched rollout or batch_episodes"):
                TRPO("MlpPolicy", "Pendulum-v1", batched_rollout=False, **kwargs)


def test_raw_actions_and_terminal_time_limits_in_episode_batches_with_sb3_sampling():
    gamma, length = 0.9, 5
    env = _env(length)
    model = collect_one_rollout(VanillaPG("MlpPolicy", env, seed=0, gamma=gamma, gae_lambda=1.0, batch_episodes=4,
                                          batched_rollout=False, clip_actions=False, bootstrap_time_limits=False,
                                          policy_kwargs=_wide_policy()))
    received = np.concatenate(env.envs[0].unwrapped.received).reshape(-1)
    np.testing.assert_array_equal(received, model.rollout_buffer.actions.reshape(-1))
    assert np.abs(received).max() > 1.0  # unclipped
    np.testing.assert_allclose(model.rollout_buffer.returns.reshape(-1), np.tile(_monte_carlo_returns(length, gamma), 4),
                               rtol=1e-5)


@pytest.mark.parametrize("algo", [NPG, TRPO])
def test_fisher_products_on_a_random_fraction_of_the_batch(algo):
    model = collect_one_rollout(algo("MlpPolicy", "CartPole-v1", n_steps=100, seed=0, fisher_sample_fraction=0.4,
                                     cg_damping=0.0, policy_kwargs=dict(net_arch=[4])))
    batch = model._policy_batch(next(model.rollout_buffer.get(batch_size=None)))[0]
    # The states the model chose (a spy around its own selection, which it still runs)
    chosen_states = []
    select = model._fisher_states
    model._fisher_states = lambda obs: chosen_states.append(select(obs)) or chosen_states[-1]
    fvp, _, _ = model._natural_direction(batch)
    (states,) = chosen_states
    # 40 distinct rows of the batch
    rows = [int(th.nonzero((batch.observations == state).all(dim=1))[0]) for state in states]
    assert len(states) == 40 and len(set(rows)) == 40
    names = {id(p): name for name, p in model.policy.named_parameters()}
    _, fisher = fisher_oracle(model.policy, [names[id(p)] for p in batch.params], states)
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
    import sb3_pg.common.critic as module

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


# ---------------------------------------------------------------- critic_time_feature


class StepCountingEnv(gym.Env):
    """Observation ``(t, noise)``: ``t`` the step within the episode; episodes end at random
    (terminated) or at the time limit the wrapper sets."""

    observation_space = gym.spaces.Box(-np.inf, np.inf, (2,), dtype=np.float32)
    action_space = gym.spaces.Discrete(2)

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return self._obs(), {}

    def _obs(self):
        return np.array([self.t, self.np_random.uniform()], dtype=np.float32)

    def step(self, action):
        self.t += 1
        return self._obs(), 1.0, bool(self.np_random.uniform() < 0.1), False, {}


class ConstantEnv(gym.Env):
    """The same observation at every step, reward 1: only the time tells the return apart."""

    observation_space = gym.spaces.Box(-1, 1, (1,), dtype=np.float32)
    action_space = gym.spaces.Discrete(2)

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        return np.zeros(1, dtype=np.float32), {}

    def step(self, action):
        return np.zeros(1, dtype=np.float32), 1.0, False, False, {}


def _timed_env(env_class, limit, n_envs=1):
    return make_vec_env(lambda: gym.wrappers.TimeLimit(env_class(), max_episode_steps=limit), n_envs=n_envs, seed=0)


@pytest.mark.parametrize("episodes", [False, True], ids=["step_batches", "episode_batches"])
def test_critic_time_feature_is_the_step_within_the_episode_over_the_limit(episodes):
    limit = 12
    kwargs = dict(batch_episodes=7) if episodes else dict(n_steps=40)
    model = collect_one_rollout(VanillaPG("MlpPolicy", _timed_env(StepCountingEnv, limit, n_envs=3), seed=0,
                                          critic_time_feature=True, policy_kwargs=dict(net_arch=[8]), **kwargs))
    buffer = model.rollout_buffer
    steps = buffer.observations[..., 0]  # what the env says t is
    assert steps.max() == limit - 1 and (steps == 0).sum() >= 3  # time limits and starts are in the batch
    np.testing.assert_allclose(buffer.time_features, steps / limit, rtol=1e-6)
    # The values in the buffer are the critic's at (obs, t / T), computed here layer by layer
    obs = th.as_tensor(buffer.observations.reshape(-1, 2))
    time = th.as_tensor(steps.reshape(-1, 1) / limit, dtype=th.float32)
    with th.no_grad():
        expected = model.policy.value_net(model.policy.mlp_extractor.value_net(th.cat([obs, time], dim=1))).flatten()
    np.testing.assert_allclose(buffer.values.reshape(-1), expected.numpy(), rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("episodes", [False, True], ids=["step_batches", "episode_batches"])
def test_critic_time_feature_bootstraps_a_time_limit_with_the_value_at_t_equal_T(episodes):
    gamma, limit = 0.9, 5
    kwargs = dict(batch_episodes=3) if episodes else dict(n_steps=3 * limit)
    model = collect_one_rollout(VanillaPG("MlpPolicy", _timed_env(ConstantEnv, limit), seed=0, gamma=gamma,
                                          critic_time_feature=True, policy_kwargs=dict(net_arch=[8]), **kwargs))
    with th.no_grad():
        v_end = model.policy.value_net(model.policy.mlp_extractor.value_net(th.tensor([[0.0, 1.0]]))).item()
    rewards = model.rollout_buffer.rewards.reshape(-1)
    expected = np.ones(3 * limit, dtype=np.float32)
    expected[limit - 1 :: limit] += gamma * v_end
    np.testing.assert_allclose(rewards, expected, rtol=1e-5)


@pytest.mark.parametrize("value_fitter", ["lbfgs", "adam"])
@pytest.mark.parametrize("time_feature", [True, False])
def test_a_critic_with_the_time_feature_fits_a_return_that_only_time_explains(time_feature, value_fitter):
    limit = 10
    fitter = dict(value_fitter="lbfgs", n_critic_updates=50) if value_fitter == "lbfgs" else \
        dict(value_fitter="adam", n_critic_updates=100, batch_size=50, critic_learning_rate=1e-2)
    model = VanillaPG("MlpPolicy", _timed_env(ConstantEnv, limit), n_steps=100, gamma=1.0, gae_lambda=1.0, seed=0,
                      bootstrap_time_limits=False, critic_time_feature=time_feature,
                      policy_kwargs=dict(net_arch=dict(pi=[4], vf=[32])), **fitter)
    model.learn(600)
    # The return from step t of a 10-step episode with reward 1 is 10 - t
    returns = limit - np.arange(limit, dtype=np.float32)
    time = np.arange(limit) / limit if time_feature else None
    from sb3_pg.common.rollout import predict_values

    values = predict_values(model.policy, np.zeros((limit, 1), dtype=np.float32), model.device, time).numpy()
    if time_feature:
        np.testing.assert_allclose(values, returns, atol=0.5)
    else:
        # One observation, one value: the best constant is the mean return
        np.testing.assert_allclose(values, np.full(limit, returns.mean()), atol=0.5)


def test_critic_time_feature_leaves_the_actor_as_it_is():
    env = _timed_env(StepCountingEnv, 12)
    kwargs = dict(seed=0, policy_kwargs=dict(net_arch=dict(pi=[8], vf=[16])))
    plain, timed = TRPO("MlpPolicy", env, **kwargs), TRPO("MlpPolicy", env, critic_time_feature=True, **kwargs)
    from sb3_pg.common.policy_parts import actor_parameters, critic_parameters

    for a, b in zip(actor_parameters(plain.policy), actor_parameters(timed.policy), strict=True):
        assert th.equal(a, b)
    assert timed.policy.mlp_extractor.value_net[0].in_features == plain.policy.mlp_extractor.value_net[0].in_features + 1
    # The critic the optimizer fits is the widened one
    fitted = {id(p) for group in timed.critic_optimizer.param_groups for p in group["params"]}
    assert fitted == {id(p) for p in critic_parameters(timed.policy)}
    assert id(timed.policy.value_net.weight) in fitted


def test_critic_time_feature_survives_save_and_load(tmp_path):
    env = _timed_env(StepCountingEnv, 12)
    model = NPG("MlpPolicy", env, n_steps=32, seed=0, critic_time_feature=True, policy_kwargs=dict(net_arch=[8]))
    model.learn(64)
    model.save(tmp_path / "model")
    loaded = NPG.load(tmp_path / "model", env=env)
    assert loaded.critic_time_feature
    for (name, a), b in zip(model.policy.state_dict().items(), loaded.policy.state_dict().values(), strict=True):
        assert th.equal(a, b), name
    obs = np.stack([env.observation_space.sample() for _ in range(5)])
    np.testing.assert_array_equal(model.predict(obs, deterministic=True)[0], loaded.predict(obs, deterministic=True)[0])
    loaded.learn(64)


def test_bad_critic_time_feature_settings():
    from stable_baselines3.common.buffers import RolloutBuffer

    with pytest.raises(ValueError, match="batched rollout"):
        VanillaPG("MlpPolicy", "CartPole-v1", critic_time_feature=True, batched_rollout=False)
    with pytest.raises(ValueError, match="step limit"):
        VanillaPG("MlpPolicy", make_vec_env(ConstantEnv, n_envs=1), critic_time_feature=True)
    with pytest.raises(ValueError, match="PGRolloutBuffer"):
        VanillaPG("MlpPolicy", "CartPole-v1", critic_time_feature=True, value_target="lambda_return",
                  rollout_buffer_class=RolloutBuffer)
