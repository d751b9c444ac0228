"""
Learning checks with the thesis's settings (issue "Done when" runs).

Each (config, seed) writes ``<out>/<config>_seed<seed>.json`` with the AverageReturn (mean of
the last 100 episodes) after every iteration; finished runs are skipped, so the script resumes.

    python scripts/thesis_checks.py --configs vpg_sgd_32 trpo_cartpole --seeds 0 1 2 --out docs/benchmarks/checks
"""

import argparse
import json
import time
from pathlib import Path

import torch as th
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.utils import safe_mean
from torch import nn

from sb3_pg import NPG, TRPO, VanillaPG
from sb3_pg.common.callbacks import StopTrainingOnIterations

MLP32_ELU = dict(net_arch=dict(pi=[32], vf=[32]), activation_fn=nn.ELU)
MLP64_ELU = dict(net_arch=dict(pi=[64, 64], vf=[64, 64]), activation_fn=nn.ELU)
# Linear policy; its baseline is one hidden layer of 20 tanh units
LINEAR = dict(net_arch=dict(pi=[], vf=[20]), activation_fn=nn.Tanh)
CARTPOLE_ALG2 = dict(n_steps=250, gamma=0.99, gae_lambda=0.97)

CONFIGS = {
    # Algorithm 2, Mlp:32:elu, SGD with alpha_k = 1/k, 8 envs x 250 = 2000 steps, 100 iterations
    "vpg_sgd_32": (VanillaPG, "CartPole-v0", 8, 100, dict(
        learning_rate=1.0, step_schedule="harmonic", **CARTPOLE_ALG2, policy_kwargs=dict(**MLP32_ELU, optimizer_class=th.optim.SGD))),
    # Fig. 2.6: Mlp:64-64:elu with Adam, lr 1e-2
    "vpg_adam_64": (VanillaPG, "CartPole-v0", 8, 100, dict(learning_rate=1e-2, **CARTPOLE_ALG2, policy_kwargs=MLP64_ELU)),
    # Table 4.2, CartPole
    "trpo_cartpole": (TRPO, "CartPole-v0", 8, 100, dict(target_kl=0.001, **CARTPOLE_ALG2, policy_kwargs=MLP32_ELU)),
    # Table 4.2, MountainCar: Linear, 20-episode batches, 10 envs, no GAE
    "trpo_mountaincar": (TRPO, "MountainCarContinuous-v0", 10, 100, dict(
        target_kl=0.001, batch_episodes=20, gamma=1.0, gae_lambda=1.0, policy_kwargs=LINEAR)),
    # Fig. 3.1: NPG on MountainCar with the Fig. 2.3 settings
    "npg_mountaincar": (NPG, "MountainCarContinuous-v0", 10, 100, dict(
        learning_rate=0.1, batch_episodes=20, gamma=1.0, gae_lambda=1.0, policy_kwargs=LINEAR)),
}


class IterationRecorder(BaseCallback):
    def __init__(self, path: Path, meta: dict):
        super().__init__()
        self.path, self.meta, self.curve, self.steps = path, meta, [], []

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        self.curve.append(float(safe_mean([ep["r"] for ep in self.model.ep_info_buffer])) if self.model.ep_info_buffer else None)
        self.steps.append(int(self.model.num_timesteps))


def run(name: str, seed: int, out: Path) -> None:
    path = out / f"{name}_seed{seed}.json"
    if path.exists():
        return
    algo, env_id, n_envs, iterations, kwargs = CONFIGS[name]
    env = make_vec_env(env_id, n_envs=n_envs, seed=seed)
    model = algo("MlpPolicy", env, seed=seed, **kwargs)
    recorder = IterationRecorder(path, {})
    start = time.time()
    model.learn(10**9, callback=[recorder, StopTrainingOnIterations(iterations)])
    result = dict(config=name, algo=algo.__name__, env=env_id, seed=seed, iterations=len(recorder.curve),
                  average_return=recorder.curve, timesteps=recorder.steps, wall_time_s=time.time() - start)
    out.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(result))
    print(name, seed, "final AverageReturn", recorder.curve[-1], f"{result['wall_time_s']:.0f}s", flush=True)


if __name__ == "__main__":
    parser = argparse.ArgumentParser()
    parser.add_argument("--configs", nargs="+", default=list(CONFIGS), choices=list(CONFIGS))
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    parser.add_argument("--out", type=Path, default=Path("docs/benchmarks/checks"))
    args = parser.parse_args()
    th.set_num_threads(1)
    for seed in args.seeds:
        for name in args.configs:
            run(name, seed, args.out)
