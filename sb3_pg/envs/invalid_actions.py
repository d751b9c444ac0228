"""
Invalid actions, counted: :class:`InvalidActionCounter` flags each step whose action the env's
``action_masks()`` did not allow (``info[INVALID_ACTION]``), and :class:`InvalidActionShare` logs the
share of flagged actions an agent sent. The key and both of its ends live here, together.
"""

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from stable_baselines3.common.callbacks import BaseCallback

#: The info key :class:`InvalidActionCounter` sets and :class:`InvalidActionShare` reads
INVALID_ACTION = "invalid_action"


def action_is_valid(action_space: spaces.Space, masks: np.ndarray, action: Any) -> bool:
    """
    :param action_space: A ``Discrete``, ``MultiDiscrete`` or ``MultiBinary`` space
    :param masks: The env's flat action masks (sb3-contrib's layout: each sub-action's choices in turn)
    :param action: The action sent to the env
    :return: whether every sub-action's choice is valid under ``masks``
    """
    masks = np.asarray(masks, dtype=bool).reshape(-1)
    values = np.atleast_1d(np.asarray(action)).astype(int).reshape(-1)
    if isinstance(action_space, spaces.Discrete):
        sizes = [int(action_space.n)]
        values = values - int(action_space.start)
    elif isinstance(action_space, spaces.MultiDiscrete):
        sizes = [int(n) for n in np.asarray(action_space.nvec).reshape(-1)]
    else:
        sizes = [2] * int(np.prod(action_space.shape or ()))
    offsets = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(int)
    return all(0 <= v < s and masks[o + v] for v, s, o in zip(values, sizes, offsets, strict=True))


class InvalidActionCounter(gym.Wrapper):
    """
    Before each step, checks the action against the env's ``action_masks()`` and puts
    ``info[INVALID_ACTION]`` (``True`` or ``False``) in the step's info, for
    :class:`InvalidActionShare` to count. Where the env itself ends the
    episode on an invalid action (TicTacToe), the flag says why.

    :param env: An env with an ``action_masks()`` method
    """

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        """The env's step, its info with ``invalid_action``."""
        valid = action_is_valid(self.action_space, self.env.get_wrapper_attr("action_masks")(), action)
        obs, reward, terminated, truncated, info = self.env.step(action)
        return obs, float(reward), terminated, truncated, {**info, INVALID_ACTION: not valid}


class InvalidActionShare(BaseCallback):
    """
    Count the actions sent to the training envs and those the envs flagged invalid
    (``info[INVALID_ACTION]``, as :class:`InvalidActionCounter` sets it),
    and log the share so far as ``rollout/invalid_action_share`` (with ``rollout/invalid_actions``,
    the count) at the end of each rollout.

    :param verbose: Verbosity level
    """

    def __init__(self, verbose: int = 0):
        super().__init__(verbose)
        self.n_actions = 0
        self.n_invalid = 0

    def _on_step(self) -> bool:
        infos = self.locals["infos"]
        self.n_actions += len(infos)
        self.n_invalid += sum(bool(info.get(INVALID_ACTION, False)) for info in infos)
        return True

    def _on_rollout_end(self) -> None:
        self.logger.record("rollout/invalid_actions", self.n_invalid)
        self.logger.record("rollout/invalid_action_share", self.n_invalid / max(1, self.n_actions))
