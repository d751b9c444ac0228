"""
The masking section's tables in docs/benchmarks.md, from the run records of
``docs/benchmarks/masking`` (read with ``sb3-pg benchmark``'s own helpers)::

    python scripts/masking_tables.py

Per task and algorithm, over the seeds recorded: the final AverageReturn (the last 100 training
episodes) as mean +- standard error and IQM [95% CI], the deterministic evaluation (50 episodes),
the timesteps until the AverageReturn first reached the task's threshold (median over the seeds
that reached it, and how many did), the FPS of the runs (two runs at once beside other work:
the speed comparison is ``scripts/fps_masked.py``'s) and the share of invalid actions sent to the
env over the whole run. Then the targets: MaskableTRPO against MaskablePPO (within one combined
standard error ``sqrt(se_a^2 + se_b^2)`` of its final return, or above) on each task, and against
our unmasked TRPO on TicTacToe (P(MaskableTRPO > TRPO) with its CI and the verdict rule of
:mod:`sb3_pg.experiments.statistics`).
"""

import math
from pathlib import Path

import numpy as np

from sb3_pg.envs.masked import register_masked_envs
from sb3_pg.experiments.progress import series
from sb3_pg.experiments.statistics import comparison, format_interval, iqm_text
from sb3_pg.experiments.summaries import final_return, reached_threshold, runs_of, solved_threshold

OUT = Path(__file__).resolve().parent.parent / "docs" / "benchmarks" / "masking"
SEEDS = [0, 1, 2, 3, 4]
#: The tasks, in table order (each one's threshold is its env spec's, set where sb3-pg registers it)
TASKS = ["TicTacToe-v0", "Knapsack-v0", "InvalidActionDiscrete-v0", "InvalidActionMultiDiscrete-v0"]
#: Spec (``{}``: the env) and name, in table order; the last two only where they ran
ALGOS = {"sb3pg_trpo_mask:{}": "MaskableTRPO", "sb3pg_npg_mask:{}": "MaskableNPG", "sb3pg_vpg_mask:{}": "MaskableVanillaPG",
         "ppo_mask:{}": "MaskablePPO (sb3-contrib)", "sb3pg_trpo:{}": "TRPO, unmasked",
         "sb3pg_trpo_mask:{}+n_steps=512": "MaskableTRPO, n_steps 512",
         "sb3pg_trpo_mask:{}+target_kl=0.05": "MaskableTRPO, target_kl 0.05"}
HARDER = ("TicTacToe-v0", "Knapsack-v0")


def runs(template: str, env: str) -> list[dict]:
    return runs_of(OUT, template.format(env), SEEDS)


def steps_to_threshold(run: dict, threshold: float) -> float:
    """:return: the timesteps at the first iteration whose AverageReturn passed ``threshold`` (``nan``: never)"""
    reached = np.flatnonzero(reached_threshold(series(run["progress"], "rollout/ep_rew_mean"), threshold))
    return float(series(run["progress"], "time/total_timesteps")[reached[0]]) if len(reached) else math.nan


def invalid_share(run: dict) -> float:
    shares = series(run["progress"], "rollout/invalid_action_share")
    return float(shares[-1]) if len(shares) else math.nan


def mean_se(values: list[float]) -> tuple[float, float]:
    array = np.asarray(values, dtype=float)
    se = float(array.std(ddof=1) / math.sqrt(len(array))) if len(array) > 1 else math.nan
    return float(array.mean()), se


def table(env: str) -> None:
    threshold = solved_threshold(env)
    assert threshold is not None, env
    print(f"\n**{env}** (threshold {threshold:g})\n")
    print("| algorithm | seeds | final AverageReturn: mean +- SE | IQM [95% CI] | deterministic evaluation: mean "
          f"| timesteps to {threshold:g}: median (seeds) | FPS | invalid actions sent |")
    print("|---|---|---|---|---|---|---|---|")
    for template, name in ALGOS.items():
        found = runs(template, env)
        if not found:
            continue
        finals = [final_return(r) for r in found]
        mean, se = mean_se(finals)
        evaluations = [r["evaluation"]["mean_return"] for r in found if r.get("evaluation")]
        steps = [steps_to_threshold(r, threshold) for r in found]
        reached = [s for s in steps if not math.isnan(s)]
        to_threshold = f"{np.median(reached):,.0f} ({len(reached)}/{len(found)})" if reached else f"- (0/{len(found)})"
        fps = np.mean([r["fps"] for r in found])
        share = np.mean([invalid_share(r) for r in found])
        evaluation = f"{np.mean(evaluations):.2f}" if evaluations else "-"
        print(f"| {name} | {len(found)} | {mean:.2f} +- {se:.2f} | {iqm_text(finals, 2)} | {evaluation} | {to_threshold} "
              f"| {fps:.0f} | {100 * share:.2f}% |")


def targets() -> None:
    print("\n| task, configuration | MaskableTRPO - MaskablePPO, final return | combined SE | within one SE or above |")
    print("|---|---|---|---|")
    for env in TASKS:
        theirs = [final_return(r) for r in runs("ppo_mask:{}", env)]
        for template in ("sb3pg_trpo_mask:{}", "sb3pg_trpo_mask:{}+n_steps=512", "sb3pg_trpo_mask:{}+target_kl=0.05"):
            ours = [final_return(r) for r in runs(template, env)]
            if len(ours) < 2 or len(theirs) < 2:
                continue
            (a, se_a), (b, se_b) = mean_se(ours), mean_se(theirs)
            combined = math.sqrt(se_a**2 + se_b**2)
            print(f"| {env}, {ALGOS[template]} | {a - b:+.2f} | {combined:.2f} | {'yes' if a - b >= -combined else 'no'} |")
    for env in HARDER:
        masked, unmasked = runs("sb3pg_trpo_mask:{}", env), runs("sb3pg_trpo:{}", env)
        if masked and unmasked:
            c = comparison([final_return(r) for r in masked], [final_return(r) for r in unmasked])
            print(f"\n{env}, P(MaskableTRPO > TRPO unmasked), final return: "
                  f"{format_interval(c['p'], c['low'], c['high'], 2)}, {c['verdict']}")


def main() -> None:
    register_masked_envs()  # their specs hold the thresholds
    print("# Invalid-action masking: the tables of docs/benchmarks.md")
    for env in TASKS:
        table(env)
    targets()


if __name__ == "__main__":
    main()
