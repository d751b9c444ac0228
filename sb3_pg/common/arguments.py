"""
Every argument check of VanillaPG, NPG and TRPO, made before an env or a network is built, and
:data:`OPTION_RULES`, the one table of which options combine.

A bad value raises :class:`InvalidArgumentError` (a ``ValueError``) or
:class:`InvalidArgumentTypeError` (a ``TypeError``) that names the argument and what it may be:
the ``sb3-pg`` command reports those as bad input, and anything else as the bug it is. Numbers
may be Python or numpy scalars (``gamma=np.float32(0.99)``).
"""

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from numbers import Integral, Real
from typing import Any

from gymnasium import spaces

from sb3_pg.common.buffers import VALUE_TARGETS, ValueTargetMixin

VALUE_FITTERS = ("lbfgs", "adam", "kfac")
SUPPORTED_ACTION_SPACES = (spaces.Box, spaces.Discrete, spaces.MultiDiscrete, spaces.MultiBinary)
STEP_SCHEDULES = ("constant", "harmonic")
#: How NPG and TRPO get the natural direction: conjugate gradient on the exact Fisher, or K-FAC's
FISHERS = ("exact", "kfac")
CG_PRECONDITIONERS = (None, "kfac")
KFAC_ESTIMATES = ("sampled", "expected")


class InvalidArgumentError(ValueError):
    """An argument value an algorithm does not take: bad input, not a bug."""


class InvalidArgumentTypeError(TypeError):
    """An argument of a kind an algorithm does not take: bad input, not a bug."""


def is_number(value: Any) -> bool:
    """:return: whether ``value`` is a real number (Python or numpy), not a bool"""
    return isinstance(value, Real) and not isinstance(value, bool)


def check_positive_int(name: str, value: Any) -> None:
    """:raises InvalidArgumentError: unless ``value`` is an integer >= 1"""
    if not isinstance(value, Integral) or isinstance(value, bool) or value < 1:
        raise InvalidArgumentError(f"{name} must be an integer >= 1, got {value!r}")


def check_unit_interval(name: str, value: Any, open_left: bool = False, open_right: bool = False) -> None:
    """:raises InvalidArgumentError: unless ``value`` is a number in [0, 1], with either end open as asked"""
    ok = is_number(value) and (0.0 < value if open_left else 0.0 <= value) and (value < 1.0 if open_right else value <= 1.0)
    if not ok:
        interval = ("(" if open_left else "[") + "0, 1" + (")" if open_right else "]")
        raise InvalidArgumentError(f"{name} must be a number in {interval}, got {value!r}")


def check_positive(name: str, value: Any, allow_zero: bool = False) -> None:
    """:raises InvalidArgumentError: unless ``value`` is a finite number > 0 (>= 0 with ``allow_zero``)"""
    ok = is_number(value) and math.isfinite(value)
    if not ok or value < 0 or (value == 0 and not allow_zero):
        bound = ">= 0" if allow_zero else "> 0"
        raise InvalidArgumentError(f"{name} must be a finite number {bound}, got {value!r}")


def check_choice(name: str, value: Any, choices: tuple[Any, ...]) -> None:
    """:raises InvalidArgumentError: unless ``value`` is one of ``choices``"""
    if value not in choices:
        raise InvalidArgumentError(f"{name} must be one of {choices}, got {value!r}")


def check_step_size(name: str, value: Any) -> None:
    """
    :raises InvalidArgumentError: if ``value`` is a number that is not positive and finite
    :raises InvalidArgumentTypeError: if ``value`` is neither a number nor callable (a schedule)
    """
    if callable(value):
        return
    if not is_number(value):
        raise InvalidArgumentTypeError(f"{name} must be a positive float or a schedule (callable), got {value!r}")
    if not 0 < value < float("inf"):
        raise InvalidArgumentError(f"{name} must be positive and finite, got {value!r}")


@dataclass(frozen=True)
class OptionRule:
    """One way two options may not combine: where ``applies``, ``holds`` must too, else ``message``."""

    #: What is asked for, as a user writes it
    asked: str
    #: What it needs
    needs: str
    #: The arguments it reads: it is checked for an algorithm that has them all
    keys: tuple[str, ...]
    applies: Callable[[Mapping[str, Any]], bool]
    holds: Callable[[Mapping[str, Any]], bool]
    #: The error, formatted with the arguments and what ``details`` derives from them
    message: str
    details: Callable[[Mapping[str, Any]], dict[str, Any]] = lambda arguments: {}


def _own_rollout(arguments: Mapping[str, Any]) -> bool:
    # Both of our collectors apply these options; SB3's collect_rollouts (batched_rollout=False
    # without batch_episodes) does not
    return bool(arguments["batched_rollout"]) or arguments["batch_episodes"] is not None


def _pg_buffer(arguments: Mapping[str, Any]) -> bool:
    buffer_class = arguments["rollout_buffer_class"]
    return buffer_class is None or issubclass(buffer_class, ValueTargetMixin)


_SB3_ROLLOUT = "SB3's collect_rollouts (batched_rollout=False without batch_episodes)"

#: Which options combine. ``critic_rate_name``/``critic_rate`` are the argument that sets the Adam
#: critic's learning rate (TRPO's ``learning_rate``, the others' ``critic_learning_rate``)
OPTION_RULES: tuple[OptionRule, ...] = (
    OptionRule("clip_actions=False", "the batched rollout or batch_episodes",
               ("clip_actions", "batched_rollout", "batch_episodes"),
               lambda a: not a["clip_actions"], _own_rollout,
               f"clip_actions=False needs the batched rollout or batch_episodes: {_SB3_ROLLOUT} always clips"),
    OptionRule("bootstrap_time_limits=False", "the batched rollout or batch_episodes",
               ("bootstrap_time_limits", "batched_rollout", "batch_episodes"),
               lambda a: not a["bootstrap_time_limits"], _own_rollout,
               f"bootstrap_time_limits=False needs the batched rollout or batch_episodes: {_SB3_ROLLOUT} always bootstraps"),
    OptionRule("critic_time_feature=True", "the batched rollout", ("critic_time_feature", "batched_rollout"),
               lambda a: a["critic_time_feature"], lambda a: a["batched_rollout"],
               "critic_time_feature=True needs the batched rollout: batched_rollout=False samples with SB3's policy(obs), "
               "which runs the policy's own critic, and that does not read the time feature"),
    OptionRule("value_target='discounted_return' or critic_time_feature=True", "a PGRolloutBuffer",
               ("value_target", "critic_time_feature", "rollout_buffer_class"),
               lambda a: a["value_target"] == "discounted_return" or a["critic_time_feature"], _pg_buffer,
               "{needs_buffer} needs a rollout buffer derived from sb3_pg.common.buffers.ValueTargetMixin (PGRolloutBuffer, "
               "PGDictRolloutBuffer or their maskable variants), got {rollout_buffer_class.__name__}",
               lambda a: {"needs_buffer": "critic_time_feature=True" if a["critic_time_feature"]
                          else "value_target='discounted_return'"}),
    OptionRule("a critic learning rate", "value_fitter='adam' or 'kfac'",
               ("critic_rate", "critic_rate_name", "value_fitter"),
               lambda a: a["critic_rate"] is not None, lambda a: a["value_fitter"] in ("adam", "kfac"),
               "{critic_rate_name}={critic_rate!r} is the learning rate of the Adam critic fit (or the K-FAC fit's largest "
               "step), but value_fitter='lbfgs': L-BFGS takes no learning rate (its strong-Wolfe line search chooses each "
               "step). Set value_fitter='adam' to fit the critic with this {critic_rate_name}, or leave {critic_rate_name} "
               "unset"),
    OptionRule("fisher_sample_fraction", "sub_sampling_factor=1",
               ("fisher_sample_fraction", "sub_sampling_factor"),
               lambda a: a["fisher_sample_fraction"] is not None, lambda a: a["sub_sampling_factor"] == 1,
               "fisher_sample_fraction and sub_sampling_factor > 1 both subsample the Fisher's states: set one"),
    OptionRule("cg_preconditioner='kfac'", "fisher='exact'", ("cg_preconditioner", "fisher"),
               lambda a: a["cg_preconditioner"] is not None, lambda a: a["fisher"] == "exact",
               "cg_preconditioner={cg_preconditioner!r} preconditions the conjugate gradient on the exact Fisher, but "
               "fisher={fisher!r} takes K-FAC's direction with no conjugate gradient: set one of them"),
    OptionRule("NPG's target_kl (the KL-normalised step)", "learning_rate=None and step_schedule=None",
               ("npg_target_kl", "learning_rate", "step_schedule"),
               lambda a: a["npg_target_kl"] is not None,
               lambda a: a["learning_rate"] is None and a["step_schedule"] is None,
               "NPG with target_kl={npg_target_kl!r} takes the KL-normalised step, which has no step size: leave "
               "learning_rate and step_schedule unset (got learning_rate={learning_rate!r}, step_schedule={step_schedule!r})"),
)


def check_option_combinations(arguments: Mapping[str, Any]) -> None:
    """:raises InvalidArgumentError: for the first rule of :data:`OPTION_RULES` the arguments break"""
    for rule in OPTION_RULES:
        if all(key in arguments for key in rule.keys) and rule.applies(arguments) and not rule.holds(arguments):
            raise InvalidArgumentError(rule.message.format(**rule.details(arguments), **arguments))


def check_policy_gradient_arguments(arguments: Mapping[str, Any]) -> None:
    """
    The checks every algorithm shares (the arguments of ``PolicyGradientBase``), then
    :func:`check_option_combinations`.

    :param arguments: The algorithm's arguments by name, with ``critic_rate_name`` and
        ``critic_rate`` (what sets the Adam critic's rate); NPG and TRPO add theirs
    """
    if arguments["batch_episodes"] is not None:
        check_positive_int("batch_episodes", arguments["batch_episodes"])
    else:  # n_steps is not used with batch_episodes
        check_positive_int("n_steps", arguments["n_steps"])
    check_unit_interval("gamma", arguments["gamma"])
    check_unit_interval("gae_lambda", arguments["gae_lambda"])
    check_choice("value_target", arguments["value_target"], VALUE_TARGETS)
    check_choice("value_fitter", arguments["value_fitter"], VALUE_FITTERS)
    if arguments["critic_learning_rate"] is not None:
        check_step_size("critic_learning_rate", arguments["critic_learning_rate"])
    check_positive_int("n_critic_updates", arguments["n_critic_updates"])
    check_unit_interval("value_target_mixing", arguments["value_target_mixing"], open_right=True)
    check_positive("critic_target_kl", arguments["critic_target_kl"])
    check_positive_int("batch_size", arguments["batch_size"])
    check_option_combinations(arguments)


def check_step_schedule(learning_rate: Any, step_schedule: Any, schedule_delta: Any) -> None:
    """The policy step's ``alpha_k`` (VanillaPG, NPG): ``learning_rate`` and its schedule."""
    check_step_size("learning_rate", learning_rate)
    check_choice("step_schedule", step_schedule, STEP_SCHEDULES)
    check_positive_int("schedule_delta", schedule_delta)


def check_natural_gradient_arguments(arguments: Mapping[str, Any]) -> None:
    """NPG's and TRPO's own: the KL size, conjugate gradient and the Fisher's states."""
    if arguments["target_kl"] is not None:
        check_positive("target_kl", arguments["target_kl"])
    check_positive_int("cg_max_steps", arguments["cg_max_steps"])
    check_positive("cg_damping", arguments["cg_damping"], allow_zero=True)
    check_positive("cg_residual_tol", arguments["cg_residual_tol"], allow_zero=True)
    check_positive_int("sub_sampling_factor", arguments["sub_sampling_factor"])
    if arguments["fisher_sample_fraction"] is not None:
        check_unit_interval("fisher_sample_fraction", arguments["fisher_sample_fraction"], open_left=True)
    check_kfac_arguments(arguments)
    check_option_combinations(arguments)


def check_kfac_arguments(arguments: Mapping[str, Any]) -> None:
    """The natural direction's source and K-FAC's settings (:mod:`sb3_pg.common.kfac`)."""
    check_choice("fisher", arguments["fisher"], FISHERS)
    check_choice("cg_preconditioner", arguments["cg_preconditioner"], CG_PRECONDITIONERS)
    check_unit_interval("kfac_stat_decay", arguments["kfac_stat_decay"], open_right=True)
    if arguments["kfac_damping"] is not None:
        check_positive("kfac_damping", arguments["kfac_damping"])
    check_positive_int("kfac_inverse_update_freq", arguments["kfac_inverse_update_freq"])
    check_choice("kfac_estimate", arguments["kfac_estimate"], KFAC_ESTIMATES)


def check_line_search_arguments(target_kl: Any, shrinking_factor: Any, max_iter: Any, accept_ratio: Any) -> None:
    """TRPO's own: the trust region and Algorithm 4's line search."""
    if target_kl is None:
        raise InvalidArgumentError("target_kl must be a finite number > 0, got None")
    check_unit_interval("line_search_shrinking_factor", shrinking_factor, open_left=True, open_right=True)
    check_unit_interval("accept_ratio", accept_ratio, open_left=True, open_right=True)
    check_positive_int("line_search_max_iter", max_iter)


def check_action_space(algorithm: str, action_space: spaces.Space | None,
                       supported: tuple[type[spaces.Space], ...] = SUPPORTED_ACTION_SPACES) -> None:
    """:raises InvalidArgumentTypeError: for an action space not in ``supported`` (``None``: not known yet)"""
    if action_space is not None and not isinstance(action_space, supported):
        names = ", ".join(s.__name__ for s in supported)
        raise InvalidArgumentTypeError(f"{algorithm} supports action spaces {names}; got {action_space}")
