"""The batched rollout against SB3's own: same batch, same model state, same callbacks."""

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import VecNormalize

from sb3_pg import NPG, TRPO, VanillaPG
from tests.helpers import DummyMultiEnv, SideEnv


class Recorder(BaseCallback):
    """Keeps, per step, the locals' keys and copies of what callbacks read; stops at ``stop_at``."""

    DATA = ("actions", "clipped_actions", "new_obs", "rewards", "dones", "infos")

    def __init__(self, stop_at=None):
        super().__init__()
        self.keys, self.data, self.stop_at, self.rollout_end_keys = [], [], stop_at, []

    def _on_step(self):
        self.keys.append(set(self.locals))
        self.data.append({k: _copy(self.locals[k]) for k in self.DATA})
        return self.stop_at is None or len(self.data) < self.stop_at

    def _on_rollout_end(self):
        self.rollout_end_keys.append(set(self.locals))
        # As SB3 leaves them: the last observation's values and the last step's log-probabilities
        self.rollout_end = {key: self.locals[key].detach().cpu().numpy().copy() for key in ("values", "log_probs")}


def _copy(value):
    if isinstance(value, dict):
        # Monitor's "t" is wall time
        return {k: _copy(v) for k, v in value.items() if k != "t"}
    if isinstance(value, list):
        return [_copy(v) for v in value]
    return np.array(value, copy=True) if isinstance(value, np.ndarray) else value


def _assert_same(a, b, exact=True):
    if isinstance(a, dict):
        assert a.keys() == b.keys()
        for key in a:
            _assert_same(a[key], b[key], exact)
    elif isinstance(a, list):
        assert len(a) == len(b)
        for x, y in zip(a, b, strict=True):
            _assert_same(x, y, exact)
    elif exact:
        np.testing.assert_array_equal(a, b)
    else:
        np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-5)


def _make_env(name):
    if name == "discrete":
        return make_vec_env("CartPole-v1", n_envs=2, seed=0)
    if name == "time_limits":
        # 20-step episodes: the time limit cuts most of them, bootstrapped with V(s_T)
        return make_vec_env("CartPole-v1", n_envs=2, seed=0, env_kwargs=dict(max_episode_steps=20))
    if name in ("box", "gsde", "squashed_gsde"):
        return make_vec_env("Pendulum-v1", n_envs=2, seed=0)
    if name == "vec_normalize":
        return VecNormalize(make_vec_env("Pendulum-v1", n_envs=2, seed=0), gamma=0.99)
    if name == "multidiscrete":
        return make_vec_env(lambda: DummyMultiEnv(gym.spaces.MultiDiscrete([2, 3])), n_envs=2, seed=0)
    if name == "multibinary":
        return make_vec_env(lambda: DummyMultiEnv(gym.spaces.MultiBinary(3)), n_envs=2, seed=0)
    if name == "dict":
        return make_vec_env(lambda: SideEnv(gym.spaces.Box(-1, 1, (1,), dtype=np.float32), dict_obs=True), n_envs=2, seed=0)
    raise KeyError(name)


CASES = ["discrete", "time_limits", "box", "gsde", "squashed_gsde", "vec_normalize", "multidiscrete", "multibinary", "dict"]


def _model(name, batched, algo=TRPO):
    kwargs = dict(n_steps=100, seed=3, batched_rollout=batched, policy_kwargs=dict(net_arch=[16]))
    if name in ("gsde", "squashed_gsde"):
        kwargs.update(use_sde=True, sde_sample_freq=4)
    if name == "squashed_gsde":
        kwargs["policy_kwargs"] = dict(net_arch=[16], squash_output=True)
    policy = "MultiInputPolicy" if name == "dict" else "MlpPolicy"
    if name == "dict":
        kwargs["policy_kwargs"] = dict(net_arch=[16], features_extractor_kwargs=dict(cnn_output_dim=8))
    model = algo(policy, _make_env(name), **kwargs)
    model._setup_learn(10**6, None)
    return model


def _buffer(model):
    buffer = model.rollout_buffer
    names = ["observations", "actions", "rewards", "episode_starts", "values", "log_probs", "returns", "advantages"]
    return {name: _copy(getattr(buffer, name)) for name in names}


@pytest.mark.parametrize("name", CASES)
def test_batched_rollout_gives_sb3s_batch_and_state(name):
    ours, sb3 = _model(name, True), _model(name, False)
    for p, q in zip(ours.policy.parameters(), sb3.policy.parameters(), strict=True):
        assert th.equal(p, q)
    timeout_seen = False
    for rollout in range(2):  # two consecutive rollouts: the second starts from the state the first left
        recorders = [Recorder(), Recorder()]
        for model, recorder in zip((ours, sb3), recorders, strict=True):
            th.manual_seed(rollout)  # the same random numbers for both samplers
            recorder.init_callback(model)
            assert model.collect_rollouts(model.env, recorder, model.rollout_buffer, model.n_steps)
        a, b = _buffer(ours), _buffer(sb3)
        for key in ("observations", "actions", "episode_starts"):
            _assert_same(a[key], b[key])
        timeouts = np.zeros_like(a["rewards"], dtype=bool)
        for t, step in enumerate(recorders[1].data):
            for e, info in enumerate(step["infos"]):
                timeouts[t, e] = bool(step["dones"][e] and info.get("TimeLimit.truncated", False))
        timeout_seen |= timeouts.any()
        # Rewards are the env's exactly, except where a time limit added gamma * V(s_T)
        np.testing.assert_array_equal(a["rewards"][~timeouts], b["rewards"][~timeouts])
        for key in ("rewards", "values", "log_probs", "returns", "advantages"):
            _assert_same(a[key], b[key], exact=False)
        # The model's state after the rollout
        assert ours.num_timesteps == sb3.num_timesteps
        _assert_same(_copy(ours._last_obs), _copy(sb3._last_obs))
        np.testing.assert_array_equal(ours._last_episode_starts, sb3._last_episode_starts)
        # Monitor's episode returns and lengths (its "t" is wall time)
        assert [(i["r"], i["l"]) for i in ours.ep_info_buffer] == [(i["r"], i["l"]) for i in sb3.ep_info_buffer]
        # Callbacks see the same data, and every key SB3 gives them
        for mine, theirs in zip(recorders[0].data, recorders[1].data, strict=True):
            _assert_same(mine, theirs)
        for mine, theirs in zip(recorders[0].keys, recorders[1].keys, strict=True):
            assert theirs <= mine, theirs - mine
        assert recorders[1].rollout_end_keys[0] <= recorders[0].rollout_end_keys[0]
        for key in ("values", "log_probs"):
            np.testing.assert_allclose(recorders[0].rollout_end[key].reshape(-1), recorders[1].rollout_end[key].reshape(-1),
                                       rtol=1e-5, atol=1e-5)
    if name in ("time_limits", "box", "gsde", "vec_normalize"):
        assert timeout_seen


@pytest.mark.parametrize("algo", [VanillaPG, NPG, TRPO])
def test_batched_rollout_trains_as_sb3s_rollout(algo):
    results = []
    for batched in (True, False):
        model = algo("MlpPolicy", make_vec_env("Pendulum-v1", n_envs=2, seed=0), n_steps=64, seed=0,
                     batched_rollout=batched, policy_kwargs=dict(net_arch=[16]))
        model.learn(128)
        results.append(th.cat([p.detach().flatten() for p in model.policy.parameters()]))
    # One update: the values' last-bit differences (one batched pass against per-step passes) go
    # through L-BFGS and CG; over several updates they would grow into different rollouts. How far
    # they go depends on the CPU's kernels (up to 3.8e-4 on an AMD EPYC with the lowest versions);
    # another batch would move the parameters by the size of the update itself
    assert not th.equal(results[0], th.cat([p.detach().flatten() for p in algo(
        "MlpPolicy", "Pendulum-v1", seed=0, policy_kwargs=dict(net_arch=[16])).policy.parameters()]))
    th.testing.assert_close(results[0], results[1], rtol=1e-2, atol=1e-3)


def test_a_callback_that_stops_training_stops_the_batched_rollout_where_sb3s_stops():
    counts = []
    for batched in (True, False):
        model = _model("discrete", batched)
        recorder = Recorder(stop_at=7)
        recorder.init_callback(model)
        assert not model.collect_rollouts(model.env, recorder, model.rollout_buffer, model.n_steps)
        counts.append((model.num_timesteps, len(recorder.data)))
    assert counts[0] == counts[1] == (14, 7)


class CounterEnv(gym.Env):
    """Observation (env id, step within the episode); episodes of 3 to 7 steps, ended by termination."""

    observation_space = gym.spaces.Box(0, 100, (2,), dtype=np.float32)
    action_space = gym.spaces.Discrete(2)

    def __init__(self, env_id):
        self.env_id = env_id

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        self.t, self.length = 0, int(self.np_random.integers(3, 8))
        return np.array([self.env_id, 0], dtype=np.float32), {}

    def step(self, action):
        self.t += 1
        return np.array([self.env_id, self.t], dtype=np.float32), 1.0, self.t >= self.length, False, {}


@pytest.mark.parametrize("batched", [True, False])
def test_every_kept_episode_is_whole_in_order_and_from_its_start(batched):
    env = make_vec_env(lambda env_id=0: CounterEnv(env_id), n_envs=3, seed=0)
    for i in range(3):
        env.envs[i].unwrapped.env_id = i
    env.reset()
    model = VanillaPG("MlpPolicy", env, batch_episodes=5, seed=0, batched_rollout=batched, policy_kwargs=dict(net_arch=[8]))
    model._setup_learn(10**6, None)
    model.collect_rollouts(model.env, model._init_callback(None), model.rollout_buffer, model.n_steps)
    buffer = model.rollout_buffer
    obs, starts = buffer.observations[:, 0], buffer.episode_starts[:, 0].astype(bool)
    episodes = np.split(obs, np.flatnonzero(starts)[1:])
    assert starts[0] and len(episodes) == 5
    for episode in episodes:
        assert np.all(episode[:, 0] == episode[0, 0])  # one env
        np.testing.assert_array_equal(episode[:, 1], np.arange(len(episode)))  # from its start, in order, whole
        assert 3 <= len(episode) <= 7
    # Every episode ended by termination: the last reward is not bootstrapped
    assert np.all(buffer.rewards == 1.0)
    discarded = model.logger.name_to_value["rollout/discarded_steps"]
    assert discarded == model.num_timesteps - len(obs) and discarded >= 0


def test_the_time_limit_is_read_once_not_every_rollout():
    env = make_vec_env("Pendulum-v1", n_envs=2, seed=0)
    model = TRPO("MlpPolicy", env, n_steps=16, critic_time_feature=True, seed=0, policy_kwargs=dict(net_arch=[8]))
    assert model.episode_clock.time_limit == 200
    reads = []
    get_attr = env.get_attr
    env.get_attr = lambda name, *args, **kwargs: reads.append(name) or get_attr(name, *args, **kwargs)
    model.learn(4 * 32)
    assert model._n_updates == 4 and "spec" not in reads and "_max_episode_steps" not in reads


@pytest.mark.parametrize("env_id", ["CartPole-v1", "Pendulum-v1"])
def test_plain_mlp_actor_is_the_actor_module_bit_for_bit(env_id):
    from sb3_pg.common.policy_parts import ActorModule
    from sb3_pg.common.rollout import ActionSampler, PlainMlpActor

    policy = TRPO("MlpPolicy", env_id, seed=0, policy_kwargs=dict(net_arch=[16, 8])).policy
    sampler = ActionSampler(policy)
    assert isinstance(sampler.actor, PlainMlpActor)
    obs = th.as_tensor(np.stack([policy.observation_space.sample() for _ in range(16)]))
    for fast, module in zip(sampler.actor(obs), ActorModule(policy)(obs), strict=True):
        assert th.equal(fast, module)
    # A forward hook must run: then the actor goes through the modules
    handle = policy.action_net.register_forward_hook(lambda module, inputs, output: output + 1.0)
    assert isinstance(ActionSampler(policy).actor, ActorModule)
    handle.remove()
    # Nor for another extractor or observation kind
    cnn = TRPO("CnnPolicy", make_vec_env(lambda: SideEnv(gym.spaces.Discrete(2))), n_steps=8).policy
    assert not PlainMlpActor.applies(cnn)
