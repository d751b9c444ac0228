"""
``sb3-pg speed``: where an iteration's time goes, ours against sb3-contrib's TRPO and against
SB3's rollout alone (the ceiling), measured in one process with the three interleaved, so that
the ratios hold on a noisy machine.

Per env: the same network and batch for all three; sb3-contrib's defaults where the
hyperparameters mean the same (CG 15 steps, damping 0.1, Adam critic: lr 1e-3, 10 epochs of
128-sample minibatches, 10 line-search tries) and ours translated as in docs/trpo.md (target_kl
and cg_damping x action dimension, lambda-return target, normalised advantages).
sb3-contrib's policy step is timed by running its ``train()`` once with no critic epochs on a
copy of the weights; its critic time is the rest of its full ``train()``.

Scaling (``--scaling``): our update (policy step + value fit) on 2k, 8k and 32k-sample batches
with the 64-64 network, and on 2k with 256-256, each against sb3-contrib's on the same data.

    sb3-pg speed --envs CartPole-v1 HalfCheetah-v5 --iterations 8 --scaling --out docs/benchmarks/speed
"""

import argparse
import copy
import json
import platform
import statistics
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from sb3_contrib import TRPO as ContribTRPO
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.utils import obs_as_tensor

from sb3_pg import TRPO
from sb3_pg.common.rollout import ActionSampler
from sb3_pg.experiments.speed.entries import entry_report
from sb3_pg.experiments.speed.timing import PhaseTimes, action_dimension, contrib_policy_step, start_learning, timed, vec_env
from sb3_pg.zoo.config import UsageError


def build_pair(env_id: str, n_steps: int, net: list[int], seed: int = 0) -> tuple[TRPO, ContribTRPO]:
    """:return: our TRPO and sb3-contrib's, same network, batch and initial weights, settings translated"""
    policy_kwargs = dict(net_arch=dict(pi=net, vf=net))
    common: dict[str, Any] = dict(n_steps=n_steps, cg_max_steps=15, n_critic_updates=10, batch_size=128, seed=seed,
                  learning_rate=1e-3, policy_kwargs=policy_kwargs)
    # sb3-contrib's KL is per action dimension: its KL and damping x d give ours the same update
    d = action_dimension(gym.make(env_id).action_space)
    # The overlap off: interleaved, its fit would run during the others' measurements (--entries times it by block)
    ours = TRPO("MlpPolicy", make_vec_env(env_id, n_envs=1, seed=seed), target_kl=0.01 * d, cg_damping=0.1 * d,
                overlap_critic_fit=False,
                value_fitter="adam", line_search_max_iter=10, value_target="lambda_return", normalize_advantage=True,
                gae_lambda=0.95, **common)
    theirs = ContribTRPO("MlpPolicy", make_vec_env(env_id, n_envs=1, seed=seed), target_kl=0.01, cg_damping=0.1, **common)
    theirs.policy.load_state_dict(ours.policy.state_dict())
    return ours, theirs


def floor_times(model: TRPO, n_steps: int) -> dict[str, float]:
    """
    Seconds for ``n_steps`` of what a rollout cannot avoid: ``env.step`` alone (same wrappers,
    actions sampled beforehand), the actor's forward with sampling alone (a one-env batch), and
    the two in one loop (the floor: each step's action from the actor, then ``env.step``; in one
    loop the two evict each other from the caches, so it costs more than the sum of the two
    measured apart).
    """
    env = make_vec_env(model.env.envs[0].spec.id, n_envs=1, seed=7)  # type: ignore[union-attr]
    env.reset()
    actions = [np.array([env.action_space.sample()]) for _ in range(n_steps)]
    env_step = timed(lambda: [env.step(a) for a in actions])
    sampler = ActionSampler(model.policy)
    first = env.reset()
    assert isinstance(first, np.ndarray), "Box or Discrete observations"
    obs = obs_as_tensor(first, model.device)
    actor = timed(lambda: [sampler(obs).cpu().numpy() for _ in range(n_steps)])

    def minimal_loop() -> None:
        obs = env.reset()
        for _ in range(n_steps):
            obs = env.step(sampler(obs_as_tensor(obs, model.device)).cpu().numpy())[0]  # type: ignore[arg-type]

    return {"env_step": env_step, "actor": actor, "floor": timed(minimal_loop)}


def iteration_times(env_id: str, n_steps: int, iterations: int, net: list[int]) -> dict[str, float]:
    """Median seconds per iteration of each phase (the first iteration is a warm-up and not counted)."""
    ours, theirs = build_pair(env_id, n_steps, net)
    ceiling = ContribTRPO("MlpPolicy", make_vec_env(env_id, n_envs=1, seed=1), n_steps=n_steps,
                          policy_kwargs=dict(net_arch=dict(pi=net, vf=net)), seed=1)
    callbacks = {id(model): start_learning(model) for model in (ours, theirs, ceiling)}
    stopwatch = PhaseTimes(ours, {"policy_step": "_policy_step", "value_fit": "_fit_value_function"})
    samples: dict[str, list[float]] = {key: [] for key in (
        "ceiling_rollout", "ours_rollout", "ours_policy_step", "ours_value_fit", "ours_train",
        "contrib_rollout", "contrib_policy_step", "contrib_train", "env_step", "actor", "floor")}
    for i in range(iterations + 1):
        row = {
            "ceiling_rollout": timed(lambda: ceiling.collect_rollouts(vec_env(ceiling), callbacks[id(ceiling)],
                                                                       ceiling.rollout_buffer, n_steps)),
            "ours_rollout": timed(lambda: ours.collect_rollouts(vec_env(ours), callbacks[id(ours)], ours.rollout_buffer,
                                                                 n_steps)),
            "ours_train": timed(ours.train),
            "contrib_rollout": timed(lambda: theirs.collect_rollouts(vec_env(theirs), callbacks[id(theirs)],
                                                                      theirs.rollout_buffer, n_steps)),
        }
        row["ours_policy_step"], row["ours_value_fit"] = stopwatch.seconds["policy_step"], stopwatch.seconds["value_fit"]
        row["contrib_policy_step"] = contrib_policy_step(theirs)
        row["contrib_train"] = timed(theirs.train)
        row.update(floor_times(ours, n_steps))
        if i > 0:
            for key, value in row.items():
                samples[key].append(value)
    result = {key: statistics.median(values) for key, values in samples.items()}
    result["contrib_value_fit"] = result["contrib_train"] - result["contrib_policy_step"]
    for who in ("ours", "contrib"):
        result[f"{who}_fps"] = n_steps / (result[f"{who}_rollout"] + result[f"{who}_train"])
    result["ceiling_fps"] = n_steps / result["ceiling_rollout"]
    return result


def episode_times(env_id: str, n_envs: int, batch_episodes: int, iterations: int) -> dict[str, float]:
    """
    Seconds per env step of our whole-episode batches (``batch_episodes``, all env steps counted,
    the discarded ones included) against SB3's rollout on the same ``n_envs`` envs, interleaved;
    medians over ``iterations`` (after one warm-up each).
    """
    kwargs: dict[str, Any] = dict(policy_kwargs=dict(net_arch=dict(pi=[64, 64], vf=[64, 64])), seed=0)
    ours = TRPO("MlpPolicy", make_vec_env(env_id, n_envs=n_envs, seed=0), batch_episodes=batch_episodes, **kwargs)
    sb3 = TRPO("MlpPolicy", make_vec_env(env_id, n_envs=n_envs, seed=0), n_steps=256, batched_rollout=False, **kwargs)
    callbacks = {id(model): start_learning(model) for model in (ours, sb3)}
    samples: dict[str, list[float]] = {"ours": [], "sb3": [], "discarded": []}
    for i in range(iterations + 1):
        before = ours.num_timesteps
        seconds = timed(lambda: ours.collect_rollouts(vec_env(ours), callbacks[id(ours)], ours.rollout_buffer, 0))
        stepped = ours.num_timesteps - before
        sb3_seconds = timed(lambda: sb3.collect_rollouts(vec_env(sb3), callbacks[id(sb3)], sb3.rollout_buffer, sb3.n_steps))
        if i > 0:
            samples["ours"].append(seconds / stepped)
            samples["sb3"].append(sb3_seconds / (sb3.n_steps * n_envs))
            samples["discarded"].append(1 - ours.rollout_buffer.buffer_size / stepped)
    return {key: statistics.median(values) for key, values in samples.items()}


def update_times(env_id: str, n_steps: int, net: list[int], repeats: int) -> dict[str, float]:
    """Our update and sb3-contrib's on the same rollout and weights (median of ``repeats``)."""
    ours, theirs = build_pair(env_id, n_steps, net)
    ours.collect_rollouts(vec_env(ours), start_learning(ours), ours.rollout_buffer, n_steps)
    start_learning(theirs)
    theirs.rollout_buffer = copy.deepcopy(ours.rollout_buffer)
    start_state = copy.deepcopy(ours.policy.state_dict())
    ours_times, contrib_times = [], []
    for _ in range(repeats):
        ours.policy.load_state_dict(start_state)
        ours_times.append(timed(ours.train))
        theirs.policy.load_state_dict(start_state)
        contrib_times.append(timed(theirs.train))
    n_params = sum(p.numel() for p in ours.policy.parameters())
    return {"ours_train": statistics.median(ours_times), "contrib_train": statistics.median(contrib_times),
            "parameters": n_params}


def _machine() -> str:
    return f"{platform.processor() or platform.machine()}, {th.get_num_threads()} torch thread(s), torch {th.__version__}"


def _parse_params(texts: list[str]) -> dict[str, Any]:
    """:return: ``KEY=VALUE`` pairs as hyperparameters, each value read as YAML; :raises UsageError: for one without ``=``"""
    import yaml

    params = {}
    for text in texts:
        key, sep, value = text.partition("=")
        if not sep or not key:
            raise UsageError(f"--params takes KEY=VALUE, got {text!r}")
        params[key] = yaml.safe_load(value)
    return params


def main(argv: list[str]) -> None:
    """``sb3-pg speed``: see the module docstring."""
    parser = argparse.ArgumentParser(prog="sb3-pg speed", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--envs", nargs="+", default=None,
                        help="envs of the one-env comparison (default: CartPole-v1 HalfCheetah-v5, unless --entries is given)")
    parser.add_argument("--entries", nargs="+", default=[], metavar="ENV",
                        help="time the default YAML entries of these envs instead, as rl-zoo builds them "
                             "(sb3_pg.experiments.speed.entries)")
    parser.add_argument("--algo", default="sb3pg_trpo", help="whose default entries --entries times")
    parser.add_argument("--contrib-defaults", action="store_true",
                        help="--entries with sb3-contrib's TRPO defaults (one env, 2048 steps) in place of the entries' settings")
    parser.add_argument("--params", nargs="+", default=[], metavar="KEY=VALUE",
                        help="with --entries: hyperparameters on top of each entry (values read as YAML: fisher=kfac)")
    parser.add_argument("--n-steps", type=int, default=2048)
    parser.add_argument("--iterations", type=int, default=8)
    parser.add_argument("--scaling", action="store_true", help="also time the update at 2k/8k/32k samples and 256-256")
    parser.add_argument("--scaling-env", default="HalfCheetah-v5")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--episodes", action="store_true",
                        help="also time whole-episode batches (CartPole-v1, 8 envs, 10 episodes) against SB3's rollout")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--out", type=Path, default=None, help="folder for speed.md and speed.json")
    args = parser.parse_args(argv)
    th.set_num_threads(args.threads)
    params = _parse_params(args.params)
    if params and not args.entries:
        raise UsageError("--params sets hyperparameters of the entries: give --entries too")
    if args.entries and args.envs is None:
        entry_lines, numbers = entry_report(args.algo, args.entries, args.iterations, args.contrib_defaults, params)
        _write(args.out, [f"Machine: {_machine()}.", "", *entry_lines], {"machine": _machine(), "entries": numbers})
        return
    args.envs = ["CartPole-v1", "HalfCheetah-v5"] if args.envs is None else args.envs

    lines = [f"Machine: {_machine()}. Batch {args.n_steps} steps (1 env), 64-64 networks, median of "
             f"{args.iterations} iterations.", "",
             "| env | SB3 rollout (ceiling) s | ours rollout s | ours policy step s | ours value fit s | ours train() s "
             "| sb3-contrib rollout s | sb3-contrib policy step s | sb3-contrib value fit s | sb3-contrib train() s "
             "| train() ours / sb3-contrib | FPS ceiling | FPS ours | FPS sb3-contrib | ours / ceiling | sb3-contrib / ceiling "
             "| FPS ours / sb3-contrib |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    report: dict[str, Any] = {"machine": _machine(), "n_steps": args.n_steps, "iterations": {}}
    for env_id in args.envs:
        r = iteration_times(env_id, args.n_steps, args.iterations, [64, 64])
        report["iterations"][env_id] = r
        lines.append(
            f"| {env_id} | {r['ceiling_rollout']:.3f} | {r['ours_rollout']:.3f} | {r['ours_policy_step']:.3f} "
            f"| {r['ours_value_fit']:.3f} | {r['ours_train']:.3f} | {r['contrib_rollout']:.3f} "
            f"| {r['contrib_policy_step']:.3f} | {r['contrib_value_fit']:.3f} | {r['contrib_train']:.3f} "
            f"| {r['ours_train'] / r['contrib_train']:.2f} | {r['ceiling_fps']:.0f} | {r['ours_fps']:.0f} "
            f"| {r['contrib_fps']:.0f} | {r['ours_fps'] / r['ceiling_fps']:.2f} | {r['contrib_fps'] / r['ceiling_fps']:.2f} "
            f"| {r['ours_fps'] / r['contrib_fps']:.2f} |")
        print(lines[-1], flush=True)
    lines += ["", "Per step (microseconds): `env.step` alone, the actor's forward with sampling alone, the two in one "
              "loop (the floor), our batched rollout and SB3's `collect_rollouts` (the same batch):", "",
              "| env | env.step | actor | floor (env.step + actor, one loop) | ours rollout | SB3 rollout | ours / floor "
              "| SB3 / floor |",
              "|---|---|---|---|---|---|---|---|"]
    for env_id, r in report["iterations"].items():
        per_step = {key: 1e6 * r[key] / args.n_steps for key in ("env_step", "actor", "floor", "ours_rollout", "ceiling_rollout")}
        lines.append(f"| {env_id} | {per_step['env_step']:.0f} | {per_step['actor']:.0f} | {per_step['floor']:.0f} "
                     f"| {per_step['ours_rollout']:.0f} | {per_step['ceiling_rollout']:.0f} "
                     f"| {r['ours_rollout'] / r['floor']:.2f} | {r['ceiling_rollout'] / r['floor']:.2f} |")
        print(lines[-1], flush=True)
    if args.episodes:
        r = episode_times("CartPole-v1", 8, 10, args.iterations)
        report["episodes"] = r
        lines += ["", f"Whole-episode batches (CartPole-v1, 8 envs, 10 episodes a batch), per env step, median of "
                  f"{args.iterations}:", "",
                  "| ours (batch_episodes) us | SB3's rollout us | ours / SB3 | env steps discarded |",
                  "|---|---|---|---|",
                  f"| {1e6 * r['ours']:.0f} | {1e6 * r['sb3']:.0f} | {r['ours'] / r['sb3']:.2f} | {100 * r['discarded']:.0f}% |"]
        print(lines[-1], flush=True)
    if args.scaling:
        lines += ["", f"Update cost (train(), median of {args.repeats}, same data and weights) on {args.scaling_env}:", "",
                  "| batch | network | parameters | ours s | sb3-contrib s | ours / sb3-contrib | ours per 1k samples s |",
                  "|---|---|---|---|---|---|---|"]
        report["scaling"] = []
        for n_steps, net in ((2048, [64, 64]), (8192, [64, 64]), (32768, [64, 64]), (2048, [256, 256])):
            r = update_times(args.scaling_env, n_steps, net, args.repeats)
            report["scaling"].append({"n_steps": n_steps, "net": net, **r})
            lines.append(f"| {n_steps} | {'-'.join(map(str, net))} | {r['parameters']} | {r['ours_train']:.3f} "
                         f"| {r['contrib_train']:.3f} | {r['ours_train'] / r['contrib_train']:.2f} "
                         f"| {1000 * r['ours_train'] / n_steps:.4f} |")
            print(lines[-1], flush=True)
    if args.entries:
        entry_lines, report["entries"] = entry_report(args.algo, args.entries, args.iterations, args.contrib_defaults, params)
        lines += ["", *entry_lines]
    _write(args.out, lines, report)


def _write(out: Path | None, lines: list[str], report: dict[str, Any]) -> None:
    """Print the tables; with ``out``, also write them to ``out/speed.md`` and the numbers to ``out/speed.json``."""
    text = "\n".join(lines) + "\n"
    if out is not None:
        text = "# Speed: sb3-pg speed\n\n" + text  # a title, for the docs' page
        out.mkdir(parents=True, exist_ok=True)
        (out / "speed.md").write_text(text)
        (out / "speed.json").write_text(json.dumps(report, indent=1))
    print(text)
