"""
Train an agent with an embedded default: TRPO on CartPole-v0 with the thesis's Table 4.2
settings (Mlp:32:elu, 8 envs, 2000-step batches, delta 0.001, GAE 0.99/0.97, 100 iterations).

    python -m sb3_pg                       # the default above
    python -m sb3_pg --algo vpg --seed 3   # Vanilla PG (Adam, Mlp:64-64:elu) on the same budget
"""

import argparse
from pathlib import Path

import torch as th
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.evaluation import evaluate_policy
from torch import nn

from sb3_pg import NPG, TRPO, VanillaPG

DEFAULTS = {
    "trpo": (TRPO, dict(target_kl=0.001, policy_kwargs=dict(net_arch=dict(pi=[32], vf=[32]), activation_fn=nn.ELU))),
    "vpg": (VanillaPG, dict(learning_rate=1e-2, policy_kwargs=dict(net_arch=dict(pi=[64, 64], vf=[64, 64]), activation_fn=nn.ELU))),
    "npg": (NPG, dict(target_kl=0.001, policy_kwargs=dict(net_arch=dict(pi=[32], vf=[32]), activation_fn=nn.ELU))),
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--algo", choices=list(DEFAULTS), default="trpo")
    parser.add_argument("--env", default="CartPole-v0")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--iterations", type=int, default=100)
    parser.add_argument("--log-folder", type=Path, default=Path("logs"))
    args = parser.parse_args()
    th.set_num_threads(1)
    algo, kwargs = DEFAULTS[args.algo]
    n_envs, n_steps = 8, 250
    env = make_vec_env(args.env, n_envs=n_envs, seed=args.seed)
    model = algo("MlpPolicy", env, n_steps=n_steps, gamma=0.99, gae_lambda=0.97, seed=args.seed, verbose=0,
                 tensorboard_log=str(args.log_folder / "tensorboard"), **kwargs)
    model.learn(args.iterations * n_envs * n_steps, progress_bar=True, tb_log_name=f"{args.algo}_{args.env}")
    path = args.log_folder / f"{args.algo}_{args.env}_seed{args.seed}"
    model.save(path)
    mean, std = evaluate_policy(model, make_vec_env(args.env, n_envs=1, seed=args.seed + 1000), n_eval_episodes=20)
    print(f"saved {path}.zip; evaluation over 20 episodes: {mean:.1f} +- {std:.1f}")


if __name__ == "__main__":
    main()
