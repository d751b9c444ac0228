"""Shared maths against independent computations: explicit Fisher, linalg.solve, KL bounds."""

import gymnasium as gym
import pytest
import torch as th
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.utils import FloatSchedule
from torch.nn.utils.stateless import _reparametrize_module

from sb3_pg.common.natural_gradient import (
    FisherVectorProduct,
    assign_flat_parameters,
    backtracking_line_search,
    conjugate_gradient,
    flat_grad,
    flat_parameters,
)
from sb3_pg.common.policy_parts import actor_parameters, critic_parameters, distribution_inputs, kl_per_state, torch_distribution

ACTION_SPACES = {
    "categorical": (gym.spaces.Discrete(3), False),
    "diag_gaussian": (gym.spaces.Box(-1, 1, (2,)), False),
    "gsde": (gym.spaces.Box(-1, 1, (2,)), True),
    "multi_categorical": (gym.spaces.MultiDiscrete([2, 3]), False),
    "bernoulli": (gym.spaces.MultiBinary(2), False),
}


def tiny_policy(action_space, use_sde=False, seed=0):
    th.manual_seed(seed)
    policy = ActorCriticPolicy(gym.spaces.Box(-1, 1, (3,)), action_space, FloatSchedule(1e-3), net_arch=[4], use_sde=use_sde)
    if use_sde:
        policy.reset_noise(1)
    # Move log std away from 0 so that the Gaussian blocks are not trivially constant
    with th.no_grad():
        if hasattr(policy, "log_std"):
            policy.log_std.add_(0.3)
    return policy


def explicit_fisher(policy, params, obs):
    """Hessian of the mean KL at theta_old, by torch.autograd.functional.hessian."""
    with th.no_grad():
        old = torch_distribution(policy, distribution_inputs(policy, obs))
    names = {id(p): name for name, p in policy.named_parameters()}

    def mean_kl(flat):
        pieces, offset = {}, 0
        for p in params:
            pieces[names[id(p)]] = flat[offset : offset + p.numel()].view_as(p)
            offset += p.numel()
        with _reparametrize_module(policy, pieces):
            new = torch_distribution(policy, distribution_inputs(policy, obs))
        return kl_per_state(old, new).mean()

    return th.autograd.functional.hessian(mean_kl, flat_parameters(params))


@pytest.mark.parametrize("name", list(ACTION_SPACES))
def test_fisher_vector_product_equals_explicit_fisher(name):
    action_space, use_sde = ACTION_SPACES[name]
    policy = tiny_policy(action_space, use_sde)
    obs = th.randn(7, 3)
    params = actor_parameters(policy)
    damping = 0.05
    fvp = FisherVectorProduct(policy, params, obs, damping=damping)
    n = sum(p.numel() for p in params)
    by_columns = th.stack([fvp(e) for e in th.eye(n)], dim=1)
    expected = explicit_fisher(policy, params, obs) + damping * th.eye(n)
    assert expected.abs().max() > 0.1
    th.testing.assert_close(by_columns, expected, atol=1e-5, rtol=1e-4)
    v = th.randn(n)
    th.testing.assert_close(fvp(v), expected @ v, atol=1e-5, rtol=1e-4)


def test_actor_and_critic_parameters_partition_the_policy():
    policy = tiny_policy(gym.spaces.Box(-1, 1, (2,)))
    actor, critic = actor_parameters(policy), critic_parameters(policy)
    assert not {id(p) for p in actor} & {id(p) for p in critic}
    assert {id(p) for p in actor} | {id(p) for p in critic} == {id(p) for p in policy.parameters()}
    assert any(p is policy.log_std for p in actor)
    assert all(any(p is q for q in critic) for p in policy.value_net.parameters())


def test_flat_grad_matches_per_parameter_gradients():
    policy = tiny_policy(gym.spaces.Discrete(3))
    params = actor_parameters(policy)
    obs = th.randn(5, 3)
    out = distribution_inputs(policy, obs)[0].pow(2).sum()
    flat = flat_grad(out, params, retain_graph=True)
    per_param = th.cat([th.autograd.grad(out, p, retain_graph=True)[0].reshape(-1) for p in params])
    th.testing.assert_close(flat, per_param)


def test_conjugate_gradient_matches_linalg_solve_on_random_spd():
    gen = th.Generator().manual_seed(1)
    a = th.randn(12, 12, generator=gen, dtype=th.float64)
    matrix = a @ a.T + 0.5 * th.eye(12, dtype=th.float64)
    b = th.randn(12, generator=gen, dtype=th.float64)
    result = conjugate_gradient(lambda v: matrix @ v, b, max_iter=50, residual_tol=1e-20)
    th.testing.assert_close(result.solution, th.linalg.solve(matrix, b))
    assert result.residual_norm < 1e-8
    assert result.iterations <= 13  # exact arithmetic needs at most n steps


def test_conjugate_gradient_matches_solve_on_damped_fisher():
    policy = tiny_policy(gym.spaces.Box(-1, 1, (2,)))
    params = actor_parameters(policy)
    obs = th.randn(9, 3)
    fvp = FisherVectorProduct(policy, params, obs, damping=0.1)
    n = sum(p.numel() for p in params)
    matrix = explicit_fisher(policy, params, obs) + 0.1 * th.eye(n)
    b = th.randn(n)
    result = conjugate_gradient(fvp, b, max_iter=200, residual_tol=1e-12)
    th.testing.assert_close(result.solution, th.linalg.solve(matrix, b), atol=1e-4, rtol=1e-3)


def test_conjugate_gradient_respects_iteration_cap_and_starts_at_zero():
    matrix = th.diag(th.arange(1.0, 11.0))
    b = th.ones(10)
    state = th.random.get_rng_state()
    result = conjugate_gradient(lambda v: matrix @ v, b, max_iter=3)
    assert result.iterations == 3
    assert result.residual_norm > 1e-3
    assert th.equal(state, th.random.get_rng_state())  # no random start
    with pytest.raises(ValueError, match="max_iter"):
        conjugate_gradient(lambda v: v, b, max_iter=0)


def _line_search_setup(seed=0):
    policy = tiny_policy(gym.spaces.Discrete(3), seed=seed)
    params = actor_parameters(policy)
    obs = th.randn(64, 3)
    with th.no_grad():
        old = torch_distribution(policy, distribution_inputs(policy, obs))
        actions = old.sample()
        old_log_prob = old.log_prob(actions)
    advantages = th.randn(64)

    def surrogate():
        dist = torch_distribution(policy, distribution_inputs(policy, obs))
        return (th.exp(dist.log_prob(actions) - old_log_prob) * advantages).mean(), kl_per_state(old, dist).mean()

    objective, _ = surrogate()
    gradient = flat_grad(objective, params)

    def evaluate():
        with th.no_grad():
            value, kl = surrogate()
        return value.item() - objective.item(), kl.item()

    return params, gradient, evaluate


def test_line_search_rejects_a_direction_that_cannot_improve_and_restores_bit_for_bit():
    params, gradient, evaluate = _line_search_setup()
    before = [p.detach().clone() for p in params]
    # Against the gradient: the surrogate decreases to first order
    result = backtracking_line_search(params, -0.5 * gradient / gradient.norm(), gradient, evaluate, max_kl=10.0)
    assert not result.accepted
    assert result.improvement_ratio == 0.0
    assert th.equal(result.step, th.zeros_like(gradient))
    assert all(th.equal(p, q) for p, q in zip(params, before, strict=True))


def test_line_search_accepted_step_respects_kl_bound():
    params, gradient, evaluate = _line_search_setup(seed=3)
    theta_k = flat_parameters(params)
    max_kl = 1e-3
    # A step far too long for the trust region: the search must shrink it below the bound
    result = backtracking_line_search(params, 5.0 * gradient / gradient.norm(), gradient, evaluate, max_kl, max_iter=40)
    assert result.accepted and result.backtracks > 0
    improvement, kl = evaluate()
    assert kl <= max_kl
    assert kl == pytest.approx(result.kl)
    assert improvement >= 0.1 * float(gradient.dot(result.step))
    th.testing.assert_close(flat_parameters(params), theta_k + result.step)


def test_assign_flat_parameters_checks_size():
    params = actor_parameters(tiny_policy(gym.spaces.Discrete(3)))
    with pytest.raises(ValueError, match="elements"):
        assign_flat_parameters(params, th.zeros(3))
