"""
The eigenvalues of the Fisher matrix of the thesis's Linear MountainCarContinuous-v0 policy on
one 20-episode batch (seed 0, raw actions), from the explicit Fisher of ``tests/oracles.py``
(``J^T H J``, built independently of the algorithms' Fisher-vector products)::

    PYTHONPATH=. python scripts/fisher_eigenvalues.py

They say how a damping compares with the curvature the natural step sees (docs/benchmarks.md).
"""

import numpy as np
import torch as th
from stable_baselines3.common.env_util import make_vec_env
from torch import nn

from sb3_pg import TRPO
from tests.helpers import collect_one_rollout
from tests.oracles import fisher_oracle

th.set_num_threads(1)
env = make_vec_env("MountainCarContinuous-v0", n_envs=10, seed=0)
model = collect_one_rollout(TRPO("MlpPolicy", env, batch_episodes=20, gamma=1.0, gae_lambda=1.0, seed=0, clip_actions=False,
                                 policy_kwargs=dict(net_arch=dict(pi=[], vf=[20]), activation_fn=nn.Tanh)))
obs = th.as_tensor(model.rollout_buffer.observations.reshape(-1, 2))
names = [name for name, _ in model.policy.named_parameters() if name.startswith("action_net") or name == "log_std"]
_, fisher = fisher_oracle(model.policy, names, obs)
print("parameters:", names)
print("Fisher eigenvalues:", np.linalg.eigvalsh(fisher.numpy()))
