"""
``sb3-pg speed --entries ENV ...``: where an iteration's time goes at the configuration users
run, a default YAML entry as rl-zoo builds it (its ``n_envs``, wrappers and ``VecNormalize``;
for HalfCheetah-v5: 16 envs x 64 steps, 20 full-batch Adam critic steps, CG 10, line search 10).

Interleaved (so that the ratios hold on a loaded machine): each of ``--iterations`` rounds (after
a warm-up round) runs :data:`BLOCK` iterations of each in turn, and the medians are reported:

- env-only: the same VecEnv, built by rl-zoo from the entry, stepped ``n_steps`` times with
  actions drawn beforehand (the floor of any rollout);
- ours end to end (``collect_rollouts`` + ``train()``), with the critic fit beside the next
  rollout (``overlap_critic_fit=True``; timed by block, the block's last fit waited
  for within it, so that no fit runs during another measurement) and with it sequential;
- the sequential run's phases: the rollout's steps, its batch pass (values and
  log-probabilities) and GAE after the last step, the policy gradient, the policy step and the
  critic fit;
- sb3-contrib's TRPO with the same settings (:func:`contrib_arguments`), end to end, and its
  policy step (its ``train()`` without critic epochs, on a copy of the weights) and critic fit.
"""

import argparse
import copy
import shutil
import statistics
import tempfile
from typing import Any

import gymnasium as gym
import numpy as np
from sb3_contrib import TRPO as ContribTRPO
from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm

from sb3_pg.common.policy_gradient import PolicyGradientBase
from sb3_pg.common.rollout import fill_values_and_log_probs, predict_values
from sb3_pg.experiments.speed.timing import PhaseTimes, action_dimension, contrib_policy_step, start_learning, timed, vec_env
from sb3_pg.zoo import register
from sb3_pg.zoo.experiment_manager import SB3PGExperimentManager

#: Our TRPO's arguments that sb3-contrib's TRPO takes with the same meaning
SAME_MEANING = ("n_steps", "gamma", "gae_lambda", "normalize_advantage", "cg_max_steps", "line_search_shrinking_factor",
                "line_search_max_iter", "n_critic_updates", "batch_size", "learning_rate", "policy_kwargs",
                "sub_sampling_factor", "use_sde", "sde_sample_freq")


def contrib_arguments(model: PolicyGradientBase) -> dict[str, Any]:
    """
    sb3-contrib's TRPO arguments for the update our TRPO ``model`` makes: the same batch,
    network, CG, line search and Adam critic; its KL is the mean over action dimensions where
    ours is their sum, so its ``target_kl`` and ``cg_damping`` are ours over the action dimension.

    :raises ValueError: for settings sb3-contrib cannot express (an L-BFGS critic, the thesis's
        discounted-return target, NPG or VanillaPG)
    """
    if model.value_fitter != "adam" or model.value_target != "lambda_return" or not hasattr(model, "line_search_max_iter"):
        raise ValueError("sb3-contrib's TRPO has an Adam critic fitted to the lambda-return and a line search: the entry "
                         f"must be our TRPO's with value_fitter='adam' and value_target='lambda_return' (got "
                         f"{type(model).__name__}, {model.value_fitter!r}, {model.value_target!r})")
    d = action_dimension(model.action_space)
    arguments = {key: getattr(model, key) for key in SAME_MEANING if hasattr(model, key)}
    arguments["policy_kwargs"] = copy.deepcopy(model.policy_kwargs)
    arguments.update(target_kl=model.target_kl / d, cg_damping=model.cg_damping / d)  # type: ignore[attr-defined]
    return arguments


def _after_last_step(model: PolicyGradientBase) -> dict[str, float]:
    """Seconds of the batch pass and of GAE, run again on the filled buffer (both idempotent; the buffer is restored)."""
    buffer = model.rollout_buffer
    saved = {name: getattr(buffer, name).copy() for name in ("values", "log_probs", "returns", "advantages")}
    last_values = predict_values(model.policy, model._last_obs, model.device)  # type: ignore[arg-type]
    batch_pass = timed(lambda: fill_values_and_log_probs(model.policy, buffer, model.action_space))
    dones = model._last_episode_starts
    assert dones is not None, "after a rollout"
    gae = timed(lambda: buffer.compute_returns_and_advantage(last_values=last_values, dones=dones))
    for name, value in saved.items():
        setattr(buffer, name, value)
    return {"batch_pass": batch_pass, "gae": gae}


#: Iterations of each model in a row, per round
BLOCK = 8


def contrib_defaults(env_id: str) -> dict[str, Any]:
    """
    Our TRPO's arguments for sb3-contrib's TRPO defaults, one env, no ``VecNormalize`` (its KL
    and damping times the action dimension: see :func:`contrib_arguments`), to override an entry.
    """
    d = action_dimension(gym.make(env_id).action_space)
    return dict(n_envs=1, normalize=False, n_steps=2048, batch_size=128, gamma=0.99, gae_lambda=0.95, cg_max_steps=15,
                cg_damping=0.1 * d, target_kl=0.01 * d, line_search_shrinking_factor=0.8, line_search_max_iter=10,
                n_critic_updates=10, learning_rate=1e-3, normalize_advantage=True, value_fitter="adam",
                value_target="lambda_return", sub_sampling_factor=1,
                policy_kwargs="dict(net_arch=dict(pi=[64, 64], vf=[64, 64]))")


def entry_times(algo: str, env_id: str, rounds: int, seed: int = 0, overrides: dict[str, Any] | None = None) -> dict[str, Any]:
    """
    :return: median seconds per iteration of each measurement (see the module docstring), FPS,
        and the entry's batch
    """
    register()
    folder = tempfile.mkdtemp(prefix="sb3pg-speed-")
    try:
        return _entry_times(algo, env_id, rounds, seed, folder, overrides or {})
    finally:
        shutil.rmtree(folder, ignore_errors=True)


def _entry_times(algo: str, env_id: str, rounds: int, seed: int, folder: str, overrides: dict[str, Any]) -> dict[str, Any]:
    def manager(hyperparams: dict[str, Any]) -> SB3PGExperimentManager:
        return SB3PGExperimentManager(argparse.Namespace(), algo, env_id, folder, hyperparams=hyperparams, seed=seed,
                                      verbose=0, eval_freq=-1)

    overlapped_manager = manager({**overrides, "overlap_critic_fit": True})
    overlapped, _ = overlapped_manager.setup_experiment()
    sequential, _ = manager({**overrides, "overlap_critic_fit": False}).setup_experiment()
    n_envs, n_steps = overlapped.n_envs, overlapped.n_steps
    env_only = overlapped_manager.create_envs(n_envs, no_log=True)
    theirs = ContribTRPO("MlpPolicy", overlapped_manager.create_envs(n_envs, no_log=True), seed=seed,
                         **contrib_arguments(overlapped))
    theirs.policy.load_state_dict(overlapped.policy.state_dict())
    env_only.reset()
    actions = [np.stack([env_only.action_space.sample() for _ in range(n_envs)]) for _ in range(n_steps)]
    callbacks = {id(model): start_learning(model) for model in (overlapped, sequential, theirs)}
    phases = PhaseTimes(sequential, {"policy_gradient": "_policy_batch", "policy_step": "_guarded_policy_step",
                                      "critic_fit": "_fit_value_function"})

    def rollout(model: OnPolicyAlgorithm) -> float:
        return timed(lambda: model.collect_rollouts(vec_env(model), callbacks[id(model)], model.rollout_buffer, n_steps))

    samples: dict[str, list[float]] = {}

    def add(row: dict[str, float]) -> None:
        for key, value in row.items():
            samples.setdefault(key, []).append(value)

    for i in range(rounds + 1):
        keep = i > 0  # the first round is a warm-up
        rows: list[dict[str, float]] = [{"env_only": timed(lambda: [env_only.step(a) for a in actions])} for _ in range(BLOCK)]
        # A block of iterations, the last fit waited for inside it: no fit runs during another's measurement
        ours = [{"ours_rollout": rollout(overlapped), "ours_train": timed(overlapped.train)} for _ in range(BLOCK)]
        ours[-1]["ours_train"] += timed(overlapped._finish_critic_fit)
        for row, ours_row in zip(rows, ours, strict=True):
            row.update(ours_row)
            row["sequential_rollout"] = rollout(sequential)
            row.update(_after_last_step(sequential))
            row["sequential_train"] = timed(sequential.train)
            row.update(phases.seconds)
            # What train() spends outside its three phases (logs, explained variance), within the same call
            row["train_other"] = row["sequential_train"] - sum(phases.seconds.values())
        for row in rows:
            row["contrib_rollout"] = rollout(theirs)
            row["contrib_policy_step"] = contrib_policy_step(theirs)
            row["contrib_train"] = timed(theirs.train)
        if keep:
            # Ours with the overlap: per block (its iterations depend on each other), the others per iteration
            add({"ours_iteration": sum(r["ours_rollout"] + r["ours_train"] for r in rows) / BLOCK,
                 "ours_rollout": statistics.mean(r["ours_rollout"] for r in rows),
                 "ours_train": statistics.mean(r["ours_train"] for r in rows)})
            for row in rows:
                add({key: value for key, value in row.items() if not key.startswith("ours_")})
    result: dict[str, Any] = {key: statistics.median(values) for key, values in samples.items()}
    result["contrib_critic_fit"] = result["contrib_train"] - result["contrib_policy_step"]
    result["sequential_steps"] = result["sequential_rollout"] - result["batch_pass"] - result["gae"]
    batch = n_envs * n_steps
    result["env_only_fps"] = batch / result["env_only"]
    result["ours_fps"] = batch / result["ours_iteration"]
    for who in ("sequential", "contrib"):
        result[f"{who}_fps"] = batch / (result[f"{who}_rollout"] + result[f"{who}_train"])
    result.update(n_envs=n_envs, n_steps=n_steps, normalize=bool(overlapped_manager.normalize))
    if overlapped.overlapped_fit is not None:
        overlapped.overlapped_fit.close()  # its worker: no learn() ends it here
    return result


def entry_report(
    algo: str, env_ids: list[str], rounds: int, with_contrib_defaults: bool = False, params: dict[str, Any] | None = None
) -> tuple[list[str], dict[str, Any]]:
    """
    :param with_contrib_defaults: Override each entry with :func:`contrib_defaults`
    :param params: Hyperparameters set on top of each entry (e.g. ``{"fisher": "kfac"}``)
    :return: the markdown lines of the entries' tables (:func:`entry_tables`), and the numbers behind them
    """
    report: dict[str, Any] = {}
    for env_id in env_ids:
        overrides = {**(contrib_defaults(env_id) if with_contrib_defaults else {}), **(params or {})}
        report[env_id] = entry_times(algo, env_id, rounds, overrides=overrides)
    report["settings"] = {"algo": algo, "rounds": rounds, "contrib_defaults": with_contrib_defaults, "params": params or {}}
    lines = entry_tables(report)
    print("\n".join(lines), flush=True)
    return lines, report


def entry_tables(report: dict[str, Any]) -> list[str]:
    """:return: the markdown tables of :func:`entry_report`'s numbers (also from a saved ``speed.json``'s ``entries``)"""
    settings = report["settings"]
    entries = {env_id: r for env_id, r in report.items() if env_id != "settings"}
    what = ("sb3-contrib's TRPO defaults (one env, 2048 steps, no VecNormalize) in place of" if settings["contrib_defaults"]
            else "Default")
    on_top = ", ".join(f"{key}={value!r}" for key, value in settings.get("params", {}).items())
    with_params = f" (with {on_top})" if on_top else ""
    lines = [f"{what} `{settings['algo']}` entries as rl-zoo builds them{with_params}. Each round runs {BLOCK} iterations "
             f"of each in "
             f"turn: env-only, ours (the default: the critic fitted after the policy step), ours with "
             f"overlap_critic_fit=True (the block's last fit waited for within it), sb3-contrib's TRPO (same settings); "
             f"medians over {settings['rounds']} rounds (after one warm-up round), of iterations (of blocks with the "
             f"overlap).", "",
             "| entry | batch | env-only FPS | ours FPS | ours, overlap FPS | sb3-contrib FPS | ours / env-only "
             "| overlap / env-only | sb3-contrib / env-only | **ours / sb3-contrib** | overlap / sb3-contrib |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for env_id, r in entries.items():
        ours, overlap, contrib, env_only = r["sequential_fps"], r["ours_fps"], r["contrib_fps"], r["env_only_fps"]
        lines.append(f"| {env_id} | {r['n_envs']} x {r['n_steps']}{', VecNormalize' if r['normalize'] else ''} "
                     f"| {env_only:.0f} | {ours:.0f} | {overlap:.0f} | {contrib:.0f} | {ours / env_only:.2f} "
                     f"| {overlap / env_only:.2f} | {contrib / env_only:.2f} | **{ours / contrib:.2f}** "
                     f"| {overlap / contrib:.2f} |")
    lines += ["", "Milliseconds per iteration: env-only; ours (the default): the rollout's steps, its batch pass (values and "
              "log-probabilities) and GAE, the policy gradient, the policy step (CG and line search), the critic fit; with the "
              "overlap: the rollout (with the wait for the fit at its end) and train(); sb3-contrib's rollout, policy step and "
              "critic fit:", "",
              "| entry | env-only | steps | batch pass | GAE | policy gradient | policy step | critic fit "
              "| overlap: rollout | overlap: train() | sb3-contrib rollout | sb3-contrib policy step | sb3-contrib critic fit |",
              "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    keys = ("env_only", "sequential_steps", "batch_pass", "gae", "policy_gradient", "policy_step", "critic_fit",
            "ours_rollout", "ours_train", "contrib_rollout", "contrib_policy_step", "contrib_critic_fit")
    for env_id, r in entries.items():
        lines.append(f"| {env_id} | " + " | ".join(f"{1e3 * r[key]:.1f}" for key in keys) + " |")
    return lines
