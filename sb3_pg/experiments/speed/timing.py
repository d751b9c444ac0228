"""What both ``sb3-pg speed`` timers share: timing a call, a model set up to collect, its phases timed inside ``train()``."""

import copy
import time
from collections.abc import Callable
from typing import Any

import numpy as np
from gymnasium import spaces
from sb3_contrib import TRPO as ContribTRPO
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import VecEnv


def timed(function: Callable[[], Any]) -> float:
    """:return: the seconds ``function()`` took"""
    start = time.perf_counter()
    function()
    return time.perf_counter() - start


def action_dimension(space: spaces.Space) -> int:
    """:return: a Box's number of action dimensions, 1 for other spaces (sb3-contrib's KL is their mean, ours their sum)"""
    return int(np.prod(space.shape)) if isinstance(space, spaces.Box) else 1


def vec_env(model: BaseAlgorithm) -> VecEnv:
    """:return: the model's VecEnv"""
    env = model.get_env()
    assert env is not None, "built with an env"
    return env


def start_learning(model: BaseAlgorithm) -> BaseCallback:
    """Set ``model`` up as ``learn()`` does before its first rollout; :return: the callback its rollouts take"""
    _, callback = model._setup_learn(10**12, None)
    callback.on_training_start(locals(), globals())
    return callback


class PhaseTimes:
    """
    Wraps a model's methods to time them inside its own ``train()``.

    :param model: The model whose methods are wrapped
    :param phases: phase name -> method name; ``seconds[phase]`` holds the last call's time
    """

    def __init__(self, model: BaseAlgorithm, phases: dict[str, str]):
        self.seconds = dict.fromkeys(phases, 0.0)
        for phase, name in phases.items():
            setattr(model, name, self._wrap(phase, getattr(model, name)))

    def _wrap(self, phase: str, method: Callable[..., Any]) -> Callable[..., Any]:
        def timed_method(*args: Any, **kwargs: Any) -> Any:
            start = time.perf_counter()
            result = method(*args, **kwargs)
            self.seconds[phase] = time.perf_counter() - start
            return result

        return timed_method


def contrib_policy_step(theirs: ContribTRPO) -> float:
    """:return: the seconds of sb3-contrib's policy step: its ``train()`` with no critic epochs, on a copy of the weights"""
    state = copy.deepcopy(theirs.policy.state_dict())
    n_critic_updates, theirs.n_critic_updates = theirs.n_critic_updates, 0
    seconds = timed(theirs.train)
    theirs.n_critic_updates = n_critic_updates
    theirs.policy.load_state_dict(state)
    return seconds
