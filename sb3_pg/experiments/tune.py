"""
``sb3-pg tune``: Optuna workers as Ray tasks on a cluster, sharing one RDB storage.

Each worker is ``sb3-pg train ... -optimize --storage URL --study-name S`` (rl-zoo's tuning,
with our samplers) in a process of its own on whichever node has room. The study is created
once, before the workers start (workers creating an RDB schema at the same moment collide); when
all are done, the best trial is printed. Every argument after ``--`` goes to ``sb3-pg train``::

    sb3-pg tune --ray auto --workers 8 --storage postgresql+psycopg2://user@db-host/optuna \\
        --study-name trpo-cartpole -- --algo sb3pg_trpo --env CartPole-v1 -n 50000 --n-trials 10
"""

import argparse
import socket
import subprocess
import sys
import tempfile
from typing import Any

from sb3_pg.experiments.cluster import MAX_RETRIES, import_ray
from sb3_pg.zoo.config import UsageError


def run_worker(train_args: list[str]) -> dict[str, Any]:
    """The body of a worker's Ray task: one ``sb3-pg train -optimize`` process in a temporary folder."""
    import ray

    with tempfile.TemporaryDirectory(prefix="sb3pg-tune-") as work:
        finished = subprocess.run([sys.executable, "-m", "sb3_pg", "train", *train_args, "-f", f"{work}/logs"], cwd=work,
                                  capture_output=True, text=True)
    return {"returncode": finished.returncode, "output": finished.stdout[-4000:] + finished.stderr[-4000:],
            "node_id": ray.get_runtime_context().get_node_id(), "hostname": socket.gethostname()}


def main(argv: list[str]) -> None:
    """``sb3-pg tune``: see the module docstring."""
    split = argv.index("--") if "--" in argv else len(argv)
    own, train_args = argv[:split], argv[split + 1 :]
    parser = argparse.ArgumentParser(prog="sb3-pg tune", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--ray", required=True, metavar="ADDRESS", help="the Ray cluster: auto, HOST:PORT or ray://HOST:10001")
    parser.add_argument("--workers", type=int, required=True, help="Optuna workers, one Ray task each")
    parser.add_argument("--cpus-per-worker", type=float, default=1.0)
    parser.add_argument("--storage", required=True, help="an RDB URL every node reaches (e.g. postgresql+psycopg2://...)")
    parser.add_argument("--study-name", required=True)
    parser.add_argument("--direction", choices=["maximize", "minimize"], default="maximize")
    args = parser.parse_args(own)
    if args.workers < 1:
        raise UsageError(f"--workers must be >= 1, got {args.workers}")
    if not train_args:
        raise UsageError("give sb3-pg train's arguments after --, e.g. -- --algo sb3pg_trpo --env CartPole-v1 --n-trials 10")
    import optuna

    ray = import_ray()
    # Once, before the workers: they then load it
    optuna.create_study(study_name=args.study_name, storage=args.storage, direction=args.direction, load_if_exists=True)
    worker_args = [*train_args, "-optimize", "--storage", args.storage, "--study-name", args.study_name]
    ray.init(address=args.ray, log_to_driver=False)
    task = ray.remote(max_retries=MAX_RETRIES)(run_worker).options(num_cpus=args.cpus_per_worker)
    answers = ray.get([task.remote(worker_args) for _ in range(args.workers)])
    ray.shutdown()
    for index, answer in enumerate(answers):
        print(f"worker {index} on {answer['hostname']} ({answer['node_id'][:8]}): exit {answer['returncode']}")
    failed = [answer for answer in answers if answer["returncode"] != 0]
    if failed:
        print(failed[0]["output"], file=sys.stderr)
        raise SystemExit(1)
    study = optuna.load_study(study_name=args.study_name, storage=args.storage)
    best = study.best_trial
    print(f"best trial {best.number}: value {best.value}, params {best.params}")
