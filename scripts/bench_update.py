"""
Time one TRPO update of sb3-pg against one of ``sb3_contrib.TRPO`` on the same rollout data
and the same policy weights, split into the policy step and the value fit.

Both use sb3-contrib's defaults where the meaning is shared: CG 15 steps, damping 0.1, Adam
critic (lr 1e-3, 10 epochs of 128-sample minibatches), at most 10 line-search tries, the
same trust region (ours: true KL = sb3-contrib's target_kl times the action dimension).

    python scripts/bench_update.py --envs CartPole-v1 HalfCheetah-v5 --repeats 7
"""

import argparse
import copy
import statistics
import time

import gymnasium as gym
import numpy as np
import torch as th
from sb3_contrib import TRPO as ContribTRPO
from stable_baselines3.common.env_util import make_vec_env

from sb3_pg import TRPO


def _action_dim(env_id: str) -> int:
    space = gym.make(env_id).action_space
    return int(np.prod(space.shape)) if isinstance(space, gym.spaces.Box) else 1


def _timed(fn) -> float:
    start = time.perf_counter()
    fn()
    return time.perf_counter() - start


def bench(env_id: str, n_steps: int, repeats: int) -> dict:
    env = make_vec_env(env_id, n_envs=1, seed=0)
    common = dict(n_steps=n_steps, cg_max_steps=15, cg_damping=0.1, n_critic_updates=10, batch_size=128, seed=0)
    ours = TRPO("MlpPolicy", env, target_kl=0.01 * _action_dim(env_id), value_fitter="adam", learning_rate=1e-3,
                line_search_max_iter=10, value_target="lambda_return", normalize_advantage=True, **common)
    theirs = ContribTRPO("MlpPolicy", env, target_kl=0.01, learning_rate=1e-3, **common)
    ours._setup_learn(n_steps, None)
    ours.collect_rollouts(ours.env, ours._init_callback(None), ours.rollout_buffer, n_steps)
    start_state = copy.deepcopy(ours.policy.state_dict())
    theirs._setup_learn(n_steps, None)
    theirs.rollout_buffer = copy.deepcopy(ours.rollout_buffer)

    def ours_policy_step():
        data = next(ours.rollout_buffer.get(batch_size=None))
        batch, _ = ours._policy_batch(data)
        ours._policy_step(batch, 1.0)

    def theirs_train(n_critic_updates):
        theirs.n_critic_updates = n_critic_updates
        theirs.train()

    times = {"ours_policy": [], "ours_value": [], "theirs_policy": [], "theirs_total": []}
    for _ in range(repeats):
        # Same weights and data for every measurement; interleaved so that machine noise hits both
        ours.policy.load_state_dict(start_state)
        times["ours_policy"].append(_timed(ours_policy_step))
        times["ours_value"].append(_timed(ours._fit_value_function))
        theirs.policy.load_state_dict(start_state)
        times["theirs_policy"].append(_timed(lambda: theirs_train(0)))
        theirs.policy.load_state_dict(start_state)
        times["theirs_total"].append(_timed(lambda: theirs_train(10)))
    med = {k: statistics.median(v) for k, v in times.items()}
    med["theirs_value"] = med["theirs_total"] - med["theirs_policy"]
    med["ours_total"] = med["ours_policy"] + med["ours_value"]
    return med


if __name__ == "__main__":
    parser = argparse.ArgumentParser()
    parser.add_argument("--envs", nargs="+", default=["CartPole-v1", "HalfCheetah-v5"])
    parser.add_argument("--n-steps", type=int, default=2048)
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    th.set_num_threads(args.threads)
    print("| env | ours policy step (s) | sb3-contrib policy step (s) | ratio | ours value fit (s) | sb3-contrib value fit (s) | ours train (s) | sb3-contrib train (s) | ratio |")
    print("|---|---|---|---|---|---|---|---|---|")
    for env_id in args.envs:
        m = bench(env_id, args.n_steps, args.repeats)
        print(f"| {env_id} | {m['ours_policy']:.4f} | {m['theirs_policy']:.4f} | {m['ours_policy'] / m['theirs_policy']:.2f} "
              f"| {m['ours_value']:.4f} | {m['theirs_value']:.4f} | {m['ours_total']:.4f} | {m['theirs_total']:.4f} "
              f"| {m['ours_total'] / m['theirs_total']:.2f} |", flush=True)
