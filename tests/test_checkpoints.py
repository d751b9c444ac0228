"""Crash-safe runs: a benchmark run killed with SIGKILL resumes from its checkpoint, its logs continue
and its schedules too; a save that dies half way leaves the previous checkpoint."""

import csv
import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from sb3_pg import VanillaPG
from sb3_pg.zoo.checkpoints import POINTER, checkpoint_folder, read_state, save_checkpoint
from tests.helpers import wait_until

BUDGET, FREQ = 40_960, 4_000
# A linear learning rate, so that the schedule's continuation shows in train/learning_rate
SPEC = "sb3pg_vpg:CartPole-v1+learning_rate='lin_0.01'+n_envs=2+n_steps=512"
BATCH = 1024


def _benchmark(out: Path, **popen) -> subprocess.Popen:
    command = [sys.executable, "-m", "sb3_pg", "benchmark", "--runs", SPEC, "--seeds", "0", "-n", str(BUDGET),
               "--checkpoint-freq", str(FREQ), "--out", str(out), "--keep-runs"]  # its logs are read
    return subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, **popen)


def _checkpoint_steps(out: Path) -> int:
    pointers = list(out.glob("runs/*/CartPole-v1/seed0/zoo/sb3pg_vpg/CartPole-v1_*/checkpoint.json"))
    return json.loads(pointers[0].read_text())["num_timesteps"] if pointers else 0


def _run_folder(out: Path) -> Path:
    (run,) = out.glob("runs/*/CartPole-v1/seed0/zoo/sb3pg_vpg/CartPole-v1_*")
    return run


def _progress(run: Path) -> list[dict]:
    with open(run / "progress.csv", newline="") as f:
        return list(csv.DictReader(f))


def _iterations(rows: list[dict]) -> list[tuple[int, int]]:
    return [(int(r["time/iterations"]), int(float(r["time/total_timesteps"]))) for r in rows if r["time/iterations"]]


@pytest.mark.e2e
def test_a_run_killed_mid_way_resumes_from_its_checkpoint(tmp_path):
    out = tmp_path / "bench"
    # Killed with SIGKILL, with its training process, once a checkpoint past 8k steps exists: the
    # process group is the one this test started (start_new_session), no other
    first = _benchmark(out, start_new_session=True)
    try:
        wait_until(lambda: _checkpoint_steps(out) >= 8_000, 240, first, "checkpoint past 8k steps")
    finally:
        if first.poll() is None:
            os.killpg(first.pid, signal.SIGKILL)
        first.wait()
    run = _run_folder(out)
    checkpoint = read_state(checkpoint_folder(run))
    before = _iterations(_progress(run))
    assert not (run / "CartPole-v1.zip").exists() and not (out / "runs" / run.relative_to(out / "runs").parts[0]
                                                             / "CartPole-v1" / "seed0" / "result.json").exists()
    # At most FREQ steps of work lost: the checkpoint is no further back than that from the last row written
    assert 0 <= before[-1][1] - checkpoint.num_timesteps <= FREQ

    # The same command again: it resumes (the same run folder) and finishes the budget
    second = _benchmark(out)
    assert second.wait(timeout=600) == 0, second.stderr.read() if second.stderr else ""
    assert _run_folder(out) == run
    rows = _progress(run)
    logged = _iterations(rows)
    n_iterations = -(-BUDGET // BATCH)
    # Iteration rows 1..K, each once, timesteps strictly increasing, to the budget of an uninterrupted run
    assert [i for i, _ in logged] == list(range(1, n_iterations + 1))
    assert [t for _, t in logged] == [BATCH * i for i in range(1, n_iterations + 1)]
    # Every update's train/ values are there (SB3 writes update k with row k + 1, the last in a row of its own)
    assert [int(r["train/n_updates"]) for r in rows[1:]] == list(range(1, n_iterations + 1))
    # The learning-rate schedule went on where it was: lin_0.01 at the progress of each update
    rates = np.array([float(r["train/learning_rate"]) for r in rows[1:]])
    np.testing.assert_allclose(rates, 0.01 * np.maximum(0, 1 - BATCH * np.arange(1, n_iterations + 1) / BUDGET), rtol=1e-5)
    # The monitors: one header each, the episodes before the checkpoint kept, those after it cut
    for monitor in run.glob("*.monitor.csv"):
        lines = monitor.read_text().splitlines()
        assert lines[0].startswith("#") and lines[1] == "r,l,t" and "r,l,t" not in lines[2:]
        assert len(lines) - 2 >= checkpoint.monitor_lines[monitor.name] - 2
    # Finished: the final model saved, the checkpoint gone
    assert (run / "CartPole-v1.zip").exists() and not (run / "checkpoint.json").exists() and not list(run.glob("checkpoint-*"))
    result = json.loads((run.parents[2] / "result.json").read_text())
    assert result["timesteps"] == BATCH * n_iterations and result["iterations"] == n_iterations and result["resumes"] == 1


class _DyingSave(VanillaPG):
    """A model whose save dies half way, after writing part of its file."""

    def save(self, path, *args, **kwargs):
        Path(path).write_bytes(b"PK\x03\x04 half a zip")
        raise KeyboardInterrupt("killed while saving")


def test_a_save_that_dies_half_way_leaves_the_previous_checkpoint(tmp_path):
    model = VanillaPG("MlpPolicy", "CartPole-v1", n_steps=64, seed=0, policy_kwargs=dict(net_arch=[8]))
    model.learn(64)
    first = save_checkpoint(model, tmp_path, "CartPole-v1", None)
    model.learn(64, reset_num_timesteps=False)
    dying = _DyingSave("MlpPolicy", "CartPole-v1", n_steps=64, seed=0, policy_kwargs=dict(net_arch=[8]))
    dying.set_parameters(model.get_parameters())
    dying.num_timesteps = model.num_timesteps
    with pytest.raises(KeyboardInterrupt):
        save_checkpoint(dying, tmp_path, "CartPole-v1", None)
    # The pointer still names the first checkpoint, whole, and it loads
    assert checkpoint_folder(tmp_path) == first
    loaded = VanillaPG.load(first / "model.zip")
    assert loaded.num_timesteps == 64 and read_state(first).num_timesteps == 64


def test_a_checkpoint_hands_the_random_states_over_past_load_s_reseeding(tmp_path):
    import random

    import torch as th

    from sb3_pg.zoo.run_state import restore_random_state

    model = VanillaPG("MlpPolicy", "CartPole-v1", n_steps=64, seed=0, policy_kwargs=dict(net_arch=[8]))
    model.learn(64)
    model.action_space.sample()  # the space's generator exists, and has moved
    folder = save_checkpoint(model, tmp_path, "CartPole-v1", None)

    def draws():
        return (th.rand(3).tolist(), np.random.rand(3).tolist(), random.random(), int(model.action_space.sample()))

    after_checkpoint = draws()
    model.set_random_seed(0)  # what load(seed=...) does at a resume
    reseeded = draws()
    model.set_random_seed(0)
    assert restore_random_state(model, folder)
    assert draws() == after_checkpoint
    assert reseeded != after_checkpoint  # else the test could not tell the two apart


def test_numpy_scalars_among_the_pending_values_survive_a_checkpoint(tmp_path):
    model = VanillaPG("MlpPolicy", "CartPole-v1", n_steps=64, seed=0, policy_kwargs=dict(net_arch=[8]))
    model.learn(64)
    model.logger.record("train/as_numpy", np.float32(1.5))
    model.logger.record("train/as_array", np.array(2.5))
    model.logger.record("train/as_int", np.int64(3))
    model.logger.record("train/not_a_number", "text")
    state = read_state(save_checkpoint(model, tmp_path, "CartPole-v1", None))
    assert state.pending_values["train/as_numpy"] == 1.5 and state.pending_values["train/as_array"] == 2.5
    assert state.pending_values["train/as_int"] == 3 and isinstance(state.pending_values["train/as_int"], int)
    assert "train/not_a_number" not in state.pending_values


def test_an_atomic_save_that_dies_half_way_leaves_the_file_as_it_was(tmp_path):
    from sb3_pg.zoo.checkpoints import save_atomically

    target = tmp_path / "CartPole-v1.zip"
    save_atomically(target, lambda path: path.write_bytes(b"the first model"))
    assert target.read_bytes() == b"the first model"

    def dies_half_way(path):
        path.write_bytes(b"PK half")
        raise KeyboardInterrupt("killed while saving")

    with pytest.raises(KeyboardInterrupt):
        save_atomically(target, dies_half_way)
    assert target.read_bytes() == b"the first model"


def test_finished_is_what_finished_json_says_not_a_final_zip(tmp_path):
    from sb3_pg.zoo.checkpoints import mark_finished, resumable_run

    model = VanillaPG("MlpPolicy", "CartPole-v1", n_steps=64, seed=0, policy_kwargs=dict(net_arch=[8]))
    model.learn(64)
    run = tmp_path / "sb3pg_vpg" / "CartPole-v1_1"
    run.mkdir(parents=True)
    save_checkpoint(model, run, "CartPole-v1", None)
    (run / "CartPole-v1.zip").write_bytes(b"PK half a zip")  # a final save cut short
    assert resumable_run(run.parent, "CartPole-v1") == run
    mark_finished(run, 64, 64)
    assert resumable_run(run.parent, "CartPole-v1") is None


def test_a_packed_run_whose_pointer_was_replaced_mid_pack_is_not_whole(tmp_path):
    # tarfile takes a file's size, then reads the file: a pointer replaced in between comes out cut short
    from sb3_pg.experiments.cluster import _checkpoint_whole, pack, pack_running

    run = tmp_path / "run" / "zoo" / "algo" / "env_1"
    (run / "ckpt_1").mkdir(parents=True)
    (run / "ckpt_1" / "model.zip").write_bytes(b"model")
    (run / "ckpt_1" / "state.json").write_text("{}")
    (run / POINTER).write_text('{"folder": "ckpt_1"}')
    assert _checkpoint_whole(pack(tmp_path / "run"))
    (run / POINTER).write_text('{"folder": "ckpt_')
    assert not _checkpoint_whole(pack(tmp_path / "run"))
    assert pack_running(tmp_path / "run", tries=2) is None
