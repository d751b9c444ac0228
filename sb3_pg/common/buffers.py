"""
Rollout buffers that can fit the value function to the thesis's discounted return, and carry
each observation's time within its episode for a critic that reads it.
"""

from collections.abc import Generator
from typing import Any, NamedTuple

import numpy as np
import torch as th
from sb3_contrib.common.maskable.buffers import MaskableDictRolloutBuffer, MaskableRolloutBuffer
from sb3_contrib.common.recurrent.buffers import RecurrentDictRolloutBuffer, RecurrentRolloutBuffer
from stable_baselines3.common.buffers import DictRolloutBuffer, RolloutBuffer
from stable_baselines3.common.type_aliases import PyTorchObs
from stable_baselines3.common.vec_env import VecNormalize

VALUE_TARGETS = ("discounted_return", "lambda_return")


class TimedRolloutBufferSamples(NamedTuple):
    """SB3's ``RolloutBufferSamples`` (or ``DictRolloutBufferSamples``) and each observation's ``t / T``."""

    observations: PyTorchObs
    actions: th.Tensor
    old_values: th.Tensor
    old_log_prob: th.Tensor
    advantages: th.Tensor
    returns: th.Tensor
    time_features: th.Tensor


class MaskableTimedRolloutBufferSamples(NamedTuple):
    """sb3-contrib's ``MaskableRolloutBufferSamples`` (or its dict variant) and each observation's ``t / T``."""

    observations: PyTorchObs
    actions: th.Tensor
    old_values: th.Tensor
    old_log_prob: th.Tensor
    advantages: th.Tensor
    returns: th.Tensor
    action_masks: th.Tensor
    time_features: th.Tensor


class ValueTargetMixin:
    """
    Chooses what ``returns`` (the critic's regression target) holds; the advantages are always
    SB3's GAE(gamma, lambda).

    - ``"discounted_return"``: the thesis's ``R^gamma`` (Algorithm 2 line 8): discounted
      rewards to the end of the trajectory, ``V = 0`` after a terminal state, bootstrapped with
      ``V`` of the last observation where the rollout ends mid-episode. Where a time limit cut
      an episode, the rollout has already added ``gamma * V(s_T)`` to its last reward (unless
      ``bootstrap_time_limits=False`` makes it terminal). SB3's recursion with ``lambda = 1``
      gives exactly that, so it is reused rather than rewritten.
    - ``"lambda_return"``: SB3's TD(lambda) target, ``advantages + values``.

    :param value_target: ``"discounted_return"`` (thesis) or ``"lambda_return"`` (SB3)
    :param time_feature: Also store each observation's ``t / T`` (``time_features``), and hand
        it out with the samples (``time_features``)
    """

    value_target: str
    time_feature: bool
    #: What the samples become with the time feature added
    timed_samples_class: type = TimedRolloutBufferSamples
    gae_lambda: float
    returns: np.ndarray
    #: With ``time_feature``: ``t / T`` of each stored observation (written by the rollout)
    time_features: np.ndarray

    def __init__(self, *args, value_target: str = "discounted_return", time_feature: bool = False, **kwargs):
        if value_target not in VALUE_TARGETS:
            raise ValueError(f"value_target must be one of {VALUE_TARGETS}, got {value_target!r}")
        self.value_target = value_target
        self.time_feature = time_feature
        super().__init__(*args, **kwargs)

    def reset(self) -> None:
        super().reset()  # type: ignore[misc]
        if self.time_feature:
            shape = (self.buffer_size, self.n_envs)  # type: ignore[attr-defined]
            self.time_features = np.zeros(shape, dtype=np.float32)

    def get(self, batch_size: int | None = None) -> Generator[Any, None, None]:
        # Flattened once, with the tensors SB3 flattens (the first call, before generator_ready)
        if self.time_feature and not self.generator_ready:  # type: ignore[attr-defined]
            self.time_features = self.swap_and_flatten(self.time_features)  # type: ignore[attr-defined]
        yield from super().get(batch_size)  # type: ignore[misc]

    def _get_samples(self, batch_inds: np.ndarray, env: VecNormalize | None = None) -> Any:
        samples = super()._get_samples(batch_inds, env)  # type: ignore[misc]
        if not self.time_feature:
            return samples
        time_features = self.to_torch(self.time_features[batch_inds].flatten())  # type: ignore[attr-defined]
        return self.timed_samples_class(*samples, time_features)

    def compute_returns_and_advantage(self, last_values: th.Tensor, dones: np.ndarray) -> None:
        if self.value_target == "discounted_return" and self.gae_lambda != 1.0:
            gae_lambda = self.gae_lambda
            self.gae_lambda = 1.0
            super().compute_returns_and_advantage(last_values, dones)  # type: ignore[misc]
            discounted_returns = self.returns.copy()
            self.gae_lambda = gae_lambda
            super().compute_returns_and_advantage(last_values, dones)  # type: ignore[misc]
            self.returns = discounted_returns
        else:
            super().compute_returns_and_advantage(last_values, dones)  # type: ignore[misc]


class PGRolloutBuffer(ValueTargetMixin, RolloutBuffer):
    """SB3's ``RolloutBuffer`` with a choice of value target and the time feature (see ``ValueTargetMixin``)."""


class PGDictRolloutBuffer(ValueTargetMixin, DictRolloutBuffer):
    """SB3's ``DictRolloutBuffer`` with a choice of value target and the time feature (see ``ValueTargetMixin``)."""


class PGMaskableRolloutBuffer(ValueTargetMixin, MaskableRolloutBuffer):
    """sb3-contrib's ``MaskableRolloutBuffer`` (each transition's action masks) with our value target and time feature."""

    timed_samples_class = MaskableTimedRolloutBufferSamples


class PGMaskableDictRolloutBuffer(ValueTargetMixin, MaskableDictRolloutBuffer):
    """sb3-contrib's ``MaskableDictRolloutBuffer`` with our value target and time feature (see ``ValueTargetMixin``)."""

    timed_samples_class = MaskableTimedRolloutBufferSamples


class _RecurrentSamples(ValueTargetMixin):
    """sb3-contrib's recurrent samples (padded sequences) as they are: no time feature (a recurrent critic reads none)."""

    def __init__(self, *args, value_target: str = "discounted_return", time_feature: bool = False, **kwargs):
        if time_feature:
            raise ValueError("a recurrent rollout buffer stores no time feature")
        super().__init__(*args, value_target=value_target, time_feature=False, **kwargs)

    def _get_samples(self, batch_inds: np.ndarray, env_change: np.ndarray, env: VecNormalize | None = None) -> Any:  # type: ignore[override]
        # sb3-contrib's signature: (batch_inds, env_change, env), not SB3's (batch_inds, env)
        return super(ValueTargetMixin, self)._get_samples(batch_inds, env_change, env)  # type: ignore[misc]


class PGRecurrentRolloutBuffer(_RecurrentSamples, RecurrentRolloutBuffer):  # type: ignore[misc]  # sb3-contrib's _get_samples
    """sb3-contrib's ``RecurrentRolloutBuffer`` (each transition's LSTM states, padded sequences) with our value target."""


class PGRecurrentDictRolloutBuffer(_RecurrentSamples, RecurrentDictRolloutBuffer):  # type: ignore[misc]
    """sb3-contrib's ``RecurrentDictRolloutBuffer`` with our value target (see ``ValueTargetMixin``)."""
