"""
Training FPS of our TRPO (its default MuJoCo entry, through ``sb3-pg train``) against Tianshou's
TRPO (its example's settings, through ``sb3_pg.zoo.tianshou_peer``): the same env, budget and
seed, one process each, one torch thread, run in turn (ours, Tianshou, ours, ...) in one
command, so that both see the same machine::

    python scripts/fps_vs_tianshou.py Hopper-v5 --steps 102400 --rounds 3 --out docs/benchmarks/fps_vs_tianshou

FPS is each run's own: SB3's ``time/fps`` (timesteps over the time inside ``learn()``) and the
peer's (timesteps over the time inside Tianshou's trainer), both from the last row of their
``progress.csv``: start-up and env creation are out of both. Writes ``<out>/<env>.json`` and
prints a markdown row per round.
"""

import argparse
import csv
import json
import subprocess
import sys
import tempfile
from pathlib import Path


def _last_fps(progress: Path) -> tuple[float, int]:
    with open(progress, newline="") as f:
        rows = [row for row in csv.DictReader(f) if row.get("time/fps")]
    return float(rows[-1]["time/fps"]), int(float(rows[-1]["time/total_timesteps"]))


def ours(env_id: str, steps: int, seed: int, folder: Path, algo: str = "sb3pg_trpo") -> tuple[float, int]:
    """:return: the FPS and timesteps of ``sb3-pg train --algo algo`` (its default entry for ``env_id``)"""
    subprocess.run([sys.executable, "-m", "sb3_pg", "train", "--algo", algo, "--env", env_id, "-n", str(steps),
                    "--seed", str(seed), "-f", str(folder), "--eval-freq", "-1", "--num-threads", "1", "--progress-csv",
                    "--verbose", "0"], check=True, capture_output=True)
    (progress,) = folder.glob(f"{algo}/*/progress.csv")
    return _last_fps(progress)


def tianshou(env_id: str, steps: int, seed: int, folder: Path) -> tuple[float, int]:
    subprocess.run([sys.executable, "-m", "sb3_pg.zoo.tianshou_peer", "--algo", "tianshou_trpo", "--env", env_id,
                    "-n", str(steps), "--seed", str(seed), "-f", str(folder)], check=True, capture_output=True)
    (progress,) = folder.glob("tianshou_trpo/*/progress.csv")
    return _last_fps(progress)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("env")
    parser.add_argument("--steps", type=int, default=102_400)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()
    rounds = []
    print("| round | ours TRPO FPS | Tianshou TRPO FPS | ratio |\n|---|---|---|---|")
    for index in range(args.rounds):
        with tempfile.TemporaryDirectory() as a, tempfile.TemporaryDirectory() as b:
            (our_fps, our_steps), (their_fps, their_steps) = (ours(args.env, args.steps, args.seed, Path(a)),
                                                              tianshou(args.env, args.steps, args.seed, Path(b)))
        rounds.append(dict(ours_fps=our_fps, ours_steps=our_steps, tianshou_fps=their_fps, tianshou_steps=their_steps))
        print(f"| {index + 1} | {our_fps:.0f} | {their_fps:.0f} | {our_fps / their_fps:.2f} |", flush=True)
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / f"{args.env}.json").write_text(json.dumps(dict(env=args.env, steps=args.steps, seed=args.seed,
                                                                   rounds=rounds), indent=1) + "\n")


if __name__ == "__main__":
    main()
