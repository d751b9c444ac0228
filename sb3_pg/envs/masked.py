"""
The masking benchmark's tasks, registered with gymnasium by :func:`register_masked_envs` (which
:func:`sb3_pg.zoo.register` calls), each wrapped in
:class:`~sb3_pg.envs.invalid_actions.InvalidActionCounter`, which tells every step whether the action
it received was valid.

- ``InvalidActionDiscrete-v0``: sb3-contrib's ``InvalidActionEnvDiscrete`` (40 actions, 30 of them
  invalid at each step, drawn anew; reward 1 for naming the state, 100 steps);
- ``InvalidActionMultiDiscrete-v0``: sb3-contrib's ``InvalidActionEnvMultiDiscrete`` (``[5, 5, 5]``,
  9 of the 15 choices invalid at each step; reward 1 for the whole action right);
- ``TicTacToe-v0``: :class:`TicTacToeEnv` against a player that wins where it can, blocks where it
  must and plays at random otherwise; the occupied cells are invalid.
- ``Knapsack-v0``: :class:`KnapsackEnv`, a new random 0/1 knapsack each episode; the items taken
  and those heavier than the room left are invalid.
"""

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from sb3_pg.envs.invalid_actions import InvalidActionCounter

#: The ids :func:`register_masked_envs` registers
MASKED_TASKS = ("InvalidActionDiscrete-v0", "InvalidActionMultiDiscrete-v0", "TicTacToe-v0", "Knapsack-v0")
#: AverageReturn above which a task counts as solved (its spec's ``reward_threshold``): 90 of the
#: 100 steps right; TicTacToe: more than +0.5 a game; Knapsack: more than 95% of the greedy packing's value
REWARD_THRESHOLDS = {"InvalidActionDiscrete-v0": 90.0, "InvalidActionMultiDiscrete-v0": 90.0, "TicTacToe-v0": 0.5,
                     "Knapsack-v0": 0.95}
#: Rows, columns and diagonals of the 3x3 board
LINES = [(0, 1, 2), (3, 4, 5), (6, 7, 8), (0, 3, 6), (1, 4, 7), (2, 5, 8), (0, 4, 8), (2, 4, 6)]


class TicTacToeEnv(gym.Env):
    """
    Tic-tac-toe as the first player (X) against a fixed opponent (O). Observation: two 3x3 planes,
    the agent's marks then the opponent's (18 numbers in {0, 1}); action: the cell, 0-8, row by row;
    ``action_masks()``: the empty cells. Reward +1 for a win, -1 for a loss, 0 for a draw. An
    occupied cell (only an unmasked agent plays one) loses at once: reward -1, episode over.

    :param opponent: ``"heuristic"``: wins where it can, else blocks the agent's winning cell,
        else a random empty cell; ``"random"``: a random empty cell
    """

    def __init__(self, opponent: str = "heuristic"):
        if opponent not in ("heuristic", "random"):
            raise ValueError(f"opponent must be 'heuristic' or 'random', got {opponent!r}")
        self.opponent = opponent
        self.observation_space = spaces.Box(0.0, 1.0, (18,), dtype=np.float32)
        self.action_space = spaces.Discrete(9)
        # 1: the agent's mark, -1: the opponent's, 0: empty
        self.board = np.zeros(9, dtype=np.int8)

    def action_masks(self) -> np.ndarray:
        """:return: the valid cells: the empty ones"""
        return self.board == 0

    def _obs(self) -> np.ndarray:
        return np.concatenate([self.board == 1, self.board == -1]).astype(np.float32)

    def _wins(self, mark: int) -> bool:
        return any(all(self.board[i] == mark for i in line) for line in LINES)

    def _winning_cell(self, mark: int) -> int | None:
        """:return: an empty cell that completes a line of ``mark``, if there is one"""
        for line in LINES:
            values = self.board[list(line)]
            if np.sum(values == mark) == 2 and np.sum(values == 0) == 1:
                return int(line[int(np.flatnonzero(values == 0)[0])])
        return None

    def _opponent_cell(self) -> int:
        if self.opponent == "heuristic":
            for mark in (-1, 1):  # win, else block
                cell = self._winning_cell(mark)
                if cell is not None:
                    return cell
        return int(self.np_random.choice(np.flatnonzero(self.board == 0)))

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        """An empty board, the agent to move."""
        super().reset(seed=seed)
        self.board[:] = 0
        return self._obs(), {}

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """The agent's mark in cell ``action``, then (the game not over) the opponent's; ``info["result"]`` at the end."""
        cell = int(action)
        if self.board[cell] != 0:
            return self._obs(), -1.0, True, False, {"result": "invalid"}
        self.board[cell] = 1
        if self._wins(1):
            return self._obs(), 1.0, True, False, {"result": "win"}
        if not (self.board == 0).any():
            return self._obs(), 0.0, True, False, {"result": "draw"}
        self.board[self._opponent_cell()] = -1
        if self._wins(-1):
            return self._obs(), -1.0, True, False, {"result": "loss"}
        if not (self.board == 0).any():
            return self._obs(), 0.0, True, False, {"result": "draw"}
        return self._obs(), 0.0, False, False, {}


class KnapsackEnv(gym.Env):
    """
    A 0/1 knapsack, new each episode: ``n_items`` items with weights and values drawn uniformly
    from [0.1, 1], and room for ``capacity_share`` of their total weight. Each step packs one item;
    the episode ends when no item left fits. Observation: each item's weight, value and whether it
    is packed, then the room left (``3 n + 1`` numbers); ``action_masks()``: the items not packed
    that fit. Reward: the packed item's value over the value the greedy heuristic packs (best
    value per weight first, skipping what does not fit), so that a return of 1 is the greedy
    packing. Packing an item already packed or too heavy (only an unmasked agent does) ends the
    episode, with reward 0.

    :param n_items: Items per episode
    :param capacity_share: The knapsack's room, as a share of the items' total weight
    """

    def __init__(self, n_items: int = 10, capacity_share: float = 0.4):
        self.n_items, self.capacity_share = n_items, capacity_share
        self.observation_space = spaces.Box(0.0, float(n_items), (3 * n_items + 1,), dtype=np.float32)
        self.action_space = spaces.Discrete(n_items)
        self.weights = np.ones(n_items)
        self.values = np.ones(n_items)
        self.packed = np.zeros(n_items, dtype=bool)
        self.room = 0.0
        self.greedy_value = 1.0

    def action_masks(self) -> np.ndarray:
        """:return: the items not packed that fit in the room left"""
        return ~self.packed & (self.weights <= self.room)

    def greedy_packing(self) -> float:
        """:return: the value the greedy heuristic packs into the empty knapsack (best value per weight first)"""
        room, total = self.capacity_share * self.weights.sum(), 0.0
        for item in np.argsort(-self.values / self.weights, kind="stable"):
            if self.weights[item] <= room:
                room -= self.weights[item]
                total += self.values[item]
        return float(total)

    def _obs(self) -> np.ndarray:
        return np.concatenate([self.weights, self.values, self.packed, [self.room]]).astype(np.float32)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        """New items, an empty knapsack."""
        super().reset(seed=seed)
        self.weights = self.np_random.uniform(0.1, 1.0, self.n_items)
        self.values = self.np_random.uniform(0.1, 1.0, self.n_items)
        self.packed[:] = False
        self.room = float(self.capacity_share * self.weights.sum())
        self.greedy_value = self.greedy_packing()
        return self._obs(), {}

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Pack item ``action``; the episode ends where it was invalid, or when nothing left fits."""
        item = int(action)
        if not self.action_masks()[item]:
            return self._obs(), 0.0, True, False, {"result": "invalid"}
        self.packed[item] = True
        self.room -= float(self.weights[item])
        reward = float(self.values[item] / self.greedy_value)
        return self._obs(), reward, not self.action_masks().any(), False, {}


def make_invalid_action_discrete() -> gym.Env:
    from sb3_contrib.common.envs import InvalidActionEnvDiscrete

    return InvalidActionCounter(InvalidActionEnvDiscrete(dim=40, n_invalid_actions=30))


def make_invalid_action_multidiscrete() -> gym.Env:
    from sb3_contrib.common.envs import InvalidActionEnvMultiDiscrete

    return InvalidActionCounter(InvalidActionEnvMultiDiscrete(dims=[5, 5, 5], n_invalid_actions=9))


def make_tictactoe(opponent: str = "heuristic") -> gym.Env:
    return InvalidActionCounter(TicTacToeEnv(opponent))


def make_knapsack() -> gym.Env:
    return InvalidActionCounter(KnapsackEnv())


def register_masked_envs() -> None:
    """Register the four tasks with gymnasium (each wrapped in :class:`InvalidActionCounter`); again is a no-op."""
    # Entry points by name: subprocess vector envs import them there
    entries = {
        "InvalidActionDiscrete-v0": f"{__name__}:make_invalid_action_discrete",
        "InvalidActionMultiDiscrete-v0": f"{__name__}:make_invalid_action_multidiscrete",
        "TicTacToe-v0": f"{__name__}:make_tictactoe",
        "Knapsack-v0": f"{__name__}:make_knapsack",
    }
    for env_id, entry_point in entries.items():
        if env_id not in gym.registry:
            gym.register(env_id, entry_point=entry_point, reward_threshold=REWARD_THRESHOLDS[env_id])
