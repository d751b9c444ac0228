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
``--keep-runs`` (:mod:`sb3_pg.experiments.records`). A recorded run is not re-run; an unfinished one
is started again, or, with ``--checkpoint-freq STEPS``, resumed from its last checkpoint (taken
at most every STEPS steps: a killed run loses no more; see :mod:`sb3_pg.zoo.checkpoints`).
``<out>/summary.md``, ``<out>/summary.csv`` and ``<out>/<env>_*.png`` are rewritten from the
records at the end (or alone with ``--summarize-only``), with the statistics of
:mod:`sb3_pg.experiments.statistics`.
"""

import argparse
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from sb3_pg.experiments import records as run_records
from sb3_pg.experiments.runner import complete_run, record_working_folders, run_one
from sb3_pg.experiments.specs import DEFAULT_SEEDS, Spec, parse_spec
from sb3_pg.experiments.summaries import collect, collect_all, summarize
from sb3_pg.zoo.config import UsageError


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
        from sb3_pg.experiments.cluster import run_on_ray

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
    from sb3_pg.experiments.plots import plot  # matplotlib: only here

    for path in plot(args.out, runs, args.x_axis, args.per_seed):
        print("wrote", path)
    print((args.out / "summary.md").read_text())
