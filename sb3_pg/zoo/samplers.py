"""
Optuna samplers for rl-zoo's ``-optimize``: one per algorithm, each adding only what its
algorithm adds (VanillaPG -> NPG -> TRPO, as the algorithms are layered).

A sampler returns the algorithm's keyword arguments; :func:`convert_params` turns a trial's raw
parameters (what Optuna stores) into the same, for ``--trial-id`` and ``--storage`` reloads.
The on-policy basics (gamma, lambda, n_steps, net_arch, activation) are converted by rl-zoo's
own ``convert_onpolicy_params``.
"""

from collections.abc import Callable
from typing import Any

import optuna
from rl_zoo3.hyperparams_opt import convert_onpolicy_params


def _suggest_common(trial: optuna.Trial) -> dict[str, Any]:
    # What every policy-gradient variant here shares: GAE, batch size, the networks, the critic fit
    params: dict[str, Any] = {
        "n_steps_pow": trial.suggest_int("n_steps_pow", 6, 11),
        "one_minus_gamma": trial.suggest_float("one_minus_gamma", 0.0001, 0.05, log=True),
        "one_minus_gae_lambda": trial.suggest_float("one_minus_gae_lambda", 0.001, 0.1, log=True),
        "net_arch": trial.suggest_categorical("net_arch", ["tiny", "small", "medium"]),
        "activation_fn": trial.suggest_categorical("activation_fn", ["tanh", "relu", "elu"]),
        "n_critic_updates": trial.suggest_int("n_critic_updates", 5, 25),
    }
    trial.set_user_attr("gamma", 1 - params["one_minus_gamma"])
    trial.set_user_attr("n_steps", 2 ** params["n_steps_pow"])
    return params


def _vpg_raw(trial: optuna.Trial) -> dict[str, Any]:
    return {**_suggest_common(trial), "learning_rate": trial.suggest_float("learning_rate", 1e-4, 3e-2, log=True)}


def _npg_raw(trial: optuna.Trial) -> dict[str, Any]:
    # NPG's step is KL-normalised when tuned: a raw beta is too sensitive to tune (thesis Table 3.1)
    return {
        **_suggest_common(trial),
        "target_kl": trial.suggest_float("target_kl", 1e-4, 5e-2, log=True),
        "cg_damping": trial.suggest_categorical("cg_damping", [0.5, 0.2, 0.1, 0.05, 0.01]),
        "cg_max_steps": trial.suggest_int("cg_max_steps", 5, 25),
    }


def _trpo_raw(trial: optuna.Trial) -> dict[str, Any]:
    return {
        **_npg_raw(trial),
        "line_search_shrinking_factor": trial.suggest_categorical("line_search_shrinking_factor", [0.6, 0.7, 0.8, 0.9]),
    }


def _acktr_raw(trial: optuna.Trial) -> dict[str, Any]:
    # The step's two sizes (the trust region and its cap) and K-FAC's damping
    return {
        **_suggest_common(trial),
        "target_kl": trial.suggest_float("target_kl", 1e-4, 5e-2, log=True),
        "learning_rate": trial.suggest_float("learning_rate", 0.01, 1.0, log=True),
        "kfac_damping": trial.suggest_categorical("kfac_damping", [0.1, 0.03, 0.01, 0.003, 0.001]),
    }


def convert_params(sampled_params: dict[str, Any]) -> dict[str, Any]:
    """
    :param sampled_params: a trial's raw parameters
    :return: keyword arguments for the algorithm
    """
    return convert_onpolicy_params(sampled_params)


def _rl_zoo_sampler(raw: Callable[[optuna.Trial], dict[str, Any]], doc: str) -> Callable[..., dict[str, Any]]:
    """:return: rl-zoo's sampler ``(trial, n_actions, n_envs, additional_args) -> kwargs`` of a search space"""

    def sample(trial: optuna.Trial, n_actions: int, n_envs: int, additional_args: dict) -> dict[str, Any]:
        return convert_params(raw(trial))

    sample.__doc__ = doc
    return sample


sample_vpg_params = _rl_zoo_sampler(
    _vpg_raw, "Sampler for VanillaPG: GAE, batch size, networks, critic iterations and Adam's learning rate.")
sample_npg_params = _rl_zoo_sampler(
    _npg_raw, "Sampler for NPG: VanillaPG's search space without the learning rate, plus the KL size of the natural step "
    "and the conjugate-gradient settings.")
sample_trpo_params = _rl_zoo_sampler(_trpo_raw, "Sampler for TRPO: NPG's search space plus the line search's backtracking ratio.")
sample_acktr_params = _rl_zoo_sampler(
    _acktr_raw, "Sampler for ACKTR: VanillaPG's search space, the trust region, the step-size cap and K-FAC's damping.")
