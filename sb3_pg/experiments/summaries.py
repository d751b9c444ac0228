"""
The benchmark's summaries: finished runs collected from their records (or working folders), and
summary.md, summary.csv and comparisons.csv written from them with the statistics of
:mod:`sb3_pg.experiments.statistics`.
"""

import csv
import json
import math
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from sb3_pg.experiments import records as run_records
from sb3_pg.experiments import statistics
from sb3_pg.experiments.progress import kl_key, progress_path, read_progress, series
from sb3_pg.experiments.specs import Spec, parse_spec, run_folder

# Solved thresholds: mean return over 100 consecutive episodes (the thesis's; else the env
# spec's reward_threshold; else none)
THESIS_THRESHOLDS = {"CartPole-v0": 195.0, "MountainCarContinuous-v0": 90.0, "LunarLanderContinuous-v3": 200.0,
                     "BipedalWalker-v3": 300.0, "HalfCheetah-v5": 3000.0, "Ant-v5": 2500.0}

# Ours, for an env whose spec has none: Walker2d-v5, a return that sb3-contrib's and Tianshou's
# published 1M-step TRPO results pass (3827-4502)
OUR_THRESHOLDS = {"Walker2d-v5": 3000.0}


def reached_threshold(average_returns: np.ndarray, threshold: float) -> np.ndarray:
    """
    The one "solved" rule of every table: an AverageReturn (the mean over the last 100 episodes)
    *greater than* the threshold (the thesis: "the average return ... is greater than a given threshold").

    :return: for each iteration, whether its AverageReturn is above ``threshold``
    """
    return np.asarray(average_returns) > threshold


def solved_threshold(env_id: str) -> float | None:
    """:return: the return over 100 episodes that counts as solved, or ``None``"""
    if env_id in THESIS_THRESHOLDS:
        return THESIS_THRESHOLDS[env_id]
    if env_id in OUR_THRESHOLDS:
        return OUR_THRESHOLDS[env_id]
    import gymnasium as gym

    try:
        spec = gym.spec(env_id)
    except gym.error.NameNotFound:  # rl-zoo's own tasks (the velocity-free ones) and ours are registered by register()
        from sb3_pg.zoo import register

        register()
        spec = gym.spec(env_id)
    return spec.reward_threshold


def final_return(run: dict) -> float:
    """:return: a run's final AverageReturn: the mean return of its last 100 training episodes at its end"""
    return float(series(run["progress"], "rollout/ep_rew_mean")[-1])


def evaluation_return(run: dict) -> float:
    """:return: a run's final deterministic evaluation: its mean return over the evaluation episodes, NaN if not evaluated"""
    return float(run["evaluation"]["mean_return"]) if run.get("evaluation") else math.nan


def runs_of(out: Path, spec_text: str, seeds: list[int] | None = None) -> list[dict]:
    """
    :param out: A benchmark folder
    :param spec_text: One configuration, as given to ``--runs``
    :param seeds: The seeds to read (each from its record, or its finished working folder); ``None``:
        every recorded seed
    :return: the configuration's finished runs under ``out`` (as :func:`collect` gives them), by seed
    """
    spec = parse_spec(spec_text)
    if seeds is None:
        found = collect_all(out, None).get((spec.label, spec.env), [])
    else:
        found = collect(out, [spec], seeds).get((spec.label, spec.env), [])
    return sorted(found, key=lambda run: run["seed"])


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
        (:mod:`sb3_pg.experiments.statistics`), on the final AverageReturn and on the evaluation
    """
    rows: list[dict[str, Any]] = []
    for (label, env), results in runs.items():
        results = sorted(results, key=lambda r: r["seed"])
        threshold = solved_threshold(env)
        finals, reached, reached_iteration = [], [], []
        for result in results:
            average_return = series(result["progress"], "rollout/ep_rew_mean")
            finals.append(final_return(result))
            passed = reached_threshold(average_return, threshold) if threshold is not None else np.zeros(0, dtype=bool)
            above = np.flatnonzero(passed)
            reached.append(series(result["progress"], "time/total_timesteps")[above[0]] if len(above) else math.nan)
            reached_iteration.append(int(above[0]) + 1 if len(above) else None)
        evaluations = [evaluation_return(r) for r in results]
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
             "`sb3_pg.experiments.statistics`).", "",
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
            for measure, values in (("final", final_return), ("eval", evaluation_return)):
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
