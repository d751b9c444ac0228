"""
A run's progress: its working folder's finished rl-zoo run, its progress.csv read as columns, and
each logged key as one value per iteration. Leaf module.
"""

import csv
from pathlib import Path
from typing import Any

import numpy as np

from sb3_pg.zoo.checkpoints import FINISHED

DIAGNOSTICS = ["train/entropy", "train/explained_variance", "train/kl_divergence", "train/improvement_ratio"]
#: Where a library logs the mean KL of an update, where not as ours (``train/kl_divergence``, summed over
#: action dimensions): sb3-contrib's TRPO logs the mean over action dimensions of the per-dimension KL
KL_KEYS = {"trpo": "train/kl_divergence_loss"}


def kl_key(algo: str) -> str:
    """:return: the progress column of the mean KL of each update, as ``algo``'s library logs it"""
    return KL_KEYS.get(algo, "train/kl_divergence")


def finished_run(folder: Path) -> Path | None:
    """
    :return: the rl-zoo run folder under a run's working folder that finished its budget (the
        latest, should there be several), or ``None``
    """
    finished = [path.parent for path in folder.glob(f"zoo/*/*/{FINISHED}")]
    return max(finished, key=lambda run: int(run.name.rsplit("_", 1)[-1]) if run.name.rsplit("_", 1)[-1].isdigit() else 0,
               default=None)


def _only(paths: Any) -> Path:
    found = list(paths)
    if len(found) != 1:
        raise RuntimeError(f"expected one file, found {len(found)}: {found}")
    return found[0]


def progress_path(folder: Path) -> Path:
    """:return: a run's working folder's progress.csv: its finished run's (a peer's, or an earlier version's: the only one)"""
    run = finished_run(folder)
    return run / "progress.csv" if run is not None else _only(folder.glob("zoo/*/*/progress.csv"))


def read_progress(path: Path) -> dict[str, np.ndarray]:
    """:return: each column of an SB3 progress.csv as floats (``nan`` where a row has no value)"""
    with open(path) as f:
        rows = list(csv.DictReader(f))
    return {key: np.array([float(row[key]) if row.get(key) not in (None, "") else np.nan for row in rows])
            for key in (rows[0] if rows else {})}


def series(progress: dict[str, np.ndarray], key: str) -> np.ndarray:
    """
    :return: ``key`` per iteration k = 1..K: for ``rollout/`` and ``time/`` keys their value at
        iteration k; for ``train/`` keys the update that followed rollout k (SB3 writes it one row
        later, with the next rollout's stats; the last one in a final row); ``nan`` where missing
    """
    n_iterations = int(np.sum(~np.isnan(progress["time/iterations"])))
    column = progress.get(key)
    if column is None:
        return np.full(n_iterations, np.nan)
    values = np.asarray(column[1 : n_iterations + 1] if key.startswith("train/") else column[:n_iterations], dtype=float)
    return np.pad(values, (0, n_iterations - len(values)), constant_values=np.nan)
