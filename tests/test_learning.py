"""Learning checks with the thesis's settings: short ones by default, long ones marked slow."""

import numpy as np
import pytest
from stable_baselines3.common.env_util import make_vec_env
from torch import nn

from sb3_pg import TRPO, VanillaPG
from sb3_pg.common.callbacks import StopTrainingOnIterations

MLP32_ELU = dict(net_arch=dict(pi=[32], vf=[32]), activation_fn=nn.ELU)
MLP64_ELU = dict(net_arch=dict(pi=[64, 64], vf=[64, 64]), activation_fn=nn.ELU)


def average_return(model):
    return float(np.mean([ep["r"] for ep in model.ep_info_buffer]))


@pytest.mark.e2e
def test_vanilla_adam_improves_cartpole_clearly():
    # Fig. 2.6 settings, 30 of its 100 iterations; a random policy averages about 22
    env = make_vec_env("CartPole-v0", n_envs=8, seed=0)
    model = VanillaPG("MlpPolicy", env, n_steps=250, learning_rate=1e-2, gamma=0.99, gae_lambda=0.97, seed=0,
                      policy_kwargs=MLP64_ELU)
    model.learn(30 * 2000)
    assert average_return(model) > 150


@pytest.mark.e2e
def test_trpo_improves_cartpole_clearly():
    # Table 4.2 settings, 60 of its 100 iterations
    env = make_vec_env("CartPole-v0", n_envs=8, seed=0)
    model = TRPO("MlpPolicy", env, n_steps=250, target_kl=0.001, gamma=0.99, gae_lambda=0.97, seed=0, policy_kwargs=MLP32_ELU)
    model.learn(60 * 2000)
    assert average_return(model) > 150


@pytest.mark.slow
def test_trpo_linear_policy_gets_positive_return_on_mountain_car():
    # Table 4.2: Linear policy, 20-episode batches, 10 envs, delta 0.001, no GAE, 100 iterations
    env = make_vec_env("MountainCarContinuous-v0", n_envs=10, seed=0)
    model = TRPO(
        "MlpPolicy", env, batch_episodes=20, target_kl=0.001, gamma=1.0, gae_lambda=1.0, seed=0,
        policy_kwargs=dict(net_arch=dict(pi=[], vf=[20]), activation_fn=nn.Tanh),
    )
    stop = StopTrainingOnIterations(100)
    model.learn(10**9, callback=stop)
    assert model._n_updates == 100
    assert average_return(model) > 0
