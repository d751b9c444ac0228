"""
Invalid-action masking for VanillaPG, NPG and TRPO: what sb3-contrib's ``MaskablePPO`` is for PPO.

Each maskable algorithm is its unmasked parent with :class:`MaskableMixin` in front. The mixin
changes what the actor reads (the observations with the env's ``action_masks()``, stored per
transition in sb3-contrib's maskable rollout buffers) and builds sb3-contrib's
``MaskableActorCriticPolicy``; the masks then act in the actor's outputs
(:mod:`sb3_pg.common.masking`), so the policy gradient, the KL, the Fisher-vector products and
the line search all see the masked distributions through the unmasked classes' own code.
"""

from typing import Any, ClassVar, TypeVar

import numpy as np
import torch as th
from gymnasium import spaces
from sb3_contrib.common.maskable.buffers import MaskableDictRolloutBuffer, MaskableRolloutBuffer
from sb3_contrib.common.maskable.policies import (
    MaskableActorCriticCnnPolicy,
    MaskableActorCriticPolicy,
    MaskableMultiInputActorCriticPolicy,
)
from sb3_contrib.common.maskable.utils import get_action_masks, is_masking_supported
from stable_baselines3.common.buffers import RolloutBuffer
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import MaybeCallback, PyTorchObs, RolloutBufferSamples
from stable_baselines3.common.vec_env import VecEnv

from sb3_pg.acktr import ACKTR
from sb3_pg.common.arguments import InvalidArgumentError, InvalidArgumentTypeError
from sb3_pg.common.buffers import PGMaskableDictRolloutBuffer, PGMaskableRolloutBuffer
from sb3_pg.common.masking import (
    MaskedObservations,
    fill_masked_values_and_log_probs,
    mask_size,
    maskable_ppo_rollout,
    masked_action_sampler,
    masked_observations,
)
from sb3_pg.common.policy_gradient import PolicyGradientBase
from sb3_pg.common.rollout import ActionSampler
from sb3_pg.common.surrogate import PolicyBatch
from sb3_pg.npg import NPG
from sb3_pg.trpo import TRPO
from sb3_pg.vpg import VanillaPG

SelfMaskable = TypeVar("SelfMaskable", bound="MaskableMixin")


def _env_name(env: Any) -> str:
    """:return: the env's id where it has one (its class name otherwise), for an error message"""
    specs = env.get_attr("spec") if isinstance(env, VecEnv) else [getattr(env, "spec", None)]
    spec = specs[0] if specs else None
    if spec is not None:
        return str(spec.id)
    inner = env.unwrapped if not isinstance(env, VecEnv) else env.get_attr("unwrapped")[0]
    return type(inner).__name__


class MaskableMixin(PolicyGradientBase):
    """
    What a maskable algorithm adds to its unmasked parent (``class MaskableTRPO(MaskableMixin,
    TRPO)``): sb3-contrib's maskable policies and rollout buffers, the env's masks read at
    every step (``learn(use_masking=True)``) and kept with each transition, and
    ``predict(..., action_masks=...)``. ``Discrete``, ``MultiDiscrete`` and ``MultiBinary`` actions.
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {
        "MlpPolicy": MaskableActorCriticPolicy,
        "CnnPolicy": MaskableActorCriticCnnPolicy,
        "MultiInputPolicy": MaskableMultiInputActorCriticPolicy,
    }
    _policy_base: ClassVar[type[BasePolicy]] = MaskableActorCriticPolicy
    _action_spaces: ClassVar[tuple[type[spaces.Space], ...]] = (spaces.Discrete, spaces.MultiDiscrete, spaces.MultiBinary)
    #: Whether the rollouts read the env's masks (set by each ``learn``)
    use_masking: bool = True

    def _setup_model(self) -> None:
        buffer_class = self.rollout_buffer_class
        if buffer_class is not None and not issubclass(buffer_class, (MaskableRolloutBuffer, MaskableDictRolloutBuffer)):
            raise InvalidArgumentTypeError(
                f"{type(self).__name__} stores each transition's action masks: rollout_buffer_class must derive from "
                f"sb3-contrib's MaskableRolloutBuffer or MaskableDictRolloutBuffer, got {buffer_class.__name__}"
            )
        super()._setup_model()

    @staticmethod
    def _default_rollout_buffer_class(dict_observations: bool) -> type[RolloutBuffer]:
        return PGMaskableDictRolloutBuffer if dict_observations else PGMaskableRolloutBuffer

    def _make_policy(self) -> BasePolicy:
        # sb3-contrib's maskable policies take no use_sde (their actions are discrete)
        return self.policy_class(self.observation_space, self.action_space, self.lr_schedule, **self.policy_kwargs)

    def _env_action_masks(self, env: VecEnv) -> np.ndarray:
        """:return: the env's masks now, ``(n_envs, mask_size)`` (all ones where ``use_masking=False``)"""
        size = mask_size(self.action_space)
        if not self.use_masking:
            return np.ones((env.num_envs, size), dtype=bool)
        return np.asarray(get_action_masks(env), dtype=bool).reshape(env.num_envs, size)

    def _actor_input(self, env: VecEnv, obs_tensor: PyTorchObs) -> tuple[MaskedObservations, dict[str, np.ndarray]]:
        masks = self._env_action_masks(env)
        return masked_observations(obs_tensor, masks), {"action_masks": masks}

    def _action_sampler(self) -> ActionSampler:
        return masked_action_sampler(self.policy)  # type: ignore[arg-type]

    def _policy_actions(self, actor_input: MaskedObservations) -> np.ndarray:
        with th.no_grad():
            actions = self.policy(actor_input.observations, action_masks=actor_input.action_masks)[0]
        return actions.cpu().numpy()

    def _fill_values_and_log_probs(self, buffer: RolloutBuffer) -> None:
        fill_masked_values_and_log_probs(self.policy, buffer, self.action_space)  # type: ignore[arg-type]

    def _sb3_collect_rollouts(self, env: VecEnv, callback: BaseCallback, rollout_buffer: RolloutBuffer,
                              n_rollout_steps: int) -> bool:
        # batched_rollout=False: sb3-contrib's own per-step rollout with masks (MaskablePPO's), not a copy of it
        return maskable_ppo_rollout(self, env, callback, rollout_buffer, n_rollout_steps, self.use_masking)

    def _policy_batch(self, data: RolloutBufferSamples) -> tuple[PolicyBatch, dict[str, Any]]:
        # The policy step's observations carry their masks; the critic fit reads ``data`` as it is
        masks = data.action_masks  # type: ignore[attr-defined]  # a maskable buffer's samples
        masked = data._replace(observations=masked_observations(data.observations, masks))  # type: ignore[arg-type]
        return super()._policy_batch(masked)

    def predict(
        self,
        observation: np.ndarray | dict[str, np.ndarray],
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
        action_masks: np.ndarray | None = None,
    ) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:
        """
        Get the policy action from an observation, among the valid actions (as ``MaskablePPO.predict``).

        :param observation: the input observation
        :param state: The last hidden states (can be None, used in recurrent policies)
        :param episode_start: The last masks (can be None, used in recurrent policies)
            this correspond to beginning of episodes,
            where the hidden states of the RNN must be reset.
        :param deterministic: Whether or not to return deterministic actions.
        :param action_masks: Action masks to apply to the action distribution (``None``: none, all actions valid)
        :return: the model's action and the next hidden state
            (used in recurrent policies)
        """
        return self.policy.predict(observation, state, episode_start, deterministic, action_masks=action_masks)  # type: ignore[call-arg]

    def learn(  # type: ignore[override]
        self: SelfMaskable,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int | None = 1,
        tb_log_name: str = "sb3pg_Maskable",
        reset_num_timesteps: bool = True,
        use_masking: bool = True,
        progress_bar: bool = False,
    ) -> SelfMaskable:
        """
        SB3's ``learn`` (as ``MaskablePPO.learn``).

        :param use_masking: Whether to read the env's ``action_masks()`` at every step and train on
            the masked distributions; ``False`` trains as the unmasked algorithm (all actions valid)
        :raises ValueError: where ``use_masking`` is set and the env has no ``action_masks()``
            (before anything is collected or changed)
        """
        if use_masking and self.env is not None and not is_masking_supported(self.env):
            raise InvalidArgumentError(
                f"{type(self).__name__}.learn(use_masking=True): the env {_env_name(self.env)} has no action_masks() method. "
                f"Give it one, wrap it in sb3_contrib.common.wrappers.ActionMasker, or pass use_masking=False"
            )
        self.use_masking = use_masking
        return super().learn(total_timesteps=total_timesteps, callback=callback, log_interval=log_interval,
                             tb_log_name=tb_log_name, reset_num_timesteps=reset_num_timesteps, progress_bar=progress_bar)


class MaskableVanillaPG(MaskableMixin, VanillaPG):
    """
    :class:`~sb3_pg.vpg.VanillaPG` with invalid-action masking (see :class:`MaskableMixin`); the
    arguments are VanillaPG's, except ``use_sde`` (discrete actions only). Learn with
    ``learn(..., use_masking=True)`` and predict with ``predict(obs, action_masks=...)``.
    """

    def learn(self, total_timesteps: int, callback: MaybeCallback = None, log_interval: int | None = 1,  # type: ignore[override]
              tb_log_name: str = "sb3pg_MaskableVanillaPG", reset_num_timesteps: bool = True, use_masking: bool = True,
              progress_bar: bool = False) -> "MaskableVanillaPG":
        return super().learn(total_timesteps, callback, log_interval, tb_log_name, reset_num_timesteps, use_masking, progress_bar)


class MaskableNPG(MaskableMixin, NPG):
    """
    :class:`~sb3_pg.npg.NPG` with invalid-action masking (see :class:`MaskableMixin`): the Fisher
    matrix is that of the masked distributions. NPG's arguments, except ``use_sde``.
    """

    def learn(self, total_timesteps: int, callback: MaybeCallback = None, log_interval: int | None = 1,  # type: ignore[override]
              tb_log_name: str = "sb3pg_MaskableNPG", reset_num_timesteps: bool = True, use_masking: bool = True,
              progress_bar: bool = False) -> "MaskableNPG":
        return super().learn(total_timesteps, callback, log_interval, tb_log_name, reset_num_timesteps, use_masking, progress_bar)


class MaskableTRPO(MaskableMixin, TRPO):
    """
    :class:`~sb3_pg.trpo.TRPO` with invalid-action masking (see :class:`MaskableMixin`): the
    trust region is measured by the KL of the masked distributions, over the valid actions only.
    TRPO's arguments, except ``use_sde``.
    """

    def learn(self, total_timesteps: int, callback: MaybeCallback = None, log_interval: int | None = 1,  # type: ignore[override]
              tb_log_name: str = "sb3pg_MaskableTRPO", reset_num_timesteps: bool = True, use_masking: bool = True,
              progress_bar: bool = False) -> "MaskableTRPO":
        return super().learn(total_timesteps, callback, log_interval, tb_log_name, reset_num_timesteps, use_masking, progress_bar)


class MaskableACKTR(MaskableMixin, ACKTR):
    """
    :class:`~sb3_pg.acktr.ACKTR` with invalid-action masking (see :class:`MaskableMixin`): K-FAC's
    factors are those of the masked distributions (actions sampled among the valid ones).
    ACKTR's arguments, except ``use_sde``.
    """

    def learn(self, total_timesteps: int, callback: MaybeCallback = None, log_interval: int | None = 1,  # type: ignore[override]
              tb_log_name: str = "sb3pg_MaskableACKTR", reset_num_timesteps: bool = True, use_masking: bool = True,
              progress_bar: bool = False) -> "MaskableACKTR":
        return super().learn(total_timesteps, callback, log_interval, tb_log_name, reset_num_timesteps, use_masking, progress_bar)
