"""
Summarise ``scripts/thesis_checks.py`` results: a markdown table and learning-curve PNGs in the
thesis's style (mean over seeds with a +-1 standard error band).

    python scripts/plot_checks.py --results docs/benchmarks/checks --out docs/benchmarks
"""

import argparse
import json
from collections import defaultdict
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

SOLVED = {"CartPole-v0": 195.0, "MountainCarContinuous-v0": 90.0}


def load(results: Path) -> dict[str, list[dict]]:
    runs = defaultdict(list)
    for path in sorted(results.glob("*_seed*.json")):
        run = json.loads(path.read_text())
        runs[run["config"]].append(run)
    return runs


def curves(runs: list[dict]) -> np.ndarray:
    n = min(len(r["average_return"]) for r in runs)
    return np.array([[np.nan if v is None else v for v in r["average_return"][:n]] for r in runs])


def table(runs_by_config: dict[str, list[dict]]) -> str:
    lines = [
        "| config | env | seeds | final AverageReturn (mean +- s.e.) | per seed | seeds solved | mean of all iterations | wall time per run (s) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name, runs in runs_by_config.items():
        c = curves(runs)
        final = c[:, -1]
        env = runs[0]["env"]
        solved = sum(bool(np.any(row > SOLVED[env])) for row in c) if env in SOLVED else "-"
        se = final.std(ddof=1) / np.sqrt(len(final)) if len(final) > 1 else float("nan")
        lines.append(
            f"| {name} | {env} | {len(runs)} | {final.mean():.1f} +- {se:.1f} | {', '.join(f'{v:.0f}' for v in final)} "
            f"| {solved}/{len(runs)} | {np.nanmean(c):.1f} | {np.mean([r['wall_time_s'] for r in runs]):.0f} |"
        )
    return "\n".join(lines)


def plot(runs_by_config: dict[str, list[dict]], names: list[str], title: str, path: Path) -> None:
    fig, ax = plt.subplots(figsize=(6, 4))
    for name in names:
        if name not in runs_by_config:
            continue
        c = curves(runs_by_config[name])
        mean = np.nanmean(c, axis=0)
        se = np.nanstd(c, axis=0, ddof=1) / np.sqrt(len(c)) if len(c) > 1 else np.zeros_like(mean)
        x = np.arange(1, len(mean) + 1)
        ax.plot(x, mean, label=f"{name} ({len(c)} seeds)")
        ax.fill_between(x, mean - se, mean + se, alpha=0.25)
    ax.set_xlabel("iteration")
    ax.set_ylabel("AverageReturn (last 100 episodes)")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    parser = argparse.ArgumentParser()
    parser.add_argument("--results", type=Path, default=Path("docs/benchmarks/checks"))
    parser.add_argument("--out", type=Path, default=Path("docs/benchmarks"))
    args = parser.parse_args()
    runs = load(args.results)
    args.out.mkdir(parents=True, exist_ok=True)
    plot(runs, ["vpg_sgd_32", "vpg_adam_64", "trpo_cartpole"], "CartPole-v0", args.out / "checks_cartpole.png")
    plot(runs, ["trpo_mountaincar", "npg_mountaincar"], "MountainCarContinuous-v0 (Linear policy)", args.out / "checks_mountaincar.png")
    text = table(runs)
    (args.out / "checks_table.md").write_text(text + "\n")
    print(text)
