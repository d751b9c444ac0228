"""
Recurrent policies for VanillaPG, NPG and TRPO: what sb3-contrib's ``RecurrentPPO`` is for PPO.

Each recurrent algorithm is its feed-forward parent with :class:`RecurrentMixin` in front. The
mixin builds sb3-contrib's ``RecurrentActorCriticPolicy`` (``MlpLstmPolicy``, ``CnnLstmPolicy``,
``MultiInputLstmPolicy``) and its recurrent rollout buffers, collects with the parents' batched
rollout (the actor alone each step, its LSTM states carried across steps and batches, reset at
episode starts, stored with each transition; the critic's LSTM run over the batch after the last
step) or, with ``batched_rollout=False``, sb3-contrib's own, and hands the policy step and the
critic fit the batch as whole padded sequences (:mod:`sb3_pg.common.recurrent`): the actor and the critic run their LSTMs over
each sequence from its stored states, so the policy gradient, the surrogate, the KL, the
Fisher-vector products, the line search and the critic's loss are those of the real steps through
time, and the Fisher's subsample is one of sequences. The parents' code does the rest unchanged.
"""

import inspect
from typing import Any, ClassVar, TypeVar

import numpy as np
import torch as th
from sb3_contrib.common.recurrent.buffers import RecurrentDictRolloutBuffer, RecurrentRolloutBuffer
from sb3_contrib.common.recurrent.policies import (
    RecurrentActorCriticCnnPolicy,
    RecurrentActorCriticPolicy,
    RecurrentMultiInputActorCriticPolicy,
)
from sb3_contrib.common.recurrent.type_aliases import RNNStates
from stable_baselines3.common.buffers import RolloutBuffer
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import MaybeCallback, PyTorchObs, RolloutBufferSamples
from stable_baselines3.common.utils import obs_as_tensor
from stable_baselines3.common.vec_env import VecEnv

from sb3_pg.common.arguments import InvalidArgumentError, InvalidArgumentTypeError
from sb3_pg.common.buffers import PGRecurrentDictRolloutBuffer, PGRecurrentRolloutBuffer
from sb3_pg.common.policy_gradient import PolicyGradientBase
from sb3_pg.common.policy_parts import actor_module, observation_rows
from sb3_pg.common.recurrent import (
    SequenceObservations,
    SteppedActor,
    critic_states_before_steps,
    initial_lstm_states,
    recurrent_ppo_rollout,
    rollout_step,
    sequence_samples,
    transitions_as_sequences,
)
from sb3_pg.common.rollout import ActionSampler, buffer_tensors, stack_observations, write_values_and_log_probs
from sb3_pg.npg import NPG
from sb3_pg.trpo import TRPO
from sb3_pg.vpg import VanillaPG

SelfRecurrent = TypeVar("SelfRecurrent", bound="RecurrentMixin")


#: What a recurrent algorithm refuses, with why: (argument, the value it must keep, the reason)
_REFUSED: tuple[tuple[str, Any, str], ...] = (
    ("overlap_critic_fit", False, "its critic's batches are sequences with their LSTM states, which the fit's worker "
                                  "process does not take"),
    ("batch_episodes", None, "its batches are n_steps per env, stored as sequences with their LSTM states"),
    ("critic_time_feature", False, "its critic reads the observations through its LSTM, and no t / T"),
)
#: The arguments whose value "kfac" it refuses (K-FAC factors no LSTM), with why; their other values the parent checks
_KFAC_REFUSED: dict[str, str] = {
    "fisher": "K-FAC factors nn.Linear and nn.Conv2d layers, not an LSTM",
    "cg_preconditioner": "K-FAC factors nn.Linear and nn.Conv2d layers, not an LSTM",
    "value_fitter": "K-FAC factors nn.Linear and nn.Conv2d layers, not the critic's LSTM; use 'lbfgs' or 'adam'",
}


class RecurrentMixin(PolicyGradientBase):
    """
    What a recurrent algorithm adds to its feed-forward parent (``class RecurrentTRPO(RecurrentMixin,
    TRPO)``): sb3-contrib's recurrent policies and rollout buffers, the rollout with the LSTM states
    (batched, or sb3-contrib's own), the batch as whole sequences, and ``predict(obs, state,
    episode_start)`` with the LSTM states. Every action space the parent takes, multiple envs, GAE,
    both critics' fits (L-BFGS on the whole batch; Adam over minibatches of whole sequences,
    ``batch_size`` steps on average).

    The parent's arguments, except: ``batch_episodes``, ``critic_time_feature``,
    ``overlap_critic_fit``, ``value_fitter="kfac"`` and, for NPG and TRPO, ``fisher="kfac"`` and
    ``cg_preconditioner="kfac"`` (K-FAC factors no LSTM): each refused with a ``ValueError``. NPG and
    TRPO run on the CPU only (``device="auto"`` picks it; another device is a ``ValueError``): torch's
    CUDA LSTM kernels have no forward-mode derivative, which the Fisher-vector products need.
    ``policy_kwargs`` takes sb3-contrib's ``lstm_hidden_size``, ``n_lstm_layers``, ``shared_lstm``,
    ``enable_critic_lstm`` and ``lstm_kwargs`` (without ``dropout``: a ``ValueError`` too).
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {
        "MlpLstmPolicy": RecurrentActorCriticPolicy,
        "CnnLstmPolicy": RecurrentActorCriticCnnPolicy,
        "MultiInputLstmPolicy": RecurrentMultiInputActorCriticPolicy,
    }
    _policy_base: ClassVar[type[BasePolicy]] = RecurrentActorCriticPolicy

    def __init__(self, policy: Any, env: Any, *args: Any, **kwargs: Any):
        # By the parent's signature, so that an argument given by position is read too
        bound = inspect.signature(super().__init__).bind_partial(policy, env, *args, **kwargs)
        given = bound.arguments
        for name, kept, reason in _REFUSED:
            if name in given and given[name] != kept:
                raise InvalidArgumentError(f"{type(self).__name__} takes no {name}={given[name]!r}: {reason}")
        for name, reason in _KFAC_REFUSED.items():
            if given.get(name) == "kfac":
                raise InvalidArgumentError(f"{type(self).__name__} takes no {name}='kfac': {reason}")
        if isinstance(self, NPG):
            # torch's CUDA LSTM kernels (cuDNN's and the fused cell) have no forward-mode derivative, which the
            # Fisher-vector product's J v needs: the step would fail at the first product
            device = given.get("device", "auto")
            if device == "auto":
                given["device"] = "cpu"
            elif th.device(device).type != "cpu":
                raise InvalidArgumentError(f"{type(self).__name__} runs on the CPU only, got device={device!r}: torch's "
                                           f"CUDA (and other accelerators') LSTM kernels have no forward-mode derivative, "
                                           f"which its Fisher-vector products need")
        lstm_kwargs = (given.get("policy_kwargs") or {}).get("lstm_kwargs") or {}
        if lstm_kwargs.get("dropout", 0):
            # A random actor between passes: the gradient, the Fisher-vector products and the line search's KL disagree
            raise InvalidArgumentError(f"{type(self).__name__} takes no LSTM dropout (lstm_kwargs={lstm_kwargs!r}): its "
                                       f"policy step compares passes of one deterministic actor")
        super().__init__(*bound.args, **bound.kwargs)

    @staticmethod
    def _default_rollout_buffer_class(dict_observations: bool) -> type[RolloutBuffer]:
        return PGRecurrentDictRolloutBuffer if dict_observations else PGRecurrentRolloutBuffer

    def _setup_rollout_buffer(self) -> None:
        buffer_class = self.rollout_buffer_class
        if buffer_class is not None and not issubclass(buffer_class, (RecurrentRolloutBuffer, RecurrentDictRolloutBuffer)):
            raise InvalidArgumentTypeError(
                f"{type(self).__name__} stores each transition's LSTM states: rollout_buffer_class must derive from "
                f"sb3-contrib's RecurrentRolloutBuffer or RecurrentDictRolloutBuffer, got {buffer_class.__name__}"
            )
        self._choose_rollout_buffer_class()
        # Built in _setup_model, once the policy's LSTM (its layers and size) exists
        self.rollout_buffer = None  # type: ignore[assignment]

    def _setup_model(self) -> None:
        super()._setup_model()
        policy = self.policy
        assert isinstance(policy, RecurrentActorCriticPolicy)  # checked by the base
        lstm = policy.lstm_actor
        # sb3-contrib's signature: the LSTM states' shape after the spaces
        buffer_class: Any = self.rollout_buffer_class
        self.rollout_buffer = buffer_class(
            self.n_steps, self.observation_space, self.action_space,
            (self.n_steps, lstm.num_layers, self.n_envs, lstm.hidden_size), self.device,
            gamma=self.gamma, gae_lambda=self.gae_lambda, n_envs=self.n_envs, **self.rollout_buffer_kwargs,
        )
        # Carried from step to step and from batch to batch (reset by the episode starts), as RecurrentPPO's
        self._last_lstm_states = initial_lstm_states(policy, self.n_envs)
        # The actor's states after the step just taken, carried once the step went through (a callback may stop it)
        self._stepped_actor_states: tuple[th.Tensor, ...] | None = None

    def _excluded_save_params(self) -> list[str]:
        # As RecurrentPPO's: rebuilt (zeros) by _setup_model at load, where a loaded model's episodes start again
        return [*super()._excluded_save_params(), "_last_lstm_states", "_stepped_actor_states"]

    def _commit_actor_states(self) -> None:
        """Carry the actor's states of the step just taken (it went through)"""
        if self._stepped_actor_states is not None:
            self._last_lstm_states = RNNStates(self._stepped_actor_states, self._last_lstm_states.vf)
            self._stepped_actor_states = None

    def _actor_input(self, env: VecEnv, obs_tensor: PyTorchObs) -> tuple[SequenceObservations, dict[str, np.ndarray]]:
        # Each env's observation as a sequence of one step, from the actor's carried states (stored with the transition)
        self._commit_actor_states()  # the previous step went through
        actor_states = self._last_lstm_states.pi
        starts = th.as_tensor(self._last_episode_starts, dtype=th.float32, device=self.device)
        stored = {"hidden_states_pi": actor_states[0].cpu().numpy(), "cell_states_pi": actor_states[1].cpu().numpy()}
        return rollout_step(obs_tensor, starts, RNNStates(actor_states, actor_states)), stored

    def _action_sampler(self) -> ActionSampler:
        return ActionSampler(self.policy, actor=SteppedActor(actor_module(self.policy)))  # type: ignore[arg-type]

    def _sample_actions(self, sampler: ActionSampler, actor_input: Any) -> np.ndarray:
        actions = super()._sample_actions(sampler, actor_input)
        actor = sampler.actor
        assert isinstance(actor, SteppedActor) and actor.states is not None
        # Carried once the step goes through; the critic's stay those of the batch's start until the
        # critic runs, after the last step
        self._stepped_actor_states = actor.states
        return actions

    @th.no_grad()
    def _fill_values_and_log_probs(self, buffer: RolloutBuffer) -> None:
        """
        The batched rollout's pass after the last step: the critic's LSTM run over the batch from
        the states it carried (its states before each step stored, as sb3-contrib's rollout stores
        them), then the values and log-probabilities of every transition at once, each run as a
        sequence of one step from its stored states (sb3-contrib's ``evaluate_actions``).
        """
        policy = self.policy
        assert isinstance(policy, RecurrentActorCriticPolicy) and isinstance(buffer, (RecurrentRolloutBuffer,
                                                                                      RecurrentDictRolloutBuffer))
        self._commit_actor_states()  # the last step's
        obs, actions, _ = buffer_tensors(policy, buffer, self.action_space)
        starts = th.as_tensor(buffer.episode_starts, dtype=th.float32, device=self.device)
        if policy.lstm_critic is not None:
            hidden, cell = critic_states_before_steps(policy, obs, starts, self._last_lstm_states.vf)
            buffer.hidden_states_vf[:] = hidden[:-1].cpu().numpy()
            buffer.cell_states_vf[:] = cell[:-1].cpu().numpy()
            # Copies: a view would keep the whole batch's states alive from batch to batch
            critic_states: tuple[th.Tensor, ...] = (hidden[-1].clone(), cell[-1].clone())
        else:  # sb3-contrib's critic then carries the actor's states (shared_lstm, or no critic LSTM)
            buffer.hidden_states_vf[:] = buffer.hidden_states_pi
            buffer.cell_states_vf[:] = buffer.cell_states_pi
            critic_states = self._last_lstm_states.pi
        self._last_lstm_states = RNNStates(self._last_lstm_states.pi, critic_states)
        states = RNNStates(transitions_as_sequences((buffer.hidden_states_pi, buffer.cell_states_pi), self.device),
                           transitions_as_sequences((buffer.hidden_states_vf, buffer.cell_states_vf), self.device))
        values, log_probs, _ = policy.evaluate_actions(obs, actions, states, starts.reshape(-1))  # type: ignore[arg-type]
        write_values_and_log_probs(buffer, values, log_probs)

    @th.no_grad()
    def _rollout_stopped(self, buffer: RolloutBuffer) -> None:
        """
        As RecurrentPPO's rollout, which carries both LSTMs' states step by step: the states after the
        steps before the stopped one (the critic's LSTM run over them from the batch's start)
        """
        policy = self.policy
        assert isinstance(policy, RecurrentActorCriticPolicy) and isinstance(buffer, (RecurrentRolloutBuffer,
                                                                                      RecurrentDictRolloutBuffer))
        self._stepped_actor_states = None  # the stopped step's: not carried
        actor_states = self._last_lstm_states.pi
        critic_states: tuple[th.Tensor, ...]
        if policy.lstm_critic is None:  # sb3-contrib's critic then carries the actor's states
            critic_states = actor_states
        elif buffer.pos == 0:  # stopped at the first step: the batch's start
            critic_states = self._last_lstm_states.vf
        else:
            obs, _, _ = buffer_tensors(policy, buffer, self.action_space)
            rows = slice(0, buffer.pos * self.n_envs)
            starts = th.as_tensor(buffer.episode_starts[: buffer.pos], dtype=th.float32, device=self.device)
            hidden, cell = critic_states_before_steps(policy, observation_rows(obs, rows), starts, self._last_lstm_states.vf)
            critic_states = (hidden[-1].clone(), cell[-1].clone())
        self._last_lstm_states = RNNStates(actor_states, critic_states)

    @th.no_grad()
    def _terminal_values(self, buffer: RolloutBuffer, index: tuple[list[int], list[int]], terminal_observations: list[Any],
                         time_feature: np.ndarray | None) -> np.ndarray:
        # Each s_T from the critic's states after its episode's last step (as sb3-contrib's rollout bootstraps)
        assert isinstance(buffer, (RecurrentRolloutBuffer, RecurrentDictRolloutBuffer))
        n_steps = buffer.buffer_size
        last = self._last_lstm_states.vf

        def after_step(stored: np.ndarray, final: th.Tensor) -> th.Tensor:
            columns = [th.as_tensor(stored[row + 1][:, env], device=self.device) if row + 1 < n_steps else final[:, env]
                       for row, env in zip(*index, strict=True)]
            return th.stack(columns, dim=1)

        states = (after_step(buffer.hidden_states_vf, last[0]), after_step(buffer.cell_states_vf, last[1]))
        obs = obs_as_tensor(stack_observations(terminal_observations), self.device)
        no_start = th.zeros(len(terminal_observations), device=self.device)
        return self.policy.predict_values(obs, states, no_start).flatten().cpu().numpy()  # type: ignore[call-arg]

    @th.no_grad()
    def _last_values(self, new_obs: Any, dones: np.ndarray, time_feature: np.ndarray | None) -> th.Tensor:
        # As sb3-contrib's rollout: the critic from its states after the last step, reset where an episode ended
        starts = th.as_tensor(dones, dtype=th.float32, device=self.device)
        return self.policy.predict_values(obs_as_tensor(new_obs, self.device), self._last_lstm_states.vf,  # type: ignore[call-arg]
                                          starts)

    def _sb3_collect_rollouts(self, env: VecEnv, callback: BaseCallback, rollout_buffer: RolloutBuffer,
                              n_rollout_steps: int) -> bool:
        return recurrent_ppo_rollout(self, env, callback, rollout_buffer, n_rollout_steps)

    def _training_samples(self) -> RolloutBufferSamples:
        # sb3-contrib's padded sequences, as the policy step and the critic fit read them (built once an update)
        return sequence_samples(super()._training_samples())

    def predict(
        self,
        observation: Any,
        state: tuple[Any, ...] | None = None,
        episode_start: Any = None,
        deterministic: bool = False,
    ) -> tuple[Any, tuple[Any, ...] | None]:
        """
        Get the policy action from an observation and the LSTM states (as ``RecurrentPPO.predict``).

        :param observation: the input observation
        :param state: The last hidden and cell states of the actor's LSTM (``None``: zeros, a new episode)
        :param episode_start: Whether each observation starts an episode (its states are then reset)
        :param deterministic: Whether or not to return deterministic actions.
        :return: the model's action and the next LSTM states (to pass as ``state`` at the next step)
        """
        return self.policy.predict(observation, state, episode_start, deterministic)


class RecurrentVanillaPG(RecurrentMixin, VanillaPG):
    """
    :class:`~sb3_pg.vpg.VanillaPG` with a recurrent policy (see :class:`RecurrentMixin`): the
    policy gradient through time, over whole sequences. VanillaPG's arguments, except those the mixin refuses.
    """

    __signature__ = inspect.signature(VanillaPG)

    def learn(self, total_timesteps: int, callback: MaybeCallback = None, log_interval: int | None = 1,
              tb_log_name: str = "sb3pg_RecurrentVanillaPG", reset_num_timesteps: bool = True,
              progress_bar: bool = False) -> "RecurrentVanillaPG":
        return super().learn(total_timesteps, callback, log_interval, tb_log_name, reset_num_timesteps, progress_bar)


class RecurrentNPG(RecurrentMixin, NPG):
    """
    :class:`~sb3_pg.npg.NPG` with a recurrent policy (see :class:`RecurrentMixin`): the Fisher of the
    mean KL over the real steps of whole sequences, its subsample one of sequences. NPG's arguments,
    except those the mixin refuses.
    """

    __signature__ = inspect.signature(NPG)

    def learn(self, total_timesteps: int, callback: MaybeCallback = None, log_interval: int | None = 1,
              tb_log_name: str = "sb3pg_RecurrentNPG", reset_num_timesteps: bool = True,
              progress_bar: bool = False) -> "RecurrentNPG":
        return super().learn(total_timesteps, callback, log_interval, tb_log_name, reset_num_timesteps, progress_bar)


class RecurrentTRPO(RecurrentMixin, TRPO):
    """
    :class:`~sb3_pg.trpo.TRPO` with a recurrent policy (see :class:`RecurrentMixin`): the trust
    region is the mean KL over the real steps of whole sequences, each run from its stored LSTM
    states. TRPO's arguments, except those the mixin refuses.
    """

    __signature__ = inspect.signature(TRPO)

    def learn(self, total_timesteps: int, callback: MaybeCallback = None, log_interval: int | None = 1,
              tb_log_name: str = "sb3pg_RecurrentTRPO", reset_num_timesteps: bool = True,
              progress_bar: bool = False) -> "RecurrentTRPO":
        return super().learn(total_timesteps, callback, log_interval, tb_log_name, reset_num_timesteps, progress_bar)
