"""
What a training run tells its user: one line per evaluation (:class:`EvaluationLine`), the
closing block of a finished run (:func:`closing_lines`), the message of an interrupted one
(:func:`report_interrupted`), and a TensorBoard writer that drops what an interrupted attempt
logged after its checkpoint (:class:`PurgingTensorBoardOutputFormat`).
"""

import sys
from pathlib import Path

import numpy as np
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback, EvalCallback
from stable_baselines3.common.logger import TensorBoardOutputFormat

from sb3_pg.zoo.checkpoints import checkpoint_folder, read_state


class EvaluationLine(BaseCallback):
    """After each evaluation of an ``EvalCallback`` (its ``callback_after_eval``): one line, the result and the best so far."""

    def _on_step(self) -> bool:
        evaluation = self.parent
        assert isinstance(evaluation, EvalCallback)
        if evaluation.evaluations_results:
            print(f"eval at step {self.num_timesteps}: {last_evaluation(evaluation)} (best {evaluation.best_mean_reward:.1f})",
                  flush=True)
        return True


def last_evaluation(evaluation: EvalCallback) -> str:
    """:return: ``evaluation``'s last result: ``mean return M +/- S over N episodes``"""
    returns = np.asarray(evaluation.evaluations_results[-1], dtype=float)
    return f"mean return {returns.mean():.1f} +/- {returns.std():.1f} over {len(returns)} episodes"


def closing_lines(algo: str, env: str, run: Path, log_folder: Path, elapsed: float, eval_callbacks: list[EvalCallback],
                  model: BaseAlgorithm) -> list[str]:
    """
    :param algo: The rl-zoo name of the algorithm
    :param env: The env id
    :param run: The run's folder
    :param log_folder: The ``-f`` folder the run is under
    :param elapsed: Seconds of training
    :param eval_callbacks: The run's evaluation callbacks
    :param model: The trained model
    :return: what a finished run says last: what it trained, how well it does, where it is, what to run next
    """
    evaluated = [c for c in eval_callbacks if len(c.evaluations_results)]
    if evaluated:
        how_well = (f"last evaluation (step {evaluated[0].evaluations_timesteps[-1]}): "
                    f"{last_evaluation(evaluated[0])}, deterministic")
    else:
        rewards = [info["r"] for info in model.ep_info_buffer] if model.ep_info_buffer else []
        how_well = (f"mean training return {np.mean(rewards):.1f} over its last {len(rewards)} episodes (no evaluation)"
                    if rewards else "no episode finished")
    run_id = run.name.rsplit("_", 1)[-1]
    return ["", f"Trained {algo} on {env}: {model.num_timesteps} steps in {elapsed:.0f} s; {how_well}.",
            f"Saved to {run / (env + '.zip')} (config, monitors and logs beside it in {run}).", "Next:",
            f"  watch it:       sb3-pg enjoy --algo {algo} --env {env} -f {log_folder} --exp-id {run_id}",
            f"  plot it:        sb3-pg plot_train --algo {algo} --env {env} -f {log_folder}",
            f"  train it more:  sb3-pg train --algo {algo} --env {env} -f {log_folder} -i {run / (env + '.zip')}",
            "  every logged value of each iteration: add --verbose 2 (or --progress-csv for progress.csv)"]


def report_interrupted(run: Path, checkpoint_freq: int, num_timesteps: int, n_timesteps: int) -> None:
    """Say on stderr where an interrupted run stopped, that it is not finished, and what the same command will do."""
    folder = checkpoint_folder(run) if checkpoint_freq else None
    if folder is not None:
        then = f"the same command resumes from its checkpoint at step {read_state(folder).num_timesteps} ({folder})"
    elif checkpoint_freq:
        then = "it had no checkpoint yet: the same command starts it again"
    else:
        then = "without --checkpoint-freq the same command starts it again"
    print(f"interrupted at step {num_timesteps} of {n_timesteps}: the model trained so far is saved in "
          f"{run}, but the run is not finished; {then}", file=sys.stderr, flush=True)


class PurgingTensorBoardOutputFormat(TensorBoardOutputFormat):
    """
    SB3's TensorBoard output; with ``purge_step``, TensorBoard drops the events at and after that
    step that earlier writers left in the folder (what an interrupted attempt logged after its checkpoint).

    :param folder: The run's TensorBoard folder
    :param purge_step: The first step this writer logs again, or ``None``
    """

    def __init__(self, folder: str, purge_step: int | None = None):
        super().__init__(folder)
        if purge_step is not None:
            from torch.utils.tensorboard import SummaryWriter

            self.writer.close()
            self.writer = SummaryWriter(log_dir=folder, purge_step=purge_step)
