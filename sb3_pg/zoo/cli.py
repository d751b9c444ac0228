"""
rl_zoo3's commands with our algorithms registered, every rl_zoo3 flag passed through:
``train`` (with our experiment manager, ``--experiment`` and our own flags), ``enjoy`` (a maskable
agent with the env's masks), ``record_video``, ``record_training``, the plot commands, and
``experiments`` (the thesis's experiments by name). The ``sb3-pg`` command (:mod:`sb3_pg.cli`)
dispatches to them.
"""

import argparse
import contextlib
import importlib
import runpy
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any, NamedTuple

from sb3_pg.zoo import rl_zoo_hooks
from sb3_pg.zoo.config import EXPERIMENTS, UsageError, closest, experiment


def _pre_parser() -> argparse.ArgumentParser:
    # Only the options checked here; everything else goes to rl_zoo3 untouched
    parser = argparse.ArgumentParser(add_help=False, allow_abbrev=False)
    parser.add_argument("--algo")
    parser.add_argument("--env")
    parser.add_argument("-conf", "--conf-file")
    parser.add_argument("--gym-packages", nargs="+", default=[])
    parser.add_argument("--experiment")
    parser.add_argument("--progress-csv", action="store_true")
    parser.add_argument("--checkpoint-freq", type=int, default=0)
    parser.add_argument("--env-processes", type=int, default=1)
    parser.add_argument("--vec-env")
    return parser


def _check_algo(algo: str | None) -> None:
    from rl_zoo3.utils import ALGOS

    if algo is not None and algo not in ALGOS:
        raise UsageError(f"unknown algorithm {algo!r}{closest(algo, list(ALGOS))}; ours are sb3pg_vpg, sb3pg_npg, sb3pg_trpo, "
                         "sb3pg_acktr, their maskable sb3pg_vpg_mask, sb3pg_npg_mask, sb3pg_trpo_mask, sb3pg_acktr_mask and "
                         "the recurrent sb3pg_vpg_lstm, sb3pg_npg_lstm, sb3pg_trpo_lstm")


def _check_env(env_id: str, gym_packages: list[str]) -> None:
    """Refuse an env gymnasium does not know (``register()`` has added rl-zoo's and ours)"""
    import gymnasium as gym

    for module in gym_packages:
        importlib.import_module(module)
    if env_id not in gym.envs.registry:
        raise UsageError(f"unknown environment {env_id!r}{closest(env_id, list(gym.envs.registry))}")


class TrainOptions(NamedTuple):
    """``sb3-pg train``'s own flags (rl_zoo3's train does not know them)"""

    progress_csv: bool
    checkpoint_freq: int
    env_processes: int
    #: Whether ``--seed`` was given (else rl_zoo3 draws one, and a resume takes the run's own)
    seed_given: bool


def _train_argv(argv: list[str]) -> tuple[list[str], TrainOptions]:
    """
    :return: rl_zoo3 train's argv, with ``--experiment`` expanded and algo, env and config
        checked, and our own flags
    """
    known, rest = _pre_parser().parse_known_args(argv)
    if known.checkpoint_freq < 0:
        raise UsageError(f"--checkpoint-freq must be >= 0 (0: no checkpoints), got {known.checkpoint_freq}")
    if known.env_processes < 1:
        raise UsageError(f"--env-processes must be >= 1 (1: every env in this process), got {known.env_processes}")
    if known.env_processes > 1 and known.vec_env not in (None, "dummy"):
        raise UsageError(f"--env-processes {known.env_processes} steps the envs in its own processes: it cannot go with "
                         f"--vec-env {known.vec_env}")
    if known.vec_env is not None:
        rest += ["--vec-env", known.vec_env]
    if known.experiment is not None:
        chosen = experiment(known.experiment)
        for flag, given, wanted in (("--algo", known.algo, chosen.algo), ("--env", known.env, chosen.env)):
            if given is not None and given != wanted:
                raise UsageError(f"experiment {known.experiment!r} runs {flag} {wanted}, not {given}")
        known.algo, known.env = chosen.algo, chosen.env
        known.conf_file = known.conf_file or str(chosen.path)
    _check_algo(known.algo)
    _check_env(known.env or "CartPole-v1", known.gym_packages)
    conf = known.conf_file
    if conf is not None and conf.endswith((".yml", ".yaml", ".py")):
        if not Path(conf).is_file():
            raise UsageError(f"config file {conf!r} not found")
    rebuilt = list(rest)
    for flag, value in (("--algo", known.algo), ("--env", known.env), ("-conf", conf)):
        if value is not None:
            rebuilt += [flag, value]
    if known.gym_packages:
        rebuilt += ["--gym-packages", *known.gym_packages]
    seed_given = any(arg == "--seed" or arg.startswith("--seed=") for arg in rest)
    return rebuilt, TrainOptions(known.progress_csv, known.checkpoint_freq, known.env_processes, seed_given)


def train(argv: list[str]) -> None:
    """
    rl_zoo3's ``train`` with our experiment manager (default YAMLs, checked hyperparameters),
    plus ``--experiment NAME`` (a thesis experiment) and ``--progress-csv`` (log to progress.csv).
    """

    import rl_zoo3.train

    from sb3_pg.zoo.experiment_manager import SB3PGExperimentManager

    if "-h" in argv or "--help" in argv:
        print("sb3-pg train adds to rl_zoo3's flags below:\n"
              "  --experiment NAME  a thesis experiment (sets --algo, --env, -conf; `sb3-pg experiments` lists them)\n"
              "  --progress-csv     also write every logged value, per iteration, to progress.csv in the run folder\n"
              "  --checkpoint-freq STEPS  a checkpoint at most every STEPS steps; the same command after a kill\n"
              "                     resumes the latest run folder from it (sb3_pg.zoo.checkpoints)\n"
              "  --env-processes N  step the envs in N processes, this one included, each its share in turn\n"
              "                     (sb3_pg.common.split_vec_env.SplitVecEnv; 1, the default: rl_zoo3's --vec-env)\n")
    zoo_argv, options = _train_argv(argv)
    with rl_zoo_hooks.experiment_manager(SB3PGExperimentManager.with_options(*options)):
        _run_with_argv("train", zoo_argv, rl_zoo3.train.train)


class MaskedPlayer:
    """
    What ``enjoy`` plays for a maskable algorithm: the loaded model, whose ``predict`` (called by
    rl_zoo3 without masks) is given the env's ``action_masks()`` at every step.

    :param model: The loaded model
    :param env: The env enjoy steps
    """

    def __init__(self, model: Any, env: Any):
        self.model, self.env = model, env

    def predict(self, observation: Any, state: Any = None, episode_start: Any = None, deterministic: bool = False) -> Any:
        from sb3_contrib.common.maskable.utils import get_action_masks

        return self.model.predict(observation, state, episode_start, deterministic, action_masks=get_action_masks(self.env))

    def __getattr__(self, name: str) -> Any:
        return getattr(self.model, name)


def enjoy(argv: list[str]) -> None:
    """rl_zoo3's ``enjoy``: load a trained agent from the log folder and run it (a maskable one with the env's masks)."""
    import rl_zoo3.enjoy

    from sb3_pg.zoo import MASKABLE_ALGOS

    known, _ = _pre_parser().parse_known_args(argv)
    _check_algo(known.algo)
    # Only the lookup of the agent is bad input; an error after it (loading, running) is not
    with rl_zoo_hooks.model_lookup_as_usage_error(), \
            rl_zoo_hooks.enjoy_loads(known.algo, MaskedPlayer) if known.algo in MASKABLE_ALGOS else contextlib.nullcontext():
        _run_with_argv("enjoy", argv, rl_zoo3.enjoy.enjoy)


def _module_command(module: str) -> Callable[[list[str]], None]:
    def command(argv: list[str]) -> None:
        from sb3_pg.zoo import MASKABLE_ALGOS

        known, _ = _pre_parser().parse_known_args(argv)
        _check_algo(known.algo)
        if known.algo in MASKABLE_ALGOS:
            raise UsageError(f"{module} predicts without the env's action masks, and {known.algo} needs them: "
                             f"play it with `sb3-pg enjoy --algo {known.algo}`")
        _run_with_argv(module, argv, lambda: runpy.run_module(module, run_name="__main__"))

    return command


def _plot_command(name: str) -> Callable[[list[str]], None]:
    def command(argv: list[str]) -> None:
        from rl_zoo3 import plots

        _run_with_argv(name, argv, getattr(plots, name))

    return command


def plot_train(argv: list[str]) -> None:
    """
    rl_zoo3's ``plot_train``, plus ``--out PATH``: the figure saved as a PNG there. Without a
    display (matplotlib's non-interactive backend) it is saved too, to ``plot_train_<env>.png``
    in the log folder, where rl_zoo3's ``plt.show()`` would show nothing; the path is printed.
    """
    parser = argparse.ArgumentParser(add_help=False, allow_abbrev=False)
    parser.add_argument("--out", type=Path, default=None)
    parser.add_argument("--env", nargs="+", default=[])
    parser.add_argument("-f", "--exp-folder", default=None)
    known, _ = parser.parse_known_args(argv)
    rest = list(argv)
    if known.out is not None:
        index = rest.index("--out")
        del rest[index : index + 2]
    import matplotlib

    if known.out is not None:
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from rl_zoo3 import plots

    interactive = matplotlib.get_backend().lower() not in ("agg", "pdf", "ps", "svg", "cairo", "template")
    _run_with_argv("plot_train", rest, plots.plot_train)
    if known.out is None and interactive:
        return  # shown on the display
    out = known.out or Path(known.exp_folder or ".") / f"plot_train_{'_'.join(known.env) or 'envs'}.png"
    if not plt.get_fignums():
        raise UsageError(f"plot_train drew no figure (no runs of {' '.join(known.env)} under {known.exp_folder}?)")
    out.parent.mkdir(parents=True, exist_ok=True)
    plt.gcf().savefig(out, dpi=100)
    plt.close("all")
    print(f"saved the plot to {out}" + ("" if known.out is not None else " (no display; --out PATH to choose where)"))


def list_experiments(argv: list[str]) -> None:
    """Print the thesis experiments: name, algorithm, env, source and the grid the thesis varies."""
    print(f"{'experiment':<24} {'algo':<11} {'env':<26} source")
    for name, exp in EXPERIMENTS.items():
        grid = f"  [vary: {exp.grid}]" if exp.grid else ""
        print(f"{name:<24} {exp.algo:<11} {exp.env:<26} {exp.source}{grid}")
    print("\nrun one with: sb3-pg train --experiment NAME [--seed K] [-params key:value ...]")


def _run_with_argv(name: str, argv: list[str], function: Callable[[], object]) -> None:
    # rl_zoo3's commands read sys.argv themselves
    saved = sys.argv
    sys.argv = [f"sb3-pg {name}", *argv]
    try:
        function()
    finally:
        sys.argv = saved


#: The ``sb3-pg`` commands that run rl_zoo3's (each takes the argv after its name)
ZOO_COMMANDS: dict[str, Callable[[list[str]], None]] = {
    "train": train,
    "enjoy": enjoy,
    "record_video": _module_command("rl_zoo3.record_video"),
    "record_training": _module_command("rl_zoo3.record_training"),
    "plot_train": plot_train,
    "plot_from_file": _plot_command("plot_from_file"),
    "all_plots": _plot_command("all_plots"),
    "experiments": list_experiments,
}
