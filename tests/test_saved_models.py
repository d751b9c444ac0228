"""Models saved before PolicyGradientBase was split (tests/data, saved by 854e5d4 with
tests/data/README.md's script) still load, act as they did, and train on."""

import json
from pathlib import Path

import numpy as np
import pytest
from stable_baselines3.common.env_util import make_vec_env

from sb3_pg import NPG, TRPO, VanillaPG

DATA = Path(__file__).parent / "data"
RECORDED = json.loads((DATA / "before_split.json").read_text())


@pytest.mark.parametrize("algo", [VanillaPG, NPG, TRPO], ids=lambda a: a.__name__)
def test_a_model_saved_before_the_split_loads_acts_and_trains(algo):
    recorded = RECORDED[algo.__name__]
    env = make_vec_env("Pendulum-v1", n_envs=2, seed=1)
    model = algo.load(DATA / f"{algo.__name__}_before_split.zip", env=env)
    actions, _ = model.predict(np.array(recorded["obs"], dtype=np.float32), deterministic=True)
    # Recorded on another CPU: its matrix kernels may round the last float32 bit differently (seen:
    # 7e-9 on an AMD EPYC against the Intel Xeon that recorded them); a wrong weight moves far more
    np.testing.assert_allclose(actions, np.array(recorded["actions"], dtype=np.float32), rtol=1e-6, atol=1e-7)
    assert model.num_timesteps == recorded["num_timesteps"] and model._n_updates == recorded["n_updates"]
    # The saved settings, and the optimizers' state (saved under their old names), in use
    if algo is VanillaPG:
        assert model.value_fitter == "adam" and model.critic_optimizer.param_groups[0]["lr"] == pytest.approx(3e-3)
        assert model.policy.optimizer.state_dict()["state"]
    if algo is NPG:
        assert model.target_kl == 0.01
    if algo is TRPO:
        assert model.critic_time_feature and model.episode_clock.time_limit == 200
    model.learn(128, reset_num_timesteps=False)
    assert model.num_timesteps == recorded["num_timesteps"] + 128 and model._n_updates == recorded["n_updates"] + 2
