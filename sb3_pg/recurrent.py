"""
Recurrent policies for VanillaPG, NPG and TRPO: what sb3-contrib's ``RecurrentPPO`` is for PPO.

Each recurrent algorithm is its feed-forward parent with :class:`RecurrentMixin` in front. The
mixin builds sb3-contrib's ``RecurrentActorCriticPolicy`` (``MlpLstmPolicy``, ``CnnLstmPolicy``,
``MultiInputLstmPolicy``) and its recurrent rollout buffers, collects with sb3-contrib's own
recurrent rollout (the LSTM states carried across steps and batches, reset at episode starts,
stored with each transition), and hands the policy step and the critic fit the batch as whole
padded sequences (:mod:`sb3_pg.common.recurrent`): the actor and the critic run their LSTMs over
each sequence from its stored states, so the policy gradient, the surrogate, the KL, the
Fisher-vector products, the line search and the critic's loss are those of the real steps through
time, and the Fisher's subsample is one of sequences. The parents' code does the rest unchanged.
"""

import inspect
from typing import Any, ClassVar, TypeVar

from gymnasium import spaces
from sb3_contrib.common.recurrent.buffers import RecurrentDictRolloutBuffer, RecurrentRolloutBuffer
from sb3_contrib.common.recurrent.policies import (
    RecurrentActorCriticCnnPolicy,
    RecurrentActorCriticPolicy,
    RecurrentMultiInputActorCriticPolicy,
)
from stable_baselines3.common.buffers import RolloutBuffer
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import MaybeCallback, RolloutBufferSamples
from stable_baselines3.common.vec_env import VecEnv

from sb3_pg.common.arguments import InvalidArgumentError, InvalidArgumentTypeError
from sb3_pg.common.buffers import PGRecurrentDictRolloutBuffer, PGRecurrentRolloutBuffer, ValueTargetMixin
from sb3_pg.common.critic import CriticBatch
from sb3_pg.common.policy_gradient import PolicyGradientBase
from sb3_pg.common.recurrent import initial_lstm_states, recurrent_ppo_rollout, sequence_samples
from sb3_pg.common.surrogate import PolicyBatch
from sb3_pg.npg import NPG
from sb3_pg.trpo import TRPO
from sb3_pg.vpg import VanillaPG

SelfRecurrent = TypeVar("SelfRecurrent", bound="RecurrentMixin")


def _signature_of(parent: type) -> inspect.Signature:
    """:return: ``parent``'s constructor signature with the recurrent default ``batched_rollout=False``
    (what ``inspect.signature``, rl-zoo's hyperparameter check and the docs read)"""
    signature = inspect.signature(parent)
    return signature.replace(parameters=[p.replace(default=False) if p.name == "batched_rollout" else p
                                         for p in signature.parameters.values()])

#: What a recurrent algorithm refuses, with why: (argument, the value it must keep, the reason)
_REFUSED: tuple[tuple[str, Any, str], ...] = (
    ("batched_rollout", False, "the rollout is sb3-contrib's recurrent one (RecurrentPPO's), which carries the LSTM "
                               "states from step to step with the whole policy at each step"),
    ("batch_episodes", None, "its batches are n_steps per env, stored as sequences with their LSTM states"),
    ("critic_time_feature", False, "its critic reads the observations through its LSTM, and no t / T"),
    ("fisher", "exact", "K-FAC factors nn.Linear and nn.Conv2d layers, not an LSTM"),
    ("cg_preconditioner", None, "K-FAC factors nn.Linear and nn.Conv2d layers, not an LSTM"),
)


class RecurrentMixin(PolicyGradientBase):
    """
    What a recurrent algorithm adds to its feed-forward parent (``class RecurrentTRPO(RecurrentMixin,
    TRPO)``): sb3-contrib's recurrent policies and rollout buffers, its recurrent rollout, the batch
    as whole sequences, and ``predict(obs, state, episode_start)`` with the LSTM states. Every
    action space the parent takes, multiple envs, GAE, both critics' fits (L-BFGS on the whole
    batch; Adam over minibatches of whole sequences, ``batch_size`` steps on average).

    The parent's arguments, except: ``batched_rollout`` (``False``, the only rollout),
    ``batch_episodes``, ``critic_time_feature``, ``value_fitter="kfac"`` and, for NPG and TRPO,
    ``fisher="kfac"`` and ``cg_preconditioner="kfac"`` (K-FAC factors no LSTM): each refused with a
    ``ValueError``. ``policy_kwargs`` takes sb3-contrib's ``lstm_hidden_size``, ``n_lstm_layers``,
    ``shared_lstm``, ``enable_critic_lstm`` and ``lstm_kwargs``.
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {
        "MlpLstmPolicy": RecurrentActorCriticPolicy,
        "CnnLstmPolicy": RecurrentActorCriticCnnPolicy,
        "MultiInputLstmPolicy": RecurrentMultiInputActorCriticPolicy,
    }
    _policy_base: ClassVar[type[BasePolicy]] = RecurrentActorCriticPolicy

    def __init__(self, policy: Any, env: Any, *args: Any, batched_rollout: bool = False, **kwargs: Any):
        kwargs["batched_rollout"] = batched_rollout
        for name, kept, reason in _REFUSED:
            if name in kwargs and kwargs[name] != kept:
                raise InvalidArgumentError(f"{type(self).__name__} takes no {name}={kwargs[name]!r}: {reason}")
        if kwargs.get("value_fitter") == "kfac":
            raise InvalidArgumentError(f"{type(self).__name__} takes no value_fitter='kfac': K-FAC factors nn.Linear and "
                                       f"nn.Conv2d layers, not the critic's LSTM; use 'lbfgs' or 'adam'")
        super().__init__(policy, env, *args, **kwargs)

    def _setup_rollout_buffer(self) -> None:
        buffer_class = self.rollout_buffer_class
        if buffer_class is None:
            dict_observations = isinstance(self.observation_space, spaces.Dict)
            self.rollout_buffer_class = PGRecurrentDictRolloutBuffer if dict_observations else PGRecurrentRolloutBuffer
        elif not issubclass(buffer_class, (RecurrentRolloutBuffer, RecurrentDictRolloutBuffer)):
            raise InvalidArgumentTypeError(
                f"{type(self).__name__} stores each transition's LSTM states: rollout_buffer_class must derive from "
                f"sb3-contrib's RecurrentRolloutBuffer or RecurrentDictRolloutBuffer, got {buffer_class.__name__}"
            )
        assert self.rollout_buffer_class is not None
        if issubclass(self.rollout_buffer_class, ValueTargetMixin):
            self.rollout_buffer_kwargs = {**self.rollout_buffer_kwargs, "value_target": self.value_target}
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

    def _sb3_collect_rollouts(self, env: VecEnv, callback: BaseCallback, rollout_buffer: RolloutBuffer,
                              n_rollout_steps: int) -> bool:
        return recurrent_ppo_rollout(self, env, callback, rollout_buffer, n_rollout_steps)

    def _policy_batch(self, data: RolloutBufferSamples) -> tuple[PolicyBatch, dict[str, Any]]:
        return super()._policy_batch(sequence_samples(data))

    def _critic_batch(self, data: RolloutBufferSamples) -> CriticBatch:
        return super()._critic_batch(sequence_samples(data))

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

    __signature__ = _signature_of(VanillaPG)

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

    __signature__ = _signature_of(NPG)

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

    __signature__ = _signature_of(TRPO)

    def learn(self, total_timesteps: int, callback: MaybeCallback = None, log_interval: int | None = 1,
              tb_log_name: str = "sb3pg_RecurrentTRPO", reset_num_timesteps: bool = True,
              progress_bar: bool = False) -> "RecurrentTRPO":
        return super().learn(total_timesteps, callback, log_interval, tb_log_name, reset_num_timesteps, progress_bar)
