"""
Training FPS of our TRPO (its default MuJoCo entry, through ``sb3-pg train``) against Tianshou's
TRPO (its example's settings, through ``sb3_pg.experiments.peers.tianshou_peer``): the same env, budget and
seed, one process each, one torch thread, run in turn (ours, Tianshou, ours, ...) in one
command, so that both see the same machine::

    python scripts/fps_vs_tianshou.py Hopper-v5 --steps 102400 --rounds 3 --out docs/benchmarks/fps_vs_tianshou

FPS is each run's own: SB3's ``time/fps`` (timesteps over the time inside ``learn()``) and the
peer's (timesteps over the time inside Tianshou's trainer), both from the last row of their
``progress.csv``: start-up and env creation are out of both. Writes ``<out>/<env>.json`` and
prints a markdown row per round.

Each round also steps each library's own env stack alone (``--env-only-steps``, in turn, in this
process: ours as rl-zoo builds it from our entry, 16 Monitor-wrapped envs in SB3's ``DummyVecEnv``
under ``VecNormalize``; Tianshou's as its runner builds it, ``VectorEnvNormObs`` over its
``DummyVectorEnv``), with actions drawn beforehand: no library trains faster than its env steps,
so ``ours env-only / Tianshou`` bounds the ratio any learner of ours could reach in one process.
"""

import argparse
import csv
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

#: Envs of both libraries' entries (our MuJoCo TRPO entries' n_envs, Tianshou's training_num)
N_ENVS = 16


def _last_fps(progress: Path) -> tuple[float, int]:
    with open(progress, newline="") as f:
        rows = [row for row in csv.DictReader(f) if row.get("time/fps")]
    return float(rows[-1]["time/fps"]), int(float(rows[-1]["time/total_timesteps"]))


def ours(env_id: str, steps: int, seed: int, folder: Path, algo: str = "sb3pg_trpo", env_processes: int = 1
         ) -> tuple[float, int]:
    """:return: the FPS and timesteps of ``sb3-pg train --algo algo`` (its default entry for ``env_id``)"""
    subprocess.run([sys.executable, "-m", "sb3_pg", "train", "--algo", algo, "--env", env_id, "-n", str(steps),
                    "--seed", str(seed), "-f", str(folder), "--eval-freq", "-1", "--num-threads", "1", "--progress-csv",
                    "--verbose", "0", "--env-processes", str(env_processes)], check=True, capture_output=True)
    (progress,) = folder.glob(f"{algo}/*/progress.csv")
    return _last_fps(progress)


def tianshou(env_id: str, steps: int, seed: int, folder: Path) -> tuple[float, int]:
    subprocess.run([sys.executable, "-m", "sb3_pg.experiments.peers.tianshou_peer", "--algo", "tianshou_trpo", "--env", env_id,
                    "-n", str(steps), "--seed", str(seed), "-f", str(folder)], check=True, capture_output=True)
    (progress,) = folder.glob("tianshou_trpo/*/progress.csv")
    return _last_fps(progress)


def _time_steps(step: object, actions: list[np.ndarray]) -> float:
    start = time.perf_counter()
    for action in actions:
        step(action)  # type: ignore[operator]
    return time.perf_counter() - start


def env_only(env_id: str, steps: int, seed: int) -> dict[str, float]:
    """:return: the FPS of each library's env stack stepped alone ``steps`` times in all, with random actions"""

    import gymnasium as gym
    from tianshou.env import DummyVectorEnv, VectorEnvNormObs

    from sb3_pg.zoo import register
    from sb3_pg.zoo.experiment_manager import SB3PGExperimentManager

    register()
    with tempfile.TemporaryDirectory() as folder:
        manager = SB3PGExperimentManager(argparse.Namespace(), "sb3pg_trpo", env_id, folder, seed=seed, verbose=0,
                                         eval_freq=-1)
        model, _ = manager.setup_experiment()  # reads the entry: its n_envs, wrappers and VecNormalize
        ours = manager.create_envs(model.n_envs, no_log=True)
    if ours.num_envs != N_ENVS:
        raise ValueError(f"our {env_id} entry has {ours.num_envs} envs, Tianshou's runner {N_ENVS}")
    ours.seed(seed)
    ours.reset()
    theirs = VectorEnvNormObs(DummyVectorEnv([lambda: gym.make(env_id) for _ in range(N_ENVS)]))
    theirs.seed(seed)
    theirs.reset()

    def tianshou_step(action: np.ndarray) -> None:
        # as Tianshou's collector does: reset the envs whose episode ended
        _, _, terminated, truncated, _ = theirs.step(action)
        done = np.flatnonzero(np.logical_or(terminated, truncated))
        if done.size:
            theirs.reset(env_id=done)

    rng = np.random.default_rng(seed)
    low, high = ours.action_space.low, ours.action_space.high  # type: ignore[attr-defined]
    actions = [rng.uniform(low, high, (N_ENVS, *low.shape)).astype(np.float32) for _ in range(steps // N_ENVS)]
    _time_steps(ours.step, actions[:8])  # warm up both
    _time_steps(tianshou_step, actions[:8])
    fps = dict(ours_env_only_fps=steps / _time_steps(ours.step, actions),
               tianshou_env_only_fps=steps / _time_steps(tianshou_step, actions))
    ours.close()
    theirs.close()
    return fps


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("env")
    parser.add_argument("--steps", type=int, default=102_400)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=None)
    parser.add_argument("--env-only-steps", type=int, default=32_768, help="steps of each env stack alone, per round")
    parser.add_argument("--env-processes", type=int, default=1,
                        help="also run ours with its envs stepped in this many processes (sb3-pg train --env-processes)")
    args = parser.parse_args()
    rounds = []
    split = args.env_processes > 1
    print("| round | ours TRPO FPS | Tianshou TRPO FPS | ratio |"
          + (f" ours, {args.env_processes} env processes, FPS | ratio |" if split else "")
          + " ours env-only FPS | Tianshou env-only FPS | ours env-only / Tianshou |\n|---|---|---|---|"
          + ("---|---|" if split else "") + "---|---|---|")
    for index in range(args.rounds):
        with tempfile.TemporaryDirectory() as a, tempfile.TemporaryDirectory() as b, tempfile.TemporaryDirectory() as c:
            (our_fps, our_steps), (their_fps, their_steps) = (ours(args.env, args.steps, args.seed, Path(a)),
                                                              tianshou(args.env, args.steps, args.seed, Path(b)))
            row = dict(ours_fps=our_fps, ours_steps=our_steps, tianshou_fps=their_fps, tianshou_steps=their_steps)
            if split:
                row["ours_split_fps"], row["ours_split_steps"] = ours(args.env, args.steps, args.seed, Path(c),
                                                                      env_processes=args.env_processes)
        alone = env_only(args.env, args.env_only_steps, args.seed)
        rounds.append({**row, **{key: round(value) for key, value in alone.items()}})
        print(f"| {index + 1} | {our_fps:.0f} | {their_fps:.0f} | {our_fps / their_fps:.2f} |"
              + (f" {row['ours_split_fps']:.0f} | {row['ours_split_fps'] / their_fps:.2f} |" if split else "")
              + f" {alone['ours_env_only_fps']:.0f} | {alone['tianshou_env_only_fps']:.0f} | "
              f"{alone['ours_env_only_fps'] / their_fps:.2f} |", flush=True)
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / f"{args.env}.json").write_text(json.dumps(dict(env=args.env, steps=args.steps, seed=args.seed,
                                                                   env_processes=args.env_processes, rounds=rounds),
                                                              indent=1) + "\n")


if __name__ == "__main__":
    main()
