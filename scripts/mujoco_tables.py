"""
The MuJoCo section's comparison tables in docs/benchmarks.md, from the finished runs of
``docs/benchmarks/mujoco`` (read with ``sb3-pg benchmark``'s own helpers)::

    python scripts/mujoco_tables.py

Prints four markdown tables: ours against sb3-contrib and the wider start against our default
entry, on the seeds both have (final AverageReturn and evaluation, differences in combined
standard errors), the mean AverageReturn along the way, and the update diagnostics over two
stretches of training.
"""

import math
from pathlib import Path

import numpy as np

from sb3_pg.zoo.benchmark import collect, parse_spec, series

OUT = Path(__file__).resolve().parent.parent / "docs" / "benchmarks" / "mujoco"
ENVS = ["HalfCheetah-v5", "Hopper-v5", "Walker2d-v5", "Ant-v5"]
OURS = "sb3pg_trpo:{}"
CONTRIB = "trpo:{}@zoo_hyperparams/benchmark/trpo.yml"
WIDER = "sb3pg_trpo:{}+policy_kwargs=dict(log_std_init=0.0)"
NAMES = {OURS: "ours TRPO", CONTRIB: "sb3-contrib TRPO", WIDER: "ours TRPO, log_std_init 0"}
STEPS = range(100_000, 1_000_001, 100_000)
STRETCHES = [(100_000, 300_000), (600_000, 1_010_000)]
SEEDS = [0, 1, 2, 3, 4]


def runs(template: str, env: str) -> dict[int, dict]:
    found = collect(OUT, [parse_spec(template.format(env))], SEEDS)
    return {r["seed"]: r for r in found.get((template.format(env), env), [])}


def mean_se(values: list[float]) -> tuple[float, float]:
    return float(np.mean(values)), float(np.std(values, ddof=1) / math.sqrt(len(values)))


def final_return(run: dict) -> float:
    return float(series(run["progress"], "rollout/ep_rew_mean")[-1])


def evaluation(run: dict) -> float:
    return float(run["evaluation"]["mean_return"])


def comparison(first: str, second: str, envs: list[str]) -> None:
    """``first`` against ``second`` on the seeds both have"""
    a_name, b_name = NAMES[first], NAMES[second]
    print(f"| env | {a_name} | {b_name} | difference (combined s.e.) | seeds {a_name} ahead"
          f" | {a_name}, evaluation | {b_name}, evaluation | difference (combined s.e.) |")
    print("|---|---|---|---|---|---|---|---|")
    for env in envs:
        ours, theirs = runs(first, env), runs(second, env)
        seeds = sorted(set(ours) & set(theirs))
        cells = []
        for measure in (final_return, evaluation):
            a, b = [measure(ours[s]) for s in seeds], [measure(theirs[s]) for s in seeds]
            (ma, sa), (mb, sb) = mean_se(a), mean_se(b)
            combined = abs(ma - mb) / math.hypot(sa, sb)
            cells += [f"{ma:.0f} +- {sa:.0f}", f"{mb:.0f} +- {sb:.0f}", f"{ma - mb:+.0f} ({combined:.2f})"]
            if measure is final_return:
                cells.append(f"{sum(x > y for x, y in zip(a, b, strict=True))}/{len(seeds)}")
        print(f"| {env} | " + " | ".join(cells) + " |")


def value_at(run: dict, key: str, step: int) -> float:
    # The last iteration at or before the step count
    timesteps, values = series(run["progress"], "time/total_timesteps"), series(run["progress"], key)
    return float(values[max(0, np.searchsorted(timesteps, step, side="right") - 1)])


def along_the_way() -> None:
    print("| steps | " + " | ".join(f"{s // 1000}k" if s < 1_000_000 else "1M" for s in STEPS) + " |")
    print("|---" * (len(STEPS) + 1) + "|")
    for env in ["Hopper-v5", "Walker2d-v5"]:
        for template in (OURS, CONTRIB, WIDER):
            found = runs(template, env).values()
            means = [np.mean([value_at(r, "rollout/ep_rew_mean", s) for r in found]) for s in STEPS]
            print(f"| {env}, {NAMES[template]} | " + " | ".join(f"{m:.0f}" for m in means) + " |")


def stretch_mean(found, keys: tuple[str, ...], low: int, high: int) -> float:
    values = []
    for run in found:
        timesteps = series(run["progress"], "time/total_timesteps")
        inside = (timesteps >= low) & (timesteps < high)
        for key in keys:  # sb3-contrib logs its KL as train/kl_divergence_loss
            column = series(run["progress"], key)[inside]
            values += list(column[~np.isnan(column)])
    return float(np.mean(values))


def diagnostics() -> None:
    print("| env, configuration | mean KL per update, 100k-300k / 600k-1M steps | policy std, the same"
          " | explained variance, the same | failed line searches |")
    print("|---|---|---|---|---|")
    for env in ["Hopper-v5", "Walker2d-v5"]:
        for template in (OURS, CONTRIB, WIDER):
            found = list(runs(template, env).values())
            cells = []
            for keys in [("train/kl_divergence", "train/kl_divergence_loss"), ("train/std",), ("train/explained_variance",)]:
                cells.append(" / ".join(f"{stretch_mean(found, keys, lo, hi):.2g}" for lo, hi in STRETCHES))
            success = np.concatenate([series(r["progress"], k) for r in found
                                      for k in ("train/line_search_success", "train/is_line_search_success")])
            success = success[~np.isnan(success)]
            cells.append(f"{int(np.sum(success < 1))} of {len(success)}")
            print(f"| {env}, {NAMES[template]} ({len(found)} seeds) | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    comparison(OURS, CONTRIB, ENVS)
    print()
    comparison(WIDER, OURS, ["Hopper-v5", "Walker2d-v5"])
    print()
    along_the_way()
    print()
    diagnostics()
