"""VanillaPG against hand computations: REINFORCE gradient, episode batches, R^gamma targets."""

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.env_util import make_vec_env

from sb3_pg import VanillaPG
from sb3_pg.common.flat import flat_parameters
from sb3_pg.common.policy_parts import actor_parameters
from tests.helpers import collect_one_rollout


def test_policy_gradient_equals_hand_computed_reinforce_gradient():
    model = collect_one_rollout(VanillaPG("MlpPolicy", "CartPole-v1", n_steps=16, seed=0, policy_kwargs=dict(net_arch=[4])))
    data = next(model.rollout_buffer.get(batch_size=None))
    batch, _ = model._policy_batch(data)
    params = actor_parameters(model.policy)
    # Sample by sample: (1/N) sum_n A_n grad log pi(a_n | s_n)
    expected = th.zeros_like(batch.gradient)
    for obs, action, advantage in zip(data.observations, data.actions, data.advantages, strict=True):
        logits = model.policy.action_net(model.policy.mlp_extractor.policy_net(obs[None]))
        log_prob = th.log_softmax(logits, dim=-1)[0, int(action.item())]
        grads = th.autograd.grad(log_prob, params)
        expected += advantage * th.cat([g.reshape(-1) for g in grads])
    expected /= len(data.advantages)
    th.testing.assert_close(batch.gradient, expected, atol=1e-6, rtol=1e-5)


def test_sgd_step_moves_actor_by_learning_rate_times_gradient():
    model = collect_one_rollout(
        VanillaPG("MlpPolicy", "CartPole-v1", n_steps=16, seed=0, learning_rate=0.05,
                  policy_kwargs=dict(optimizer_class=th.optim.SGD))
    )
    data = next(model.rollout_buffer.get(batch_size=None))
    batch, _ = model._policy_batch(data)
    before = flat_parameters(batch.params)
    assert model._policy_step(batch) == {"step_size": 0.05}
    th.testing.assert_close(flat_parameters(batch.params), before + 0.05 * batch.gradient)


@pytest.mark.parametrize("n_envs, m", [(1, 3), (4, 6), (8, 5), (3, 2)])
def test_episode_batch_holds_exactly_m_whole_episodes(n_envs, m):
    env = make_vec_env("CartPole-v1", n_envs=n_envs, seed=0)
    model = VanillaPG("MlpPolicy", env, batch_episodes=m, seed=0, stats_window_size=1000)
    model._setup_learn(10**6, None)
    for _ in range(2):  # the second batch starts after envs were left mid-episode
        n_seen = len(model.ep_info_buffer)
        steps_before = model.num_timesteps
        env_steps_before = sum(env.env_method("get_total_steps"))  # the Monitors' own count
        assert model.collect_rollouts(env, model._init_callback(None), model.rollout_buffer, model.n_steps)
        buffer = model.rollout_buffer
        starts = buffer.episode_starts.flatten().astype(bool)
        assert starts[0] and starts.sum() == m
        lengths = np.diff(np.append(np.flatnonzero(starts), buffer.buffer_size))
        # The episodes in the batch are those the Monitor saw complete, whole, in this rollout
        recorded = [ep["l"] for ep in list(model.ep_info_buffer)[n_seen:]]
        assert sorted(lengths.tolist()) == sorted(recorded)
        assert buffer.buffer_size == sum(recorded)
        # num_timesteps counts every env step, discarded ones included, and the discarded ones are logged
        env_steps = sum(env.env_method("get_total_steps")) - env_steps_before
        assert model.num_timesteps - steps_before == env_steps
        assert model.logger.name_to_value["rollout/discarded_steps"] == env_steps - buffer.buffer_size
        model.train()


def test_discounted_return_target_is_thesis_r_gamma():
    gamma = 0.9
    env = make_vec_env("CartPole-v1", n_envs=1, seed=0)
    model = collect_one_rollout(VanillaPG("MlpPolicy", env, n_steps=64, gamma=gamma, gae_lambda=0.5, seed=0))
    buffer = model.rollout_buffer
    rewards, starts, values = buffer.rewards[:, 0], buffer.episode_starts[:, 0], buffer.values[:, 0]
    with th.no_grad():
        last_value = model.policy.predict_values(th.as_tensor(model._last_obs)).item()
    # R_t = r_t + gamma R_{t+1} within an episode; bootstrapped with V at the cut
    expected = np.zeros(64)
    next_return = 0.0 if model._last_episode_starts[0] else last_value
    for t in reversed(range(64)):
        if t < 63 and starts[t + 1]:
            next_return = 0.0
        expected[t] = rewards[t] + gamma * next_return
        next_return = expected[t]
    np.testing.assert_allclose(buffer.returns[:, 0], expected, rtol=1e-5)
    # Advantages stay GAE(gamma, 0.5), not R - V
    assert not np.allclose(buffer.advantages[:, 0], expected - values)


def test_lambda_return_target_is_sb3s():
    model = collect_one_rollout(
        VanillaPG("MlpPolicy", "CartPole-v1", n_steps=32, gae_lambda=0.5, value_target="lambda_return", seed=0)
    )
    buffer = model.rollout_buffer
    np.testing.assert_allclose(buffer.returns, buffer.advantages + buffer.values)


def test_policy_optimizer_covers_the_actor_only_and_follows_policy_kwargs():
    policy_kwargs = dict(optimizer_class=th.optim.SGD, optimizer_kwargs=dict(momentum=0.5))
    model = VanillaPG("MlpPolicy", "CartPole-v1", policy_kwargs=policy_kwargs)
    assert isinstance(model.policy.optimizer, th.optim.SGD)
    assert model.policy.optimizer.param_groups[0]["momentum"] == 0.5
    optimized = {id(p) for group in model.policy.optimizer.param_groups for p in group["params"]}
    assert optimized == {id(p) for p in actor_parameters(model.policy)}


def test_harmonic_schedule_sets_the_step_size_each_iteration():
    model = VanillaPG("MlpPolicy", "CartPole-v1", n_steps=32, learning_rate=0.5, step_schedule="harmonic", schedule_delta=2,
                      seed=0)
    sizes = []
    for _ in range(5):
        model.learn(32, reset_num_timesteps=False)
        sizes.append(model.policy.optimizer.param_groups[0]["lr"])
    assert sizes == pytest.approx([0.5, 0.5, 0.25, 0.25, 0.5 / 3])


def test_bad_max_grad_norm():
    with pytest.raises(ValueError, match="max_grad_norm"):
        VanillaPG("MlpPolicy", "CartPole-v1", max_grad_norm=0.0)
