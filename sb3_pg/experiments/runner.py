"""
One benchmark run from start to record: train it (``sb3-pg train`` in a subprocess, resumed from its
checkpoint where it has one), evaluate its final policy, write its compact record
(:mod:`sb3_pg.experiments.records`) and remove its working folder.
"""

import contextlib
import json
import shutil
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from sb3_pg.experiments import records as run_records
from sb3_pg.experiments.peers.tianshou_peer import PEER_ALGOS
from sb3_pg.experiments.progress import _only, finished_run, progress_path, read_progress, series
from sb3_pg.experiments.specs import Spec, run_folder
from sb3_pg.zoo import MASKABLE_ALGOS
from sb3_pg.zoo.checkpoints import FINISHED
from sb3_pg.zoo.checkpoints import POINTER as CHECKPOINT_POINTER
from sb3_pg.zoo.config import UsageError

#: Seed offset of the evaluation env, so that it never replays a training env's episodes
EVALUATION_SEED_OFFSET = 10_000


def run_one(out: Path, spec: Spec, seed: int, n_timesteps: int | None, checkpoint_freq: int = 0) -> dict:
    """
    Train one (spec, seed) unless it is recorded or its result.json exists; :return: the result

    An unfinished run starts again, or, with ``checkpoint_freq``, resumes from its checkpoint
    (``sb3-pg train --checkpoint-freq``); its wall time is that of all its attempts.
    """
    record = run_records.find_record(out, spec.folder, spec.env, seed)
    if record is not None:
        return record["result"]
    folder = run_folder(out, spec, seed)
    result_path = folder / "result.json"
    if result_path.exists():
        return json.loads(result_path.read_text())
    resumable = checkpoint_freq > 0 and any(folder.glob(f"zoo/*/*/{CHECKPOINT_POINTER}"))
    if folder.exists() and not resumable:  # unfinished, nothing to resume: start again
        shutil.rmtree(folder)
    folder.mkdir(parents=True, exist_ok=True)
    if spec.algo in PEER_ALGOS:  # Tianshou's, with its example's settings; no checkpoints
        command = [sys.executable, "-m", "sb3_pg.experiments.peers.tianshou_peer", *spec.train_args, "--seed", str(seed),
                   "-f", str(folder / "zoo")]
    else:
        command = [sys.executable, "-m", "sb3_pg", "train", *spec.train_args, "--seed", str(seed), "-f", str(folder / "zoo"),
                   "--eval-freq", "-1", "--num-threads", "1", "--progress-csv", "--verbose", "0"]
        if checkpoint_freq > 0:
            command += ["--checkpoint-freq", str(checkpoint_freq)]
    if n_timesteps is not None:
        command += ["-n", str(n_timesteps)]
    # Each attempt's start and wall time; one that was killed ran until the last file it wrote
    attempts_path = folder / "attempts.json"
    attempts = json.loads(attempts_path.read_text()) if attempts_path.exists() else []
    if attempts and attempts[-1]["seconds"] is None:
        # Until its last checkpoint (the work after it is done again), else its last write
        pointers = [json.loads(p.read_text()) for p in folder.glob(f"zoo/*/*/{CHECKPOINT_POINTER}")]
        saved = [p["saved_at"] for p in pointers if "saved_at" in p]
        last = saved[0] if saved else max(path.stat().st_mtime for path in folder.rglob("*") if path.is_file())
        attempts[-1]["seconds"] = max(0.0, last - attempts[-1]["started"])
    attempts.append({"started": time.time(), "seconds": None})
    attempts_path.write_text(json.dumps(attempts))
    with open(folder / "stdout.txt", "a") as log:
        finished = subprocess.run(command, stdout=log, stderr=subprocess.STDOUT)
    attempts[-1]["seconds"] = time.time() - attempts[-1]["started"]
    attempts_path.write_text(json.dumps(attempts))
    wall_time = sum(attempt["seconds"] for attempt in attempts)
    if finished.returncode != 0:
        how = "interrupted" if finished.returncode in (130, 143, -2, -15) else f"exit {finished.returncode}"
        print(f"FAILED {spec.label} seed {seed} ({how}): {failure_report(folder / 'stdout.txt')}", flush=True)
        return {}
    if spec.algo not in PEER_ALGOS and finished_run(folder) is None:
        # Trained to its budget and saved: finished.json says so (an interrupted run exits non-zero, and has none)
        print(f"FAILED {spec.label} seed {seed}: it ended without finishing its budget (no {FINISHED}): "
              f"{failure_report(folder / 'stdout.txt')}", flush=True)
        return {}
    rows = read_progress(progress_path(folder))
    timesteps = int(series(rows, "time/total_timesteps")[-1])
    # FPS as SB3 logs it: timesteps over the time inside learn() (no start-up, no env creation;
    # of the last attempt, for a resumed run)
    iterations = len(series(rows, "time/iterations"))
    result = dict(label=spec.label, algo=spec.algo, env=spec.env, seed=seed, timesteps=timesteps,
                  iterations=iterations, wall_time_s=wall_time,
                  fps=float(series(rows, "time/fps")[-1]), resumes=len(attempts) - 1,
                  command=" ".join(command[1:]), average_return=float(series(rows, "rollout/ep_rew_mean")[-1]))
    result_path.write_text(json.dumps(result, indent=1))
    print(f"done {done_line(result, n_timesteps)}", flush=True)
    return result


def done_line(result: dict[str, Any], n_timesteps: int | None) -> str:
    """:return: what a finished run reports: its steps (and a budget rounded up to whole batches), time and AverageReturn"""
    rounded = ""
    if n_timesteps is not None and result["timesteps"] > n_timesteps and result["iterations"]:
        batch = result["timesteps"] // result["iterations"]
        rounded = f" (-n {n_timesteps} rounded up to whole batches of {batch} steps)"
    return (f"{result['label']} seed {result['seed']}: {result['timesteps']} steps{rounded} in {result['wall_time_s']:.0f} s, "
            f"AverageReturn {result['average_return']:.1f}")


def failure_report(stdout: Path, n_lines: int = 12) -> str:
    """:return: why a run failed, from its output: the command's one-line error where it printed one, then its last lines"""
    lines = stdout.read_text(errors="replace").splitlines() if stdout.exists() else []
    errors = [line for line in lines if line.startswith("sb3-pg: error:")]
    tail = "\n".join(f"    {line}" for line in lines[-n_lines:])
    cause = f"{errors[-1]}\n" if errors else ""
    return f"{cause}  the last lines of {stdout}:\n{tail}"


def evaluate_run(out: Path, spec: Spec, seed: int, n_episodes: int) -> dict:
    """
    Evaluate a finished run's final model with deterministic actions, unless it is recorded or
    its ``evaluation.json`` exists; :return: the evaluation (``{}`` for an unfinished run, or a
    run recorded without one: its model is gone)
    """
    record = run_records.find_record(out, spec.folder, spec.env, seed)
    if record is not None and record["evaluation"] is not None:
        return record["evaluation"]
    folder = run_folder(out, spec, seed)
    path = folder / "evaluation.json"
    if path.exists():
        return json.loads(path.read_text())
    if not (folder / "result.json").exists():
        return {}
    if spec.algo in PEER_ALGOS:
        from sb3_pg.experiments.peers.tianshou_peer import evaluate
        from sb3_pg.experiments.peers.tianshou_peer import run_folder as peer_folder

        peer_returns, peer_lengths = evaluate(peer_folder(folder / "zoo", spec.algo, spec.env), n_episodes,
                                              EVALUATION_SEED_OFFSET + seed)
        return _write_evaluation(path, n_episodes, peer_returns, peer_lengths)
    import yaml
    from rl_zoo3.utils import ALGOS, get_wrapper_class
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import VecNormalize

    from sb3_pg.zoo import register

    register()  # the run registered rl-zoo's own envs (CartPoleNoVel-v1 ...) and ours in its process: so does this one
    run = finished_run(folder)
    model_path = run / f"{spec.env}.zip" if run is not None else _only(folder.glob(f"zoo/*/*/{spec.env}.zip"))
    config = yaml.load((model_path.parent / spec.env / "config.yml").read_text(), Loader=yaml.UnsafeLoader)
    hyperparams = dict(config)
    if any(hyperparams.get(key) for key in ("frame_stack", "vec_env_wrapper")):
        raise UsageError(f"{spec.label}: --eval-episodes does not rebuild vec-env wrappers (frame_stack, vec_env_wrapper)")
    # The run's own env wrappers (rl-zoo's env_wrapper, e.g. RescaleAction), as it trained
    env = make_vec_env(spec.env, n_envs=1, seed=EVALUATION_SEED_OFFSET + seed, env_kwargs=hyperparams.get("env_kwargs"),
                       wrapper_class=get_wrapper_class(hyperparams))
    stats = model_path.parent / spec.env / "vecnormalize.pkl"
    if stats.exists():
        env = VecNormalize.load(str(stats), env)
        env.training, env.norm_reward = False, False
    model = ALGOS[spec.algo].load(model_path, device="cpu")
    if spec.algo in MASKABLE_ALGOS:  # among the valid actions, as it trained
        from sb3_contrib.common.maskable.evaluation import evaluate_policy as evaluate_masked

        evaluated = evaluate_masked(model, env, n_eval_episodes=n_episodes, deterministic=True,  # type: ignore[arg-type]
                                    return_episode_rewards=True)
    else:
        from stable_baselines3.common.evaluation import evaluate_policy

        evaluated = evaluate_policy(model, env, n_eval_episodes=n_episodes, deterministic=True, return_episode_rewards=True)
    episode_returns, episode_lengths = evaluated
    env.close()
    return _write_evaluation(path, n_episodes, episode_returns, episode_lengths)


def _write_evaluation(path: Path, n_episodes: int, episode_returns: Any, episode_lengths: Any) -> dict:
    returns, lengths = np.asarray(episode_returns, dtype=float), np.asarray(episode_lengths, dtype=int)
    evaluation = dict(episodes=n_episodes, deterministic=True, mean_return=float(np.mean(returns)),
                      std_return=float(np.std(returns)), returns=returns.tolist(), lengths=lengths.tolist())
    path.write_text(json.dumps(evaluation, indent=1))
    return evaluation


def record_run(out: Path, spec: Spec, seed: int, keep_runs: bool = False) -> bool:
    """
    Write a finished run's compact record (:mod:`sb3_pg.experiments.records`) and, unless
    ``keep_runs``, remove its working folder; :return: whether the run is recorded (now or before)
    """
    folder = run_folder(out, spec, seed)
    result_path = folder / "result.json"
    record = run_records.find_record(out, spec.folder, spec.env, seed)
    if not result_path.exists():
        return record is not None
    evaluation_path = folder / "evaluation.json"
    evaluation = json.loads(evaluation_path.read_text()) if evaluation_path.exists() else None
    # A kept folder is recorded once (again only to add an evaluation made since)
    if record is None or (record["evaluation"] is None and evaluation is not None):
        run_records.add_record(out, spec.folder, spec.label, spec.algo, spec.env, seed, json.loads(result_path.read_text()),
                               evaluation, read_progress(progress_path(folder)))
    if not keep_runs:
        shutil.rmtree(folder)
        for parent in (folder.parent, folder.parent.parent):  # <env>/, <label>/ once empty
            with contextlib.suppress(OSError):  # another run's folder made there meanwhile: kept
                if not any(parent.iterdir()):
                    parent.rmdir()
    return True


def record_working_folders(out: Path, keep_runs: bool = False) -> None:
    """:func:`record_run` for every finished working folder under ``out/runs`` (a spec rebuilt from its result)"""
    for result_path in sorted(out.glob("runs/*/*/seed*/result.json")):
        result = json.loads(result_path.read_text())
        spec = Spec(result["label"], result["algo"], result["env"], ())
        if run_folder(out, spec, result["seed"]) == result_path.parent:
            record_run(out, spec, result["seed"], keep_runs)


def complete_run(out: Path, spec: Spec, seed: int, eval_episodes: int, keep_runs: bool) -> None:
    """A finished run's evaluation (if asked), then its record: what follows training, as each run ends."""
    if eval_episodes:
        evaluate_run(out, spec, seed, eval_episodes)
    record_run(out, spec, seed, keep_runs)
