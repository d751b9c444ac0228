"""sb3-pg benchmark on a real 2-node Ray cluster (tests/ray_cluster.py): runs land on both nodes, a lost
node costs only its runs in flight, and the results equal a local run's."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from tests.helpers import wait_until
from tests.ray_cluster import RayCluster, _processes, descendants

pytest.importorskip("ray")
pytestmark = [pytest.mark.cluster, pytest.mark.e2e]

RUNS = ["sb3pg_trpo:CartPole-v1+n_envs=1+n_steps=512", "sb3pg_vpg:CartPole-v1+n_envs=1+n_steps=512"]
SEEDS = ["0", "1"]
BUDGET = 6144
#: The killed-driver test's budget: a checkpoint reaches the driver up to two polls after it is taken
#: (the task's sender and the driver's loop, cluster.POLL_SECONDS = 2 s each), so each run must train
#: for several times that past 2048 steps. At 6144 steps a run trained in about 1 s on a faster
#: machine and the grid ended before the driver held any checkpoint; 122880 take about 24 s there
KILLED_BUDGET = 122880


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    started = RayCluster(tmp_path_factory.mktemp("ray")).start()
    try:
        yield started
    finally:
        started.stop()


def _command(out: Path, *extra: str, budget: int = BUDGET) -> list[str]:
    # --keep-runs: the run folders the driver got back stay, to be looked at
    return [sys.executable, "-m", "sb3_pg", "benchmark", "--runs", *RUNS, "--seeds", *SEEDS, "-n", str(budget), "--out",
            str(out), "--keep-runs", *extra]


def _results(out: Path) -> dict[tuple[str, int], dict]:
    return {(r["label"], r["seed"]): r for r in (json.loads(p.read_text()) for p in out.glob("runs/*/*/seed*/result.json"))}


def _training_on_second_node(cluster: RayCluster) -> bool:
    table = _processes()
    node = {pid for pid, (_, cmdline) in table.items() if str(cluster.root / "node") in cmdline and "raylet" in cmdline}
    return any("sb3_pg train" in table[pid][1] for pid in descendants(node, table) if pid in table)


def _final_returns(out: Path) -> dict[tuple[str, int], str]:
    finals = {}
    for key in _results(out):
        (progress,) = out.glob(f"runs/*/CartPole-v1/seed{key[1]}/zoo/{key[0].split(':')[0]}/*/progress.csv")
        rows = [line.split(",") for line in progress.read_text().splitlines()]
        column = rows[0].index("rollout/ep_rew_mean")
        finals[key] = [row[column] for row in rows[1:] if row[column]][-1]
    return finals


@pytest.fixture(scope="module")
def local(tmp_path_factory):
    out = tmp_path_factory.mktemp("local")
    subprocess.run(_command(out, "--n-jobs", "2"), check=True, capture_output=True, timeout=600)
    return out


def test_a_grid_on_two_nodes_equals_the_local_grid(cluster, local, tmp_path):
    out = tmp_path / "ray"
    subprocess.run(_command(out, "--ray", cluster.address), check=True, capture_output=True, env=cluster.env, timeout=600)
    results = _results(out)
    assert len(results) == 4
    # Where each run ran: both nodes, each result saying so
    assert len({r["node_id"] for r in results.values()}) == 2 and all(r["hostname"] for r in results.values())
    # Deterministic on CPU: the same final AverageReturn as the local runs of the same seeds
    assert _final_returns(out) == _final_returns(local)
    # The driver's --out holds each run folder whole (no shared file system), and each run's record
    assert all((out / "runs").rglob("CartPole-v1.zip"))
    from sb3_pg.experiments.records import find_record
    from sb3_pg.experiments.specs import parse_spec

    for label, seed in results:
        spec = parse_spec(label)
        assert find_record(out, spec.folder, spec.env, seed)["result"]["node_id"] == results[(label, seed)]["node_id"]
    print({key: r["node_id"][:8] for key, r in results.items()})


def test_optuna_workers_as_ray_tasks_share_one_postgresql_study(cluster, tmp_path):
    import optuna

    from tests.postgres import postgres_server

    with postgres_server(port=54331) as url:
        tuned = subprocess.run(
            [sys.executable, "-m", "sb3_pg", "tune", "--ray", cluster.address, "--workers", "2", "--storage", url,
             "--study-name", "on-ray", "--", "--algo", "sb3pg_trpo", "--env", "CartPole-v1", "--n-trials", "1",
             "--max-total-trials", "2", "-n", "512", "--n-evaluations", "1", "--eval-episodes", "2", "--sampler", "random",
             "--pruner", "none", "--no-optim-plots", "--num-threads", "1", "-params", "n_envs:1"],
            env=cluster.env, capture_output=True, text=True, timeout=600, cwd=tmp_path)
        assert tuned.returncode == 0, tuned.stdout[-3000:] + tuned.stderr[-3000:]
        study = optuna.load_study(study_name="on-ray", storage=url)
        complete = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]
        assert len(complete) == 2 and complete[0].params != complete[1].params
        assert f"best trial {study.best_trial.number}: value {study.best_trial.value}" in tuned.stdout
        workers = [line for line in tuned.stdout.splitlines() if line.startswith("worker ")]
        assert len(workers) == 2 and all(line.endswith("exit 0") for line in workers)
        print("\n".join(workers))


def test_a_killed_driver_resumes_the_grid_from_the_checkpoints_it_holds(cluster, tmp_path):
    import os
    import signal

    out = tmp_path / "ray"
    command = _command(out, "--ray", cluster.address, "--checkpoint-freq", "1024", budget=KILLED_BUDGET)
    driver = subprocess.Popen(command, env=cluster.env, start_new_session=True, stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL)
    try:
        # Killed once the driver holds a checkpoint of some run past 2048 steps
        held = lambda: [json.loads(p.read_text())["num_timesteps"] for p in out.glob("runs/*/*/seed*/zoo/*/*/checkpoint.json")]  # noqa: E731
        wait_until(lambda: any(steps >= 2048 for steps in held()), 300, driver, "checkpoint at the driver")
    finally:
        if driver.poll() is None:
            os.killpg(driver.pid, signal.SIGKILL)
        driver.wait()
    unfinished = {p.parents[3].name for p in out.glob("runs/*/*/seed*/zoo/*/*/checkpoint.json")
                  if not (p.parents[3] / "result.json").exists()}
    assert unfinished
    # The same command again: the runs it held checkpoints of resume from them, the others start
    subprocess.run(command, env=cluster.env, check=True, capture_output=True, timeout=600)
    results = _results(out)
    assert len(results) == 4
    resumed = [r for r in results.values() if r["resumes"] >= 1]
    assert resumed
    for label, seed in results:
        (progress,) = out.glob(f"runs/*/CartPole-v1/seed{seed}/zoo/{label.split(':')[0]}/*/progress.csv")
        rows = [line.split(",") for line in progress.read_text().splitlines()]
        iterations = [int(row[rows[0].index("time/iterations")]) for row in rows[1:] if row[rows[0].index("time/iterations")]]
        assert iterations == list(range(1, KILLED_BUDGET // 512 + 1)), (label, seed)  # n_steps 512, each row once
    # Nothing of the killed grid runs on: Ray ends a dead driver's tasks, and their training processes
    # (in its own time: on a loaded machine a killed grid's run was seen still ending after the rerun)
    def left_running():
        return [pid for pid, (_, cmdline) in _processes().items() if "sb3_pg train" in cmdline and "sb3pg-run-" in cmdline]

    wait_until(lambda: not left_running(), 120, what="the killed grid's training processes to end")


def test_a_lost_node_costs_only_its_runs_in_flight(cluster, local, tmp_path):
    out = tmp_path / "ray"
    driver = subprocess.Popen(_command(out, "--ray", cluster.address), env=cluster.env, stdout=subprocess.PIPE,
                              stderr=subprocess.STDOUT, text=True)
    try:
        # Wait for a training run under the second node (a descendant of its raylet), then kill that node
        wait_until(lambda: _training_on_second_node(cluster), 300, driver, "run on the second node")
        killed = cluster.kill_second_node()
        assert killed
        # The lost runs again on the node left: 600 s was too short once on a loaded 2-vCPU machine
        output, _ = driver.communicate(timeout=900)
    finally:
        if driver.poll() is None:
            driver.kill()
    assert driver.returncode == 0, output[-3000:]
    results = _results(out)
    # Complete: every run finished, the lost ones again on the node left, with the same results
    assert len(results) == 4
    assert _final_returns(out) == _final_returns(local)
    print({key: r["node_id"][:8] for key, r in results.items()})


@pytest.fixture
def driver_here(cluster, monkeypatch):
    """This process as a Ray driver of the test cluster (its token in the environment), shut down after"""
    for key, value in cluster.env.items():
        monkeypatch.setenv(key, value)
    import ray

    yield ray
    ray.shutdown()


def test_a_task_that_raises_costs_only_its_own_run(cluster, driver_here, tmp_path, capsys):
    from sb3_pg.experiments.cluster import run_on_ray
    from sb3_pg.experiments.records import find_record
    from sb3_pg.experiments.runner import complete_run
    from sb3_pg.experiments.specs import Spec, parse_spec

    good = parse_spec(RUNS[1])
    # A spec its task cannot parse: train_on_node raises (a UsageError), on the node
    broken = Spec("broken", "sb3pg_vpg", "CartPole-v1", ())
    finished = run_on_ray(cluster.address, tmp_path, [(broken, 0), (good, 0)], BUDGET, 1024, 1.0)
    out = capsys.readouterr().out
    # The other run finished and is recorded, with its whole budget
    assert [r["label"] for r in finished] == [good.label]
    complete_run(tmp_path, good, 0, 0, keep_runs=False)
    assert find_record(tmp_path, good.folder, good.env, 0)["result"]["timesteps"] == BUDGET
    # The failed one: reported with its traceback and the command that retries it
    assert "FAILED broken seed 0: its task raised; its traceback, from the node:" in out, out
    assert "in train_on_node" in out and "UsageError: run spec 'broken' is neither" in out, out
    assert (f"retry it with: sb3-pg benchmark --runs broken --seeds 0 --out {tmp_path} --ray {cluster.address} -n {BUDGET} "
            "--checkpoint-freq 1024") in out
    # Every run ended: the store on the head holds no archive any more
    assert "ray: 1 runs finished, 1 failed; the checkpoint store holds 0 archives" in out


def test_the_checkpoint_sender_survives_files_changing_under_it(cluster, driver_here, tmp_path):
    import io
    import tarfile
    import threading

    from sb3_pg.experiments.cluster import CheckpointSender, CheckpointStore
    from sb3_pg.zoo.checkpoints import POINTER

    ray = driver_here
    ray.init(address=cluster.address, log_to_driver=False)
    store = ray.remote(num_cpus=0)(CheckpointStore).remote({})
    run = tmp_path / "zoo" / "sb3pg_vpg" / "CartPole-v1_1"
    (run / "checkpoint-1024").mkdir(parents=True)
    for name in ("model.zip", "state.json"):
        (run / "checkpoint-1024" / name).write_bytes(b"a checkpoint's file")
    (run / POINTER).write_text('{"folder": "checkp')  # a pointer cut short: not JSON
    sender = CheckpointSender(ray, store, "run|0", tmp_path, poll_seconds=0.05).start()
    stop = threading.Event()
    try:
        # A pointer that stays unreadable: packed again and again, then the error is kept and said, and the thread goes on
        wait_until(lambda: sender.errors, 60, what="an error kept")
        assert "no whole checkpoint" in sender.errors[0]

        def rewrite() -> None:  # a log that changes size under the packer, all the time
            size = 0
            while not stop.is_set():
                size = (size + 1) % 7
                (run / "0.monitor.csv").write_bytes(b"x" * (size * 200_000))

        writer = threading.Thread(target=rewrite, daemon=True)
        writer.start()
        (run / POINTER).write_text(json.dumps({"folder": "checkpoint-1024", "num_timesteps": 1024}))
        wait_until(lambda: sender.sent >= 1, 120, what="a checkpoint sent")
        assert sender._thread.is_alive()
    finally:
        stop.set()
        sender.stop()
    with tarfile.open(fileobj=io.BytesIO(ray.get(store.get.remote("run|0"))), mode="r:gz") as archive:
        names = set(archive.getnames())
    prefix = "zoo/sb3pg_vpg/CartPole-v1_1"
    assert {f"{prefix}/{POINTER}", f"{prefix}/checkpoint-1024/model.zip", f"{prefix}/checkpoint-1024/state.json"} <= names
