"""
Recurrent policies on the policy's side: sb3-contrib's ``RecurrentActorCriticPolicy`` (and its Cnn
and MultiInput variants) as the policy-gradient algorithms see it.

sb3-contrib's recurrent rollout buffers hand out the batch as padded sequences: each env's steps
cut at episode starts (and at the start of the batch), padded to one length, with the LSTM states
each sequence starts from and a mask that is 0 at the padding. :class:`SequenceObservations` is
that batch as the actor (and the critic) reads it; the recurrent actor module runs the LSTM over
whole sequences, its states reset at every episode start inside them, and outputs the
distribution's inputs at the real steps only. So the policy gradient, the surrogate, the KL, the
Fisher-vector products and the line search average over the real steps, with no mask anywhere
else and nothing of the padding in the curvature; and the Fisher's subsample is one of whole
sequences (:meth:`SequenceObservations.rows` selects sequences).
"""

from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch as th
from sb3_contrib.common.recurrent.policies import RecurrentActorCriticPolicy
from sb3_contrib.common.recurrent.type_aliases import RNNStates
from sb3_contrib.ppo_recurrent import RecurrentPPO
from stable_baselines3.common.buffers import RolloutBuffer
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm
from stable_baselines3.common.type_aliases import PyTorchObs, RolloutBufferSamples
from stable_baselines3.common.vec_env import VecEnv
from torch import nn

from sb3_pg.common.policy_parts import ActorModule, CriticParts, _features, register_actor_module, register_critic_parts


def _pair(states: Any) -> tuple[th.Tensor, th.Tensor]:
    """:return: an LSTM's (hidden, cell) states as sb3-contrib's ``_process_sequence`` takes them"""
    return states[0], states[1]


def _by_sequence(padded: th.Tensor, n_sequences: int, index: th.Tensor | slice) -> th.Tensor:
    """:return: the rows of sequences ``index`` of a padded, sequence-major tensor ``(n_seq * length, ...)``"""
    per_sequence = padded.reshape(n_sequences, -1, *padded.shape[1:])[index]
    return per_sequence.reshape(-1, *padded.shape[1:])


@dataclass(frozen=True)
class SequenceObservations:
    """
    A batch of padded sequences, what a recurrent policy's actor and critic read: sb3-contrib's
    ``RecurrentRolloutBufferSamples`` without the per-step targets.
    """

    #: ``(n_seq * max_length, ...)``, sequence-major (a dict of such tensors for MultiInput)
    observations: PyTorchObs
    #: ``(n_seq * max_length,)``, 1.0 where an episode starts (the LSTM states are reset there)
    episode_starts: th.Tensor
    #: ``(n_seq * max_length,)`` booleans, ``False`` at the padding
    mask: th.Tensor
    #: The actor's (``pi``) and critic's (``vf``) LSTM states each sequence starts from, ``(n_layers, n_seq, hidden)``
    lstm_states: RNNStates

    @property
    def n_sequences(self) -> int:
        return int(self.lstm_states.pi[0].shape[1])

    def __len__(self) -> int:
        """The number of sequences (what the Fisher's subsample and the critic's minibatches draw from)"""
        return self.n_sequences

    @property
    def lengths(self) -> th.Tensor:
        """:return: each sequence's number of real steps"""
        return self.mask.reshape(self.n_sequences, -1).sum(dim=1)

    def rows(self, index: th.Tensor | slice) -> "SequenceObservations":
        """:return: sequences ``index`` (whole sequences, with the states they start from)"""
        n = self.n_sequences

        def states(pair: tuple[th.Tensor, ...]) -> tuple[th.Tensor, ...]:
            return tuple(state[:, index].contiguous() for state in pair)

        observations: PyTorchObs
        if isinstance(self.observations, dict):
            observations = {key: _by_sequence(value, n, index) for key, value in self.observations.items()}
        else:
            observations = _by_sequence(self.observations, n, index)
        return SequenceObservations(observations, _by_sequence(self.episode_starts, n, index),
                                    _by_sequence(self.mask, n, index),
                                    RNNStates(states(self.lstm_states.pi), states(self.lstm_states.vf)))

    def minibatches(self, targets: th.Tensor, order: th.Tensor, batch_size: int) -> Iterator[tuple["SequenceObservations",
                                                                                                     th.Tensor]]:
        """
        Minibatches of whole sequences, in the order ``order``, of ``batch_size`` real steps on
        average (at least one sequence each): the Adam critic fit's minibatches.

        :param targets: one target per real step, in the order of the steps (as :func:`sequence_samples` gives them)
        :param order: a permutation of the sequences
        :param batch_size: the steps a minibatch holds on average
        :return: each minibatch's sequences and targets
        """
        lengths = self.lengths
        offsets = th.cumsum(lengths, dim=0) - lengths
        per_minibatch = max(1, round(batch_size * self.n_sequences / max(1, int(lengths.sum()))))
        for start in range(0, self.n_sequences, per_minibatch):
            chosen = order[start : start + per_minibatch]
            steps = th.cat([th.arange(int(offsets[i]), int(offsets[i] + lengths[i]), device=targets.device) for i in chosen])
            yield self.rows(chosen), targets[steps]


def sequence_observations(data: Any) -> SequenceObservations:
    """:return: the sequences of sb3-contrib's ``RecurrentRolloutBufferSamples`` (or its dict variant), starts folded"""
    return folded_starts(SequenceObservations(data.observations, data.episode_starts, data.mask > 0.5, data.lstm_states))


def folded_starts(sequences: SequenceObservations) -> SequenceObservations:
    """
    The same sequences with each episode start at a sequence's first step folded into the states it
    starts from (zeroed there), where no episode starts later inside a sequence (as sb3-contrib cuts
    them): the LSTM then runs over each whole sequence in one call, not one call a step
    (``_process_sequence``'s fast path), to float rounding the same outputs.

    :return: the folded sequences, or ``sequences`` as they are where an episode starts inside one
    """
    starts = sequences.episode_starts.reshape(sequences.n_sequences, -1)
    if not bool((starts[:, 1:] == 0).all()) or not bool(starts[:, 0].any()):
        return sequences
    kept = (1.0 - starts[:, 0]).view(1, -1, 1)

    def reset(pair: tuple[th.Tensor, ...]) -> tuple[th.Tensor, ...]:
        return tuple(state * kept.to(state.dtype) for state in pair)

    states = RNNStates(reset(sequences.lstm_states.pi), reset(sequences.lstm_states.vf))
    return SequenceObservations(sequences.observations, th.zeros_like(sequences.episode_starts), sequences.mask, states)


def sequence_samples(data: Any) -> Any:
    """
    :param data: sb3-contrib's ``RecurrentRolloutBufferSamples`` (or its dict variant), padded
    :return: SB3's ``RolloutBufferSamples`` whose observations are the :class:`SequenceObservations`
        and whose actions, values, log-probabilities, advantages and returns are those of the real
        steps, in the order the recurrent actor module outputs them
    """
    sequences = sequence_observations(data)
    mask = sequences.mask
    # As SB3's buffers hand them out: float32 (sb3-contrib's recurrent ones keep the space's dtype, int8 for MultiBinary)
    return RolloutBufferSamples(sequences, data.actions[mask].float(), data.old_values[mask],  # type: ignore[arg-type]
                                data.old_log_prob[mask], data.advantages[mask], data.returns[mask])


class RecurrentActorModule(ActorModule):
    """
    :class:`~sb3_pg.common.policy_parts.ActorModule` of an sb3-contrib
    ``RecurrentActorCriticPolicy``: the features extractor, the actor's LSTM (``lstm_actor``, run
    over whole sequences by the policy's own ``_process_sequence``, its states reset at each
    episode start), ``mlp_extractor.policy_net`` and ``action_net``; it reads
    :class:`SequenceObservations` and outputs the distribution's inputs at the real steps only.
    """

    def __init__(self, policy: RecurrentActorCriticPolicy):
        super().__init__(policy)
        self.lstm_actor = policy.lstm_actor

    def sequence(self, obs: SequenceObservations) -> tuple[th.Tensor, tuple[th.Tensor, th.Tensor]]:
        """:return: the actor's LSTM outputs at every step of the padded sequences, and its states after them"""
        features = super().trunk(obs.observations)
        # _process_sequence calls the LSTM it is given: this module's (torch.func substitutes its parameters)
        latent, states = RecurrentActorCriticPolicy._process_sequence(features, _pair(obs.lstm_states.pi), obs.episode_starts,
                                                                      self.lstm_actor)
        return latent, _pair(states)  # (sb3-contrib annotates the states as one tensor)

    def trunk(self, obs: SequenceObservations) -> th.Tensor:  # type: ignore[override]
        latent, _ = self.sequence(obs)
        return latent[obs.mask]


class SteppedActor:
    """
    The recurrent actor one rollout step at a time, for :class:`~sb3_pg.common.rollout.ActionSampler`:
    it reads each env's observation as a sequence of one step (:func:`rollout_step`), with the LSTM
    states the step starts from, and keeps the states after it in :attr:`states` (what the next
    step starts from). The same operations as ``RecurrentActorCriticPolicy.forward``'s actor half.
    """

    def __init__(self, module: RecurrentActorModule):
        self.module = module
        #: The actor's LSTM states after the last step, ``None`` before the first
        self.states: tuple[th.Tensor, th.Tensor] | None = None

    def __call__(self, step: SequenceObservations) -> tuple[th.Tensor, ...]:
        latent, self.states = self.module.sequence(step)
        return self.module.head(latent)


def rollout_step(obs: PyTorchObs, episode_starts: th.Tensor, lstm_states: RNNStates) -> SequenceObservations:
    """:return: one rollout step of ``n_envs`` envs as sequences of one step each, from the states they carry"""
    mask = th.ones(episode_starts.shape[0], dtype=th.bool, device=episode_starts.device)
    return SequenceObservations(obs, episode_starts, mask, lstm_states)


def critic_states_before_steps(policy: RecurrentActorCriticPolicy, obs: PyTorchObs, episode_starts: th.Tensor,
                               start: tuple[th.Tensor, ...]) -> tuple[th.Tensor, th.Tensor]:
    """
    The critic's LSTM states before each step of a batch and after its last, run after the
    rollout from the states it started from, reset at episode starts: what sb3-contrib's rollout
    computes step by step with the whole policy.

    :param policy: A policy with its own critic LSTM (``lstm_critic``)
    :param obs: The batch's observations, flat in step-major order (``n_steps * n_envs`` rows)
    :param episode_starts: ``(n_steps, n_envs)``, 1.0 where an observation starts an episode
    :param start: The critic's (hidden, cell) states before the first step, ``(n_layers, n_envs, hidden)``
    :return: hidden and cell states, each ``(n_steps + 1, n_layers, n_envs, hidden)``
    """
    assert policy.lstm_critic is not None
    extractor = policy.features_extractor if policy.share_features_extractor else policy.vf_features_extractor
    n_steps = episode_starts.shape[0]
    # The features of the whole batch at once; only the LSTM goes step by step
    features = _features(policy, obs, extractor).reshape(n_steps, episode_starts.shape[1], -1)
    states = _pair(start)
    hidden, cell = [states[0]], [states[1]]
    for t in range(n_steps):
        _, after = policy._process_sequence(features[t], states, episode_starts[t], policy.lstm_critic)
        states = _pair(after)
        hidden.append(states[0])
        cell.append(states[1])
    return th.stack(hidden), th.stack(cell)


def transitions_as_sequences(states: tuple[np.ndarray, ...], device: th.device) -> tuple[th.Tensor, ...]:
    """
    :param states: LSTM states as a recurrent buffer stores them, ``(n_steps, n_layers, n_envs, hidden)`` each
    :return: the same as the states of ``n_steps * n_envs`` sequences of one step each, in step-major
        order, ``(n_layers, n_steps * n_envs, hidden)``: each transition run alone from its stored states
    """
    return tuple(th.as_tensor(np.ascontiguousarray(state.swapaxes(0, 1)).reshape(state.shape[1], -1, state.shape[3]),
                              device=device) for state in states)


register_actor_module(RecurrentActorCriticPolicy, RecurrentActorModule)


def _critic_modules(policy: RecurrentActorCriticPolicy) -> list[nn.Module]:
    modules: list[nn.Module] = [] if policy.share_features_extractor else [policy.vf_features_extractor]
    if policy.lstm_critic is not None:
        modules.append(policy.lstm_critic)
    elif policy.critic is not None:  # no LSTM for the critic: sb3-contrib's Linear in its place
        modules.append(policy.critic)
    return [*modules, policy.mlp_extractor.value_net, policy.value_net]


def _values_for_fit(policy: RecurrentActorCriticPolicy, obs: SequenceObservations) -> th.Tensor:
    # As sb3-contrib's predict_values, over whole sequences; nothing of the actor in the graph
    if policy.share_features_extractor:
        with th.no_grad():
            features = _features(policy, obs.observations, policy.features_extractor)
    else:
        features = _features(policy, obs.observations, policy.vf_features_extractor)
    if policy.lstm_critic is not None:
        latent, _ = policy._process_sequence(features, _pair(obs.lstm_states.vf), obs.episode_starts, policy.lstm_critic)
    elif policy.shared_lstm:
        with th.no_grad():  # the actor's LSTM: the critic fit does not move it
            latent, _ = policy._process_sequence(features, _pair(obs.lstm_states.pi), obs.episode_starts, policy.lstm_actor)
    else:
        assert policy.critic is not None  # no LSTM for the critic: sb3-contrib's Linear in its place
        latent = policy.critic(features)
    return policy.value_net(policy.mlp_extractor.forward_critic(latent[obs.mask])).flatten()


register_critic_parts(RecurrentActorCriticPolicy, CriticParts(_critic_modules, _values_for_fit))  # type: ignore[arg-type]


def recurrent_ppo_rollout(algorithm: OnPolicyAlgorithm, env: VecEnv, callback: BaseCallback, rollout_buffer: RolloutBuffer,
                          n_rollout_steps: int) -> bool:
    """
    sb3-contrib's own recurrent rollout, run for one of our recurrent algorithms: the LSTM states
    carried from step to step (and from batch to batch) in ``algorithm._last_lstm_states``, reset
    at episode starts, stored with each transition; the values and log-probabilities of the whole
    policy at each step; a time limit bootstrapped with the critic's value of the last
    observation (with the critic's LSTM state).

    As :func:`~sb3_pg.common.masking.maskable_ppo_rollout`: the rollout is a method,
    ``RecurrentPPO.collect_rollouts``, that reads only what every ``OnPolicyAlgorithm`` with a
    recurrent policy, a recurrent buffer and ``_last_lstm_states`` has, so it is called with our
    algorithm as its ``self`` rather than copied.

    :return: whether the rollout completed (as ``collect_rollouts``)
    """
    return RecurrentPPO.collect_rollouts(algorithm, env, callback, rollout_buffer, n_rollout_steps)  # type: ignore[arg-type]


def initial_lstm_states(policy: RecurrentActorCriticPolicy, n_envs: int) -> RNNStates:
    """:return: zero LSTM states of the actor and the critic for ``n_envs`` envs (what ``RecurrentPPO`` starts from)"""
    lstm = policy.lstm_actor
    shape = (lstm.num_layers, n_envs, lstm.hidden_size)
    device = policy.device

    def zeros() -> tuple[th.Tensor, th.Tensor]:
        return th.zeros(shape, device=device), th.zeros(shape, device=device)

    return RNNStates(zeros(), zeros())
