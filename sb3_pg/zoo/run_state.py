"""
What a checkpoint holds beside the model and the logs, so that a resumed run goes on as the run
it continues: what defines the run (refused if the command changed), the random states a
process can hand over (torch, numpy, Python's, the action and observation spaces'), and the
evaluation callback's state (its best mean reward, its evaluations so far, its step count).

What cannot be handed over, and so is not reproduced by a resume, is said in docs/cluster.md:
the envs' own states (a resumed run's envs start new episodes, seeded from the run's seed and the
checkpoint's step) and the episodes in flight at the checkpoint.
"""

import pickle
import random
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import EvalCallback

#: The random states of a checkpoint, in its folder
RANDOM_STATE = "random_state.pkl"


def run_identity(algo: str, env_id: str, seed: int | None, n_timesteps: int, hyperparams: dict[str, Any],
                 env_kwargs: dict[str, Any] | None) -> dict[str, str]:
    """
    :return: what defines a run, as text (what a resume must find unchanged): the algorithm, the env,
        the seed, the budget, every hyperparameter (the YAML's with ``-params`` on top) and the
        env's keyword arguments
    """
    identity = {"--algo": algo, "--env": env_id, "--seed": repr(seed), "-n": repr(int(n_timesteps)),
                "--env-kwargs": repr(sorted((env_kwargs or {}).items()))}
    identity.update({f"-params {key}": repr(value) for key, value in sorted(hyperparams.items()) if key != "n_timesteps"})
    return identity


def identity_differences(saved: dict[str, str], now: dict[str, str]) -> list[str]:
    """:return: one line per difference between a checkpoint's run identity and this command's"""
    return [f"{key}: the run has {saved.get(key, '(not set)')}, this command {now.get(key, '(not set)')}"
            for key in sorted(set(saved) | set(now)) if saved.get(key) != now.get(key)]


def save_random_state(model: BaseAlgorithm, folder: Path) -> None:
    """Write the random states of this process and of ``model``'s spaces into ``folder``."""
    state = {"torch": th.get_rng_state(), "numpy": np.random.get_state(), "python": random.getstate(),
             "action_space": _space_state(model.action_space), "observation_space": _space_state(model.observation_space)}
    with open(folder / RANDOM_STATE, "wb") as f:
        pickle.dump(state, f)


def restore_random_state(model: BaseAlgorithm, folder: Path) -> bool:
    """
    Give this process and ``model``'s spaces the random states of the checkpoint in ``folder``
    (after ``load(seed=...)`` reseeded them with the run's seed); :return: whether it had them
    """
    path = folder / RANDOM_STATE
    if not path.is_file():
        return False
    with open(path, "rb") as f:
        state = pickle.load(f)
    th.set_rng_state(state["torch"])
    np.random.set_state(state["numpy"])
    random.setstate(state["python"])
    for space, saved in ((model.action_space, state["action_space"]), (model.observation_space, state["observation_space"])):
        if saved is not None and getattr(space, "_np_random", None) is not None:
            space.np_random.bit_generator.state = saved
    return True


def _space_state(space: Any) -> dict | None:
    # A space that never sampled has no generator yet
    generator = getattr(space, "_np_random", None)
    return generator.bit_generator.state if generator is not None else None


def resumed_env_seed(seed: int | None, num_timesteps: int) -> int:
    """:return: the seed of a resumed run's envs: new episodes, not the ones of step 0, the same for every resume at that step"""
    entropy = [0 if seed is None else int(seed), int(num_timesteps)]
    return int(np.random.SeedSequence(entropy).generate_state(1)[0] % (2**31))


#: The attributes of SB3's EvalCallback that a resumed run takes over
_EVAL_ATTRIBUTES = ("n_calls", "best_mean_reward", "last_mean_reward", "evaluations_results", "evaluations_timesteps",
                    "evaluations_length", "_is_success_buffer", "evaluations_successes")


def eval_callback_state(callback: EvalCallback) -> dict[str, Any]:
    """:return: ``callback``'s state, as JSON-able values"""
    return {name: _plain(getattr(callback, name)) for name in _EVAL_ATTRIBUTES if hasattr(callback, name)}


def restore_eval_callback(callback: EvalCallback, state: dict[str, Any]) -> None:
    """Give ``callback`` the state of the checkpoint: the same evaluation schedule, the same best, evaluations.npz going on"""
    for name, value in state.items():
        setattr(callback, name, value)


def _plain(value: Any) -> Any:
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, (np.ndarray, np.generic)):
        return value.tolist()  # a numpy scalar's tolist() is its Python number
    return value
