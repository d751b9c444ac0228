"""
Base class of sb3-pg's algorithms (thesis chapters 2 to 4).

Everything the thesis's Algorithms 1, 2, 3 and 5 share lives here: rollouts (SB3's, or whole
episodes), advantages (SB3's GAE), the baseline fit, step-size schedules, guards against
non-finite steps, and logging. ``train()`` is: batch -> policy step -> value fit -> record;
a subclass supplies only :meth:`PolicyGradientBase._policy_step`.
"""

import math
from abc import abstractmethod
from dataclasses import dataclass
from typing import Any, ClassVar, TypeVar

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import RolloutBuffer
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm
from stable_baselines3.common.policies import ActorCriticCnnPolicy, ActorCriticPolicy, BasePolicy, MultiInputActorCriticPolicy
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, PyTorchObs, RolloutBufferSamples, Schedule
from stable_baselines3.common.utils import FloatSchedule, explained_variance, obs_as_tensor, update_learning_rate
from stable_baselines3.common.vec_env import VecEnv
from torch import nn

from sb3_pg.common.buffers import VALUE_TARGETS, PGDictRolloutBuffer, PGRolloutBuffer
from sb3_pg.common.natural_gradient import assign_flat_parameters, flat_grad, flat_parameters
from sb3_pg.common.policy_parts import (
    actor_parameters,
    critic_parameters,
    distribution_inputs,
    kl_per_state,
    torch_distribution,
    widen_critic_input,
)
from sb3_pg.common.rollout import (
    ActionSampler,
    add_transition,
    cut_by_time_limit,
    env_actions,
    fill_values_and_log_probs,
    predict_values,
    stack_observations,
)
from sb3_pg.common.schedules import StepSizeSchedule, validate_step_size
from sb3_pg.common.validation import check_positive_int, check_unit_interval
from sb3_pg.common.value_fitting import VALUE_FITTERS, fit_full_batch_lbfgs, fit_minibatch_adam, make_adam, value_loss

SelfPolicyGradientBase = TypeVar("SelfPolicyGradientBase", bound="PolicyGradientBase")

SUPPORTED_ACTION_SPACES = (spaces.Box, spaces.Discrete, spaces.MultiDiscrete, spaces.MultiBinary)

#: The Adam critic's learning rate when none is given (sb3-contrib's TRPO default)
ADAM_CRITIC_LEARNING_RATE = 1e-3


@dataclass
class PolicyBatch:
    """One iteration's data for the policy step, with the policy's state at ``theta_k``."""

    observations: PyTorchObs
    actions: th.Tensor
    advantages: th.Tensor
    #: Log-probabilities of the actions under ``theta_k`` (no graph)
    old_log_prob: th.Tensor
    #: Action distribution(s) under ``theta_k`` (no graph)
    old_distribution: Any
    #: Actor's parameters, the ones the step moves
    params: list[nn.Parameter]
    #: Gradient of ``mean(A * log pi)`` over ``params`` at ``theta_k`` (an ascent direction)
    gradient: th.Tensor


class PolicyGradientBase(OnPolicyAlgorithm):
    """
    Common base of VanillaPG, NPG and TRPO (not to be used directly).

    :param policy: The policy model to use (MlpPolicy, CnnPolicy, MultiInputPolicy, ...)
    :param env: The environment to learn from (if registered in Gym, can be str)
    :param learning_rate: Base step size of the policy update, ``alpha_0``: a float or an SB3
        schedule of the remaining progress (see each algorithm for what the step means)
    :param n_steps: Number of steps to run for each environment per update; the batch is
        ``n_steps * n_envs`` transitions (Algorithm 2). Ignored when ``batch_episodes`` is set
    :param batch_episodes: If set, each batch is exactly this many complete episodes, each
        collected from its start under the current policy (Algorithm 1's batches)
    :param gamma: Discount factor
    :param gae_lambda: Factor for trade-off of bias vs variance for Generalized Advantage
        Estimator; 1.0 gives ``R^gamma - V`` (Algorithm 1's advantage)
    :param normalize_advantage: Whether to normalize the advantages (not in the thesis)
    :param value_target: The critic's regression target: ``"discounted_return"`` (the thesis's
        ``R^gamma``, bootstrapped at cut trajectories) or ``"lambda_return"`` (SB3's TD(lambda))
    :param value_fitter: ``"lbfgs"``: L-BFGS on the full batch (the thesis), or ``"adam"``:
        Adam over minibatches (as sb3-contrib's TRPO)
    :param critic_learning_rate: Learning rate of the Adam critic fit (``value_fitter="adam"``),
        float or schedule; ``None``: 1e-3. The L-BFGS fit takes none (its strong-Wolfe line
        search chooses each step): giving one with ``value_fitter="lbfgs"`` is a ``ValueError``
    :param n_critic_updates: L-BFGS iterations (thesis: at most 10), or Adam epochs
    :param value_target_mixing: Fit the critic to ``(1 - m) * target + m * V_old`` (the predictions
        the advantages used) instead of the target: a damped fit; the thesis's code used 0.1
    :param batch_size: Minibatch size of the Adam value fit
    :param step_schedule: ``"constant"`` or ``"harmonic"``: ``alpha_k = alpha_0 / (floor(k / delta) + 1)``
    :param schedule_delta: ``delta`` of the harmonic schedule
    :param use_sde: Whether to use generalized State Dependent Exploration (gSDE)
    :param sde_sample_freq: Sample a new noise matrix every n steps when using gSDE
    :param batched_rollout: Sample each step's action with the actor alone and compute the
        values and log-probabilities for the whole batch after the last step (same batch as
        SB3's rollout, faster); ``False``: SB3's ``collect_rollouts``, which runs the whole
        policy every step
    :param clip_actions: Clip Box actions to the bounds before ``env.step`` (SB3's rollout);
        ``False`` sends the raw Gaussian sample (the thesis's code), which the buffer stores
        either way. ``predict`` (and rl-zoo's ``enjoy``) still clip, as SB3's always do
    :param bootstrap_time_limits: Where a time limit ends an episode, add ``gamma * V(s_T)`` to
        the last reward (SB3's rollout); ``False`` treats it as terminal, ``V = 0`` after it (the
        thesis's code)
    :param critic_time_feature: The critic (baseline) also reads ``t / T``, the observation's step
        within its episode over the env's step limit (``spec.max_episode_steps``); the policy
        does not (the thesis's code). The critic's MLP is rebuilt one input wider, so SB3's
        ``policy.predict_values`` / ``evaluate_actions`` / ``forward`` no longer apply to it
        (``predict`` does). Needs the batched rollout and an env with a step limit
    :param rollout_buffer_class: Rollout buffer class to use. If ``None``, it will be automatically selected.
    :param rollout_buffer_kwargs: Keyword arguments to pass to the rollout buffer on creation.
    :param stats_window_size: Window size for the rollout logging, specifying the number of episodes to average
        the reported success rate, mean episode length, and mean reward over
    :param tensorboard_log: the log location for tensorboard (if None, no logging)
    :param policy_kwargs: additional arguments to be passed to the policy on creation
    :param verbose: Verbosity level: 0 for no output, 1 for info messages, 2 for debug messages
    :param seed: Seed for the pseudo random generators
    :param device: Device (cpu, cuda, ...) on which the code should be run.
    :param _init_setup_model: Whether or not to build the network at the creation of the instance
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {
        "MlpPolicy": ActorCriticPolicy,
        "CnnPolicy": ActorCriticCnnPolicy,
        "MultiInputPolicy": MultiInputActorCriticPolicy,
    }

    def __init__(
        self,
        policy: str | type[ActorCriticPolicy],
        env: GymEnv | str,
        learning_rate: float | Schedule | None,
        n_steps: int = 2048,
        batch_episodes: int | None = None,
        gamma: float = 0.99,
        gae_lambda: float = 0.98,
        normalize_advantage: bool = False,
        value_target: str = "discounted_return",
        value_fitter: str = "lbfgs",
        critic_learning_rate: float | Schedule | None = None,
        n_critic_updates: int = 10,
        value_target_mixing: float = 0.0,
        batch_size: int = 128,
        step_schedule: str = "constant",
        schedule_delta: int = 1,
        use_sde: bool = False,
        sde_sample_freq: int = -1,
        batched_rollout: bool = True,
        clip_actions: bool = True,
        bootstrap_time_limits: bool = True,
        critic_time_feature: bool = False,
        rollout_buffer_class: type[RolloutBuffer] | None = None,
        rollout_buffer_kwargs: dict[str, Any] | None = None,
        stats_window_size: int = 100,
        tensorboard_log: str | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: th.device | str = "auto",
        _init_setup_model: bool = True,
    ):
        # Everything is checked before an environment or a network is built
        if self._learning_rate_sets_policy_step:
            StepSizeSchedule(learning_rate, step_schedule, schedule_delta)  # type: ignore[arg-type]
        elif learning_rate is not None:
            validate_step_size("learning_rate", learning_rate)
        check_positive_int("n_steps", n_steps)
        if batch_episodes is not None:
            check_positive_int("batch_episodes", batch_episodes)
        check_unit_interval("gamma", gamma)
        check_unit_interval("gae_lambda", gae_lambda)
        if value_target not in VALUE_TARGETS:
            raise ValueError(f"value_target must be one of {VALUE_TARGETS}, got {value_target!r}")
        if value_fitter not in VALUE_FITTERS:
            raise ValueError(f"value_fitter must be one of {VALUE_FITTERS}, got {value_fitter!r}")
        if critic_learning_rate is not None:
            validate_step_size("critic_learning_rate", critic_learning_rate)
        self.value_fitter = value_fitter
        self.critic_learning_rate = critic_learning_rate
        self._check_critic_learning_rate(learning_rate)
        check_positive_int("n_critic_updates", n_critic_updates)
        check_unit_interval("value_target_mixing", value_target_mixing, open_right=True)
        if not batched_rollout and (not clip_actions or not bootstrap_time_limits):
            raise ValueError(
                "clip_actions=False and bootstrap_time_limits=False need the batched rollout: SB3's collect_rollouts "
                "(batched_rollout=False) always clips and bootstraps"
            )
        if critic_time_feature and not batched_rollout:
            raise ValueError(
                "critic_time_feature=True needs the batched rollout: SB3's collect_rollouts (batched_rollout=False) "
                "runs the policy's own critic, which does not read the time feature"
            )
        check_positive_int("batch_size", batch_size)
        if rollout_buffer_class is not None and (value_target == "discounted_return" or critic_time_feature):
            if not issubclass(rollout_buffer_class, (PGRolloutBuffer, PGDictRolloutBuffer)):
                needs = "critic_time_feature=True" if critic_time_feature else "value_target='discounted_return'"
                raise ValueError(
                    f"{needs} needs a rollout buffer derived from "
                    f"sb3_pg.common.buffers.PGRolloutBuffer or PGDictRolloutBuffer, got {rollout_buffer_class.__name__}"
                )

        super().__init__(
            policy,
            env,
            # TRPO's may be None (the Adam critic's default): its _setup_lr_schedule handles it
            learning_rate=learning_rate,  # type: ignore[arg-type]
            n_steps=n_steps,
            gamma=gamma,
            gae_lambda=gae_lambda,
            # Neither an entropy bonus nor a joint actor-critic loss: the critic has its own fit
            ent_coef=0.0,
            vf_coef=0.0,
            max_grad_norm=float("inf"),
            use_sde=use_sde,
            sde_sample_freq=sde_sample_freq,
            rollout_buffer_class=rollout_buffer_class,
            rollout_buffer_kwargs=rollout_buffer_kwargs,
            stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log,
            policy_kwargs=policy_kwargs,
            verbose=verbose,
            device=device,
            seed=seed,
            _init_setup_model=False,
            supported_action_spaces=None,
        )
        # Without an env (``load(path)``) the spaces come later, from the saved model
        action_space = getattr(self, "action_space", None)
        if action_space is not None and not isinstance(action_space, SUPPORTED_ACTION_SPACES):
            names = ", ".join(s.__name__ for s in SUPPORTED_ACTION_SPACES)
            raise TypeError(f"{type(self).__name__} supports action spaces {names}; got {self.action_space}")

        self.batch_episodes = batch_episodes
        self.batched_rollout = batched_rollout
        self.clip_actions = clip_actions
        self.bootstrap_time_limits = bootstrap_time_limits
        self.critic_time_feature = critic_time_feature
        if critic_time_feature and self.env is not None:
            self._time_limit(self.env)  # fails here, not at learn(), for an env without a step limit
        self.normalize_advantage = normalize_advantage
        self.value_target = value_target
        self.step_schedule = step_schedule
        self.schedule_delta = schedule_delta
        self.n_critic_updates = n_critic_updates
        self.value_target_mixing = value_target_mixing
        self.batch_size = batch_size
        self.n_skipped_policy_steps = 0
        self.n_skipped_value_fits = 0

        if _init_setup_model:
            self._setup_model()

    # ------------------------------------------------------------------ setup

    def _setup_model(self) -> None:
        if self.rollout_buffer_class is None:
            dict_obs = isinstance(self.observation_space, spaces.Dict)
            self.rollout_buffer_class = PGDictRolloutBuffer if dict_obs else PGRolloutBuffer
        if issubclass(self.rollout_buffer_class, (PGRolloutBuffer, PGDictRolloutBuffer)):
            self.rollout_buffer_kwargs = {**self.rollout_buffer_kwargs, "value_target": self.value_target,
                                          "time_feature": self.critic_time_feature}
        super()._setup_model()
        if not isinstance(self.policy, ActorCriticPolicy):
            raise TypeError(f"{type(self).__name__} needs an ActorCriticPolicy, got {type(self.policy).__name__}")
        if self.critic_time_feature:
            # Before the critic's optimizer is built, and at load before the saved weights are
            widen_critic_input(self.policy, 1)
        # Built here, not in __init__, so that load(..., custom_objects={"learning_rate": ...})
        # changes the schedules that training then uses
        self.step_size_schedule = StepSizeSchedule(self.lr_schedule, self.step_schedule, self.schedule_delta)
        critic = critic_parameters(self.policy)
        if self.value_fitter == "lbfgs":
            self.critic_lr_schedule: Schedule | None = None
            # Unit initial step: the strong-Wolfe line search scales each step itself
            self.critic_optimizer: th.optim.Optimizer = th.optim.LBFGS(
                critic, lr=1.0, max_iter=self.n_critic_updates, line_search_fn="strong_wolfe"
            )
        else:
            critic_lr = self._critic_learning_rate()
            self.critic_lr_schedule = FloatSchedule(ADAM_CRITIC_LEARNING_RATE if critic_lr is None else critic_lr)
            self.critic_optimizer = make_adam(critic, lr=self.critic_lr_schedule(1.0))

    #: Whether ``learning_rate`` is the policy step's ``alpha_0`` (VanillaPG, NPG); TRPO's is the critic's
    _learning_rate_sets_policy_step: ClassVar[bool] = True

    @property
    def _schedule_progress(self) -> float:
        """
        SB3's remaining progress, clipped at 0: the last batch overshoots ``total_timesteps``
        when it is not a multiple of the batch, and a schedule evaluated below 0 (a linear one:
        a negative learning rate) would step the wrong way.
        """
        return max(0.0, self._current_progress_remaining)

    def _critic_learning_rate(self) -> float | Schedule | None:
        """:return: what sets the Adam critic's learning rate (``None``: the default)"""
        return self.learning_rate if not self._learning_rate_sets_policy_step else self.critic_learning_rate

    def _check_critic_learning_rate(self, learning_rate: float | Schedule | None) -> None:
        """:raises ValueError: if a critic learning rate is given for the L-BFGS fit, which has none"""
        name = "critic_learning_rate" if self._learning_rate_sets_policy_step else "learning_rate"
        value = self.critic_learning_rate if self._learning_rate_sets_policy_step else learning_rate
        if self.value_fitter == "lbfgs" and value is not None:
            raise ValueError(
                f"{name}={value!r} is the learning rate of the Adam critic fit, but value_fitter='lbfgs': L-BFGS "
                f"takes no learning rate (its strong-Wolfe line search chooses each step). Set value_fitter='adam' "
                f"to fit the critic with this {name}, or leave {name} unset"
            )

    def _excluded_save_params(self) -> list[str]:
        # Rebuilt from learning_rate and the schedule settings by _setup_model at load
        return [*super()._excluded_save_params(), "step_size_schedule", "critic_lr_schedule"]

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        # The policy's own optimizer only where an algorithm steps it (VanillaPG adds it)
        return ["policy", "critic_optimizer"], []

    # --------------------------------------------------------------- rollouts

    def _time_limit(self, env: VecEnv) -> int:
        """
        :return: ``T`` of the critic's time feature: the envs' common step limit, from their spec
            (``gym.make``), else from a ``TimeLimit`` wrapper around an unregistered env
        :raises ValueError: if an env has none, or the envs differ
        """
        limits = {getattr(spec, "max_episode_steps", None) for spec in env.get_attr("spec")}
        if None in limits:
            try:
                limits = set(env.get_attr("_max_episode_steps"))  # TimeLimit's own
            except AttributeError:
                pass
        if len(limits) != 1 or None in limits:
            raise ValueError(
                "critic_time_feature=True needs environments with one step limit (spec.max_episode_steps, or a "
                f"gymnasium TimeLimit wrapper); got {sorted(limits, key=str)}"
            )
        return int(limits.pop())  # type: ignore[arg-type]

    def _rollout_time_limit(self, env: VecEnv) -> int | None:
        """:return: ``T`` for this rollout's time features, ``None`` without ``critic_time_feature``"""
        return self._time_limit(env) if self.critic_time_feature else None

    @staticmethod
    def _episode_time(episode_steps: np.ndarray, time_limit: int | None) -> np.ndarray | None:
        """:return: the critic's time feature ``t / T`` at these steps within their episodes; ``None`` without it"""
        return None if time_limit is None else episode_steps / time_limit

    def _start_episode_clocks(self, n_envs: int) -> None:
        """Each env's step within its episode: 0 where an episode starts (after a reset, or a done)."""
        episode_steps: np.ndarray | None = getattr(self, "_episode_steps", None)
        if episode_steps is None or len(episode_steps) != n_envs:
            self._episode_steps = np.zeros(n_envs, dtype=np.int64)
        self._episode_steps[np.asarray(self._last_episode_starts, dtype=bool)] = 0

    def collect_rollouts(self, env: VecEnv, callback: BaseCallback, rollout_buffer: RolloutBuffer, n_rollout_steps: int) -> bool:
        """
        ``n_steps`` per environment (the batched rollout, or SB3's with ``batched_rollout=False``),
        or, with ``batch_episodes``, a batch of whole episodes (see :meth:`_collect_episodes`).
        """
        if self.batch_episodes is not None:
            return self._collect_episodes(env, callback)
        if not self.batched_rollout:
            return super().collect_rollouts(env, callback, rollout_buffer, n_rollout_steps)
        return self._collect_batched(env, callback, rollout_buffer, n_rollout_steps)

    def _collect_batched(self, env: VecEnv, callback: BaseCallback, rollout_buffer: RolloutBuffer, n_rollout_steps: int) -> bool:
        """
        SB3's ``collect_rollouts`` with the per-step work cut to the actor: each step samples
        the action with the actor alone (the same random numbers as ``policy(obs)``); after the
        last step, one pass over the batch computes the values and log-probabilities, and one
        more the values of the observations that ended in a time limit (SB3's bootstrap
        ``r += gamma V(s_T)``) and of the last observation. The buffer, ``num_timesteps``,
        ``ep_info_buffer``, ``_last_obs`` and ``_last_episode_starts`` end as SB3's would; callbacks
        see the same ``locals``, except that ``values`` and ``log_probs`` are ``None`` until
        ``on_rollout_end`` (and ``terminal_value`` stays ``None``).
        """
        assert self._last_obs is not None, "No previous observation was provided"
        self.policy.set_training_mode(False)
        n_steps = 0
        rollout_buffer.reset()
        if self.use_sde:
            self.policy.reset_noise(env.num_envs)
        callback.on_rollout_start()
        sampler = ActionSampler(self.policy)
        # Computed for the whole batch after the last step
        values = log_probs = None
        # (buffer row, env index, terminal observation, its step in the episode) of each episode cut by a time limit
        timeouts: list[tuple[int, int, Any, int]] = []
        self._start_episode_clocks(env.num_envs)
        time_limit = self._rollout_time_limit(env)
        while n_steps < n_rollout_steps:
            if self.use_sde and self.sde_sample_freq > 0 and n_steps % self.sde_sample_freq == 0:
                self.policy.reset_noise(env.num_envs)
            obs_tensor = obs_as_tensor(self._last_obs, self.device)  # type: ignore[arg-type]
            actions = sampler(obs_tensor).cpu().numpy()
            clipped_actions = env_actions(self.policy, self.action_space, actions, clip=self.clip_actions)
            new_obs, rewards, dones, infos = env.step(clipped_actions)
            self.num_timesteps += env.num_envs
            callback.update_locals(locals())
            if not callback.on_step():
                return False
            self._update_info_buffer(infos, dones)
            n_steps += 1
            if isinstance(self.action_space, spaces.Discrete):
                actions = actions.reshape(-1, 1)
            for idx, done in enumerate(dones):
                if self.bootstrap_time_limits and done and cut_by_time_limit(infos[idx]):
                    terminal_obs = infos[idx]["terminal_observation"]
                    terminal_value = None  # computed in batch with the others, after the last step
                    timeouts.append((rollout_buffer.pos, idx, terminal_obs, int(self._episode_steps[idx]) + 1))
            if time_limit is not None:
                rollout_buffer.time_features[rollout_buffer.pos] = self._episode_time(self._episode_steps, time_limit)  # type: ignore[attr-defined]
            add_transition(rollout_buffer, self._last_obs, actions, rewards, self._last_episode_starts)  # type: ignore[arg-type]
            self._last_obs = new_obs  # type: ignore[assignment]
            self._last_episode_starts = dones
            self._episode_steps = np.where(dones, 0, self._episode_steps + 1)

        fill_values_and_log_probs(self.policy, rollout_buffer, self.action_space)
        if timeouts:
            rows, envs, terminal, terminal_steps = zip(*timeouts, strict=True)
            terminal_time = self._episode_time(np.array(terminal_steps), time_limit)
            terminal_values = predict_values(self.policy, stack_observations(list(terminal)), self.device, terminal_time)
            rollout_buffer.rewards[list(rows), list(envs)] += self.gamma * terminal_values.cpu().numpy()
        values = predict_values(self.policy, new_obs, self.device, self._episode_time(self._episode_steps, time_limit))  # type: ignore[arg-type]
        rollout_buffer.compute_returns_and_advantage(last_values=values, dones=dones)
        callback.update_locals(locals())
        callback.on_rollout_end()
        return True

    def _collect_episodes(self, env: VecEnv, callback: BaseCallback) -> bool:
        """
        Collect exactly ``batch_episodes`` complete episodes, each from its first step under the
        current policy, into a new buffer of that many transitions.

        All environments start a fresh episode; each starts another while fewer than
        ``batch_episodes`` have been started. An environment whose episode was not started
        within the count keeps stepping (a ``VecEnv`` steps all environments) until the others
        finish, and those steps are discarded (``rollout/discarded_steps``); ``num_timesteps``
        counts them all. Actions come from the actor alone
        (:class:`~sb3_pg.common.rollout.ActionSampler`, or ``policy(obs)`` with
        ``batched_rollout=False``); the kept transitions are selected, and their values and
        log-probabilities computed, for the whole batch at once.
        """
        assert self.batch_episodes is not None
        n_envs = env.num_envs
        self.policy.set_training_mode(False)
        if not np.all(self._last_episode_starts):
            self._last_obs = env.reset()  # type: ignore[assignment]
            self._last_episode_starts = np.ones((n_envs,), dtype=bool)
        self._start_episode_clocks(n_envs)
        if self.use_sde:
            self.policy.reset_noise(n_envs)
        callback.on_rollout_start()
        sampler = ActionSampler(self.policy)

        active = np.arange(n_envs) < self.batch_episodes
        n_started = int(active.sum())
        # Per step, for all envs: what the buffer may keep, and whether it is kept
        steps: dict[str, list] = {"obs": [], "actions": [], "rewards": [], "dones": [], "kept": [], "episode_steps": []}
        terminal: dict[tuple[int, int], Any] = {}  # (step, env) -> terminal observation, time limits only
        n_steps = 0
        while active.any():
            if self.use_sde and self.sde_sample_freq > 0 and n_steps % self.sde_sample_freq == 0:
                self.policy.reset_noise(n_envs)
            obs_tensor = obs_as_tensor(self._last_obs, self.device)  # type: ignore[arg-type]
            if self.batched_rollout:
                actions = sampler(obs_tensor).cpu().numpy()
            else:
                with th.no_grad():
                    actions = self.policy(obs_tensor)[0].cpu().numpy()
            clipped_actions = env_actions(self.policy, self.action_space, actions, clip=self.clip_actions)
            new_obs, rewards, dones, infos = env.step(clipped_actions)
            self.num_timesteps += n_envs
            callback.update_locals(locals())
            if not callback.on_step():
                return False
            stepped = np.flatnonzero(active)
            self._update_info_buffer([infos[i] for i in stepped], dones[stepped])
            for idx in np.flatnonzero(dones & active):
                info = infos[idx]
                if self.bootstrap_time_limits and cut_by_time_limit(info):
                    terminal[(n_steps, int(idx))] = info["terminal_observation"]
            per_step = (self._last_obs, actions, rewards, dones, active.copy(), self._episode_steps)
            for key, value in zip(steps, per_step, strict=True):
                steps[key].append(value)
            self._episode_steps = np.where(dones, 0, self._episode_steps + 1)
            n_steps += 1
            for idx in np.flatnonzero(dones & active):
                if n_started < self.batch_episodes:
                    n_started += 1
                else:
                    active[idx] = False
            self._last_obs = new_obs  # type: ignore[assignment]
            self._last_episode_starts = dones

        self.rollout_buffer = self._buffer_from_steps(steps, terminal)
        self.logger.record("rollout/discarded_steps", n_steps * n_envs - self.rollout_buffer.buffer_size)
        callback.update_locals(locals())
        callback.on_rollout_end()
        return True

    def _buffer_from_steps(self, steps: dict[str, list], terminal: dict[tuple[int, int], Any]) -> RolloutBuffer:
        """
        A one-env buffer holding the kept transitions, each env's in its time order (whole
        episodes, back to back), with values, log-probabilities, timeout bootstraps, returns and
        advantages computed for the whole batch.

        :param steps: Per step, for all envs: ``obs``, ``actions``, ``rewards``, ``dones``,
            ``kept`` (whether the step belongs to a counted episode) and ``episode_steps`` (the
            observation's step within its episode)
        :param terminal: ``(step, env) -> terminal observation`` where a time limit ended a kept episode
        """
        assert self.rollout_buffer_class is not None
        kept = np.stack(steps["kept"])  # (T, n_envs)
        dones = np.stack(steps["dones"])
        # Env-major order: each env's transitions in time order, so its episodes stay whole
        order = np.argwhere(kept.T)  # rows (env, step), sorted
        env_index, step_index = order[:, 0], order[:, 1]

        def select(per_step: list) -> np.ndarray:
            return np.stack(per_step)[step_index, env_index]

        n_transitions = len(order)
        buffer = self.rollout_buffer_class(
            n_transitions,
            self.observation_space,
            self.action_space,
            device=self.device,
            gamma=self.gamma,
            gae_lambda=self.gae_lambda,
            n_envs=1,
            **self.rollout_buffer_kwargs,
        )
        if isinstance(self.observation_space, spaces.Dict):
            for key in buffer.observations:
                values = select([obs[key] for obs in steps["obs"]])
                buffer.observations[key][:] = values.reshape(buffer.observations[key].shape)
        else:
            buffer.observations[:] = select(steps["obs"]).reshape(buffer.observations.shape)
        buffer.actions[:] = select(steps["actions"]).reshape(buffer.actions.shape)
        rewards = select(steps["rewards"]).astype(np.float32)
        # A kept transition starts an episode at the env's first step or after its last done
        previous_done = np.vstack([np.ones((1, dones.shape[1]), dtype=bool), dones[:-1]])
        buffer.episode_starts[:, 0] = previous_done[step_index, env_index]
        buffer.pos, buffer.full = n_transitions, True
        episode_steps = select(steps["episode_steps"])
        time_limit = self._rollout_time_limit(self.env)  # type: ignore[arg-type]
        if time_limit is not None:
            buffer.time_features[:, 0] = self._episode_time(episode_steps, time_limit)  # type: ignore[attr-defined]
        fill_values_and_log_probs(self.policy, buffer, self.action_space)
        if terminal:
            # Time-limit truncation: bootstrap with the value of the final state (as SB3)
            row_of = {(int(t), int(e)): row for row, (e, t) in enumerate(order)}
            rows = [row_of[key] for key in terminal]
            terminal_time = self._episode_time(episode_steps[rows] + 1, time_limit)
            terminal_values = predict_values(self.policy, stack_observations(list(terminal.values())), self.device,
                                             terminal_time)
            rewards[rows] += self.gamma * terminal_values.cpu().numpy()
        buffer.rewards[:, 0] = rewards
        # Every episode is complete: the step after the last one is an episode start
        buffer.compute_returns_and_advantage(last_values=th.zeros(1), dones=np.ones(1, dtype=bool))
        return buffer

    # ------------------------------------------------------------------ train

    def learn(
        self: SelfPolicyGradientBase,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int | None = 1,
        tb_log_name: str = "sb3pg",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfPolicyGradientBase:
        """SB3's ``learn``, then one last dump of the logs (none with ``log_interval=None``)."""
        # Again here for a loaded model: custom_objects may have set it (rl-zoo's enjoy sets 0
        # on load, and never trains)
        self._check_critic_learning_rate(self.learning_rate)
        result = super().learn(
            total_timesteps=total_timesteps,
            callback=callback,
            log_interval=log_interval,  # type: ignore[arg-type]
            tb_log_name=tb_log_name,
            reset_num_timesteps=reset_num_timesteps,
            progress_bar=progress_bar,
        )
        # SB3 writes train/ values with the next iteration's rollout stats, so the last update's
        # diagnostics would never reach the logs (one-update runs would log none)
        if log_interval is not None and self.logger.name_to_value:
            self.logger.dump(step=self.num_timesteps)
        return result

    def train(self) -> None:
        """
        One iteration of the thesis's algorithms: policy step on the whole batch, then the
        baseline fit (which the advantages were computed with before it), then the logs.
        """
        self.policy.set_training_mode(True)
        data = next(self.rollout_buffer.get(batch_size=None))
        step_size = self.step_size_schedule(self._n_updates, self._schedule_progress)
        batch, logs = self._policy_batch(data)

        theta_k = flat_parameters(batch.params)
        if math.isfinite(logs["policy_loss"]) and bool(th.isfinite(batch.gradient).all()):
            logs.update(self._policy_step(batch, step_size))
        else:
            logs["skipped"] = True
        theta = flat_parameters(batch.params)
        if logs.get("skipped") or not bool(th.isfinite(theta).all()):
            # A non-finite step never reaches the policy
            assign_flat_parameters(batch.params, theta_k)
            self.n_skipped_policy_steps += 1
        with th.no_grad():
            logs["kl_divergence"] = self._surrogate_and_kl(batch)[1]
        logs.update(self._fit_value_function())
        self._n_updates += 1
        self._record(logs)

    def _policy_batch(self, data: RolloutBufferSamples) -> tuple[PolicyBatch, dict[str, Any]]:
        """Advantages, the distribution at ``theta_k`` and the policy gradient (thesis eq. 2.2 / line 12)."""
        actions = data.actions
        if isinstance(self.action_space, spaces.Discrete):
            actions = actions.long().flatten()
        advantages = data.advantages
        if self.normalize_advantage and len(advantages) > 1:
            advantages = (advantages - advantages.mean()) / (advantages.std() + 1e-8)

        params = actor_parameters(self.policy)
        inputs = distribution_inputs(self.policy, data.observations)
        old_distribution = torch_distribution(self.policy, tuple(i.detach() for i in inputs))
        distribution = self.policy.action_dist.proba_distribution(*inputs)
        log_prob = distribution.log_prob(actions)
        entropy = distribution.entropy()
        # Mean over all N transitions, as the thesis (sec. 2.3.2)
        objective = (advantages * log_prob).mean()
        gradient = flat_grad(objective, params)
        batch = PolicyBatch(data.observations, actions, advantages, log_prob.detach(), old_distribution, params, gradient)
        logs: dict[str, Any] = {
            "policy_loss": -objective.item(),
            "grad_norm": gradient.norm().item(),
            "entropy": float("nan") if entropy is None else entropy.mean().item(),
        }
        return batch, logs

    @abstractmethod
    def _policy_step(self, batch: PolicyBatch, step_size: float) -> dict[str, Any]:
        """
        Move the actor's parameters from ``theta_k``.

        :param batch: The iteration's data and gradient
        :param step_size: ``alpha_k`` from the step-size schedule
        :return: Values to log under ``train/``; ``"skipped": True`` restores ``theta_k``
        """

    def _surrogate_and_kl(self, batch: PolicyBatch) -> tuple[float, float]:
        """
        :return: Surrogate gain ``L(theta) - L(theta_k)`` with ``L = mean(ratio * A)`` (thesis
            sec. 4.3), and the mean ``KL(pi_k || pi_theta)`` summed over action dimensions,
            at the current parameters
        """
        inputs = distribution_inputs(self.policy, batch.observations)
        distribution = self.policy.action_dist.proba_distribution(*inputs)
        ratio = th.exp(distribution.log_prob(batch.actions) - batch.old_log_prob)
        gain = ((ratio - 1.0) * batch.advantages).mean()
        kl = kl_per_state(batch.old_distribution, distribution.distribution).mean()
        return gain.item(), kl.item()

    def _fit_value_function(self) -> dict[str, float]:
        """Fit the critic to the batch's targets; a non-finite result restores the critic."""
        buffer = self.rollout_buffer
        data = next(buffer.get(batch_size=None))
        params = critic_parameters(self.policy)
        logs: dict[str, float] = {}
        if self.critic_lr_schedule is not None:
            critic_lr = self.critic_lr_schedule(self._schedule_progress)
            update_learning_rate(self.critic_optimizer, critic_lr)
            logs["critic_learning_rate"] = critic_lr
        else:
            # Read at every step, so a changed n_critic_updates applies (max_eval as L-BFGS's default)
            group = self.critic_optimizer.param_groups[0]
            group["max_iter"], group["max_eval"] = self.n_critic_updates, self.n_critic_updates * 5 // 4
        # The thesis's code mixes the old predictions into the targets (a damped fit)
        targets = data.returns
        if self.value_target_mixing > 0:
            targets = (1.0 - self.value_target_mixing) * data.returns + self.value_target_mixing * data.old_values
        time = data.time_features if self.critic_time_feature else None  # type: ignore[attr-defined]
        phi_k = flat_parameters(params)
        with th.no_grad():
            loss_before = value_loss(self.policy, data.observations, targets, time).item()
        if self.value_fitter == "lbfgs":
            fit_full_batch_lbfgs(self.policy, self.critic_optimizer, data.observations, targets, time)  # type: ignore[arg-type]
        else:
            fit_minibatch_adam(self.policy, self.critic_optimizer, data.observations, targets, self.n_critic_updates,
                               self.batch_size, time)
        with th.no_grad():
            loss_after = value_loss(self.policy, data.observations, targets, time).item()
        if not math.isfinite(loss_after) or not bool(th.isfinite(flat_parameters(params)).all()):
            assign_flat_parameters(params, phi_k)
            self.critic_optimizer.state.clear()
            self.n_skipped_value_fits += 1
            loss_after = loss_before
        return {
            **logs,
            "value_loss_before": loss_before,
            "value_loss": loss_after,
            # Of the baseline the advantages were computed with (thesis eq. 2.14)
            "explained_variance": float(explained_variance(buffer.values.flatten(), buffer.returns.flatten())),
        }

    def _record(self, logs: dict[str, Any]) -> None:
        logs.pop("skipped", None)
        for key, value in logs.items():
            self.logger.record(f"train/{key}", value)
        log_std = getattr(self.policy, "log_std", None)
        if isinstance(log_std, nn.Parameter):
            self.logger.record("train/std", th.exp(log_std).mean().item())
        self.logger.record("train/skipped_policy_steps", self.n_skipped_policy_steps)
        self.logger.record("train/skipped_value_fits", self.n_skipped_value_fits)
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")

