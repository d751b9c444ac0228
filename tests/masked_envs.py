"""
Envs with action masks for the masking tests, written here (not sb3-contrib's): the masks are
drawn anew at every step, and the env records every action it receives and whether it was valid.
Importing the module registers ``MaskRecording-v0`` (for rl-zoo's ``--gym-packages tests.masked_envs``).
"""

import gymnasium as gym
import numpy as np
from gymnasium import spaces

#: The choices of each sub-action, by action-space kind
SUB_ACTIONS = {"discrete": [5], "multidiscrete": [3, 4], "multibinary": [2, 2, 2]}


class MaskRecordingEnv(gym.Env):
    """
    Each step draws new masks (each sub-action keeps at least one valid choice) from the env's
    RNG; the observation shows them. Reward 1 for each sub-action that takes its highest valid
    choice. ``invalid`` counts the invalid actions received, ``actions`` keeps every action.

    :param kind: ``"discrete"``, ``"multidiscrete"`` or ``"multibinary"``
    :param observation: ``"vector"``, ``"image"`` (36x36x1 uint8, for CnnPolicy) or ``"dict"``
    :param ep_length: Steps per episode (then truncated)
    :param raise_on_invalid: Raise on an invalid action instead of counting it
    """

    def __init__(self, kind: str = "discrete", observation: str = "vector", ep_length: int = 8,
                 raise_on_invalid: bool = False):
        self.kind, self.observation, self.ep_length, self.raise_on_invalid = kind, observation, ep_length, raise_on_invalid
        self.sizes = SUB_ACTIONS[kind]
        self.action_space = {"discrete": spaces.Discrete(5), "multidiscrete": spaces.MultiDiscrete([3, 4]),
                             "multibinary": spaces.MultiBinary(3)}[kind]
        n = sum(self.sizes)
        vector = spaces.Box(0.0, 1.0, (n,), dtype=np.float32)
        if observation == "image":
            self.observation_space = spaces.Box(0, 255, (36, 36, 1), dtype=np.uint8)
        elif observation == "dict":
            self.observation_space = spaces.Dict({"masks": vector, "step": spaces.Discrete(ep_length + 1)})
        else:
            self.observation_space = vector
        self.actions: list = []
        self.invalid = 0
        self._masks = np.ones(n, dtype=bool)
        self._t = 0

    def action_masks(self) -> np.ndarray:
        return self._masks.copy()

    def _draw(self) -> None:
        parts = []
        for size in self.sizes:
            part = self.np_random.random(size) < 0.5
            part[self.np_random.integers(size)] = True
            parts.append(part)
        self._masks = np.concatenate(parts)

    def _obs(self):
        vector = self._masks.astype(np.float32)
        if self.observation == "image":
            image = np.zeros((36, 36, 1), dtype=np.uint8)
            image[: len(vector), :, 0] = (vector * 255).astype(np.uint8)[:, None]
            return image
        if self.observation == "dict":
            return {"masks": vector, "step": self._t}
        return vector

    def _choices(self, action) -> list[int]:
        """The flat mask index of each sub-action's choice."""
        values = np.atleast_1d(np.asarray(action)).astype(int)
        offsets = np.concatenate([[0], np.cumsum(self.sizes)[:-1]])
        return [int(o + v) for o, v in zip(offsets, values, strict=True)]

    def valid(self, action) -> bool:
        values = np.atleast_1d(np.asarray(action)).astype(int)
        if len(values) != len(self.sizes) or np.any(values < 0) or np.any(values >= np.array(self.sizes)):
            return False
        return all(self._masks[i] for i in self._choices(action))

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self._t = 0
        self._draw()
        return self._obs(), {}

    def step(self, action):
        self.actions.append(np.copy(action))
        if not self.valid(action):
            if self.raise_on_invalid:
                raise AssertionError(f"invalid action {action} under masks {self._masks}")
            self.invalid += 1
        offsets = np.concatenate([[0], np.cumsum(self.sizes)[:-1]])
        best = [int(np.flatnonzero(self._masks[o:o + s])[-1]) for o, s in zip(offsets, self.sizes, strict=True)]
        values = np.atleast_1d(np.asarray(action)).astype(int)
        reward = float(np.sum(values == np.array(best)))
        self._t += 1
        self._draw()
        return self._obs(), reward, False, self._t >= self.ep_length, {}


gym.register("MaskRecording-v0", entry_point=MaskRecordingEnv, kwargs={"raise_on_invalid": True})
