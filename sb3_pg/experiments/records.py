"""
The compact record of a finished benchmark run: what a summary, a table or a plot needs, and
nothing else.

A run trains in its working folder ``<out>/runs/<label>/<env>/seed<k>/`` (rl-zoo's logs, the
model, checkpoints). Once it is finished (and evaluated, where asked), its result, its
evaluation and the progress columns of :data:`KEPT_COLUMNS` go into
``<out>/data/<label>/<env>.runs.gz``, one file per configuration and env holding all its seeds,
and the working folder is removed (``--keep-runs`` keeps it).

The file, gzipped with no timestamp: one line of JSON (label, algo, env, and per seed its
result, its evaluation and its columns' names and lengths), then the columns' values as
little-endian float64, each column byte-shuffled (its values' first bytes, then their second
bytes, ...: neighbouring values share their leading bytes, which gzip then finds; half the size
of the same numbers as text). The values are those of the run's ``progress.csv`` exactly (as
:func:`sb3_pg.experiments.benchmark.read_progress` parses them), so a summary or a plot made from a
record is the one made from the working folder, bit for bit; the same runs give the same bytes.
"""

import contextlib
import fcntl
import gzip
import json
import os
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

#: The progress columns the summaries, plots and docs tables read (scripts/mujoco_tables.py
#: too): the x axes, the return, wall time and FPS, the update diagnostics, the line search's
#: outcome (ours, and sb3-contrib's name for it) and the KL (sb3-contrib's name too)
KEPT_COLUMNS = (
    "time/iterations", "time/total_timesteps", "time/time_elapsed", "time/fps", "rollout/ep_rew_mean",
    "train/entropy", "train/explained_variance", "train/kl_divergence", "train/kl_divergence_loss",
    "train/improvement_ratio", "train/std", "train/line_search_success", "train/is_line_search_success",
    "rollout/invalid_action_share", "rollout/invalid_actions",
)
SUFFIX = ".runs.gz"
#: One writer at a time per process (the benchmark's runs finish in threads of one driver), and per
#: configuration folder across processes
_LOCK = threading.Lock()


def record_path(out: Path, folder: str, env: str) -> Path:
    """:return: where the records of configuration folder ``folder`` on ``env`` live"""
    return out / "data" / folder / f"{env}{SUFFIX}"


def _shuffled(values: np.ndarray) -> bytes:
    return np.ascontiguousarray(values, dtype="<f8").view(np.uint8).reshape(-1, 8).T.tobytes()


def _unshuffled(data: bytes, length: int) -> np.ndarray:
    return np.frombuffer(data, dtype=np.uint8).reshape(8, length).T.copy().view("<f8").ravel().astype(float)


def read_records(path: Path) -> dict[str, Any]:
    """
    :return: the file's content, ``{"label", "algo", "env", "seeds": {"K": record}}``, each record
        ``{"result", "evaluation", "progress": {column: array}}``; empty if there is no file
    """
    if not path.exists():
        return {}
    data = gzip.decompress(path.read_bytes())
    header_end = data.index(b"\n")
    content = json.loads(data[:header_end])
    offset = header_end + 1
    for seed in sorted(content["seeds"], key=int):
        record = content["seeds"][seed]
        progress = {}
        for name, length in record.pop("columns"):
            progress[name] = _unshuffled(data[offset:offset + 8 * length], length)
            offset += 8 * length
        record["progress"] = progress
    return content


def _write(path: Path, content: dict[str, Any]) -> None:
    # Atomic: a kill mid-write leaves the old file
    header = {key: value for key, value in content.items() if key != "seeds"}
    header["seeds"] = {}
    body = []
    for seed in sorted(content["seeds"], key=int):
        record = content["seeds"][seed]
        columns = sorted(record["progress"])
        header["seeds"][seed] = {"result": record["result"], "evaluation": record["evaluation"],
                                 "columns": [[name, len(record["progress"][name])] for name in columns]}
        body += [_shuffled(record["progress"][name]) for name in columns]
    data = json.dumps(header, sort_keys=True, separators=(",", ":")).encode() + b"\n" + b"".join(body)
    partial = path.with_name(path.name + ".partial")
    partial.write_bytes(gzip.compress(data, compresslevel=9, mtime=0))
    os.replace(partial, path)


def compact_progress(progress: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """:return: the kept columns of a parsed progress.csv (``nan`` kept as ``nan``)"""
    return {key: np.asarray(values, dtype=float) for key, values in progress.items() if key in KEPT_COLUMNS}


def add_record(out: Path, folder: str, label: str, algo: str, env: str, seed: int, result: dict[str, Any],
               evaluation: dict[str, Any] | None, progress: dict[str, np.ndarray]) -> None:
    """Write (or replace) seed ``seed``'s record in its configuration's file."""
    path = record_path(out, folder, env)
    path.parent.mkdir(parents=True, exist_ok=True)
    with _LOCK, _locked(path.parent):
        content = read_records(path) or {"label": label, "algo": algo, "env": env, "seeds": {}}
        content["seeds"][str(seed)] = {"result": result, "evaluation": evaluation, "progress": compact_progress(progress)}
        _write(path, content)


@contextlib.contextmanager
def _locked(folder: Path) -> Iterator[None]:
    # Across processes too (two benchmark commands on one --out): an flock on the folder itself,
    # so that no lock file joins the records
    descriptor = os.open(folder, os.O_RDONLY)
    try:
        fcntl.flock(descriptor, fcntl.LOCK_EX)
        yield
    finally:
        os.close(descriptor)


def all_records(out: Path) -> list[dict[str, Any]]:
    """:return: the content of every record file under ``out/data``, in path order"""
    return [read_records(path) for path in sorted((out / "data").glob(f"*/*{SUFFIX}"))]


def find_record(out: Path, folder: str, env: str, seed: int) -> dict[str, Any] | None:
    """:return: seed ``seed``'s record, or ``None``"""
    return read_records(record_path(out, folder, env)).get("seeds", {}).get(str(seed))


def as_run(record: dict[str, Any]) -> dict[str, Any]:
    """
    :return: a record as the benchmark's summaries and plots take a run: its result, with its
        progress columns as arrays under ``progress`` and its evaluation under ``evaluation`` (if any)
    """
    run = dict(record["result"])
    run["progress"] = dict(record["progress"])
    if record.get("evaluation") is not None:
        run["evaluation"] = record["evaluation"]
    return run
