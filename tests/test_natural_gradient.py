"""Shared maths against independent computations: explicit Fisher, linalg.solve, KL bounds."""

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3.common.policies import ActorCriticCnnPolicy, ActorCriticPolicy, MultiInputActorCriticPolicy
from stable_baselines3.common.utils import FloatSchedule

from sb3_pg.common.flat import assign_flat_parameters, flat_grad, flat_parameters
from sb3_pg.common.natural_gradient import FisherVectorProduct, backtracking_line_search, conjugate_gradient
from sb3_pg.common.policy_parts import actor_parameters, critic_parameters, distribution_inputs, kl_per_state, torch_distribution
from tests.helpers import MlpTrunk
from tests.oracles import closed_form_kl, explicit_fisher, fisher_oracle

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
    # exact arithmetic needs at most n = 12 steps; rounding costs a few more, how many depends on the
    # CPU's kernels (13 on an Intel Xeon, 14 on an AMD EPYC)
    assert result.iterations <= 16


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


IMAGE_SPACE = gym.spaces.Box(0, 255, (1, 36, 36), dtype=np.uint8)  # NatureCNN's smallest input


def _policy_with_trunk(kind, action_space, seed=0):
    th.manual_seed(seed)
    if kind == "cnn":
        return ActorCriticCnnPolicy(IMAGE_SPACE, action_space, FloatSchedule(1e-3), net_arch=[],
                                    features_extractor_kwargs=dict(features_dim=4))
    if kind == "multi_input":
        space = gym.spaces.Dict({"image": IMAGE_SPACE, "vector": gym.spaces.Box(-1, 1, (3,))})
        return MultiInputActorCriticPolicy(space, action_space, FloatSchedule(1e-3), net_arch=[4],
                                           features_extractor_kwargs=dict(cnn_output_dim=4))
    return ActorCriticPolicy(gym.spaces.Box(-1, 1, (3,)), action_space, FloatSchedule(1e-3), net_arch=[4],
                             features_extractor_class=MlpTrunk, features_extractor_kwargs=dict(features_dim=5),
                             share_features_extractor=kind == "shared_trunk")


def _observations(policy, n, seed=0):
    gen = th.Generator().manual_seed(seed)

    def sample(space):
        if isinstance(space, gym.spaces.Box) and space.dtype == np.uint8:
            return th.randint(0, 256, (n, *space.shape), generator=gen).float()
        return th.rand((n, *space.shape), generator=gen) * 2 - 1

    space = policy.observation_space
    return {key: sample(sub) for key, sub in space.spaces.items()} if isinstance(space, gym.spaces.Dict) else sample(space)


@pytest.mark.parametrize("kind", ["cnn", "multi_input", "shared_trunk", "separate_trunk"])
@pytest.mark.parametrize("action_space", [gym.spaces.Discrete(3), gym.spaces.Box(-1, 1, (2,))], ids=["discrete", "box"])
def test_fisher_vector_product_with_a_trunk_equals_the_oracle(kind, action_space):
    policy = _policy_with_trunk(kind, action_space)
    obs = _observations(policy, 5)
    params = actor_parameters(policy)
    trunk = list(policy.pi_features_extractor.parameters())
    assert trunk and all(any(p is q for q in params) for p in trunk)
    before = {name: (p, p.detach().clone()) for name, p in policy.named_parameters()}
    fvp = FisherVectorProduct(policy, params, obs, damping=0.0)
    names = {id(p): name for name, p in policy.named_parameters()}
    oracle, _ = fisher_oracle(policy, [names[id(p)] for p in params], obs)
    gen = th.Generator().manual_seed(1)
    for _ in range(3):
        v = th.randn(sum(p.numel() for p in params), generator=gen)
        expected = oracle(v)
        got = fvp(v)
        assert expected.norm() > 1e-3
        th.testing.assert_close(got, expected, atol=1e-5 * float(expected.abs().max()), rtol=1e-3)
        # The trunk's block of F v is not zero: the products reach the extractor's weights
        trunk_slice = slice(0, sum(p.numel() for p in trunk))
        assert got[trunk_slice].abs().max() > 0
    # The products leave the policy holding its own Parameters, unchanged and trainable
    for name, p in policy.named_parameters():
        original, value = before[name]
        assert p is original and isinstance(p, th.nn.Parameter) and p.requires_grad
        assert th.equal(p.detach(), value)


@pytest.mark.parametrize("kind", ["cnn", "multi_input", "shared_trunk", "separate_trunk"])
def test_actor_parameters_are_exactly_what_the_distribution_depends_on(kind):
    policy = _policy_with_trunk(kind, gym.spaces.Box(-1, 1, (2,)))
    obs = _observations(policy, 3)
    distribution = policy.get_distribution(obs).distribution
    output = distribution.loc.sum() + distribution.scale.sum()
    named = list(policy.named_parameters())
    grads = th.autograd.grad(output, [p for _, p in named], allow_unused=True)
    depends = {id(p) for (_, p), g in zip(named, grads, strict=True) if g is not None and g.abs().sum() > 0}
    assert {id(p) for p in actor_parameters(policy)} == depends
    # ... and the critic's are the rest
    assert {id(p) for p in critic_parameters(policy)} == {id(p) for _, p in named} - depends


@pytest.mark.parametrize("name", list(ACTION_SPACES))
def test_kl_per_state_equals_the_closed_form(name):
    action_space, use_sde = ACTION_SPACES[name]
    policy = tiny_policy(action_space, use_sde)
    obs = th.randn(6, 3)
    with th.no_grad():
        old = torch_distribution(policy, distribution_inputs(policy, obs))
        for p in actor_parameters(policy):
            p.add_(0.2 * th.randn_like(p))
        new = torch_distribution(policy, distribution_inputs(policy, obs))
    expected = closed_form_kl(old, new)
    assert expected.shape == (6,) and expected.min() > 0
    th.testing.assert_close(kl_per_state(old, new), expected, rtol=1e-4, atol=1e-7)


class ScaledTrunk(MlpTrunk):
    """A features extractor with a buffer beside its weights (as normalisation layers have)."""

    def __init__(self, observation_space, features_dim=5):
        super().__init__(observation_space, features_dim)
        self.register_buffer("scale", th.tensor(2.0))

    def forward(self, obs):
        return self.net(obs * self.scale)


def test_fisher_vector_product_with_an_extractor_that_has_buffers():
    th.manual_seed(0)
    policy = ActorCriticPolicy(gym.spaces.Box(-1, 1, (3,)), gym.spaces.Discrete(3), FloatSchedule(1e-3), net_arch=[4],
                               features_extractor_class=ScaledTrunk)
    obs = th.randn(6, 3)
    params = actor_parameters(policy)
    fvp = FisherVectorProduct(policy, params, obs, damping=0.0)
    n = sum(p.numel() for p in params)
    th.testing.assert_close(th.stack([fvp(e) for e in th.eye(n)], dim=1), explicit_fisher(policy, params, obs),
                            atol=1e-5, rtol=1e-4)


def test_fisher_vector_products_in_two_threads_at_once_give_the_one_thread_results():
    # torch's forward-mode AD is one dual level per process: Optuna's n_jobs=2 ran two products at once and
    # failed ("Nested forward mode AD is not supported") before the products took turns in it
    import threading

    from sb3_pg import TRPO
    from sb3_pg.common.natural_gradient import FisherVectorProduct
    from sb3_pg.common.policy_parts import actor_parameters

    models = [TRPO("MlpPolicy", "Pendulum-v1", seed=seed, policy_kwargs=dict(net_arch=[16])) for seed in (0, 1)]
    obs = th.randn(64, 3)
    products = [FisherVectorProduct(m.policy, actor_parameters(m.policy), obs, damping=0.1) for m in models]
    vectors = [th.randn(sum(p.numel() for p in actor_parameters(m.policy))) for m in models]
    alone = [product(vector) for product, vector in zip(products, vectors, strict=True)]
    results: dict[int, list[th.Tensor]] = {0: [], 1: []}
    errors: list[BaseException] = []
    start = threading.Barrier(2)

    def work(i: int) -> None:
        try:
            start.wait()
            for _ in range(300):
                results[i].append(products[i](vectors[i]))
        except BaseException as error:
            errors.append(error)

    threads = [threading.Thread(target=work, args=(i,)) for i in (0, 1)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    assert not errors, errors
    for i in (0, 1):
        assert all(th.equal(result, alone[i]) for result in results[i])
