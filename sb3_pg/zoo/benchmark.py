"""
``sb3-pg benchmark``: algorithms x envs x seeds through the rl-zoo path, in parallel worker
processes, resumable, with a summary table and learning-curve PNGs in the thesis's style.

A run is a spec and a seed. A spec is a thesis experiment name (``table4.2-cartpole``) or
``ALGO:ENV`` (``trpo:CartPole-v1``), optionally with a config (``@path.yml``, default: the
algorithm's rl-zoo YAML) and hyperparameter overrides (``+gae_lambda=0.96``)::

    sb3-pg benchmark --runs table4.2-cartpole fig2.6-cartpole-adam+gae_lambda=0.96 --seeds 0 1 2 --out bench
    sb3-pg benchmark --algos sb3pg_trpo trpo --envs CartPole-v1 Pendulum-v1 \\
        --conf-dir zoo_hyperparams/benchmark --seeds 0 1 2 3 4 -n 100000 --n-jobs 2 --out bench

Each run trains with ``sb3-pg train ... --progress-csv`` in its own working folder
``<out>/runs/<label>/<env>/seed<k>/`` (rl-zoo's monitor CSVs, ``progress.csv`` with every
``train/`` diagnostic per iteration, the model) and writes ``result.json`` (wall time, FPS) when it
finishes. With ``--eval-episodes N`` its final policy is then evaluated: ``N`` episodes with
deterministic actions on a fresh env (seed ``10000 + seed``; the run's ``VecNormalize``
statistics, frozen, where it had them), written to ``evaluation.json``. Then the run's compact
record (its result, its evaluation and the progress columns the summaries and plots read) goes
into ``<out>/data/<label>/<env>.runs.gz`` and the working folder is removed, unless
``--keep-runs`` (:mod:`sb3_pg.zoo.run_records`). A recorded run is not re-run; an unfinished one
is started again, or, with ``--checkpoint-freq STEPS``, resumed from its last checkpoint (taken
at most every STEPS steps: a killed run loses no more; see :mod:`sb3_pg.zoo.checkpoints`).
``<out>/summary.md``, ``<out>/summary.csv`` and ``<out>/<env>_*.png`` are rewritten from the
records at the end (or alone with ``--summarize-only``), with the statistics of
:mod:`sb3_pg.zoo.statistics`.
"""

import argparse
import contextlib
import csv
import json
import math
import shutil
import subprocess
import sys
import time
import warnings
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from sb3_pg.zoo import MASKABLE_ALGOS, run_records, statistics
from sb3_pg.zoo.checkpoints import FINISHED
from sb3_pg.zoo.checkpoints import POINTER as CHECKPOINT_POINTER
from sb3_pg.zoo.config import EXPERIMENTS, UsageError
from sb3_pg.zoo.tianshou_peer import PEER_ALGOS

# Solved thresholds: mean return over 100 consecutive episodes (the thesis's; else the env
# spec's reward_threshold; else none)
THESIS_THRESHOLDS = {"CartPole-v0": 195.0, "MountainCarContinuous-v0": 90.0, "LunarLanderContinuous-v3": 200.0,
                     "BipedalWalker-v3": 300.0, "HalfCheetah-v5": 3000.0, "Ant-v5": 2500.0}
DIAGNOSTICS = ["train/entropy", "train/explained_variance", "train/kl_divergence", "train/improvement_ratio"]
#: Where a library logs the mean KL of an update, where not as ours (``train/kl_divergence``, summed over
#: action dimensions): sb3-contrib's TRPO logs the mean over action dimensions of the per-dimension KL
KL_KEYS = {"trpo": "train/kl_divergence_loss"}


def kl_key(algo: str) -> str:
    """:return: the progress column of the mean KL of each update, as ``algo``'s library logs it"""
    return KL_KEYS.get(algo, "train/kl_divergence")


# Ours, for an env whose spec has none: Walker2d-v5, a return that sb3-contrib's and Tianshou's
# published 1M-step TRPO results pass (3827-4502)
OUR_THRESHOLDS = {"Walker2d-v5": 3000.0}


def solved_threshold(env_id: str) -> float | None:
    """:return: the return over 100 episodes that counts as solved, or ``None``"""
    if env_id in THESIS_THRESHOLDS:
        return THESIS_THRESHOLDS[env_id]
    if env_id in OUR_THRESHOLDS:
        return OUR_THRESHOLDS[env_id]
    import gymnasium as gym

    return gym.spec(env_id).reward_threshold


@dataclass(frozen=True)
class Spec:
    """One configuration: what ``sb3-pg train`` gets for it, and its label in tables and plots."""

    label: str
    algo: str
    env: str
    train_args: tuple[str, ...]

    @property
    def folder(self) -> str:
        return "".join(c if c.isalnum() or c in "-_.=" else "_" for c in self.label)


def parse_spec(text: str) -> Spec:
    """
    :param text: ``NAME`` or ``ALGO:ENV``, then optionally ``@CONFIG`` and ``+key=value`` overrides
    :raises UsageError: for a spec that is neither
    """
    head, *overrides = text.split("+")
    head, _, config = head.partition("@")
    if head in EXPERIMENTS:
        exp = EXPERIMENTS[head]
        algo, env, args = exp.algo, exp.env, ["--experiment", head]
    elif head.split(":", 1)[0] in PEER_ALGOS:
        algo, env = head.split(":", 1)
        if config or overrides:
            raise UsageError(f"{text!r}: a Tianshou peer runs its example's settings (no @CONFIG, no +key=value)")
        return Spec(text, algo, env, ("--algo", algo, "--env", env))
    elif ":" in head:
        algo, env = head.split(":", 1)
        args = ["--algo", algo, "--env", env]
    else:
        raise UsageError(f"run spec {text!r} is neither an experiment name nor ALGO:ENV")
    if config:
        args += ["-conf", config]
    params = []
    for override in overrides:
        key, sep, value = override.partition("=")
        if not sep:
            raise UsageError(f"override {override!r} in {text!r} must be key=value")
        params.append(f"{key}:{value}")
    if params:
        args += ["-params", *params]
    return Spec(text, algo, env, tuple(args))


def run_folder(out: Path, spec: Spec, seed: int) -> Path:
    return out / "runs" / spec.folder / spec.env / f"seed{seed}"


def run_one(out: Path, spec: Spec, seed: int, n_timesteps: int | None, checkpoint_freq: int = 0) -> dict:
    """
    Train one (spec, seed) unless it is recorded or its result.json exists; :return: the result

    An unfinished run starts again, or, with ``checkpoint_freq``, resumes from its checkpoint
    (``sb3-pg train --checkpoint-freq``); its wall time is that of all its attempts.
    """
    record = run_records.find_record(out, spec.folder, spec.env, seed)
    if record is not None:
        return record["result"]
    folder = run_folder(out, spec, seed)
    result_path = folder / "result.json"
    if result_path.exists():
        return json.loads(result_path.read_text())
    resumable = checkpoint_freq > 0 and any(folder.glob(f"zoo/*/*/{CHECKPOINT_POINTER}"))
    if folder.exists() and not resumable:  # unfinished, nothing to resume: start again
        shutil.rmtree(folder)
    folder.mkdir(parents=True, exist_ok=True)
    if spec.algo in PEER_ALGOS:  # Tianshou's, with its example's settings; no checkpoints
        command = [sys.executable, "-m", "sb3_pg.zoo.tianshou_peer", *spec.train_args, "--seed", str(seed),
                   "-f", str(folder / "zoo")]
    else:
        command = [sys.executable, "-m", "sb3_pg", "train", *spec.train_args, "--seed", str(seed), "-f", str(folder / "zoo"),
                   "--eval-freq", "-1", "--num-threads", "1", "--progress-csv", "--verbose", "0"]
        if checkpoint_freq > 0:
            command += ["--checkpoint-freq", str(checkpoint_freq)]
    if n_timesteps is not None:
        command += ["-n", str(n_timesteps)]
    # Each attempt's start and wall time; one that was killed ran until the last file it wrote
    attempts_path = folder / "attempts.json"
    attempts = json.loads(attempts_path.read_text()) if attempts_path.exists() else []
    if attempts and attempts[-1]["seconds"] is None:
        # Until its last checkpoint (the work after it is done again), else its last write
        pointers = [json.loads(p.read_text()) for p in folder.glob(f"zoo/*/*/{CHECKPOINT_POINTER}")]
        saved = [p["saved_at"] for p in pointers if "saved_at" in p]
        last = saved[0] if saved else max(path.stat().st_mtime for path in folder.rglob("*") if path.is_file())
        attempts[-1]["seconds"] = max(0.0, last - attempts[-1]["started"])
    attempts.append({"started": time.time(), "seconds": None})
    attempts_path.write_text(json.dumps(attempts))
    with open(folder / "stdout.txt", "a") as log:
        finished = subprocess.run(command, stdout=log, stderr=subprocess.STDOUT)
    attempts[-1]["seconds"] = time.time() - attempts[-1]["started"]
    attempts_path.write_text(json.dumps(attempts))
    wall_time = sum(attempt["seconds"] for attempt in attempts)
    if finished.returncode != 0:
        how = "interrupted" if finished.returncode in (130, 143, -2, -15) else f"exit {finished.returncode}"
        print(f"FAILED {spec.label} seed {seed} ({how}): {failure_report(folder / 'stdout.txt')}", flush=True)
        return {}
    if spec.algo not in PEER_ALGOS and finished_run(folder) is None:
        # Trained to its budget and saved: finished.json says so (an interrupted run exits non-zero, and has none)
        print(f"FAILED {spec.label} seed {seed}: it ended without finishing its budget (no {FINISHED}): "
              f"{failure_report(folder / 'stdout.txt')}", flush=True)
        return {}
    rows = read_progress(progress_path(folder))
    timesteps = int(series(rows, "time/total_timesteps")[-1])
    # FPS as SB3 logs it: timesteps over the time inside learn() (no start-up, no env creation;
    # of the last attempt, for a resumed run)
    iterations = len(series(rows, "time/iterations"))
    result = dict(label=spec.label, algo=spec.algo, env=spec.env, seed=seed, timesteps=timesteps,
                  iterations=iterations, wall_time_s=wall_time,
                  fps=float(series(rows, "time/fps")[-1]), resumes=len(attempts) - 1,
                  command=" ".join(command[1:]), average_return=float(series(rows, "rollout/ep_rew_mean")[-1]))
    result_path.write_text(json.dumps(result, indent=1))
    print(f"done {done_line(result, n_timesteps)}", flush=True)
    return result


def done_line(result: dict[str, Any], n_timesteps: int | None) -> str:
    """:return: what a finished run reports: its steps (and a budget rounded up to whole batches), time and AverageReturn"""
    rounded = ""
    if n_timesteps is not None and result["timesteps"] > n_timesteps and result["iterations"]:
        batch = result["timesteps"] // result["iterations"]
        rounded = f" (-n {n_timesteps} rounded up to whole batches of {batch} steps)"
    return (f"{result['label']} seed {result['seed']}: {result['timesteps']} steps{rounded} in {result['wall_time_s']:.0f} s, "
            f"AverageReturn {result['average_return']:.1f}")


def failure_report(stdout: Path, n_lines: int = 12) -> str:
    """:return: why a run failed, from its output: the command's one-line error where it printed one, then its last lines"""
    lines = stdout.read_text(errors="replace").splitlines() if stdout.exists() else []
    errors = [line for line in lines if line.startswith("sb3-pg: error:")]
    tail = "\n".join(f"    {line}" for line in lines[-n_lines:])
    cause = f"{errors[-1]}\n" if errors else ""
    return f"{cause}  the last lines of {stdout}:\n{tail}"


DEFAULT_SEEDS = [0, 1, 2, 3, 4]
#: Seed offset of the evaluation env, so that it never replays a training env's episodes
EVALUATION_SEED_OFFSET = 10_000


def evaluate_run(out: Path, spec: Spec, seed: int, n_episodes: int) -> dict:
    """
    Evaluate a finished run's final model with deterministic actions, unless it is recorded or
    its ``evaluation.json`` exists; :return: the evaluation (``{}`` for an unfinished run, or a
    run recorded without one: its model is gone)
    """
    record = run_records.find_record(out, spec.folder, spec.env, seed)
    if record is not None and record["evaluation"] is not None:
        return record["evaluation"]
    folder = run_folder(out, spec, seed)
    path = folder / "evaluation.json"
    if path.exists():
        return json.loads(path.read_text())
    if not (folder / "result.json").exists():
        return {}
    if spec.algo in PEER_ALGOS:
        from sb3_pg.zoo.tianshou_peer import evaluate
        from sb3_pg.zoo.tianshou_peer import run_folder as peer_folder

        peer_returns, peer_lengths = evaluate(peer_folder(folder / "zoo", spec.algo, spec.env), n_episodes,
                                              EVALUATION_SEED_OFFSET + seed)
        return _write_evaluation(path, n_episodes, peer_returns, peer_lengths)
    import yaml
    from rl_zoo3.utils import ALGOS, get_wrapper_class
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import VecNormalize

    from sb3_pg.zoo import register

    register()
    run = finished_run(folder)
    model_path = run / f"{spec.env}.zip" if run is not None else _only(folder.glob(f"zoo/*/*/{spec.env}.zip"))
    config = yaml.load((model_path.parent / spec.env / "config.yml").read_text(), Loader=yaml.UnsafeLoader)
    hyperparams = dict(config)
    if any(hyperparams.get(key) for key in ("frame_stack", "vec_env_wrapper")):
        raise UsageError(f"{spec.label}: --eval-episodes does not rebuild vec-env wrappers (frame_stack, vec_env_wrapper)")
    # The run's own env wrappers (rl-zoo's env_wrapper, e.g. RescaleAction), as it trained
    env = make_vec_env(spec.env, n_envs=1, seed=EVALUATION_SEED_OFFSET + seed, env_kwargs=hyperparams.get("env_kwargs"),
                       wrapper_class=get_wrapper_class(hyperparams))
    stats = model_path.parent / spec.env / "vecnormalize.pkl"
    if stats.exists():
        env = VecNormalize.load(str(stats), env)
        env.training, env.norm_reward = False, False
    model = ALGOS[spec.algo].load(model_path, device="cpu")
    if spec.algo in MASKABLE_ALGOS:  # among the valid actions, as it trained
        from sb3_contrib.common.maskable.evaluation import evaluate_policy as evaluate_masked

        evaluated = evaluate_masked(model, env, n_eval_episodes=n_episodes, deterministic=True,  # type: ignore[arg-type]
                                    return_episode_rewards=True)
    else:
        from stable_baselines3.common.evaluation import evaluate_policy

        evaluated = evaluate_policy(model, env, n_eval_episodes=n_episodes, deterministic=True, return_episode_rewards=True)
    episode_returns, episode_lengths = evaluated
    env.close()
    return _write_evaluation(path, n_episodes, episode_returns, episode_lengths)


def _write_evaluation(path: Path, n_episodes: int, episode_returns: Any, episode_lengths: Any) -> dict:
    returns, lengths = np.asarray(episode_returns, dtype=float), np.asarray(episode_lengths, dtype=int)
    evaluation = dict(episodes=n_episodes, deterministic=True, mean_return=float(np.mean(returns)),
                      std_return=float(np.std(returns)), returns=returns.tolist(), lengths=lengths.tolist())
    path.write_text(json.dumps(evaluation, indent=1))
    return evaluation


def record_run(out: Path, spec: Spec, seed: int, keep_runs: bool = False) -> bool:
    """
    Write a finished run's compact record (:mod:`sb3_pg.zoo.run_records`) and, unless
    ``keep_runs``, remove its working folder; :return: whether the run is recorded (now or before)
    """
    folder = run_folder(out, spec, seed)
    result_path = folder / "result.json"
    record = run_records.find_record(out, spec.folder, spec.env, seed)
    if not result_path.exists():
        return record is not None
    evaluation_path = folder / "evaluation.json"
    evaluation = json.loads(evaluation_path.read_text()) if evaluation_path.exists() else None
    # A kept folder is recorded once (again only to add an evaluation made since)
    if record is None or (record["evaluation"] is None and evaluation is not None):
        run_records.add_record(out, spec.folder, spec.label, spec.algo, spec.env, seed, json.loads(result_path.read_text()),
                               evaluation, read_progress(progress_path(folder)))
    if not keep_runs:
        shutil.rmtree(folder)
        for parent in (folder.parent, folder.parent.parent):  # <env>/, <label>/ once empty
            with contextlib.suppress(OSError):  # another run's folder made there meanwhile: kept
                if not any(parent.iterdir()):
                    parent.rmdir()
    return True


def record_working_folders(out: Path, keep_runs: bool = False) -> None:
    """:func:`record_run` for every finished working folder under ``out/runs`` (a spec rebuilt from its result)"""
    for result_path in sorted(out.glob("runs/*/*/seed*/result.json")):
        result = json.loads(result_path.read_text())
        spec = Spec(result["label"], result["algo"], result["env"], ())
        if run_folder(out, spec, result["seed"]) == result_path.parent:
            record_run(out, spec, result["seed"], keep_runs)


def complete_run(out: Path, spec: Spec, seed: int, eval_episodes: int, keep_runs: bool) -> None:
    """A finished run's evaluation (if asked), then its record: what follows training, as each run ends."""
    if eval_episodes:
        evaluate_run(out, spec, seed, eval_episodes)
    record_run(out, spec, seed, keep_runs)


def finished_run(folder: Path) -> Path | None:
    """
    :return: the rl-zoo run folder under a run's working folder that finished its budget (the
        latest, should there be several), or ``None``
    """
    finished = [path.parent for path in folder.glob(f"zoo/*/*/{FINISHED}")]
    return max(finished, key=lambda run: int(run.name.rsplit("_", 1)[-1]) if run.name.rsplit("_", 1)[-1].isdigit() else 0,
               default=None)


def _only(paths: Any) -> Path:
    found = list(paths)
    if len(found) != 1:
        raise RuntimeError(f"expected one file, found {len(found)}: {found}")
    return found[0]


def progress_path(folder: Path) -> Path:
    """:return: a run's working folder's progress.csv: its finished run's (a peer's, or an earlier version's: the only one)"""
    run = finished_run(folder)
    return run / "progress.csv" if run is not None else _only(folder.glob("zoo/*/*/progress.csv"))


def read_progress(path: Path) -> dict[str, np.ndarray]:
    """:return: each column of an SB3 progress.csv as floats (``nan`` where a row has no value)"""
    with open(path) as f:
        rows = list(csv.DictReader(f))
    return {key: np.array([float(row[key]) if row.get(key) not in (None, "") else np.nan for row in rows])
            for key in (rows[0] if rows else {})}


def series(progress: dict[str, np.ndarray], key: str) -> np.ndarray:
    """
    :return: ``key`` per iteration k = 1..K: for ``rollout/`` and ``time/`` keys their value at
        iteration k; for ``train/`` keys the update that followed rollout k (SB3 writes it one row
        later, with the next rollout's stats; the last one in a final row); ``nan`` where missing
    """
    n_iterations = int(np.sum(~np.isnan(progress["time/iterations"])))
    column = progress.get(key)
    if column is None:
        return np.full(n_iterations, np.nan)
    values = np.asarray(column[1 : n_iterations + 1] if key.startswith("train/") else column[:n_iterations], dtype=float)
    return np.pad(values, (0, n_iterations - len(values)), constant_values=np.nan)


def collect(out: Path, specs: list[Spec], seeds: list[int]) -> dict[tuple[str, str], list[dict]]:
    """
    :return: finished runs per (label, env), each with its progress columns under ``progress``:
        from its record, else (finished, not yet recorded) from its working folder
    """
    runs: dict[tuple[str, str], list[dict]] = {}
    for spec in specs:
        recorded = run_records.read_records(run_records.record_path(out, spec.folder, spec.env)).get("seeds", {})
        for seed in seeds:
            folder = run_folder(out, spec, seed)
            if str(seed) in recorded:
                runs.setdefault((spec.label, spec.env), []).append(run_records.as_run(recorded[str(seed)]))
            elif (folder / "result.json").exists():
                runs.setdefault((spec.label, spec.env), []).append(run_from_folder(folder))
    return runs


def run_from_folder(folder: Path) -> dict:
    """:return: a finished run's working folder as :func:`collect` gives runs (its result, ``progress``, ``evaluation``)"""
    result = json.loads((folder / "result.json").read_text())
    result["progress"] = read_progress(progress_path(folder))
    evaluation_path = folder / "evaluation.json"
    if evaluation_path.exists():
        result["evaluation"] = json.loads(evaluation_path.read_text())
    return result


def collect_all(out: Path, seeds: list[int] | None) -> dict[tuple[str, str], list[dict]]:
    """:return: every recorded run under ``out`` per (label, env) (of ``seeds`` only, if given), as :func:`collect`"""
    runs: dict[tuple[str, str], list[dict]] = {}
    for content in run_records.all_records(out):
        for seed in sorted(content["seeds"], key=int):
            if seeds is None or int(seed) in seeds:
                runs.setdefault((content["label"], content["env"]), []).append(run_records.as_run(content["seeds"][seed]))
    return runs


def _per_seed(values: list[float]) -> str:
    return " ".join(f"{v:.0f}" for v in values if not math.isnan(v))


def summarize(out: Path, runs: dict[tuple[str, str], list[dict]], compare: list[tuple[str, str]] | None = None) -> list[dict]:
    """
    Write summary.md and summary.csv (and comparisons.csv, for ``compare``); :return: the summary rows

    :param compare: pairs of configuration labels: for each env both ran, the probability that a
        run of the first beats one of the second, with its interval and verdict
        (:mod:`sb3_pg.zoo.statistics`), on the final AverageReturn and on the evaluation
    """
    rows: list[dict[str, Any]] = []
    for (label, env), results in runs.items():
        results = sorted(results, key=lambda r: r["seed"])
        threshold = solved_threshold(env)
        finals, reached, reached_iteration = [], [], []
        for result in results:
            average_return = series(result["progress"], "rollout/ep_rew_mean")
            finals.append(float(average_return[-1]))
            above = np.flatnonzero(average_return > threshold) if threshold is not None else np.array([], dtype=int)
            reached.append(series(result["progress"], "time/total_timesteps")[above[0]] if len(above) else math.nan)
            reached_iteration.append(int(above[0]) + 1 if len(above) else None)
        evaluations = [r["evaluation"]["mean_return"] if "evaluation" in r else math.nan for r in results]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # a run with no KL logged
            kl = float(np.nanmean([np.nanmean(series(r["progress"], kl_key(r["algo"]))) for r in results]))
        solved = [not math.isnan(r) for r in reached]
        row: dict[str, Any] = dict(label=label, env=env, seeds=len(results))
        row.update({f"final_return_{k}": v for k, v in statistics.interval_estimates(finals).items()})
        row.update(
            threshold=threshold, solved_fraction=float(np.mean(solved)) if threshold is not None else math.nan,
            timesteps_to_solve_mean=float(np.mean([r for r in reached if not math.isnan(r)])) if any(solved) else math.nan,
            timesteps=int(np.mean([r["timesteps"] for r in results])),
            wall_time_s=float(np.mean([r["wall_time_s"] for r in results])), fps=float(np.mean([r["fps"] for r in results])),
            per_seed=_per_seed(finals), mean_kl=kl, eval_seeds=int(np.sum(~np.isnan(evaluations))))
        row.update({f"eval_return_{k}": v for k, v in statistics.interval_estimates(evaluations).items()})
        row.update(eval_per_seed=_per_seed(evaluations), seed_list=" ".join(str(r["seed"]) for r in results),
                   iterations_to_solve=" ".join("-" if i is None else str(i) for i in reached_iteration))
        rows.append(row)
    with open(out / "summary.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]) if rows else ["label"])
        writer.writeheader()
        writer.writerows(rows)
    # A title, so that the docs build the summary as a page of its own
    evaluated = any(r["eval_seeds"] for r in rows)
    eval_header = (" deterministic evaluation: IQM [95% CI] | mean [95% CI] | evaluation per seed |" if evaluated else "")
    lines = [f"# Benchmark summary: {out.name}", "",
             "Final AverageReturn: the mean return of the last 100 training episodes at the end of each run. "
             "IQM and mean over the runs with 95% stratified-bootstrap confidence intervals (rliable; "
             "`sb3_pg.zoo.statistics`).", "",
             "| configuration | env | seeds | final AverageReturn: IQM [95% CI] | mean [95% CI] | per seed | solved (threshold) "
             "| timesteps to solve (mean of solved) | timesteps | wall time per run (s) | FPS "
             "| mean KL per update (as logged; sb3-contrib: per action dimension) "
             "| iterations to solve, per seed |" + eval_header,
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|" + ("---|---|---|" if evaluated else "")]
    for r in rows:
        solved_text = (f"{round(r['solved_fraction'] * r['seeds'])}/{r['seeds']} (> {r['threshold']:g})"
                       if r["threshold"] is not None else "n/a")
        to_solve = f"{r['timesteps_to_solve_mean']:.0f}" if not math.isnan(r["timesteps_to_solve_mean"]) else "-"
        lines.append(f"| {r['label']} | {r['env']} | {r['seeds']} | {_interval(r, 'final_return_iqm')} "
                     f"| {_interval(r, 'final_return_mean')} "
                     f"| {r['per_seed']} | {solved_text} | {to_solve} | {r['timesteps']} | {r['wall_time_s']:.0f} "
                     f"| {r['fps']:.0f} "
                     f"| {r['mean_kl']:.2g} | {r['iterations_to_solve']} |"
                     + (f" {_interval(r, 'eval_return_iqm')} | {_interval(r, 'eval_return_mean')} ({r['eval_seeds']})"
                        f" | {r['eval_per_seed']} |" if evaluated else ""))
    if compare:
        lines += ["", *comparison_lines(out, runs, compare)]
    (out / "summary.md").write_text("\n".join(lines) + "\n")
    return rows


def _interval(row: dict[str, Any], key: str) -> str:
    return statistics.format_interval(row[key], row[f"{key}_low"], row[f"{key}_high"])


def comparison_lines(out: Path, runs: dict[tuple[str, str], list[dict]], compare: list[tuple[str, str]]) -> list[str]:
    """Write comparisons.csv; :return: its markdown table: per pair and env, P(first > second) with its interval and verdict"""
    rows = []
    for first, second in compare:
        for env in sorted({env for label, env in runs if label == first} & {env for label, env in runs if label == second}):
            a, b = runs[(first, env)], runs[(second, env)]
            row: dict[str, Any] = dict(first=first, second=second, env=env, seeds_first=len(a), seeds_second=len(b))
            for measure, values in (("final", lambda r: series(r["progress"], "rollout/ep_rew_mean")[-1]),
                                    ("eval", lambda r: r["evaluation"]["mean_return"] if "evaluation" in r else math.nan)):
                c = statistics.comparison([values(r) for r in a], [values(r) for r in b])
                row.update({f"{measure}_p_improvement": c["p"], f"{measure}_low": c["low"], f"{measure}_high": c["high"],
                            f"{measure}_verdict": c["verdict"]})
            rows.append(row)
    with open(out / "comparisons.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]) if rows else ["first"])
        writer.writeheader()
        writer.writerows(rows)
    lines = ["## Comparisons", "",
             "P(first > second): the probability that a run of the first configuration ends above one of the second "
             "(ties half), with its 95% bootstrap CI. Verdict: *ahead* if the CI lies above 0.5, *behind* if below, "
             f"*level* otherwise; *too few runs* with fewer than {statistics.MIN_RUNS_FOR_VERDICT} on a side.", "",
             "| first | second | env | seeds | final AverageReturn: P(first > second) [95% CI] | verdict "
             "| evaluation: P(first > second) [95% CI] | verdict |", "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['first']} | {r['second']} | {r['env']} | {r['seeds_first']} / {r['seeds_second']} "
                     f"| {statistics.format_interval(r['final_p_improvement'], r['final_low'], r['final_high'], 2)} "
                     f"| {r['final_verdict']} "
                     f"| {statistics.format_interval(r['eval_p_improvement'], r['eval_low'], r['eval_high'], 2)} "
                     f"| {r['eval_verdict'] or '-'} |")
    return lines


def _checked_specs(args: argparse.Namespace) -> list[Spec]:
    """:return: the specs the arguments name; :raises UsageError: for arguments that do not go together"""
    if bool(args.algos) != bool(args.envs):
        raise UsageError("--algos and --envs go together")
    texts = list(args.runs)
    for env_id in args.envs:
        for algo in args.algos:
            config = args.conf_dir / f"{algo}.yml" if args.conf_dir is not None else None
            texts.append(f"{algo}:{env_id}" + (f"@{config}" if config is not None and config.is_file() else ""))
    if not texts and not args.summarize_only:
        raise UsageError("nothing to run: give --runs, or --algos with --envs")
    specs = [parse_spec(text) for text in texts]
    # --summarize-only alone: every recorded run
    labels = {spec.label for spec in specs} or {content["label"] for content in run_records.all_records(args.out)}
    for pair in args.compare:
        for label in pair:
            if label not in labels:
                raise UsageError(f"--compare {label!r} is not one of the runs: {sorted(labels)}")
    if args.n_jobs < 1:
        raise UsageError(f"--n-jobs must be >= 1, got {args.n_jobs}")
    if args.checkpoint_freq < 0:
        raise UsageError(f"--checkpoint-freq must be >= 0, got {args.checkpoint_freq}")
    if args.eval_episodes < 0:
        raise UsageError(f"--eval-episodes must be >= 0, got {args.eval_episodes}")
    return specs


def _train(args: argparse.Namespace, todo: list[tuple[Spec, int]]) -> None:
    """The unrecorded runs, on Ray or in local worker threads (each recorded as it ends)"""
    if args.ray is not None:
        from sb3_pg.zoo.cluster import run_on_ray

        run_on_ray(args.ray, args.out, todo, args.n_timesteps, args.checkpoint_freq, args.cpus_per_run)
        return

    def train_and_complete(job: tuple[Spec, int]) -> None:
        # Each run recorded as it ends: a grid stopped midway keeps every finished run compact
        if run_one(args.out, job[0], job[1], args.n_timesteps, args.checkpoint_freq):
            complete_run(args.out, job[0], job[1], args.eval_episodes, args.keep_runs)

    with ThreadPoolExecutor(args.n_jobs) as pool:
        list(pool.map(train_and_complete, todo))


def main(argv: list[str]) -> None:
    """``sb3-pg benchmark``: see the module docstring."""
    parser = argparse.ArgumentParser(prog="sb3-pg benchmark", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--runs", nargs="+", default=[], help="specs: NAME or ALGO:ENV, [@CONFIG], [+key=value...]")
    parser.add_argument("--algos", nargs="+", default=[], help="with --envs: every ALGO:ENV pair")
    parser.add_argument("--envs", nargs="+", default=[])
    parser.add_argument("--conf-dir", type=Path, default=None,
                        help="with --algos: read ALGO.yml from this folder where it exists (else rl-zoo's default)")
    parser.add_argument("--seeds", nargs="+", type=int, default=None,
                        help="default: 0 1 2 3 4 (with --summarize-only alone: every recorded seed)")
    parser.add_argument("-n", "--n-timesteps", type=int, default=None, help="budget per run (default: the config's)")
    parser.add_argument("--n-jobs", type=int, default=1, help="runs in parallel (one torch thread each)")
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--x-axis", choices=["iterations", "timesteps"], default="iterations")
    parser.add_argument("--per-seed", action="store_true", help="also plot each seed's curve")
    parser.add_argument("--summarize-only", action="store_true", help="do not train; summarise the finished runs")
    parser.add_argument("--ray", default=None, metavar="ADDRESS",
                        help="run on a Ray cluster (auto, HOST:PORT or ray://HOST:10001), each run a task (needs .[ray])")
    parser.add_argument("--cpus-per-run", type=float, default=1.0, help="with --ray: CPUs each run's task asks for")
    parser.add_argument("--checkpoint-freq", type=int, default=0,
                        help="a checkpoint of each run at most every this many steps; an unfinished run resumes from it")
    parser.add_argument("--eval-episodes", type=int, default=0,
                        help="evaluate each finished run's final policy over this many deterministic episodes")
    parser.add_argument("--compare", nargs=2, action="append", default=[], metavar=("FIRST", "SECOND"),
                        help="two configurations (as given to --runs): P(a run of FIRST beats one of SECOND) per env, "
                             "with its CI and verdict, in the summary (repeatable)")
    parser.add_argument("--keep-runs", action="store_true",
                        help="keep each recorded run's working folder (logs, model) instead of removing it")
    args = parser.parse_args(argv)
    specs = _checked_specs(args)
    args.out.mkdir(parents=True, exist_ok=True)
    if not specs:  # --summarize-only alone
        record_working_folders(args.out, args.keep_runs)
        _report(args, collect_all(args.out, args.seeds))
        return
    args.seeds = args.seeds if args.seeds is not None else DEFAULT_SEEDS
    jobs = [(spec, seed) for seed in args.seeds for spec in specs]
    if not args.summarize_only:
        try:
            _train(args, [(spec, seed) for spec, seed in jobs
                          if run_records.find_record(args.out, spec.folder, spec.env, seed) is None])
        except KeyboardInterrupt:
            # The runs in flight stopped (Ctrl-C reaches the whole process group): none of them is recorded
            print("interrupted: the runs that finished are recorded; the others are not, and the same command "
                  + ("resumes them from their checkpoints" if args.checkpoint_freq else "starts them again"),
                  file=sys.stderr, flush=True)
            sys.exit(130)
    # Finished runs not recorded yet (from Ray, or from an earlier version's working folders)
    for spec, seed in jobs:
        complete_run(args.out, spec, seed, args.eval_episodes, args.keep_runs)
    unevaluated = [f"{spec.label} seed {seed}" for spec, seed in jobs if args.eval_episodes
                   and (record := run_records.find_record(args.out, spec.folder, spec.env, seed)) is not None
                   and record["evaluation"] is None]
    if unevaluated:
        print(f"no evaluation (recorded without one, its model removed): {', '.join(unevaluated)}", flush=True)
    _report(args, collect(args.out, specs, args.seeds))


def _report(args: argparse.Namespace, runs: dict[tuple[str, str], list[dict]]) -> None:
    """The summary, its comparisons and the plots of ``runs``"""
    if not runs:
        raise UsageError(f"no finished runs under {args.out}")
    summarize(args.out, runs, [tuple(pair) for pair in args.compare])
    from sb3_pg.zoo.benchmark_plots import plot  # matplotlib: only here

    for path in plot(args.out, runs, args.x_axis, args.per_seed):
        print("wrote", path)
    print((args.out / "summary.md").read_text())
