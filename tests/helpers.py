"""Test helpers: set-ups, loggers, features extractors and the small envs several test modules use."""

import time

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3.common.logger import KVWriter, Logger
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor


def collect_one_rollout(model):
    """Set the model up for learning and fill its rollout buffer once, without training."""
    model._setup_learn(10**6, None)
    model.collect_rollouts(model.env, model._init_callback(None), model.rollout_buffer, model.n_steps)
    return model


def next_update_of_both(model, loaded, parameters_of) -> list:
    """
    One ``train()`` of ``model`` and of ``loaded`` (its saved copy) on the same new batch, from the same
    torch and numpy generators: :return: ``parameters_of(policy)`` after each, flat
    """
    collect_one_rollout(model)
    loaded.rollout_buffer = model.rollout_buffer
    after = []
    for each in (model, loaded):
        each.set_logger(recording_logger()[0])
        th.manual_seed(7)
        np.random.seed(7)
        each.train()
        after.append(th.cat([p.detach().reshape(-1) for p in parameters_of(each.policy)]))
    return after


def wait_until(condition, timeout: float, process=None, what: str = "the condition") -> None:
    """Poll ``condition()`` until it holds; fail after ``timeout`` seconds, or if ``process`` (a Popen) ended first."""
    deadline = time.time() + timeout
    while time.time() < deadline:
        if condition():
            return
        if process is not None and process.poll() is not None:
            pytest.fail(f"the process ended (exit {process.returncode}) before {what}")
        time.sleep(0.1)
    pytest.fail(f"no {what} within {timeout} s")


def critic_mse(model):
    """The mean squared error of SB3's own ``policy.predict_values`` against the rollout buffer's returns."""
    buffer = model.rollout_buffer
    obs = th.as_tensor(buffer.observations.reshape(-1, *model.observation_space.shape))
    with th.no_grad():
        values = model.policy.predict_values(obs).flatten()
    return float(((values - th.as_tensor(buffer.returns.reshape(-1))) ** 2).mean())


class RecordingOutput(KVWriter):
    """An SB3 logger output that keeps every dumped row (``rows[i]``: the values of dump ``i``)."""

    def __init__(self):
        self.rows = []

    def write(self, key_values, key_excluded, step=0):
        self.rows.append(dict(key_values))

    def close(self):
        pass


def recording_logger():
    """:return: an SB3 ``Logger`` writing only to a :class:`RecordingOutput`, and that output"""
    output = RecordingOutput()
    return Logger(None, [output]), output


class MlpTrunk(BaseFeaturesExtractor):
    """A custom features extractor with weights (for the shared and separate trunk cases)."""

    def __init__(self, observation_space, features_dim=8):
        super().__init__(observation_space, features_dim=features_dim)
        self.net = th.nn.Sequential(th.nn.Linear(observation_space.shape[0], features_dim), th.nn.Tanh())

    def forward(self, obs):
        return self.net(obs)


IMAGE = gym.spaces.Box(0, 255, (36, 36, 1), dtype=np.uint8)  # NatureCNN's smallest input, channel last


class SideEnv(gym.Env):
    """
    A bright square on the left or the right half of an image (and, in the Dict variant, a
    vector of noise beside it). Discrete actions: reward 1 for naming the side. Box actions:
    reward ``-(a - side)^2``. 8 steps an episode.
    """

    def __init__(self, action_space, dict_obs=False, vector_only=False):
        self.action_space = action_space
        self.dict_obs, self.vector_only = dict_obs, vector_only
        if vector_only:
            self.observation_space = gym.spaces.Box(-1, 1, (4,), dtype=np.float32)
        elif dict_obs:
            self.observation_space = gym.spaces.Dict({"image": IMAGE, "vector": gym.spaces.Box(-1, 1, (3,), dtype=np.float32)})
        else:
            self.observation_space = IMAGE

    def _obs(self):
        self.side = int(self.np_random.integers(2))
        if self.vector_only:
            return np.array([2.0 * self.side - 1, *self.np_random.uniform(-1, 1, 3)], dtype=np.float32)
        image = np.zeros(IMAGE.shape, dtype=np.uint8)
        row, col = self.np_random.integers(0, 26), self.np_random.integers(0, 8) + 18 * self.side
        image[row : row + 10, col : col + 10] = 255
        if self.dict_obs:
            return {"image": image, "vector": self.np_random.uniform(-1, 1, 3).astype(np.float32)}
        return image

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return self._obs(), {}

    def step(self, action):
        if isinstance(self.action_space, gym.spaces.Discrete):
            reward = float(int(action) == self.side)
        else:
            reward = -float((np.asarray(action).reshape(-1)[0] - (2 * self.side - 1)) ** 2)
        self.t += 1
        return self._obs(), reward, False, self.t >= 8, {}


class DummyMultiEnv(gym.Env):
    """Random observations (from the env's seeded generator), action space chosen by the test."""

    def __init__(self, action_space):
        self.observation_space = gym.spaces.Box(-1, 1, (3,), dtype=np.float32)
        self.action_space = action_space
        self._t = 0

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        self._t = 0
        return self.np_random.uniform(-1, 1, 3).astype(np.float32), {}

    def step(self, action):
        self._t += 1
        return self.np_random.uniform(-1, 1, 3).astype(np.float32), float(self.np_random.normal()), False, self._t >= 20, {}
