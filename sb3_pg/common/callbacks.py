"""Callbacks: iteration-based budgets, as the thesis counts them; the share of invalid actions an agent sent."""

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


class InvalidActionShare(BaseCallback):
    """
    Count the actions sent to the training envs and those the envs flagged invalid
    (``info["invalid_action"]``, as :class:`~sb3_pg.zoo.masked_envs.InvalidActionCounter` sets it),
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
        self.n_invalid += sum(bool(info.get("invalid_action", False)) for info in infos)
        return True

    def _on_rollout_end(self) -> None:
        self.logger.record("rollout/invalid_actions", self.n_invalid)
        self.logger.record("rollout/invalid_action_share", self.n_invalid / max(1, self.n_actions))
