"""
docs/recurrent.md's benchmark tables, from the run records of ``docs/benchmarks/recurrent`` (read
with ``sb3-pg benchmark``'s own helpers)::

    python scripts/recurrent_tables.py

Prints two markdown tables. The first, per task: each configuration's seeds, its final
AverageReturn (the mean return of its last 100 training episodes) and its final deterministic
evaluation (10 episodes, LSTM states carried) as IQMs with their 95% CIs, its FPS (the median over
its seeds; each run on one core, one torch thread, two runs at once) and the probability that a
RecurrentTRPO run ends above one of it, with its CI and verdict (:mod:`sb3_pg.experiments.statistics`),
on the seeds both have. The second: issue 38's targets, task by task, from the same comparisons.
``--docs docs/recurrent.md`` writes them into the page between its two markers instead.
"""

import argparse
from pathlib import Path

import numpy as np

from sb3_pg.experiments.markdown import printed, replace_between_markers
from sb3_pg.experiments.statistics import comparison, format_interval, iqm_text
from sb3_pg.experiments.summaries import evaluation_return, final_return, runs_of

OUT = Path(__file__).resolve().parent.parent / "docs" / "benchmarks" / "recurrent"
TASKS = ["CartPoleNoVel-v1", "PendulumNoVel-v1", "MountainCarContinuousNoVel-v0", "LunarLanderContinuousNoVel-v3"]
SEEDS = [0, 1, 2, 3, 4]
#: The lines around the two tables in docs/recurrent.md
MARKERS = ("<!-- recurrent benchmark tables: python scripts/recurrent_tables.py -->",
           "<!-- end of the recurrent benchmark tables -->")
TRPO_LSTM = "sb3pg_trpo_lstm:{}"
PPO_LSTM = "ppo_lstm:{}"
#: Our feed-forward TRPO at the recurrent entry with the LSTM taken out (what memory adds)
FEED_FORWARD = "sb3pg_trpo:{}@zoo_hyperparams/benchmark/sb3pg_trpo_novel.yml"
CONFIGURATIONS = {TRPO_LSTM: "RecurrentTRPO", "sb3pg_npg_lstm:{}": "RecurrentNPG",
                  "sb3pg_vpg_lstm:{}": "RecurrentVanillaPG", PPO_LSTM: "RecurrentPPO (sb3-contrib, rl-zoo's entry)",
                  FEED_FORWARD: "TRPO, feed-forward (MlpPolicy)"}


#: RecurrentPPO's entries are rl_zoo3's ppo_lstm.yml's, but for a task it names under an older version
PPO_LSTM_CONFIGS = {"LunarLanderContinuousNoVel-v3": "zoo_hyperparams/benchmark/ppo_lstm.yml"}


def runs(out: Path, template: str, task: str) -> dict[int, dict]:
    """:return: the configuration's finished runs on ``task``, by seed"""
    spec = template.format(task)
    if template == PPO_LSTM and task in PPO_LSTM_CONFIGS:
        spec += f"@{PPO_LSTM_CONFIGS[task]}"
    return {run["seed"]: run for run in runs_of(out, spec, SEEDS)}


def versus(ours: dict[int, dict], theirs: dict[int, dict], measure) -> dict | None:
    """:return: P(ours > theirs) on ``measure`` over the seeds both have (each evaluated), or None"""
    seeds = sorted(set(ours) & set(theirs))
    if measure is evaluation_return:
        seeds = [s for s in seeds if ours[s].get("evaluation") and theirs[s].get("evaluation")]
    if not seeds:
        return None
    return comparison([measure(ours[s]) for s in seeds], [measure(theirs[s]) for s in seeds])


def cells_of(c: dict | None) -> list[str]:
    return ["-", "-"] if c is None else [format_interval(c["p"], c["low"], c["high"], 2), c["verdict"]]


def results(out: Path) -> None:
    print("| task | configuration | seeds | final AverageReturn: IQM [95% CI] | evaluation: IQM [95% CI] | FPS "
          "| P(RecurrentTRPO > it), final return [95% CI] | verdict | P(RecurrentTRPO > it), evaluation [95% CI] "
          "| verdict |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for task in TASKS:
        trpo = runs(out, TRPO_LSTM, task)
        for template, name in CONFIGURATIONS.items():
            found = runs(out, template, task)
            if not found:
                continue
            finals = [final_return(r) for r in found.values()]
            evaluations = [evaluation_return(r) for r in found.values() if r.get("evaluation")]
            fps = f"{np.median([r['fps'] for r in found.values()]):.0f}"
            against: list[str] = ["-"] * 4
            if template != TRPO_LSTM and trpo:
                against = cells_of(versus(trpo, found, final_return)) + cells_of(versus(trpo, found, evaluation_return))
            cells = [name, str(len(found)), iqm_text(finals, 1), iqm_text(evaluations, 1) if evaluations else "-", fps,
                     *against]
            print(f"| {task} | " + " | ".join(cells) + " |")


def targets(out: Path) -> None:
    print("| task | RecurrentTRPO against RecurrentPPO (target: level or ahead; ahead on one task) "
          "| feed-forward TRPO against RecurrentTRPO (target: behind) |")
    print("|---|---|---|")
    for task in TASKS:
        trpo, ppo, feed_forward = (runs(out, t, task) for t in (TRPO_LSTM, PPO_LSTM, FEED_FORWARD))
        row = []
        for theirs, flip in ((ppo, False), (feed_forward, True)):
            c = versus(trpo, theirs, final_return)
            seeds = len(set(trpo) & set(theirs))
            if c is None:  # one side has no runs yet: how far each is
                row.append(f"not run yet (seeds: RecurrentTRPO {len(trpo)}, the other {len(theirs)}, of {len(SEEDS)})")
            elif c["verdict"] == "too few runs":
                row.append(f"too few runs (seeds on both sides: {seeds} of {len(SEEDS)})")
            else:
                verdict = {"ahead": "behind", "behind": "ahead"}.get(c["verdict"], c["verdict"]) if flip else c["verdict"]
                row.append(f"{verdict} (P = {c['p']:.2f}, {seeds} seeds)")
        print(f"| {task} | " + " | ".join(row) + " |")


def tables(out: Path) -> str:
    """:return: both tables, as docs/recurrent.md holds them"""
    return printed(lambda: results(out), lambda: targets(out))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=OUT, help="the benchmark folder")
    parser.add_argument("--docs", type=Path, help="write the tables into this markdown file (docs/recurrent.md) "
                        "between its two markers instead of printing them")
    args = parser.parse_args()
    if args.docs is not None:
        try:
            replace_between_markers(args.docs, *MARKERS, tables(args.out))
        except ValueError as error:  # a marker missing in the page: say so, no traceback
            parser.error(str(error))
    else:
        print(tables(args.out), end="")


if __name__ == "__main__":
    main()
