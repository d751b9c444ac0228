"""The critic fitters against hand-written loops."""

import torch as th
import torch.nn.functional as F
from gymnasium import spaces
from stable_baselines3.common.policies import ActorCriticPolicy

from sb3_pg.common.critic import fit_minibatch_adam, make_adam
from sb3_pg.common.policy_parts import critic_parameters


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


def test_make_adam_steps_as_torch_adam():
    # Fused or not (as this torch build allows), the same updates as torch's plain Adam
    th.manual_seed(0)
    start, target = th.randn(5), th.randn(5)
    ours, plain = th.nn.Parameter(start.clone()), th.nn.Parameter(start.clone())
    optimizers = [make_adam([ours], lr=0.1), th.optim.Adam([plain], lr=0.1)]
    assert isinstance(optimizers[0], th.optim.Adam) and optimizers[0].param_groups[0]["lr"] == 0.1
    for _ in range(5):
        for param, optimizer in zip((ours, plain), optimizers, strict=True):
            optimizer.zero_grad()
            ((param - target) ** 2).sum().backward()
            optimizer.step()
    th.testing.assert_close(ours.detach(), plain.detach(), atol=1e-6, rtol=1e-5)
    assert not th.equal(ours.detach(), start)
