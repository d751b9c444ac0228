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

import numpy as np
from stable_baselines3.common.running_mean_std import RunningMeanStd
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper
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

