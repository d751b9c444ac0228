"""
Recurrent VanillaPG, NPG and TRPO (issue 38): the Fisher through time against an explicit one,
the training pass against the rollout, one TRPO update against a hand-assembled one, the rollout
against RecurrentPPO's, save/load and predict with LSTM states, every policy class and action
space, the refused options; and (end to end) a memory task a feed-forward policy cannot solve.
"""

import inspect

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from sb3_contrib import RecurrentPPO
from sb3_contrib.common.recurrent.policies import RecurrentActorCriticPolicy
from sb3_contrib.common.recurrent.type_aliases import RNNStates
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.save_util import load_from_zip_file
from torch.func import functional_call, jacrev

from sb3_pg import NPG, TRPO, RecurrentNPG, RecurrentTRPO, RecurrentVanillaPG, VanillaPG
from sb3_pg.common.natural_gradient import FisherVectorProduct
from sb3_pg.common.policy_parts import actor_parameters, critic_parameters, distribution_inputs, predict_values_for_fit
from sb3_pg.common.recurrent import SequenceObservations, rollout_step, sequence_samples
from tests.helpers import DummyMultiEnv, SideEnv, collect_one_rollout, recording_logger

RECURRENT = [RecurrentVanillaPG, RecurrentNPG, RecurrentTRPO]
TINY = dict(lstm_hidden_size=3, net_arch=[], ortho_init=False)


def _lstm_by_hand(weights, x, state, start):
    """One step of a one-layer LSTM written out (torch's gate order i, f, g, o), reset where ``start``."""
    h, c = state[0] * (1 - start), state[1] * (1 - start)
    gates = x @ weights["weight_ih_l0"].T + weights["bias_ih_l0"] + h @ weights["weight_hh_l0"].T + weights["bias_hh_l0"]
    i, f, g, o = gates.chunk(4, dim=-1)
    c = th.sigmoid(f) * c + th.sigmoid(i) * th.tanh(g)
    return th.sigmoid(o) * th.tanh(c), c


def test_recurrent_fisher_vector_product_equals_the_explicit_fisher_through_time():
    # A diagonal Gaussian on a one-layer LSTM, no MLP: mean_t = action_net(h_t), log_std alone
    model = RecurrentTRPO("MlpLstmPolicy", DummyMultiEnv(gym.spaces.Box(-1, 1, (2,))), n_steps=8, seed=0, policy_kwargs=TINY)
    policy = model.policy
    generator = th.Generator().manual_seed(1)
    n_seq, length = 2, 4
    obs = th.randn(n_seq * length, 3, generator=generator)
    # An episode starts inside the first sequence; the second is padded after its third step
    starts = th.tensor([0, 0, 1, 0, 1, 0, 0, 0])
    mask = th.tensor([1, 1, 1, 1, 1, 1, 1, 0], dtype=th.bool)
    states = tuple(th.randn(1, n_seq, 3, generator=generator) for _ in range(2))
    sequences = SequenceObservations(obs, starts, mask, RNNStates(states, states))
    params = actor_parameters(policy)
    lstm, head = policy.lstm_actor, policy.action_net
    assert {id(p) for p in params} == {id(p) for p in [*lstm.parameters(), *head.parameters(), policy.log_std]}

    def means(flat):
        # The test's own forward pass, from the parameters in actor_parameters' order
        pieces = dict(zip([id(p) for p in params], th.split(flat, [p.numel() for p in params]), strict=True))
        weights = {name: pieces[id(p)].view(p.shape) for name, p in lstm.named_parameters()}
        w, b = (pieces[id(p)].view(p.shape) for p in (head.weight, head.bias))
        out = []
        for s in range(n_seq):
            state = (states[0][0, s], states[1][0, s])
            for t in range(length):
                k = s * length + t
                state = _lstm_by_hand(weights, obs[k], state, starts[k])
                if mask[k]:
                    out.append(state[0] @ w.T + b)
        return th.stack(out)

    theta = th.cat([p.detach().reshape(-1) for p in params])
    jacobians = jacrev(means)(theta)  # (n_valid, action_dim, n_params)
    inverse_variance = th.exp(-2 * policy.log_std.detach())
    fisher = th.einsum("nai,a,naj->ij", jacobians, inverse_variance, jacobians) / int(mask.sum())
    log_std_at = sum(p.numel() for p in params[: [id(p) for p in params].index(id(policy.log_std))])
    for k in range(2):  # the Gaussian's Fisher in its log std: 2 per dimension
        fisher[log_std_at + k, log_std_at + k] += 2.0
    product = FisherVectorProduct(policy, params, sequences)
    for _ in range(3):
        v = th.randn(len(theta), generator=generator)
        th.testing.assert_close(product(v), fisher @ v, rtol=1e-4, atol=1e-6)


def _env_sequences(model) -> SequenceObservations:
    """Each env's whole rollout as one sequence from the states it started with, episode starts inside."""
    buffer = model.rollout_buffer
    n_steps, n_envs = buffer.buffer_size, buffer.n_envs

    def by_env(array):
        return th.as_tensor(array.swapaxes(0, 1).reshape(n_envs * n_steps, *array.shape[2:]))

    pi = (th.as_tensor(buffer.hidden_states_pi[0]), th.as_tensor(buffer.cell_states_pi[0]))
    vf = (th.as_tensor(buffer.hidden_states_vf[0]), th.as_tensor(buffer.cell_states_vf[0]))
    return SequenceObservations(by_env(buffer.observations), by_env(buffer.episode_starts).float(),
                                th.ones(n_envs * n_steps, dtype=th.bool), RNNStates(pi, vf))


@pytest.mark.parametrize("algo", [RecurrentTRPO, pytest.param(RecurrentNPG, marks=pytest.mark.e2e),
                                  pytest.param(RecurrentVanillaPG, marks=pytest.mark.e2e)])
def test_training_pass_log_probabilities_equal_the_rollouts_across_episode_boundaries(algo):
    model = collect_one_rollout(algo("MlpLstmPolicy", make_vec_env("CartPole-v1", n_envs=2, seed=0), n_steps=64, seed=0,
                                     policy_kwargs=dict(lstm_hidden_size=8)))
    buffer = model.rollout_buffer
    assert buffer.episode_starts[1:].sum() >= 2  # episodes end inside each env's sequence
    sequences = _env_sequences(model)
    distribution = model.policy.action_dist.proba_distribution(*distribution_inputs(model.policy, sequences))
    actions = th.as_tensor(buffer.actions.swapaxes(0, 1).reshape(-1)).long()
    with th.no_grad():
        th.testing.assert_close(distribution.log_prob(actions), th.as_tensor(buffer.log_probs.swapaxes(0, 1).reshape(-1)),
                                rtol=1e-5, atol=1e-5)
    # And through sb3-contrib's own padded sequences (cut at episode starts, at a random split)
    samples = sequence_samples(next(buffer.get(batch_size=None)))
    with th.no_grad():
        log_prob = model.policy.action_dist.proba_distribution(
            *distribution_inputs(model.policy, samples.observations)).log_prob(samples.actions.long().flatten())
    th.testing.assert_close(log_prob, samples.old_log_prob, rtol=1e-5, atol=1e-5)
    assert len(samples.actions) == 128
    # sb3-contrib cuts its sequences at episode starts: each start folded into the states, one LSTM call a pass
    assert not samples.observations.episode_starts.any()


class _SequenceLogits(th.nn.Module):
    """sb3-contrib's ``get_distribution`` of a recurrent policy as a module: the logits of its categorical."""

    def __init__(self, policy):
        super().__init__()
        self.policy = policy

    def forward(self, obs, states, starts):
        distribution, _ = self.policy.get_distribution(obs, states, starts)
        return distribution.distribution.logits


def test_one_recurrent_trpo_update_equals_a_hand_assembled_one():
    model = collect_one_rollout(RecurrentTRPO(
        "MlpLstmPolicy", make_vec_env("CartPole-v1", n_envs=2, seed=0), n_steps=32, seed=0, cg_damping=0.1,
        cg_max_steps=200, cg_residual_tol=1e-14, value_fitter="adam", policy_kwargs=dict(lstm_hidden_size=2, net_arch=[])))
    policy = model.policy
    params = actor_parameters(policy)
    theta_k = th.cat([p.detach().reshape(-1) for p in params])
    np.random.seed(3)
    data = next(model.rollout_buffer.get(batch_size=None))
    mask = data.mask > 0.5
    logits_module = _SequenceLogits(policy)
    names = {id(p): f"policy.{name}" for name, p in policy.named_parameters()}

    def logits_of(flat):
        # sb3-contrib's own recurrent forward (get_distribution) on its padded sequences, at the real steps
        pieces = th.split(flat, [p.numel() for p in params])
        substituted = {names[id(p)]: piece.view(p.shape) for p, piece in zip(params, pieces, strict=True)}
        logits = functional_call(logits_module, substituted, (data.observations, data.lstm_states.pi, data.episode_starts),
                                 strict=False)
        return logits[mask]

    actions = data.actions[mask].long().flatten()
    advantages = data.advantages[mask]
    th.backends.mkldnn.enabled = False  # its LSTM kernel has no batched (vmap) backward
    try:
        logits = logits_of(theta_k)
        jacobian = jacrev(logits_of)(theta_k)  # (n, 2, n_params)
    finally:
        th.backends.mkldnn.enabled = True
    theta = theta_k.clone().requires_grad_(True)
    log_prob = th.distributions.Categorical(logits=logits_of(theta)).log_prob(actions)
    (gradient,) = th.autograd.grad((advantages * log_prob).mean(), theta)
    p = th.softmax(logits.detach(), dim=-1)
    hessians = th.diag_embed(p) - p[:, :, None] * p[:, None, :]  # the categorical KL's Hessian in the logits
    fisher = th.einsum("nai,nab,nbj->ij", jacobian, hessians, jacobian) / len(actions) + 0.1 * th.eye(len(theta_k))
    direction = th.linalg.solve(fisher.double(), gradient.double()).float()
    scale = float(th.sqrt(2 * 0.01 / (direction @ (fisher @ direction))))

    # Algorithm 4 by hand over the sequences: the first 0.8^j of the step whose mean KL is at most
    # delta and whose surrogate gain is at least accept_ratio of its linear prediction
    old = th.distributions.Categorical(logits=logits.detach())

    def accepted(fraction):
        with th.no_grad():
            new = th.distributions.Categorical(logits=logits_of(theta_k + fraction * scale * direction))
        kl = float(th.distributions.kl_divergence(old, new).mean())
        gain = float((th.exp(new.log_prob(actions) - old.log_prob(actions)) * advantages).mean() - advantages.mean())
        return kl <= 0.01 and gain >= 0.1 * float(gradient @ (fraction * scale * direction))

    backtracks = next(j for j in range(model.line_search_max_iter) if accepted(0.8**j))

    model.set_logger(recording_logger()[0])
    np.random.seed(3)  # the same split of the batch into sequences
    model.train()
    step = th.cat([p.detach().reshape(-1) for p in params]) - theta_k
    assert model.logger.name_to_value["train/line_search_success"] == 1.0
    assert model.logger.name_to_value["train/line_search_backtracks"] == backtracks
    th.testing.assert_close(step, 0.8**backtracks * scale * direction, rtol=2e-3, atol=2e-6)


@pytest.mark.parametrize("critic", [{}, {"shared_lstm": True, "enable_critic_lstm": False}, {"enable_critic_lstm": False},
                                    {"share_features_extractor": False}],
                         ids=["critic-lstm", "shared-lstm", "critic-without-lstm", "separate-extractors"])
def test_the_critic_fit_reads_the_values_the_rollout_stored_in_whole_batches_and_in_minibatches(critic):
    # Before any fit, the critic's values on the training pass's sequences (its states reset at the
    # episode starts inside them) are the rollout's, step for step; the Adam fit's minibatches keep
    # each step's target with its step
    model = collect_one_rollout(RecurrentTRPO("MlpLstmPolicy", make_vec_env("CartPole-v1", n_envs=2, seed=0), n_steps=64,
                                              seed=0, policy_kwargs=dict(lstm_hidden_size=4, **critic)))
    assert model.rollout_buffer.episode_starts[1:].sum() >= 2
    samples = sequence_samples(next(model.rollout_buffer.get(batch_size=None)))
    with th.no_grad():
        th.testing.assert_close(predict_values_for_fit(model.policy, samples.observations), samples.old_values,
                                rtol=1e-5, atol=1e-5)
        order = th.randperm(samples.observations.n_sequences, generator=th.Generator().manual_seed(0))
        batches = list(samples.observations.minibatches(samples.old_values, order, batch_size=16))
        assert len(batches) > 2 and sum(len(targets) for _, targets in batches) == len(samples.old_values)
        for obs, targets in batches:
            th.testing.assert_close(predict_values_for_fit(model.policy, obs), targets, rtol=1e-5, atol=1e-5)


def _assert_rollouts_equal_recurrent_ppos(make_env, batched_rollout, policy="MlpLstmPolicy", policy_kwargs=None,
                                          **extra):
    """Ours (batched or not) and RecurrentPPO from the same weights and seeds: the same two batches"""
    kwargs = dict(n_steps=24, gamma=0.99, gae_lambda=0.95, seed=0,
                  policy_kwargs=dict(lstm_hidden_size=4, **(policy_kwargs or {})), **extra)
    ours = RecurrentTRPO(policy, make_env(), batched_rollout=batched_rollout, value_target="lambda_return",
                         **kwargs)  # SB3's returns, advantages + values
    theirs = RecurrentPPO(policy, make_env(), **kwargs)
    theirs.policy.load_state_dict(ours.policy.state_dict())
    for model in (ours, theirs):
        th.manual_seed(11)
        collect_one_rollout(model)
    buffers = (ours.rollout_buffer, theirs.rollout_buffer)
    for rollout in range(2):  # the second from the states the first left (carried from batch to batch)
        # What the actor alone decides, step by step: exactly the same
        for name in ("actions", "episode_starts", "hidden_states_pi", "cell_states_pi"):
            np.testing.assert_array_equal(getattr(buffers[0], name), getattr(buffers[1], name), err_msg=name)
        observations = [b.observations if isinstance(b.observations, dict) else {"": b.observations} for b in buffers]
        for key in observations[0]:
            np.testing.assert_array_equal(observations[0][key], observations[1][key], err_msg=f"observations {key}")
        # What the batched rollout computes after the last step, in other batches: the same to float rounding
        for name in ("log_probs", "values", "hidden_states_vf", "cell_states_vf", "rewards", "returns", "advantages"):
            np.testing.assert_allclose(getattr(buffers[0], name), getattr(buffers[1], name), rtol=1e-5, atol=1e-6,
                                       err_msg=name)
        for mine, sb3_contrib in zip(ours._last_lstm_states, theirs._last_lstm_states, strict=True):
            for state, expected in zip(mine, sb3_contrib, strict=True):
                th.testing.assert_close(state, expected, rtol=1e-5, atol=1e-6)
        if rollout == 0:
            assert buffers[0].episode_starts[1:].any()  # the states were reset inside the rollout
            for model in (ours, theirs):
                th.manual_seed(12)
                model.collect_rollouts(model.env, model._init_callback(None), model.rollout_buffer, model.n_steps)
    return buffers


@pytest.mark.parametrize("batched_rollout", [True, False])
@pytest.mark.parametrize("critic", [{}, {"shared_lstm": True, "enable_critic_lstm": False}, {"enable_critic_lstm": False}],
                         ids=["critic-lstm", "shared-lstm", "critic-without-lstm"])
def test_rollout_equals_recurrent_ppos_per_step_collection(batched_rollout, critic):
    # Episodes cut by a 10-step time limit: the bootstrap V(s_T) runs from the critic's states after the step
    buffers = _assert_rollouts_equal_recurrent_ppos(
        lambda: make_vec_env("CartPole-v1", n_envs=2, seed=5, env_kwargs=dict(max_episode_steps=10)), batched_rollout,
        policy_kwargs=critic)
    assert (buffers[0].rewards != 1.0).any()  # a time limit's bootstrap: r + gamma V(s_T)


ROLLOUT_SPACES = {
    "box": (lambda: make_vec_env(lambda: DummyMultiEnv(gym.spaces.Box(-1, 1, (2,))), n_envs=2, seed=5), "MlpLstmPolicy", {}),
    "box-gsde": (lambda: make_vec_env(lambda: DummyMultiEnv(gym.spaces.Box(-1, 1, (2,))), n_envs=2, seed=5), "MlpLstmPolicy",
                 dict(use_sde=True, sde_sample_freq=4)),
    "dict": (lambda: make_vec_env(lambda: SideEnv(gym.spaces.Discrete(2), dict_obs=True), n_envs=2, seed=5),
             "MultiInputLstmPolicy", dict(policy_kwargs=dict(net_arch=[8]))),
}


@pytest.mark.parametrize("batched_rollout", [True, False])
@pytest.mark.parametrize("space", list(ROLLOUT_SPACES))
def test_rollout_equals_recurrent_ppos_with_box_actions_gsde_and_dict_observations(batched_rollout, space):
    make_env, policy, extra = ROLLOUT_SPACES[space]
    _assert_rollouts_equal_recurrent_ppos(make_env, batched_rollout, policy, **extra)


class _StopAtStep(BaseCallback):
    def __init__(self, step):
        super().__init__()
        self.step = step

    def _on_step(self):
        return self.n_calls < self.step


@pytest.mark.parametrize("critic", [{}, {"shared_lstm": True, "enable_critic_lstm": False}, {"enable_critic_lstm": False}],
                         ids=["critic-lstm", "shared-lstm", "critic-without-lstm"])
@pytest.mark.parametrize("stop_at", [1, 5])
def test_a_rollout_stopped_by_a_callback_leaves_the_lstm_states_as_recurrent_ppos(critic, stop_at):
    # The stopped step is not carried: both LSTMs' states are those after the steps before it, as
    # RecurrentPPO's (its rollout carries both step by step; ours runs the critic's LSTM then)
    kwargs = dict(n_steps=16, seed=0, policy_kwargs=dict(lstm_hidden_size=4, **critic))
    ours = RecurrentTRPO("MlpLstmPolicy", make_vec_env("CartPole-v1", n_envs=2, seed=5), **kwargs)
    theirs = RecurrentPPO("MlpLstmPolicy", make_vec_env("CartPole-v1", n_envs=2, seed=5), **kwargs)
    theirs.policy.load_state_dict(ours.policy.state_dict())
    for model in (ours, theirs):
        th.manual_seed(11)
        model._setup_learn(100)
        callback = model._init_callback(_StopAtStep(stop_at))
        assert model.collect_rollouts(model.env, callback, model.rollout_buffer, model.n_steps) is False
    for mine, sb3_contrib in zip(ours._last_lstm_states, theirs._last_lstm_states, strict=True):
        for state, expected in zip(mine, sb3_contrib, strict=True):
            th.testing.assert_close(state, expected, rtol=1e-5, atol=1e-6)
    # And the next rollout goes on as RecurrentPPO's from there
    for model in (ours, theirs):
        th.manual_seed(12)
        model.collect_rollouts(model.env, model._init_callback(None), model.rollout_buffer, model.n_steps)
    np.testing.assert_array_equal(ours.rollout_buffer.actions, theirs.rollout_buffer.actions)
    np.testing.assert_array_equal(ours.rollout_buffer.hidden_states_pi, theirs.rollout_buffer.hidden_states_pi)


@pytest.mark.parametrize("stop_at", [None, 5])
def test_the_carried_lstm_states_hold_only_their_own_values(stop_at):
    # Carried from batch to batch: a view into the critic's states of the whole batch would keep all
    # of them (11 MB at LunarLanderContinuousNoVel's entry, where these are 2 KB; checkpoints saved them)
    model = RecurrentTRPO("MlpLstmPolicy", make_vec_env("CartPole-v1", n_envs=2, seed=0), n_steps=64, seed=0,
                          policy_kwargs=dict(lstm_hidden_size=4))
    model._setup_learn(200)
    callback = model._init_callback(None if stop_at is None else _StopAtStep(stop_at))
    model.collect_rollouts(model.env, callback, model.rollout_buffer, model.n_steps)
    for states in model._last_lstm_states:
        for state in states:
            assert state.shape == (1, 2, 4)
            assert state.untyped_storage().nbytes() == state.numel() * state.element_size()


def test_save_load_and_predict_with_lstm_states(tmp_path):
    model = RecurrentTRPO("MlpLstmPolicy", "CartPole-v1", n_steps=32, seed=0, policy_kwargs=dict(lstm_hidden_size=4))
    model.learn(64)
    model.save(tmp_path / "model")
    # The carried LSTM states are not saved (as RecurrentPPO's): a loaded model's episodes start again
    data, _, _ = load_from_zip_file(tmp_path / "model")
    assert data is not None and not {"_last_lstm_states", "_stepped_actor_states"} & set(data)
    loaded = RecurrentTRPO.load(tmp_path / "model")
    env = gym.make("CartPole-v1")
    obs, _ = env.reset(seed=0)
    states = {"saved": None, "loaded": None}
    start = np.array([True])
    for _ in range(20):
        actions = {}
        for name, each in (("saved", model), ("loaded", loaded)):
            actions[name], states[name] = each.predict(obs, state=states[name], episode_start=start, deterministic=True)
        assert actions["saved"] == actions["loaded"]
        np.testing.assert_array_equal(states["saved"][0], states["loaded"][0])
        obs, _, terminated, truncated, _ = env.step(int(actions["saved"]))
        start = np.array([terminated or truncated])
    # The states carry memory: the same observation after another history gives other states
    action, fresh = model.predict(obs, state=None, episode_start=np.array([True]))
    assert not np.allclose(fresh[0], states["saved"][0])
    # An episode start resets whatever states are passed: the same as no states at all
    reset_action, reset = model.predict(obs, state=states["saved"], episode_start=np.array([True]), deterministic=True)
    none_action, none = model.predict(obs, state=None, episode_start=np.array([True]), deterministic=True)
    assert reset_action == none_action and all(np.array_equal(a, b) for a, b in zip(reset, none, strict=True))
    # predict's deterministic action is the training actor's most likely one, from the same states
    carried = tuple(th.as_tensor(s) for s in states["saved"])
    sequence = rollout_step(th.as_tensor(obs[None]), th.zeros(1), RNNStates(carried, carried))
    with th.no_grad():
        (logits,) = distribution_inputs(model.policy, sequence)
    action, _ = model.predict(obs, state=states["saved"], episode_start=np.array([False]), deterministic=True)
    assert int(action) == int(logits.argmax())


@pytest.mark.parametrize("algo", RECURRENT)
def test_two_lstm_layers_train_and_their_log_probabilities_match_the_rollouts(algo):
    model = collect_one_rollout(algo("MlpLstmPolicy", make_vec_env("CartPole-v1", n_envs=2, seed=0), n_steps=32, seed=0,
                                     policy_kwargs=dict(lstm_hidden_size=4, n_lstm_layers=2)))
    assert model.rollout_buffer.hidden_states_pi.shape == (32, 2, 2, 4)
    samples = sequence_samples(next(model.rollout_buffer.get(batch_size=None)))
    with th.no_grad():
        log_prob = model.policy.action_dist.proba_distribution(
            *distribution_inputs(model.policy, samples.observations)).log_prob(samples.actions.long().flatten())
    th.testing.assert_close(log_prob, samples.old_log_prob, rtol=1e-5, atol=1e-5)
    before = [p.detach().clone() for p in actor_parameters(model.policy)]
    model.learn(64)
    assert any(not th.equal(b, p) for b, p in zip(before, actor_parameters(model.policy), strict=True))


CASES = {
    "mlp-discrete": (lambda: make_vec_env("CartPole-v1", n_envs=2, seed=0), "MlpLstmPolicy", {}),
    "mlp-box-gsde": (lambda: make_vec_env(lambda: DummyMultiEnv(gym.spaces.Box(-1, 1, (2,))), n_envs=2, seed=0),
                     "MlpLstmPolicy", {"use_sde": True}),
    "multidiscrete": (lambda: make_vec_env(lambda: DummyMultiEnv(gym.spaces.MultiDiscrete([3, 2])), n_envs=2, seed=0),
                      "MlpLstmPolicy", {}),
    "multibinary": (lambda: make_vec_env(lambda: DummyMultiEnv(gym.spaces.MultiBinary(3)), n_envs=2, seed=0),
                    "MlpLstmPolicy", {}),
    "cnn": (lambda: make_vec_env(lambda: SideEnv(gym.spaces.Discrete(2)), n_envs=2, seed=0), "CnnLstmPolicy",
            {"policy_kwargs": {"features_extractor_kwargs": {"features_dim": 16}}}),
    "multi-input": (lambda: make_vec_env(lambda: SideEnv(gym.spaces.Discrete(2), dict_obs=True), n_envs=2, seed=0),
                    "MultiInputLstmPolicy", {}),
    "shared-lstm": (lambda: make_vec_env("CartPole-v1", n_envs=2, seed=0), "MlpLstmPolicy",
                    {"policy_kwargs": {"shared_lstm": True, "enable_critic_lstm": False}}),
    "critic-without-lstm": (lambda: make_vec_env("CartPole-v1", n_envs=2, seed=0), "MlpLstmPolicy",
                            {"policy_kwargs": {"enable_critic_lstm": False}}),
    "separate-extractors": (lambda: make_vec_env("CartPole-v1", n_envs=2, seed=0), "MlpLstmPolicy",
                            {"policy_kwargs": {"share_features_extractor": False}}),
    "adam-critic": (lambda: make_vec_env("CartPole-v1", n_envs=2, seed=0), "MlpLstmPolicy",
                    {"value_fitter": "adam", "batch_size": 16, "n_critic_updates": 3}),
}


def _policy_cases():
    # The fast suite: TRPO on each policy class and on gSDE and the shared LSTM, the others' first case; the rest end to end
    fast = {"mlp-discrete", "mlp-box-gsde", "cnn", "multi-input", "shared-lstm"}
    for algo in RECURRENT:
        for position, case in enumerate(CASES):
            in_fast = case in fast if algo is RecurrentTRPO else position == 0
            marks = [] if in_fast else [pytest.mark.e2e]
            yield pytest.param(algo, case, id=f"{algo.__name__}-{case}", marks=marks)


@pytest.mark.parametrize("algo, case", _policy_cases())
def test_each_policy_class_and_action_space_trains(algo, case):
    make_env, policy, kwargs = CASES[case]
    extra = dict(kwargs)
    policy_kwargs = {"lstm_hidden_size": 8, **extra.pop("policy_kwargs", {})}
    if case in ("cnn", "multi-input"):
        policy_kwargs["net_arch"] = [8]
    model = algo(policy, make_env(), n_steps=16, seed=0, policy_kwargs=policy_kwargs, **extra)
    actor = [p.detach().clone() for p in actor_parameters(model.policy)]
    critic = [p.detach().clone() for p in critic_parameters(model.policy)]
    assert {id(p) for p in model.policy.lstm_actor.parameters()} <= {id(p) for p in actor_parameters(model.policy)}
    if model.policy.lstm_critic is not None:
        assert {id(p) for p in model.policy.lstm_critic.parameters()} <= {id(p) for p in critic_parameters(model.policy)}
    model.learn(64)
    assert model.num_timesteps == 64 and model.n_skipped_policy_steps == 0
    assert any(not th.equal(a, p) for a, p in zip(actor, actor_parameters(model.policy), strict=True))
    assert any(not th.equal(c, p) for c, p in zip(critic, critic_parameters(model.policy), strict=True))


@pytest.mark.parametrize("algo", [RecurrentTRPO, pytest.param(RecurrentNPG, marks=pytest.mark.e2e),
                                  pytest.param(RecurrentVanillaPG, marks=pytest.mark.e2e)])
def test_same_seed_same_result(algo):
    runs = []
    for _ in range(2):
        model = algo("MlpLstmPolicy", make_vec_env("CartPole-v1", n_envs=2, seed=0), n_steps=16, seed=4,
                     policy_kwargs=dict(lstm_hidden_size=4))
        model.learn(48)
        runs.append(th.cat([p.detach().reshape(-1) for p in model.policy.parameters()]))
    th.testing.assert_close(runs[0], runs[1], rtol=0, atol=0)


@pytest.mark.parametrize("kwargs, message", [
    ({"overlap_critic_fit": True}, "overlap_critic_fit=True"),
    ({"batch_episodes": 4}, "batch_episodes=4"),
    ({"critic_time_feature": True}, "critic_time_feature=True"),
    ({"value_fitter": "kfac"}, "value_fitter='kfac'"),
    ({"fisher": "kfac"}, "not an LSTM"),
    ({"cg_preconditioner": "kfac"}, "not an LSTM"),
    ({"policy_kwargs": {"n_lstm_layers": 2, "lstm_kwargs": {"dropout": 0.2}}}, "takes no LSTM dropout"),
])
def test_what_a_recurrent_algorithm_cannot_do_is_a_clear_value_error(kwargs, message):
    algorithms = [RecurrentNPG, RecurrentTRPO] if "fisher" in kwargs or "cg_preconditioner" in kwargs else [
        RecurrentVanillaPG, RecurrentNPG, RecurrentTRPO]
    for algo in algorithms:
        with pytest.raises(ValueError, match=message):
            algo("MlpLstmPolicy", "CartPole-v1", **kwargs)
        with pytest.raises(ValueError, match="MlpPolicy"):  # a feed-forward policy: not one of its aliases
            algo("MlpPolicy", "CartPole-v1")


def test_a_refused_argument_given_by_position_is_refused_too_and_a_typo_gets_the_valid_values():
    # TRPO(policy, env, learning_rate, n_steps, batch_episodes, ...)
    assert list(inspect.signature(TRPO.__init__).parameters)[3:6] == ["learning_rate", "n_steps", "batch_episodes"]
    with pytest.raises(ValueError, match="batch_episodes=4"):
        RecurrentTRPO("MlpLstmPolicy", "CartPole-v1", 1e-3, 64, 4)
    with pytest.raises(ValueError, match="fisher must be one of"):
        RecurrentTRPO("MlpLstmPolicy", "CartPole-v1", fisher="diagonal")


def test_recurrent_npg_and_trpo_run_on_the_cpu_and_auto_picks_it_where_cuda_is_there(monkeypatch):
    # torch's CUDA LSTM kernels have no forward-mode derivative: the Fisher-vector product would fail on them
    for algo in (RecurrentNPG, RecurrentTRPO):
        for device in ("cuda", th.device("cuda", 0), "mps"):
            with pytest.raises(ValueError, match="runs on the CPU only"):
                algo("MlpLstmPolicy", "CartPole-v1", device=device)
    # As if a GPU were there: "auto" would pick it (SB3's get_device), and these two build on the CPU
    monkeypatch.setattr(th.cuda, "is_available", lambda: True)
    for algo in (RecurrentNPG, RecurrentTRPO):
        model = algo("MlpLstmPolicy", "CartPole-v1", n_steps=8, policy_kwargs=TINY)
        assert model.device == th.device("cpu") and next(model.policy.parameters()).device == th.device("cpu")
    # RecurrentVanillaPG has no forward-mode pass and takes the device asked for (SB3 resolves it)
    assert RecurrentVanillaPG("MlpLstmPolicy", "CartPole-v1", device="cpu", policy_kwargs=TINY).device.type == "cpu"


@pytest.mark.parametrize("algo", [VanillaPG, NPG, TRPO])
def test_a_feed_forward_algorithm_refuses_a_recurrent_policy_class(algo):
    # A TypeError, as for any policy class outside the algorithm's base
    with pytest.raises(TypeError, match="is recurrent: use RecurrentVanillaPG, RecurrentNPG or RecurrentTRPO"):
        algo(RecurrentActorCriticPolicy, "CartPole-v1")


class CueRecall(gym.Env):
    """
    Remember a cue: the first observation shows it (+1 or -1), the next ones show nothing, and
    the last step's action is rewarded +1 if it names the cue, -1 if not. A feed-forward policy
    sees the same observation at the last step whatever the cue: it cannot do better than chance.
    """

    observation_space = gym.spaces.Box(-1, 1, (2,), dtype=np.float32)
    action_space = gym.spaces.Discrete(2)
    length = 4

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        self.t, self.cue = 0, int(self.np_random.integers(2))
        return np.array([2.0 * self.cue - 1, 0.0], dtype=np.float32), {}

    def step(self, action):
        self.t += 1
        last = self.t == self.length
        reward = (1.0 if int(action) == self.cue else -1.0) if last else 0.0
        query = 1.0 if self.t == self.length - 1 else 0.0  # the next step is the one that counts
        return np.array([0.0, query], dtype=np.float32), reward, last, False, {}


def _success(model, episodes=200, seed=100):
    env = CueRecall()
    wins = 0
    for k in range(episodes):
        obs, _ = env.reset(seed=seed + k)
        state, start, done, reward = None, np.array([True]), False, 0.0
        while not done:
            action, state = model.predict(obs, state=state, episode_start=start, deterministic=True)
            obs, reward, terminated, truncated, _ = env.step(int(action))
            start, done = np.array([False]), terminated or truncated
        wins += reward > 0
    return wins / episodes


@pytest.mark.e2e
def test_a_memory_task_a_feed_forward_policy_cannot_solve():
    kwargs = dict(n_steps=128, seed=0, gamma=0.99, gae_lambda=0.95, normalize_advantage=True)
    recurrent = RecurrentTRPO("MlpLstmPolicy", make_vec_env(CueRecall, n_envs=4, seed=0), target_kl=0.05,
                              policy_kwargs=dict(lstm_hidden_size=16, net_arch=[16]), **kwargs)
    recurrent.learn(30_000)
    feed_forward = TRPO("MlpPolicy", make_vec_env(CueRecall, n_envs=4, seed=0), target_kl=0.05,
                        policy_kwargs=dict(net_arch=[16]), **kwargs)
    feed_forward.learn(30_000)
    assert _success(recurrent) >= 0.95
    assert 0.3 <= _success(feed_forward) <= 0.7


@pytest.mark.parametrize("kwargs", [{"fisher_sample_fraction": 0.5}, {"sub_sampling_factor": 3}])
def test_the_fishers_subsample_is_one_of_whole_sequences(kwargs):
    model = collect_one_rollout(RecurrentNPG("MlpLstmPolicy", make_vec_env("CartPole-v1", n_envs=2, seed=0), n_steps=64, seed=0,
                                            policy_kwargs=dict(lstm_hidden_size=4), **kwargs))
    sequences = sequence_samples(next(model.rollout_buffer.get(batch_size=None))).observations
    chosen = model._fisher_states(sequences)
    assert isinstance(chosen, SequenceObservations) and 1 <= len(chosen) < len(sequences)

    def whole(batch, k):
        length = int(batch.lengths[k])
        rows = batch.observations.reshape(batch.n_sequences, -1, *batch.observations.shape[1:])[k, :length]
        return rows, batch.lstm_states.pi[0][:, k]

    originals = [whole(sequences, k) for k in range(len(sequences))]
    for k in range(len(chosen)):
        rows, state = whole(chosen, k)
        assert any(len(o) == len(rows) and th.equal(o, rows) and th.equal(s, state) for o, s in originals)
