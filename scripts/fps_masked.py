"""
Training FPS of our MaskableTRPO against sb3-contrib's MaskablePPO, each with its default entry
for the env (``zoo_hyperparams/sb3pg_trpo_mask.yml``, ``ppo_mask.yml``: one env, 2048 steps per
batch, MlpPolicy 64-64), the same budget and seed, one torch thread, run in turn (ours, theirs,
ours, ...) through ``sb3-pg train`` in one command, so that both see the same machine::

    python scripts/fps_masked.py TicTacToe-v0 --steps 40960 --rounds 3 --out docs/benchmarks/fps_masked

FPS is SB3's ``time/fps`` of each run's last ``progress.csv`` row (timesteps over the time inside
``learn()``). Writes ``<out>/<env>.json`` and prints a markdown row per round.
"""

import argparse
import json
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from fps_vs_tianshou import ours  # the same `sb3-pg train` run and FPS read-out

PAIR = ("sb3pg_trpo_mask", "ppo_mask")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("env")
    parser.add_argument("--steps", type=int, default=40_960)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()
    rounds = []
    print("| round | MaskableTRPO FPS | MaskablePPO FPS | ratio |\n|---|---|---|---|")
    for index in range(args.rounds):
        fps = {}
        for algo in PAIR:
            with tempfile.TemporaryDirectory() as folder:
                fps[algo] = ours(args.env, args.steps, args.seed, Path(folder), algo)
        rounds.append({algo: dict(fps=value, steps=steps) for algo, (value, steps) in fps.items()})
        ratio = fps[PAIR[0]][0] / fps[PAIR[1]][0]
        print(f"| {index + 1} | {fps[PAIR[0]][0]:.0f} | {fps[PAIR[1]][0]:.0f} | {ratio:.2f} |", flush=True)
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / f"{args.env}.json").write_text(json.dumps(dict(env=args.env, steps=args.steps, seed=args.seed,
                                                                   rounds=rounds), indent=1) + "\n")


if __name__ == "__main__":
    main()
