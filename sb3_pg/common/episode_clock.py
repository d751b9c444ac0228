"""
Each env's step within its current episode, and the critic's time feature ``t / T`` (the
thesis's code's baseline input) read from it.
"""

import numpy as np
from stable_baselines3.common.vec_env import VecEnv

from sb3_pg.common.arguments import InvalidArgumentError


def episode_time_limit(env: VecEnv) -> int:
    """
    :return: ``T`` of the critic's time feature: the envs' common step limit, from their spec
        (``gym.make``), else from a ``TimeLimit`` wrapper around an unregistered env
    :raises InvalidArgumentError: if an env has none, or the envs differ
    """
    limits = {getattr(spec, "max_episode_steps", None) for spec in env.get_attr("spec")}
    if None in limits:
        try:
            limits = set(env.get_attr("_max_episode_steps"))  # TimeLimit's own
        except AttributeError:
            pass
    if len(limits) != 1 or None in limits:
        raise InvalidArgumentError(
            "critic_time_feature=True needs environments with one step limit (spec.max_episode_steps, or a "
            f"gymnasium TimeLimit wrapper); got {sorted(limits, key=str)}"
        )
    return int(limits.pop())  # type: ignore[arg-type]


class EpisodeClock:
    """
    Each env's step within its episode (0 at the first observation of an episode), kept across
    rollouts, and ``t / T`` at those steps for a critic that reads the time.

    :param time_limit: ``T``; ``None`` for a critic without the time feature (``time`` is then ``None``)
    """

    def __init__(self, time_limit: int | None = None):
        self.time_limit = time_limit
        self.steps = np.zeros(0, dtype=np.int64)

    @classmethod
    def for_env(cls, env: VecEnv, time_feature: bool) -> "EpisodeClock":
        """:return: a clock with the env's step limit (read once, here) if the critic reads the time"""
        return cls(episode_time_limit(env) if time_feature else None)

    def start(self, episode_starts: np.ndarray) -> None:
        """At a rollout's start: step 0 where an episode starts (after a reset, or a done)."""
        if len(self.steps) != len(episode_starts):
            self.steps = np.zeros(len(episode_starts), dtype=np.int64)
        self.steps[np.asarray(episode_starts, dtype=bool)] = 0

    def tick(self, dones: np.ndarray) -> None:
        """After ``env.step``: the next step of each episode, 0 where one ended."""
        self.steps = np.where(dones, 0, self.steps + 1)

    def time(self, steps: np.ndarray | None = None) -> np.ndarray | None:
        """:return: ``t / T`` at ``steps`` (default: each env's current step); ``None`` without the time feature"""
        if self.time_limit is None:
            return None
        return (self.steps if steps is None else steps) / self.time_limit
