"""Test helpers."""

import torch as th
from stable_baselines3.common.logger import KVWriter, Logger
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor


def collect_one_rollout(model):
    """Set the model up for learning and fill its rollout buffer once, without training."""
    model._setup_learn(10**6, None)
    model.collect_rollouts(model.env, model._init_callback(None), model.rollout_buffer, model.n_steps)
    return model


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
