"""Callbacks: iteration-based budgets, as the thesis counts them."""

from stable_baselines3.common.callbacks import BaseCallback


class StopTrainingOnIterations(BaseCallback):
    """
    Stop training once ``max_iterations`` rollouts (and their updates) are done: a budget in
    iterations, which with ``batch_episodes`` has no fixed number of timesteps.

    :param max_iterations: Number of iterations to run
    :param verbose: Verbosity level
    """

    def __init__(self, max_iterations: int, verbose: int = 0):
        super().__init__(verbose)
        self.max_iterations = max_iterations
        self.n_rollouts = 0

    def _on_rollout_end(self) -> None:
        self.n_rollouts += 1

    def _on_step(self) -> bool:
        # Called first in the rollout after the last update: ends learn() there
        return self.n_rollouts < self.max_iterations
