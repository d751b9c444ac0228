"""
Crash-safe runs: a checkpoint of a training run every ``--checkpoint-freq`` steps, and the resume
of a run killed after one.

A checkpoint is taken between two iterations (after an update, before the next rollout), in the
run folder rl-zoo made (``<log folder>/<algo>/<env>_<id>/``):

- ``checkpoint-<steps>/model.zip``: the model (policy, optimizers, ``num_timesteps``, the number
  of updates, the episode statistics behind ``rollout/ep_rew_mean``, so the schedules continue);
- ``checkpoint-<steps>/<env>/vecnormalize.pkl``: the ``VecNormalize`` statistics, where used
  (where rl-zoo looks for them beside a model it continues from);
- ``checkpoint-<steps>/state.json``: what the logs need: the rows of ``progress.csv`` and the
  lines of each monitor CSV written so far, and the update's ``train/`` values that SB3 writes
  with the next row; what defines the run (a resume under another command is refused); the
  evaluation callbacks' state; the run's TensorBoard folder;
- ``checkpoint-<steps>/random_state.pkl``: the random states of torch, numpy, Python and the
  model's spaces (:mod:`sb3_pg.zoo.run_state`).

A checkpoint is written whole in a folder of its own, its files synced to disk, then made the
run's checkpoint by an atomic ``os.replace`` of ``checkpoint.json``: a kill (or a power loss) at
any moment leaves the previous one in place. A run is finished when ``finished.json`` says so,
written after the final model (itself written beside and moved in place) and before the
checkpoint is removed: a kill during the final save leaves an unfinished run that resumes.
Resuming cuts ``progress.csv`` and the monitor CSVs back to the checkpoint, loads the model and
trains the steps left, appending to both (:class:`AppendingCSVOutputFormat`, Monitor's
``override_existing=False``).
"""

import csv
import json
import numbers
import os
import shutil
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback, EvalCallback
from stable_baselines3.common.logger import CSVOutputFormat, Logger

from sb3_pg.zoo.run_state import eval_callback_state, save_random_state

#: The pointer to a run's checkpoint, replaced atomically
POINTER = "checkpoint.json"
#: What says that a run trained its whole budget and its final model is saved
FINISHED = "finished.json"


@dataclass
class CheckpointState:
    """What a checkpoint records beside the model (``state.json``)."""

    num_timesteps: int
    n_updates: int
    #: Iterations logged (``time/iterations``) before the checkpoint
    iterations: int = 0
    #: Data rows of progress.csv, and its columns, at the checkpoint (0 and none without one)
    progress_rows: int = 0
    progress_keys: list[str] = field(default_factory=list)
    #: Lines of each monitor CSV (by file name) at the checkpoint
    monitor_lines: dict[str, int] = field(default_factory=dict)
    #: The logger's values not yet written (the last update's ``train/``), and what they exclude
    pending_values: dict[str, Any] = field(default_factory=dict)
    pending_excluded: dict[str, list[str]] = field(default_factory=dict)
    #: What defines the run (:func:`sb3_pg.zoo.run_state.run_identity`); empty in checkpoints of earlier versions
    identity: dict[str, str] = field(default_factory=dict)
    #: The state of each evaluation callback, in the order of the run's callbacks
    eval_callbacks: list[dict[str, Any]] = field(default_factory=list)
    #: The run's TensorBoard folder, where it logs to TensorBoard
    tensorboard_folder: str | None = None


def checkpoint_folder(run: Path) -> Path | None:
    """:return: the folder of ``run``'s checkpoint, or ``None`` where it has none"""
    pointer = run / POINTER
    if not pointer.is_file():
        return None
    return run / json.loads(pointer.read_text())["folder"]


def is_finished(run: Path) -> bool:
    """:return: whether ``run`` trained its whole budget and saved its final model"""
    return (run / FINISHED).is_file()


def mark_finished(run: Path, num_timesteps: int, n_timesteps: int) -> None:
    """Say that ``run`` is finished (after its final model is saved, before its checkpoint is removed)."""
    _replace_atomically(run / FINISHED, json.dumps({"num_timesteps": num_timesteps, "n_timesteps": n_timesteps}))


def resumable_run(log_path: Path, env_name: str) -> Path | None:
    """
    :param log_path: rl-zoo's ``<log folder>/<algo>/``
    :param env_name: the env's name in the run folders (``<env>_<id>``)
    :return: the latest run folder of ``env_name`` that has a checkpoint and is not finished
        (a run that was killed or interrupted, in training or in its final save), or ``None``
    """
    if not log_path.is_dir():
        return None
    runs = [p for p in log_path.glob(f"{env_name}_*") if p.name[len(env_name) + 1 :].isdigit()]
    if not runs:
        return None
    latest = max(runs, key=lambda p: int(p.name[len(env_name) + 1 :]))
    return latest if checkpoint_folder(latest) is not None and not is_finished(latest) else None


def _checkpoint_folders(run: Path) -> list[Path]:
    """:return: every checkpoint folder of ``run``, whole or half made"""
    return [*run.glob("checkpoint-*"), *run.glob(".checkpoint-*.tmp")]


def _monitor_files(run: Path) -> list[Path]:
    return sorted(run.glob("*monitor.csv"))


def _data_rows(path: Path) -> tuple[list[str], list[list[str]]]:
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    return (rows[0], rows[1:]) if rows else ([], [])


def _replace_atomically(path: Path, text: str) -> None:
    save_atomically(path, lambda temporary: temporary.write_text(text))


def sync_folder(folder: Path) -> None:
    """fsync a folder, so that the names made or replaced in it survive a power loss"""
    descriptor = os.open(folder, os.O_RDONLY)
    try:
        os.fsync(descriptor)
    finally:
        os.close(descriptor)


def sync_tree(folder: Path) -> None:
    """fsync every file under ``folder`` and every folder of it"""
    for path in sorted(folder.rglob("*")):
        if path.is_file():
            with open(path, "rb") as f:
                os.fsync(f.fileno())
        elif path.is_dir():
            sync_folder(path)
    sync_folder(folder)


def save_atomically(path: Path, write: Callable[[Path], object]) -> None:
    """``write(temporary)`` beside ``path``, synced, then moved onto ``path``: a kill mid-write leaves no half file at ``path``"""
    temporary = path.with_name(f".{path.name}.tmp")
    write(temporary)
    with open(temporary, "rb") as f:
        os.fsync(f.fileno())
    os.replace(temporary, path)
    sync_folder(path.parent)


def _loggable(value: Any) -> bool:
    # numpy scalars too (SB3's algorithms record np.float32 and np.mean results)
    return isinstance(value, numbers.Real) or (isinstance(value, np.ndarray) and value.size == 1)


def _plain_number(value: Any) -> int | float:
    value = value.item() if isinstance(value, (np.ndarray, np.generic)) else value
    return value if isinstance(value, (int, float)) else float(value)


def save_checkpoint(model: BaseAlgorithm, run: Path, env_name: str, progress_csv: Path | None,
                    identity: dict[str, str] | None = None, eval_callbacks: list[EvalCallback] | None = None,
                    tensorboard_folder: str | None = None) -> Path:
    """
    Write a checkpoint of ``model`` in ``run`` and make it the run's; the older one is removed.

    :param identity: what defines the run (:func:`sb3_pg.zoo.run_state.run_identity`)
    :param eval_callbacks: the run's evaluation callbacks, whose state goes into the checkpoint
    :param tensorboard_folder: the run's TensorBoard folder, where a resume goes on writing
    :return: the checkpoint's folder
    """
    name = f"checkpoint-{model.num_timesteps}"
    building = run / f".{name}.tmp"
    shutil.rmtree(building, ignore_errors=True)
    building.mkdir()
    model.save(building / "model.zip")
    save_random_state(model, building)
    vec_normalize = model.get_vec_normalize_env()
    if vec_normalize is not None:
        (building / env_name).mkdir()
        vec_normalize.save(str(building / env_name / "vecnormalize.pkl"))
    keys, rows = _data_rows(progress_csv) if progress_csv is not None and progress_csv.exists() else ([], [])
    logger = model.logger
    n_updates = int(getattr(model, "_n_updates", 0))
    # Iterations: the rows that logged one (one update each, where there is no progress.csv)
    column = keys.index("time/iterations") if "time/iterations" in keys else None
    iterations = sum(1 for row in rows if row[column]) if column is not None else n_updates
    state = CheckpointState(
        num_timesteps=model.num_timesteps,
        n_updates=n_updates,
        iterations=iterations,
        progress_rows=len(rows),
        progress_keys=keys,
        monitor_lines={path.name: len(path.read_text().splitlines()) for path in _monitor_files(run)},
        pending_values={k: _plain_number(v) for k, v in logger.name_to_value.items() if _loggable(v)},
        pending_excluded={k: list(v) for k, v in logger.name_to_excluded.items() if isinstance(v, tuple) and _loggable(
            logger.name_to_value.get(k))},
        identity=dict(identity or {}),
        eval_callbacks=[eval_callback_state(callback) for callback in eval_callbacks or []],
        tensorboard_folder=tensorboard_folder,
    )
    _replace_atomically(building / "state.json", json.dumps(asdict(state), indent=1))
    sync_tree(building)
    final = run / name
    shutil.rmtree(final, ignore_errors=True)
    os.replace(building, final)
    sync_folder(run)
    # saved_at: what a killed attempt ran until, for its wall time (file times change with a checkout)
    pointer = {"folder": name, "num_timesteps": model.num_timesteps, "saved_at": time.time()}
    _replace_atomically(run / POINTER, json.dumps(pointer))
    # The previous checkpoint, and any a kill left half made
    for stale in _checkpoint_folders(run):
        if stale != final:
            shutil.rmtree(stale, ignore_errors=True)
    return final


def remove_checkpoint(run: Path) -> None:
    """Remove a finished run's checkpoint: the pointer first, so that no half-removed one is ever named."""
    (run / POINTER).unlink(missing_ok=True)
    for stale in _checkpoint_folders(run):
        shutil.rmtree(stale, ignore_errors=True)


def read_state(folder: Path) -> CheckpointState:
    return CheckpointState(**json.loads((folder / "state.json").read_text()))


def restore_logs(run: Path, state: CheckpointState, progress_csv: Path | None) -> None:
    """Cut progress.csv and the monitor CSVs back to what they held at the checkpoint."""
    if progress_csv is not None and progress_csv.exists():
        _, rows = _data_rows(progress_csv)
        width = len(state.progress_keys)
        with open(progress_csv, "w", newline="") as f:
            writer = csv.writer(f)
            if width:
                writer.writerow(state.progress_keys)
                # Columns added after the checkpoint (padded onto the old rows) go with them
                writer.writerows(row[:width] for row in rows[: state.progress_rows])
    for path in _monitor_files(run):
        lines = path.read_text().splitlines(keepends=True)
        path.write_text("".join(lines[: state.monitor_lines.get(path.name, 0)]))


def monitor_start_time(run: Path) -> float | None:
    """:return: the earliest ``t_start`` in the headers of ``run``'s monitor CSVs, or ``None`` where it has none"""
    starts = []
    for path in _monitor_files(run):
        with open(path) as f:
            header = f.readline()
        if header.startswith("#"):
            starts.append(float(json.loads(header[1:])["t_start"]))
    return min(starts) if starts else None


def restore_pending_logs(logger: Logger, state: CheckpointState) -> None:
    """Give the logger back the values it held at the checkpoint (written with the next row)."""
    for key, value in state.pending_values.items():
        logger.record(key, value, exclude=tuple(state.pending_excluded[key]) if key in state.pending_excluded else None)


class AppendingCSVOutputFormat(CSVOutputFormat):
    """
    SB3's CSV output continuing an existing file: its columns are the file's, new rows go after
    its rows (SB3's own truncates the file it opens; its constructor has no mode to ask otherwise).

    :param filename: The CSV file, created if missing
    """

    def __init__(self, filename: str):
        path = Path(filename)
        if not path.exists():
            super().__init__(filename)
            return
        keys, _ = _data_rows(path)
        # SB3's writer set up by its own constructor, on a file it may truncate; then given the
        # existing file (read and write: SB3 rewrites the header in place when a new column appears)
        super().__init__(os.devnull)
        self.file.close()
        self.file = open(path, "r+")
        self.file.seek(0, os.SEEK_END)
        self.keys = list(keys)


class ResumedLogger(Logger):
    """
    SB3's logger for a resumed run: ``time/iterations`` goes on from the iterations done before
    (SB3's ``learn`` counts its own from 1).

    :param iterations_done: Iterations logged before the resume
    """

    def __init__(self, folder: str | None, output_formats: list, iterations_done: int):
        super().__init__(folder, output_formats)
        self.iterations_done = iterations_done

    def record(self, key: str, value: Any, exclude: str | tuple[str, ...] | None = None) -> None:
        if key == "time/iterations":
            value = value + self.iterations_done
        super().record(key, value, exclude)


class IterationCheckpoint(BaseCallback):
    """
    Take a checkpoint between iterations so that no more than ``save_freq`` steps pass between
    two of them (every iteration where one batch is already longer).

    :param save_freq: Steps between checkpoints, at most
    :param run: The run folder
    :param env_name: The env's name in rl-zoo's folders
    :param progress_csv: The run's progress.csv, if it writes one
    :param resumed: The checkpoint the run resumed from: its pending ``train/`` values go back
        to the logger when training starts
    :param identity: What defines the run, kept in each checkpoint
    :param eval_callbacks: The run's evaluation callbacks, whose state each checkpoint keeps
    :param tensorboard_folder: The run's TensorBoard folder, kept in each checkpoint
    """

    def __init__(self, save_freq: int, run: Path, env_name: str, progress_csv: Path | None,
                 resumed: CheckpointState | None = None, verbose: int = 0, identity: dict[str, str] | None = None,
                 eval_callbacks: list[EvalCallback] | None = None, tensorboard_folder: str | None = None):
        super().__init__(verbose)
        self.save_freq = save_freq
        self.run = run
        self.env_name = env_name
        self.progress_csv = progress_csv
        self.resumed = resumed
        self.identity = identity
        self.eval_callbacks = eval_callbacks or []
        self.tensorboard_folder = tensorboard_folder
        self.last_saved = self.last_boundary = 0

    def _on_training_start(self) -> None:
        self.last_saved = self.last_boundary = self.num_timesteps
        if self.resumed is not None:
            restore_pending_logs(self.logger, self.resumed)

    def _on_rollout_start(self) -> None:
        # Here the last update is done and its train/ values are recorded, not yet written
        steps = self.num_timesteps
        batch, self.last_boundary = steps - self.last_boundary, steps
        if batch > 0 and steps + batch - self.last_saved > self.save_freq:
            save_checkpoint(self.model, self.run, self.env_name, self.progress_csv, self.identity, self.eval_callbacks,
                            self.tensorboard_folder)
            self.last_saved = steps
            if self.verbose:
                print(f"checkpoint at {steps} steps")

    def _on_step(self) -> bool:
        return True
