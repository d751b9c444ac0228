"""
Runs that tell the truth after a fault: Ctrl-C (SIGINT) and SIGTERM of ``sb3-pg train`` and of
``sb3-pg benchmark``, a resume under another command, a kill during the final save; and, after a
resume, the monitors, the evaluations, TensorBoard and the random states going on from the
checkpoint. Each fault is a real signal to a real process group that the test started.
"""

import json
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from sb3_pg.zoo.checkpoints import FINISHED, POINTER, checkpoint_folder, read_state
from tests.helpers import wait_until

# Real processes trained, signalled and resumed: end to end (.ci/run's own step)
pytestmark = pytest.mark.e2e

# A budget well past the checkpoints the tests wait for (FREQ and 2 * FREQ): the run must still be
# training when the test sees one and signals it. At 8192 the 4096-6144 steps left took under a
# second on a faster machine, close to outrunning the test's 0.1 s poll
BUDGET, FREQ = 32768, 2048
TRAIN = ["--algo", "sb3pg_vpg", "--env", "CartPole-v1", "--seed", "0", "-n", str(BUDGET), "--checkpoint-freq", str(FREQ),
         "--progress-csv", "--verbose", "0", "--num-threads", "1", "-params", "n_envs:2", "n_steps:512"]


def _default_sigint() -> None:
    # A child of a non-interactive shell starts with SIGINT ignored, and then never sees Ctrl-C
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _start(command: list[str], cwd: Path) -> subprocess.Popen:
    """A process in a group of its own (the signals go to that group only), its output in ``cwd/output.txt``"""
    cwd.mkdir(parents=True, exist_ok=True)
    with open(cwd / "output.txt", "a") as output:
        return subprocess.Popen(command, cwd=cwd, stdout=output, stderr=subprocess.STDOUT, start_new_session=True,
                                preexec_fn=_default_sigint)


def _sb3_pg(*args: str) -> list[str]:
    return [sys.executable, "-m", "sb3_pg", *args]


def _run(command: list[str], cwd: Path, timeout: float = 600) -> tuple[int, str]:
    cwd.mkdir(parents=True, exist_ok=True)
    done = subprocess.run(command, cwd=cwd, capture_output=True, text=True, timeout=timeout)
    return done.returncode, done.stdout + done.stderr


def _checkpoint_steps(runs: Path) -> int:
    pointers = list(runs.glob(f"*/{POINTER}"))
    return json.loads(pointers[0].read_text())["num_timesteps"] if pointers else 0


def _stop(process: subprocess.Popen, signum: int) -> int:
    if process.poll() is None:
        os.killpg(process.pid, signum)
    return process.wait(timeout=120)


def _train_until_checkpoint(cwd: Path, signum: int, extra: tuple[str, ...] = (), steps: int = FREQ) -> int:
    """``sb3-pg train`` stopped by ``signum`` once it has a checkpoint of at least ``steps``; :return: its exit code"""
    process = _start(_sb3_pg("train", *TRAIN, "-f", "logs", *extra), cwd)
    try:
        wait_until(lambda: _checkpoint_steps(cwd / "logs" / "sb3pg_vpg") >= steps, 300, process, "a checkpoint")
    finally:
        code = _stop(process, signum)
    return code


def _snapshot(folder: Path) -> dict[str, bytes]:
    return {str(path.relative_to(folder)): path.read_bytes() for path in sorted(folder.rglob("*")) if path.is_file()}


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_a_signal_to_train_keeps_the_checkpoint_and_the_same_command_resumes(tmp_path, signum):
    code = _train_until_checkpoint(tmp_path, signum, ("-tb", "tb"))
    run = tmp_path / "logs" / "sb3pg_vpg" / "CartPole-v1_1"
    output = (tmp_path / "output.txt").read_text()
    # Interrupted, said so, not finished: the checkpoint stays (it was deleted), no finished.json
    assert code == 128 + signum, output[-2000:]
    assert "interrupted at step" in output and "the same command resumes from its checkpoint" in output
    folder = checkpoint_folder(run)
    assert folder is not None and (folder / "model.zip").is_file() and not (run / FINISHED).exists()
    steps = read_state(folder).num_timesteps

    code, output = _run(_sb3_pg("train", *TRAIN, "-f", "logs", "-tb", "tb"), tmp_path)
    assert code == 0, output[-3000:]
    assert f"resuming from step {steps} of {BUDGET}" in output
    # The same run folder, finished with the whole budget, its checkpoint gone
    assert sorted(p.name for p in run.parent.iterdir()) == ["CartPole-v1_1"]
    finished = json.loads((run / FINISHED).read_text())
    assert finished["num_timesteps"] >= BUDGET and finished["n_timesteps"] == BUDGET
    assert checkpoint_folder(run) is None and not list(run.glob("checkpoint-*"))
    # TensorBoard: one folder for the run, both attempts in it, each step once (the interrupted
    # attempt's steps after the checkpoint purged)
    (tensorboard,) = (tmp_path / "tb" / "CartPole-v1").iterdir()
    assert tensorboard.name == "sb3pg_VanillaPG_1" and not list((tmp_path / "tb" / "CartPole-v1").glob("events*"))
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(tensorboard))
    events.Reload()
    # (time/fps: SB3 logs it once an iteration, at the iteration's step)
    logged = sorted(event.step for event in events.Scalars("time/fps"))
    assert logged == [1024 * k for k in range(1, BUDGET // 1024 + 1)]


def test_fresh_runs_log_to_tensorboard_folders_of_their_own(tmp_path):
    for _ in range(2):
        code, output = _run(_sb3_pg("train", "--algo", "sb3pg_vpg", "--env", "CartPole-v1", "-n", "1024", "--progress-csv",
                                    "-f", "logs", "-tb", "tb", "--verbose", "0", "-params", "n_envs:2", "n_steps:512"), tmp_path)
        assert code == 0, output[-3000:]
    folders = sorted(p.name for p in (tmp_path / "tb" / "CartPole-v1").iterdir())
    assert folders == ["sb3pg_VanillaPG_1", "sb3pg_VanillaPG_2"]


@pytest.fixture(scope="module")
def killed_run(tmp_path_factory) -> Path:
    """A ``sb3-pg train --checkpoint-freq`` run killed with SIGKILL after its first checkpoint (the working folder)"""
    cwd = tmp_path_factory.mktemp("killed")
    assert _train_until_checkpoint(cwd, signal.SIGKILL) == -signal.SIGKILL
    return cwd


@pytest.mark.parametrize("change, difference", [
    (("--seed", "1"), "--seed: the run has 0, this command 1"),
    (("-n", str(2 * BUDGET)), f"-n: the run has {BUDGET}, this command {2 * BUDGET}"),
    (("-params", "n_envs:2", "n_steps:256"), "-params n_steps: the run has 512, this command 256"),
], ids=["seed", "budget", "params"])
def test_a_resume_under_another_command_is_refused_and_writes_nothing(killed_run, tmp_path, change, difference):
    cwd = tmp_path / "work"
    shutil.copytree(killed_run, cwd)
    before = _snapshot(cwd / "logs")
    command = list(TRAIN)
    flag = change[0]
    position = command.index(flag)
    # The flag's values in the command replaced by the changed ones
    end = position + 1
    while end < len(command) and not command[end].startswith("-"):
        end += 1
    command[position:end] = list(change)
    code, output = _run(_sb3_pg("train", *command, "-f", "logs"), cwd)
    assert code == 2, output[-3000:]
    assert difference in output and "start afresh" in output, output[-3000:]
    assert _snapshot(cwd / "logs") == before


def test_a_kill_during_the_final_save_resumes_in_the_same_run(killed_run, tmp_path):
    # What a kill halfway through writing the final model used to leave: a half zip beside the
    # checkpoint. Not finished (no finished.json): the same command resumes, no new run folder
    cwd = tmp_path / "work"
    shutil.copytree(killed_run, cwd)
    run = cwd / "logs" / "sb3pg_vpg" / "CartPole-v1_1"
    (run / "CartPole-v1.zip").write_bytes(b"PK\x03\x04 half a zip")
    code, output = _run(_sb3_pg("train", *TRAIN, "-f", "logs"), cwd)
    assert code == 0, output[-3000:]
    assert "resuming from step" in output
    assert sorted(p.name for p in run.parent.iterdir()) == ["CartPole-v1_1"] and (run / FINISHED).is_file()
    from sb3_pg import VanillaPG

    assert VanillaPG.load(run / "CartPole-v1.zip").num_timesteps >= BUDGET


BENCH_SPEC = "sb3pg_vpg:CartPole-v1+n_envs=2+n_steps=512"


def test_ctrl_c_of_a_benchmark_records_nothing_and_the_same_command_trains_the_full_budget(tmp_path):
    from sb3_pg.experiments.records import find_record
    from sb3_pg.experiments.specs import parse_spec, run_folder

    command = _sb3_pg("benchmark", "--runs", BENCH_SPEC, "--seeds", "0", "-n", str(BUDGET), "--checkpoint-freq", str(FREQ),
                      "--out", "bench")
    spec = parse_spec(BENCH_SPEC)
    folder = tmp_path / run_folder(Path("bench"), spec, 0)
    process = _start(command, tmp_path)
    try:
        wait_until(lambda: _checkpoint_steps(folder / "zoo" / "sb3pg_vpg") >= FREQ, 300, process, "a checkpoint")
    finally:
        # Ctrl-C: SIGINT to the whole process group (the driver and its training run)
        code = _stop(process, signal.SIGINT)
    output = (tmp_path / "output.txt").read_text()
    assert code == 130, output[-3000:]
    assert "interrupted" in output
    # Nothing recorded as finished: no result.json, no record; the checkpoint kept
    assert not (folder / "result.json").exists() and find_record(tmp_path / "bench", spec.folder, spec.env, 0) is None
    assert _checkpoint_steps(folder / "zoo" / "sb3pg_vpg") >= FREQ

    code, output = _run(command, tmp_path)
    assert code == 0, output[-3000:]
    record = find_record(tmp_path / "bench", spec.folder, spec.env, 0)
    assert record is not None and record["result"]["timesteps"] == BUDGET and record["result"]["resumes"] == 1
    assert record["progress"]["time/total_timesteps"][-2] == BUDGET  # the last iteration's row (the last row: its update)


def test_monitors_and_evaluations_after_a_resume_go_on_as_the_uninterrupted_run(tmp_path):
    from stable_baselines3.common.monitor import load_results

    evaluating = ("--eval-freq", "2048", "--eval-episodes", "2")
    # The same command, uninterrupted, and killed after its checkpoint at 4096 steps then resumed
    code, output = _run(_sb3_pg("train", *TRAIN, "-f", "logs", *evaluating), tmp_path / "whole")
    assert code == 0, output[-3000:]
    assert _train_until_checkpoint(tmp_path / "resumed", signal.SIGKILL, evaluating, steps=2 * FREQ) == -signal.SIGKILL
    run = tmp_path / "resumed" / "logs" / "sb3pg_vpg" / "CartPole-v1_1"
    checkpoint = read_state(checkpoint_folder(run))
    code, output = _run(_sb3_pg("train", *TRAIN, "-f", "logs", *evaluating), tmp_path / "resumed")
    assert code == 0, output[-3000:]
    whole = tmp_path / "whole" / "logs" / "sb3pg_vpg" / "CartPole-v1_1"

    # Monitors: each file's times increase down the file, the resumed rows after every row of the
    # first attempt (SB3's load_results sorts all files' rows by their header's t_start plus t);
    # up to the checkpoint they are the uninterrupted run's episodes
    kept_times, resumed_times = [], []
    for name, kept in checkpoint.monitor_lines.items():
        lines = (run / name).read_text().splitlines()
        start = json.loads(lines[0][1:])["t_start"]
        rows = [line.split(",") for line in lines[2:]]
        times = [start + float(row[2]) for row in rows]
        assert times == sorted(times), name
        kept_times += times[: kept - 2]
        resumed_times += times[kept - 2 :]
        uninterrupted = [line.split(",")[:2] for line in (whole / name).read_text().splitlines()[2:kept]]
        assert [row[:2] for row in rows[: kept - 2]] == uninterrupted, name
    assert kept_times and resumed_times and min(resumed_times) > max(kept_times)
    merged = load_results(str(run))
    assert len(merged) == len(kept_times) + len(resumed_times)
    # Evaluations: the same schedule as the uninterrupted run, the same results up to the
    # checkpoint, every evaluation kept (evaluations.npz did not start again)
    resumed_npz, whole_npz = np.load(run / "evaluations.npz"), np.load(whole / "evaluations.npz")
    np.testing.assert_array_equal(resumed_npz["timesteps"], whole_npz["timesteps"])
    before = int(np.sum(whole_npz["timesteps"] <= checkpoint.num_timesteps))
    assert before >= 2
    np.testing.assert_array_equal(resumed_npz["results"][:before], whole_npz["results"][:before])
    assert checkpoint.eval_callbacks and checkpoint.eval_callbacks[0]["best_mean_reward"] == pytest.approx(
        float(np.max(whole_npz["results"][:before].mean(axis=1))))
