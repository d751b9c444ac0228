"""
MaskableVanillaPG, MaskableNPG and MaskableTRPO against independent oracles: the env's own record
of the actions it received, the closed-form renormalised categorical, the explicit Fisher of the
masked distributions, and one TRPO update assembled by hand.
"""

import numpy as np
import pytest
import torch as th
from sb3_contrib.common.maskable.buffers import MaskableRolloutBuffer
from sb3_contrib.common.maskable.callbacks import MaskableEvalCallback
from sb3_contrib.common.maskable.evaluation import evaluate_policy
from sb3_contrib.common.maskable.policies import MaskableActorCriticPolicy
from sb3_contrib.common.wrappers import ActionMasker
from stable_baselines3.common.buffers import RolloutBuffer
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_pg import TRPO, MaskableNPG, MaskableTRPO, MaskableVanillaPG
from sb3_pg.common.flat import flat_parameters
from sb3_pg.common.masking import MaskedObservations
from sb3_pg.common.policy_parts import observation_rows
from tests.helpers import MlpTrunk, collect_one_rollout
from tests.masked_envs import MaskRecordingEnv
from tests.oracles import explicit_fisher

ALGOS = [MaskableVanillaPG, MaskableNPG, MaskableTRPO]
KINDS = ["discrete", "multidiscrete", "multibinary"]
ROLLOUTS = {"batched": {}, "episodes": {"batch_episodes": 3}, "sb3": {"batched_rollout": False}}


def _vec_env(kind="discrete", observation="vector", n_envs=2, seed=0):
    return make_vec_env(MaskRecordingEnv, n_envs=n_envs, seed=seed, env_kwargs=dict(kind=kind, observation=observation),
                        vec_env_cls=DummyVecEnv)


def _envs(vec_env):
    return [e.unwrapped for e in vec_env.envs]


def _tiny(algo, env, **kwargs):
    return algo("MlpPolicy", env, n_steps=16, seed=0, policy_kwargs=dict(net_arch=[8]), **kwargs)


@pytest.mark.parametrize("rollout", ROLLOUTS)
@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("algo", ALGOS)
def test_no_invalid_action_reaches_the_env_in_training_or_predict(algo, kind, rollout):
    env = _vec_env(kind)
    model = _tiny(algo, env, **ROLLOUTS[rollout])
    model.learn(160)
    received = sum(len(e.actions) for e in _envs(env))
    assert received >= 160 and sum(e.invalid for e in _envs(env)) == 0
    # predict with the env's masks, sampled and deterministic
    obs = env.reset()
    for step in range(60):
        masks = np.stack(env.env_method("action_masks"))
        actions, _ = model.predict(obs, action_masks=masks, deterministic=step % 2 == 0)
        obs, *_ = env.step(actions)
    assert sum(e.invalid for e in _envs(env)) == 0


@pytest.mark.parametrize("algo", ALGOS)
def test_without_masks_the_same_agent_does_send_invalid_actions(algo):
    # use_masking=False trains as the unmasked algorithm: the recording env then sees invalid actions
    env = _vec_env("discrete")
    _tiny(algo, env).learn(160, use_masking=False)
    assert sum(e.invalid for e in _envs(env)) > 0


def _masked_batch(algo, kind, **kwargs):
    model = _tiny(algo, _vec_env(kind), **kwargs)
    collect_one_rollout(model)
    data = next(model.rollout_buffer.get(batch_size=None))
    batch, logs = model._policy_batch(data)
    return model, data, batch, logs


def _renormalised_log_probs(policy, obs, masks, sizes):
    """
    Each sub-action's categorical renormalised over its valid actions, ``log p_i = z_i -
    log sum_{j valid} e^{z_j}`` (``-inf`` where invalid), from the raw logits of sb3-contrib's
    policy (no masks), with a graph to the parameters.
    """
    built = policy.get_distribution(obs)
    parts = built.distributions if getattr(built, "distributions", None) else [built.distribution]
    log_probs, start = [], 0
    for part, size in zip(parts, sizes, strict=True):
        valid = masks[:, start:start + size]
        start += size
        log_probs.append(th.where(valid, part.logits, th.full_like(part.logits, -th.inf)).log_softmax(-1))
    return log_probs


def _closed_form(policy, obs, masks, actions, sizes):
    """log pi(a|s) and the entropy of the renormalised categoricals, and their log-probabilities."""
    actions = actions.reshape(len(masks), -1).long()
    log_probs = _renormalised_log_probs(policy, obs, masks, sizes)
    log_prob = sum(lp.gather(1, actions[:, i:i + 1]).squeeze(1) for i, lp in enumerate(log_probs))
    entropy = -sum(th.where(lp > -th.inf, lp.exp() * lp, th.zeros_like(lp)).sum(-1) for lp in log_probs)
    return log_prob, entropy, log_probs


def _closed_form_kl(old_log_probs, new_log_probs):
    """Mean over states of KL(old || new), summed over sub-actions, over the valid actions only."""
    return sum(th.where(o > -th.inf, o.exp() * (o - n), th.zeros_like(o)).sum(-1)
               for o, n in zip(old_log_probs, new_log_probs, strict=True)).mean()


@pytest.mark.parametrize("kind", KINDS)
def test_log_probabilities_entropy_and_kl_are_those_of_the_renormalised_categorical(kind):
    model, data, batch, logs = _masked_batch(MaskableTRPO, kind)
    sizes = MaskRecordingEnv(kind).sizes
    masks = data.action_masks.bool()
    assert not masks.all(), "the batch must have invalid actions"
    with th.no_grad():
        log_prob, entropy, log_probs_k = _closed_form(model.policy, data.observations, masks, data.actions, sizes)
    th.testing.assert_close(batch.old_log_prob, log_prob, atol=1e-5, rtol=1e-5)
    assert logs["entropy"] == pytest.approx(float(entropy.mean()), rel=1e-5)
    # The rollout's stored log-probabilities are the masked ones too
    th.testing.assert_close(data.old_log_prob, log_prob, atol=1e-5, rtol=1e-5)
    # Move the actor; the KL the line search measures is KL(pi_k || pi) over the valid actions
    with th.no_grad():
        for p in batch.params:
            p.add_(0.05 * th.randn_like(p))
        _, _, log_probs = _closed_form(model.policy, data.observations, masks, data.actions, sizes)
    _, kl = model._surrogate_and_kl(batch)
    assert kl == pytest.approx(float(_closed_form_kl(log_probs_k, log_probs)), rel=1e-4)
    assert kl > 0


@pytest.mark.parametrize("kind", KINDS)
def test_fisher_vector_product_equals_the_explicit_fisher_of_the_masked_distributions(kind):
    model, data, batch, _ = _masked_batch(MaskableNPG, kind, cg_damping=0.0)
    fisher = explicit_fisher(model.policy, batch.params, data.observations, data.action_masks)
    fvp, _, _ = model._natural_direction(batch)
    vectors = th.randn(4, len(batch.gradient), generator=th.Generator().manual_seed(1))
    for v in vectors:
        th.testing.assert_close(fvp(v), fisher @ v, atol=1e-5, rtol=1e-4)
    # and differs from the unmasked distributions' Fisher: the masks are in it
    unmasked = explicit_fisher(model.policy, batch.params, data.observations)
    assert not th.allclose(unmasked, fisher, atol=1e-4)


def test_fisher_subsampling_takes_the_masks_of_the_same_rows():
    model, data, batch, _ = _masked_batch(MaskableNPG, "discrete", sub_sampling_factor=3)
    states = model._fisher_states(batch.observations)
    assert isinstance(states, MaskedObservations)
    th.testing.assert_close(states.observations, data.observations[::3])
    assert th.equal(states.action_masks, data.action_masks.bool()[::3])
    assert th.equal(observation_rows(batch.observations, th.tensor([2, 0])).action_masks, data.action_masks.bool()[[2, 0]])


def test_one_masked_trpo_update_equals_a_hand_assembled_update():
    kwargs = dict(target_kl=0.01, cg_damping=0.1, cg_max_steps=500, cg_residual_tol=1e-16, line_search_max_iter=10)
    model = _tiny(MaskableTRPO, _vec_env("multidiscrete"), **kwargs)
    collect_one_rollout(model)
    data = next(model.rollout_buffer.get(batch_size=None))
    # The actor's parameters, taken by module here: features extractor, policy MLP, action net
    policy = model.policy
    params = [*policy.pi_features_extractor.parameters(), *policy.mlp_extractor.policy_net.parameters(),
              *policy.action_net.parameters()]
    theta_k = flat_parameters(params).clone()
    masks, sizes, advantages = data.action_masks.bool(), [3, 4], data.advantages

    def at(flat):
        """The closed-form (log pi(a|s), log-probabilities) with the actor at ``flat``."""
        offset = 0
        with th.no_grad():
            for p in params:
                p.copy_(flat[offset:offset + p.numel()].view_as(p))
                offset += p.numel()
        log_prob, _, log_probs = _closed_form(policy, data.observations, masks, data.actions, sizes)
        return log_prob, log_probs

    # Thesis eq. 2.2 by plain autograd, the explicit masked Fisher, a direct solve, eq. 4.13's scale
    log_prob_k, log_probs_k = at(theta_k)
    gradient = th.cat([g.reshape(-1) for g in th.autograd.grad((advantages * log_prob_k).mean(), params)])
    damped = explicit_fisher(policy, params, data.observations, data.action_masks) + 0.1 * th.eye(len(gradient))
    direction = th.linalg.solve(damped, gradient)
    full_step = (2 * 0.01 / (direction @ damped @ direction)).sqrt() * direction
    # Algorithm 4's search: the first 0.8^i of the step with enough gain and KL <= target
    expected = None
    with th.no_grad():
        for i in range(10):
            step = 0.8**i * full_step
            log_prob, log_probs = at(theta_k + step)
            gain = ((th.exp(log_prob - log_prob_k) - 1) * advantages).mean()
            if _closed_form_kl(log_probs_k, log_probs) <= 0.01 and gain >= 0.1 * (gradient @ step):
                expected = theta_k + step
                break
    assert expected is not None, "the hand search accepts a step on this batch"
    at(theta_k)
    model.train()
    th.testing.assert_close(flat_parameters(params), expected, atol=2e-5, rtol=1e-3)


@pytest.mark.parametrize("kind", ["discrete", "multidiscrete"])
def test_batched_rollout_gives_the_batch_of_sb3_contribs_per_step_rollout(kind):
    # The same random numbers: actions, masks, values and log-probabilities agree (Discrete: the
    # fast path, masked logits sampled as torch's Categorical; MultiDiscrete: sb3-contrib's distribution)
    buffers = []
    for batched in (True, False):
        model = _tiny(MaskableTRPO, _vec_env(kind), batched_rollout=batched)
        collect_one_rollout(model)
        buffers.append(model.rollout_buffer)
    ours, theirs = buffers
    assert np.array_equal(ours.actions, theirs.actions) and np.array_equal(ours.action_masks, theirs.action_masks)
    np.testing.assert_allclose(ours.log_probs, theirs.log_probs, atol=1e-5)
    np.testing.assert_allclose(ours.values, theirs.values, atol=1e-5)


@pytest.mark.parametrize("policy_kind", ["mlp", "cnn", "multi_input", "custom_extractor", "separate_extractors"])
@pytest.mark.parametrize("algo", ALGOS)
def test_each_maskable_policy_class_trains_with_masks(algo, policy_kind):
    observation = {"cnn": "image", "multi_input": "dict"}.get(policy_kind, "vector")
    policy = {"cnn": "CnnPolicy", "multi_input": "MultiInputPolicy"}.get(policy_kind, "MlpPolicy")
    policy_kwargs = {"cnn": dict(features_extractor_kwargs=dict(features_dim=16)),
                     "custom_extractor": dict(features_extractor_class=MlpTrunk, net_arch=[]),
                     "separate_extractors": dict(share_features_extractor=False, net_arch=[8])}.get(policy_kind,
                                                                                                    dict(net_arch=[8]))
    env = _vec_env("multidiscrete", observation)
    model = algo(policy, env, n_steps=16, seed=0, policy_kwargs=policy_kwargs)
    assert isinstance(model.policy, MaskableActorCriticPolicy)
    before = flat_parameters(list(model.policy.action_net.parameters())).clone()
    model.learn(64)
    assert sum(e.invalid for e in _envs(env)) == 0 and sum(len(e.actions) for e in _envs(env)) >= 64
    assert not th.equal(flat_parameters(list(model.policy.action_net.parameters())), before)


def test_saved_and_loaded_model_predicts_and_trains_with_masks(tmp_path):
    env = _vec_env("discrete")
    model = _tiny(MaskableTRPO, env)
    model.learn(64)
    obs = env.reset()
    masks = np.stack(env.env_method("action_masks"))
    expected, _ = model.predict(obs, action_masks=masks, deterministic=True)
    model.save(tmp_path / "model")
    loaded = MaskableTRPO.load(tmp_path / "model", env=env)
    assert isinstance(loaded.policy, MaskableActorCriticPolicy)
    assert np.array_equal(loaded.predict(obs, action_masks=masks, deterministic=True)[0], expected)
    invalid_before = sum(e.invalid for e in _envs(env))
    loaded.learn(64, reset_num_timesteps=False)
    assert sum(e.invalid for e in _envs(env)) == invalid_before == 0


def test_maskable_evaluation_and_eval_callback_send_only_valid_actions():
    env, eval_env = _vec_env("multibinary"), _vec_env("multibinary", n_envs=1, seed=5)
    model = _tiny(MaskableNPG, env)
    model.learn(96, callback=MaskableEvalCallback(eval_env, eval_freq=16, n_eval_episodes=2, warn=False))
    evaluate_policy(model, eval_env, n_eval_episodes=3, warn=False)
    assert sum(len(e.actions) for e in _envs(eval_env)) > 0 and sum(e.invalid for e in _envs(eval_env)) == 0


def test_action_masker_wrapper_gives_the_masks():
    # sb3-contrib's ActionMasker over an env whose masks come from a function of the env
    def env_fn():
        inner = MaskRecordingEnv("discrete")
        inner.action_masks_from_wrapper = inner.action_masks
        return ActionMasker(inner, lambda e: e.unwrapped.action_masks_from_wrapper())

    env = make_vec_env(env_fn, n_envs=2, seed=0, vec_env_cls=DummyVecEnv)
    _tiny(MaskableVanillaPG, env).learn(64)
    assert sum(e.unwrapped.invalid for e in env.envs) == 0


def test_an_env_without_action_masks_is_an_error_naming_it_and_leaves_the_model_unchanged():
    model = _tiny(MaskableTRPO, "CartPole-v1")
    before = flat_parameters(list(model.policy.parameters())).clone()
    with pytest.raises(ValueError, match=r"CartPole-v1 has no action_masks\(\).*ActionMasker"):
        model.learn(64)
    assert th.equal(flat_parameters(list(model.policy.parameters())), before) and model.num_timesteps == 0
    # Without masks it trains as TRPO does
    model.learn(32, use_masking=False)
    assert model.num_timesteps >= 32


@pytest.mark.parametrize(
    "kwargs, error, match",
    [(dict(use_sde=True), ValueError, "gSDE"),  # SB3's own check
     (dict(rollout_buffer_class=RolloutBuffer, value_target="lambda_return"), TypeError, "MaskableRolloutBuffer")],
)
def test_bad_arguments_are_clear_errors(kwargs, error, match):
    with pytest.raises(error, match=match):
        MaskableTRPO("MlpPolicy", _vec_env("discrete"), **kwargs)


def test_sb3_contribs_own_maskable_buffer_is_taken_with_sb3s_value_target():
    env = _vec_env("discrete")
    model = _tiny(MaskableTRPO, env, rollout_buffer_class=MaskableRolloutBuffer, value_target="lambda_return")
    model.learn(64)
    assert type(model.rollout_buffer) is MaskableRolloutBuffer and sum(e.invalid for e in _envs(env)) == 0


def test_critic_time_feature_reads_the_time_beside_the_masks():
    # gym.make's step limit gives the clock its T; the env raises on an invalid action
    env = make_vec_env("MaskRecording-v0", n_envs=2, seed=0, env_kwargs=dict(max_episode_steps=8))
    model = _tiny(MaskableTRPO, env, critic_time_feature=True)
    collect_one_rollout(model)
    data = next(model.rollout_buffer.get(batch_size=None))
    assert type(data).__name__ == "MaskableTimedRolloutBufferSamples" and not data.action_masks.bool().all()
    # t / T of each observation: 0, 1/8, ... within each episode of 8 steps
    assert set(np.round(data.time_features.numpy() * 8).astype(int).tolist()) == set(range(8))
    model.learn(64)


def test_box_actions_are_refused():
    with pytest.raises(TypeError, match="Discrete, MultiDiscrete, MultiBinary"):
        MaskableTRPO("MlpPolicy", "Pendulum-v1")


def test_the_unmasked_trpo_is_untouched():
    # The unmasked class builds SB3's policy and buffer, and its actor reads plain observations
    model = TRPO("MlpPolicy", _vec_env("discrete"), n_steps=16, seed=0)
    assert type(model.policy).__name__ == "ActorCriticPolicy" and not hasattr(model.rollout_buffer, "action_masks")
