"""The critic fitters against hand-written loops."""

import torch as th
import torch.nn.functional as F
from gymnasium import spaces
from stable_baselines3.common.policies import ActorCriticPolicy

from sb3_pg.common.policy_parts import critic_parameters
from sb3_pg.common.value_fitting import fit_minibatch_adam, make_adam


def _policy(seed: int) -> ActorCriticPolicy:
    th.manual_seed(seed)
    return ActorCriticPolicy(spaces.Box(-1, 1, (3,)), spaces.Discrete(2), lambda _: 1e-3, net_arch=[8])


def test_minibatch_adam_is_epochs_of_shuffled_minibatches_with_adam():
    obs, targets = th.randn(50, 3), th.randn(50)
    ours, reference = _policy(0), _policy(0)

    th.manual_seed(1)
    optimizer = make_adam(critic_parameters(ours), lr=1e-2)
    fit_minibatch_adam(ours, optimizer, obs, targets, n_epochs=3, batch_size=16)

    # By hand: per epoch one permutation, minibatches of 16, 16, 16, 2; plain (unfused) Adam
    th.manual_seed(1)
    plain = th.optim.Adam(critic_parameters(reference), lr=1e-2)
    steps = 0
    for _ in range(3):
        order = th.randperm(50)
        for start in range(0, 50, 16):
            rows = order[start:start + 16]
            plain.zero_grad()
            F.mse_loss(reference.predict_values(obs[rows]).flatten(), targets[rows]).backward()
            plain.step()
            steps += 1
    assert steps == 12
    for mine, theirs in zip(critic_parameters(ours), critic_parameters(reference), strict=True):
        assert th.allclose(mine, theirs, atol=1e-6)
    # The actor's parameters are not touched
    for mine, theirs in zip(ours.action_net.parameters(), reference.action_net.parameters(), strict=True):
        assert th.equal(mine, theirs)


def test_make_adam_is_fused_on_cpu_from_torch_2_4():
    optimizer = make_adam([th.nn.Parameter(th.zeros(3))], lr=0.1)
    major, minor = (int(part) for part in th.__version__.split(".")[:2])
    assert optimizer.defaults["fused"] is ((major, minor) >= (2, 4))
