"""
The critic fit beside the rollout inside ``learn()``, against the sequential fit: the default
TRPO entry of an env (default HalfCheetah-v5) built by rl-zoo, alternately with
``overlap_critic_fit`` off and on, each ``learn()`` 30 iterations; per run its FPS, the median
rollout and ``train()`` times, minor page faults per iteration and the worker's CPU time.

    python scripts/overlap_in_learn.py [ENV]
"""

import argparse
import resource
import statistics
import sys
import tempfile
import time

import torch as th

from sb3_pg.zoo import register
from sb3_pg.zoo.experiment_manager import SB3PGExperimentManager

ITERATIONS = 30


def build(env_id: str, overlap: bool):
    folder = tempfile.mkdtemp(prefix="sb3pg-overlap-")
    manager = SB3PGExperimentManager(argparse.Namespace(), "sb3pg_trpo", env_id, folder, seed=0, verbose=0, eval_freq=-1,
                                     hyperparams={"overlap_critic_fit": overlap})
    return manager.setup_experiment()[0]


def timed_learn(env_id: str, overlap: bool) -> str:
    model = build(env_id, overlap)
    batch = model.n_envs * model.n_steps
    model.learn(2 * batch)  # warm-up
    rollouts, trains = [], []
    collect, train = model.collect_rollouts, model.train

    def timed_collect(*args, **kwargs):
        start = time.perf_counter()
        result = collect(*args, **kwargs)
        rollouts.append(time.perf_counter() - start)
        return result

    def timed_train():
        start = time.perf_counter()
        train()
        trains.append(time.perf_counter() - start)

    model.collect_rollouts, model.train = timed_collect, timed_train
    faults, children = resource.getrusage(resource.RUSAGE_SELF).ru_minflt, resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    model.learn(ITERATIONS * batch, reset_num_timesteps=False)
    seconds = time.perf_counter() - start
    faults = resource.getrusage(resource.RUSAGE_SELF).ru_minflt - faults
    worker = resource.getrusage(resource.RUSAGE_CHILDREN).ru_utime - children.ru_utime
    return (f"overlap_critic_fit={overlap}: {ITERATIONS * batch / seconds:.0f} FPS, rollout median "
            f"{1e3 * statistics.median(rollouts):.1f} ms, train() median {1e3 * statistics.median(trains):.1f} ms, "
            f"minor faults per iteration {faults / ITERATIONS:.0f}, worker CPU {worker:.2f} s")


if __name__ == "__main__":
    th.set_num_threads(1)
    register()
    env = sys.argv[1] if len(sys.argv) > 1 else "HalfCheetah-v5"
    for overlap in (False, True, False, True):
        print(timed_learn(env, overlap), flush=True)
