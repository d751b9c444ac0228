"""Rollout buffers that can fit the value function to the thesis's discounted return."""

import numpy as np
import torch as th
from stable_baselines3.common.buffers import DictRolloutBuffer, RolloutBuffer

VALUE_TARGETS = ("discounted_return", "lambda_return")


class _ValueTargetMixin:
    """
    Chooses what ``returns`` (the critic's regression target) holds; the advantages are always
    SB3's GAE(gamma, lambda).

    - ``"discounted_return"``: the thesis's ``R^gamma`` (Algorithm 2 line 8): discounted
      rewards to the end of the trajectory, bootstrapped with ``V`` where the trajectory was
      cut (time limit or end of the rollout), ``V = 0`` at terminal states. SB3's recursion with
      ``lambda = 1`` gives exactly that, so it is reused rather than rewritten.
    - ``"lambda_return"``: SB3's TD(lambda) target, ``advantages + values``.
    """

    value_target: str
    gae_lambda: float
    returns: np.ndarray

    def _init_value_target(self, value_target: str) -> None:
        if value_target not in VALUE_TARGETS:
            raise ValueError(f"value_target must be one of {VALUE_TARGETS}, got {value_target!r}")
        self.value_target = value_target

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


class PGRolloutBuffer(_ValueTargetMixin, RolloutBuffer):
    """
    SB3's ``RolloutBuffer`` with a choice of value target.

    :param value_target: ``"discounted_return"`` (thesis) or ``"lambda_return"`` (SB3)
    """

    def __init__(self, *args, value_target: str = "discounted_return", **kwargs):
        self._init_value_target(value_target)
        super().__init__(*args, **kwargs)


class PGDictRolloutBuffer(_ValueTargetMixin, DictRolloutBuffer):
    """
    SB3's ``DictRolloutBuffer`` with a choice of value target.

    :param value_target: ``"discounted_return"`` (thesis) or ``"lambda_return"`` (SB3)
    """

    def __init__(self, *args, value_target: str = "discounted_return", **kwargs):
        self._init_value_target(value_target)
        super().__init__(*args, **kwargs)
