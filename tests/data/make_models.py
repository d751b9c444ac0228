"""Save a small model of each algorithm with the code before the split (test data for loading)."""
import json
import sys

import numpy as np
from stable_baselines3.common.env_util import make_vec_env

from sb3_pg import NPG, TRPO, VanillaPG

out = sys.argv[1]
record = {}
for algo, kwargs in ((VanillaPG, dict(value_fitter="adam", critic_learning_rate=3e-3)), (NPG, dict(target_kl=0.01)),
                     (TRPO, dict(critic_time_feature=True))):
    env = make_vec_env("Pendulum-v1", n_envs=2, seed=0)
    model = algo("MlpPolicy", env, n_steps=32, seed=0, policy_kwargs=dict(net_arch=[8]), **kwargs)
    model.learn(128)
    model.save(f"{out}/{algo.__name__}_before_split.zip")
    obs = np.linspace(-1, 1, 5 * 3, dtype=np.float32).reshape(5, 3)
    record[algo.__name__] = dict(obs=obs.tolist(), actions=model.predict(obs, deterministic=True)[0].tolist(),
                                 num_timesteps=model.num_timesteps, n_updates=model._n_updates)
json.dump(record, open(f"{out}/before_split.json", "w"), indent=1)
print(record)
