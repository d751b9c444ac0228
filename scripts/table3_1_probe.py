"""
Table 3.1 candidates: the mean KL after one NPG update (alpha = beta) on MountainCarContinuous-v0
with the thesis entry's settings (zoo_hyperparams/thesis/table3_1.yml), varying one thing:
the policy architecture, the baseline's time input, or the step (plain ``beta * x``, or the
natural gradient handed to Adam as its gradient, as the thesis's code allowed: Adam's first step
is ``beta * x / |x|``). Prints the mean and per-seed KL for beta 0.1 and 0.6::

    python scripts/table3_1_probe.py --arch linear --seeds 3
    python scripts/table3_1_probe.py --step adam --seeds 3
    python scripts/table3_1_probe.py --no-time-feature --seeds 3
"""

import argparse

import numpy as np
import torch as th
from stable_baselines3.common.env_util import make_vec_env
from torch import nn

from sb3_pg import NPG
from sb3_pg.common.callbacks import StopTrainingOnIterations
from sb3_pg.common.flat import assign_flat_parameters, flat_parameters


class AdamFirstStepNPG(NPG):
    """NPG whose step is torch Adam's first step with the natural gradient as the gradient."""

    def _step_along(self, batch, direction, fisher_vector_product):
        step_size = self._step_size()
        assign_flat_parameters(batch.params, flat_parameters(batch.params) + step_size * direction / (direction.abs() + 1e-8))
        return {"step_size": step_size}


ARCHITECTURES = {"mlp32": dict(net_arch=dict(pi=[32], vf=[32]), activation_fn=nn.ELU),
                 "linear": dict(net_arch=dict(pi=[], vf=[20]), activation_fn=nn.Tanh),
                 "mlp64": dict(net_arch=dict(pi=[64, 64], vf=[64, 64]), activation_fn=nn.ELU)}


def first_update_kl(algo: type[NPG], beta: float, seed: int, arch: str, time_feature: bool) -> float:
    env = make_vec_env("MountainCarContinuous-v0", n_envs=10, seed=seed)
    model = algo("MlpPolicy", env, learning_rate=beta, seed=seed, batch_episodes=20, gamma=1.0, gae_lambda=1.0,
                 clip_actions=False, bootstrap_time_limits=False, critic_time_feature=time_feature, value_target_mixing=0.1,
                 cg_damping=1e-3, cg_max_steps=10, fisher_sample_fraction=0.4, policy_kwargs=ARCHITECTURES[arch])
    # No dump (log_interval=None): the one update's values stay in the logger
    model.learn(10**6, callback=StopTrainingOnIterations(1), log_interval=None)
    return float(model.logger.name_to_value["train/kl_divergence"])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--arch", choices=sorted(ARCHITECTURES), default="mlp32")
    parser.add_argument("--step", choices=["plain", "adam"], default="plain")
    parser.add_argument("--no-time-feature", action="store_true")
    parser.add_argument("--seeds", type=int, default=3)
    args = parser.parse_args()
    th.set_num_threads(1)
    algo = AdamFirstStepNPG if args.step == "adam" else NPG
    for beta in (0.1, 0.6):
        kls = [first_update_kl(algo, beta, seed, args.arch, not args.no_time_feature) for seed in range(args.seeds)]
        print(f"{args.step} {args.arch} time_feature={not args.no_time_feature} beta {beta}: mean {np.mean(kls):.4f}, "
              f"per seed {' '.join(f'{k:.4f}' for k in kls)}", flush=True)


if __name__ == "__main__":
    main()
