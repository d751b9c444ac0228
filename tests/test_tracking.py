"""sb3-pg train --track: a Weights & Biases run (offline, no network) holding our train/ diagnostics."""

import os
import struct
import subprocess
import sys
from pathlib import Path

import pytest

from tests.test_conventions import documented_train_names

pytest.importorskip("wandb")
pytestmark = pytest.mark.e2e  # a subprocess training run


def wandb_records(path: Path):
    """
    The records of an offline run's ``.wandb`` file, read here rather than by W&B's own code:
    a 7-byte header (":W&B", magic, version), then 32 KiB blocks of chunks, each a 7-byte header
    (CRC-32, little-endian length, type: 1 full, 2 first, 3 middle, 4 last) and its bytes; a
    block's tail shorter than a header is padding. Each record is a protobuf ``Record``.
    """
    from wandb.proto import wandb_internal_pb2

    raw = path.read_bytes()
    assert raw[:4] == b":W&B"
    block, position, pending = 32 * 1024, 7, b""
    while position + 7 <= len(raw):
        left_in_block = block - position % block
        if left_in_block < 7:
            position += left_in_block
            continue
        _, length, kind = struct.unpack("<IHB", raw[position:position + 7])
        data, position = raw[position + 7:position + 7 + length], position + 7 + length
        if kind == 0:
            continue
        pending += data
        if kind in (1, 4):
            record = wandb_internal_pb2.Record()
            record.ParseFromString(pending)
            pending = b""
            yield record


def history(path: Path) -> list[dict[str, float]]:
    import json

    rows = []
    for record in wandb_records(path):
        if record.WhichOneof("record_type") == "history":
            rows.append({item.key or "/".join(item.nested_key): json.loads(item.value_json) for item in record.history.item})
    return rows


def tensorboard_scalars(folder: Path) -> dict[str, list[tuple[int, float]]]:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    (events,) = folder.rglob("events.out.tfevents.*")
    accumulator = EventAccumulator(str(events.parent))
    accumulator.Reload()
    return {tag: [(event.step, event.value) for event in accumulator.Scalars(tag)] for tag in accumulator.Tags()["scalars"]}


def test_track_writes_every_train_diagnostic_into_an_offline_wandb_run(tmp_path):
    env = {**os.environ, "WANDB_MODE": "offline", "WANDB_DIR": str(tmp_path), "WANDB_SILENT": "true"}
    trained = subprocess.run(
        [sys.executable, "-m", "sb3_pg", "train", "--algo", "sb3pg_trpo", "--env", "CartPole-v1", "-n", "3072", "--track",
         "--wandb-project-name", "sb3pg-test", "-f", str(tmp_path / "logs"), "--seed", "1", "--num-threads", "1"],
        cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    assert trained.returncode == 0, trained.stdout[-2000:] + trained.stderr[-2000:]
    (run_file,) = tmp_path.glob("wandb/offline-run-*/run-*.wandb")
    rows = history(run_file)
    assert len(rows) == 3  # rl-zoo's entry: 2 envs x 512 steps, 3 iterations
    logged = {key for row in rows for key in row if key.startswith("train/")}
    # Ours, as docs/vpg.md lists them for TRPO; the line search's and the natural gradient's among them
    trpo_names = {name for name, algorithms in documented_train_names().items() if "TRPO" in algorithms}
    assert {name.removeprefix("train/") for name in logged} <= trpo_names
    assert {"train/kl_divergence", "train/line_search_success", "train/cg_iterations", "train/explained_variance"} <= logged
    # The same values as the run's own tensorboard file (W&B syncs it; rl_zoo3 writes it under runs/)
    scalars = tensorboard_scalars(tmp_path / "runs")
    assert logged == {tag for tag in scalars if tag.startswith("train/")}
    for key in logged:
        # W&B keeps one value per step: the last update's, written at learn()'s end, shares its step with
        # the one before, and W&B shows the later
        last_at_step = dict(scalars[key])
        from_wandb = {row["global_step"]: row[key] for row in rows if key in row}
        assert from_wandb.keys() == last_at_step.keys(), key
        assert [from_wandb[s] for s in sorted(from_wandb)] == pytest.approx([last_at_step[s] for s in sorted(from_wandb)],
                                                                            rel=1e-6), key  # tensorboard: float32
