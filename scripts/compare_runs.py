"""
Two configurations from (possibly) different benchmark folders, compared as ``--compare`` does
within one: each one's IQM with its 95% CI, P(first > second) with its CI and the verdict
(:mod:`sb3_pg.experiments.statistics`), on the final AverageReturn (and the evaluation, where both have
one)::

    python scripts/compare_runs.py docs/benchmarks/fig3.2_cartpole fig3.2-npg-cartpole+gae_lambda=0.96 \\
        docs/benchmarks/fig2.4_cartpole alg2-cartpole+gamma=0.99+gae_lambda=0.96

Prints one markdown row per measure.
"""

import argparse
import math
from pathlib import Path

from sb3_pg.experiments.statistics import comparison, format_interval, iqm_text
from sb3_pg.experiments.summaries import evaluation_return, final_return, runs_of


def recorded_runs(out: Path, label: str) -> list[dict]:
    found = runs_of(out, label)
    if not found:
        raise SystemExit(f"no records of {label!r} under {out}")
    return found


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("first_folder", type=Path)
    parser.add_argument("first")
    parser.add_argument("second_folder", type=Path)
    parser.add_argument("second")
    args = parser.parse_args()
    first, second = recorded_runs(args.first_folder, args.first), recorded_runs(args.second_folder, args.second)
    measures = {"final AverageReturn": final_return, "evaluation": evaluation_return}
    for name, measure in measures.items():
        a, b = [measure(r) for r in first], [measure(r) for r in second]
        if all(math.isnan(v) for v in a + b):
            continue
        c = comparison(a, b)
        print(f"| {args.first} | {args.second} | {name} | {len(a)} / {len(b)} | {iqm_text(a)} | {iqm_text(b)}"
              + f" | {format_interval(c['p'], c['low'], c['high'], 2)} | {c['verdict'] or 'too few runs'} |")


if __name__ == "__main__":
    main()
