"""
Return scaling (``return_scaling=True``): the critic learns the returns divided by a running
standard deviation of the returns, as Tianshou's actor-critic algorithms do (its ``reward_normalization``).

Tianshou multiplies the critic's outputs by ``s = sqrt(var + eps)`` before GAE, computes the returns
``R`` from the raw rewards and fits the critic to ``R / s``; then it updates the running variance
with ``R``. With one ``s`` for the whole batch, dividing every reward of the batch by ``s`` and
running GAE on the critic's own (scaled) outputs gives the same numbers: the advantages ``A / s``,
the targets ``A / s + V / s = R / s``, and the timeout bootstraps ``gamma * V(s_T) / s``. So here
the env's rewards are divided by ``s`` as they arrive (:class:`RewardScale`, a ``VecEnvWrapper``
the algorithm puts on its env), which holds for each of the three collectors, and after the batch
the variance is updated with the buffer's returns times ``s`` (:class:`ReturnScaler`).

It differs from VecNormalize's reward scaling in what the variance is of (this batch's value
targets, against VecNormalize's running discounted sum of rewards, updated at every step), in
when it changes (between batches only), and in that it never clips the rewards.
"""

import warnings
from collections.abc import Callable
from typing import Any

import numpy as np
from stable_baselines3.common.buffers import RolloutBuffer
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm
from stable_baselines3.common.running_mean_std import RunningMeanStd
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper, unwrap_vec_normalize, unwrap_vec_wrapper
from stable_baselines3.common.vec_env.base_vec_env import VecEnvObs, VecEnvStepReturn

#: Added to the variance before its square root (Tianshou's ``eps``)
EPSILON = 1e-8


class RewardScale(VecEnvWrapper):
    """
    Divides each step's rewards by ``scale`` (set by the algorithm between rollouts); the
    episode statistics of SB3's ``Monitor`` (``info["episode"]``) stay the env's own.

    :param venv: The vectorized env
    """

    def __init__(self, venv: VecEnv):
        super().__init__(venv)
        self.scale = 1.0

    def reset(self) -> VecEnvObs:
        return self.venv.reset()

    def step_wait(self) -> VecEnvStepReturn:
        observations, rewards, dones, infos = self.venv.step_wait()
        return observations, rewards / self.scale, dones, infos


class ReturnScaler:
    """The running variance of the value targets, and the scale ``s = sqrt(var + eps)`` it gives."""

    def __init__(self) -> None:
        self.return_rms = RunningMeanStd(shape=())

    @property
    def scale(self) -> float:
        return float(np.sqrt(self.return_rms.var + EPSILON))

    def update(self, scaled_returns: np.ndarray, scale: float) -> None:
        """
        :param scaled_returns: A batch's value targets, computed from rewards divided by ``scale``
        :param scale: The scale the batch was collected with
        """
        returns = np.asarray(scaled_returns, dtype=np.float64).reshape(-1) * scale
        if returns.size and np.all(np.isfinite(returns)):
            self.return_rms.update(returns)

    def collect(self, env: VecEnv, collect_rollout: Callable[[], bool], batch_returns: Callable[[], np.ndarray]) -> bool:
        """
        One rollout at this batch's scale, the variance updated after it.

        :param env: The env the rollout steps (the algorithm's own, under a :class:`RewardScale`)
        :param collect_rollout: The rollout; :return: whether it completed (as SB3's ``collect_rollouts``)
        :param batch_returns: The completed batch's value targets (read after the rollout: an episode
            batch builds its own buffer)
        """
        wrapper = unwrap_vec_wrapper(env, RewardScale)
        if wrapper is None:
            raise ValueError("return_scaling=True needs the model's own env (model.get_env()), which divides the rewards")
        scale = wrapper.scale = self.scale
        collected = collect_rollout()
        if collected:
            self.update(batch_returns(), scale)
        return collected


def with_reward_scale(env: VecEnv) -> VecEnv:
    """:return: ``env`` under a :class:`RewardScale` (itself where it has one); a warning where VecNormalize scales rewards too"""
    if unwrap_vec_wrapper(env, RewardScale) is not None:
        return env
    normalize = unwrap_vec_normalize(env)
    if normalize is not None and normalize.norm_reward:
        # stacklevel: the algorithm's constructor or set_env, as called by the user's code
        warnings.warn("return_scaling=True on a VecNormalize env with norm_reward=True: the rewards are scaled twice "
                      "(VecNormalize's scaling, then the return scale). Pass norm_reward=False to scale them once",
                      UserWarning, stacklevel=4)
    return RewardScale(env)


def reward_scale(env: VecEnv) -> float:
    """:return: the scale the rewards of ``env``'s current batch are divided by"""
    wrapper = unwrap_vec_wrapper(env, RewardScale)
    if wrapper is None:
        raise ValueError("the env has no RewardScale wrapper (return_scaling=True puts one on the model's own env)")
    return float(wrapper.scale)


class ReturnScalingMixin(OnPolicyAlgorithm):
    """
    ``return_scaling`` as the algorithms apply it: the model's env under a :class:`RewardScale`
    (:meth:`_setup_return_scaling`, and again at ``set_env``), each rollout at the batch's scale
    with the variance updated after it, and the scale logged as ``train/return_scale``.
    """

    return_scaling: bool
    return_scaler: ReturnScaler

    def _setup_return_scaling(self) -> None:
        if self.return_scaling:
            # A loaded model keeps its saved statistics (set before _setup_model runs)
            self.return_scaler = getattr(self, "return_scaler", None) or ReturnScaler()
            if self.env is not None:
                self.env = with_reward_scale(self.env)

    def set_env(self, env: Any, force_reset: bool = True) -> None:
        super().set_env(env, force_reset)
        if self.return_scaling:
            self.env = with_reward_scale(self.env)  # type: ignore[arg-type]  # set just above

    def collect_rollouts(self, env: VecEnv, callback: BaseCallback, rollout_buffer: RolloutBuffer, n_rollout_steps: int) -> bool:
        """The collector's rollout; with ``return_scaling``, at this batch's return scale, updated after it."""
        collect = super().collect_rollouts
        if not self.return_scaling:
            return collect(env, callback, rollout_buffer, n_rollout_steps)
        # The returns of self.rollout_buffer: the buffer an episode batch collects replaces it
        return self.return_scaler.collect(env, lambda: collect(env, callback, rollout_buffer, n_rollout_steps),
                                          lambda: self.rollout_buffer.returns)

    def _record_return_scale(self) -> None:
        if self.return_scaling:  # the scale of this batch's rewards and targets
            self.logger.record("train/return_scale", reward_scale(self.env))  # type: ignore[arg-type]  # the model's env
