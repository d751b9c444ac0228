"""
The ``sb3-pg`` command (also ``python -m sb3_pg``): rl_zoo3's commands with our algorithms
registered, every rl_zoo3 flag passed through.

    sb3-pg                          train the embedded default (thesis Table 4.2, TRPO on CartPole-v0)
    sb3-pg train --algo sb3pg_trpo --env CartPole-v1 -P
    sb3-pg train --experiment table4.2-cartpole --seed 3
    sb3-pg enjoy --algo sb3pg_trpo --env CartPole-v0 -f logs
    sb3-pg train --algo sb3pg_trpo --env CartPole-v1 -optimize --storage logs/study.log --study-name s
    sb3-pg plot_train --algo sb3pg_trpo --env CartPole-v0 -f logs
    sb3-pg experiments              list the thesis experiments by name
    sb3-pg benchmark --runs table4.2-cartpole fig2.6-cartpole-adam --seeds 0 1 2 --n-jobs 2 --out bench
    sb3-pg speed --envs CartPole-v1 HalfCheetah-v5 --scaling
    sb3-pg benchmark ... --ray auto --checkpoint-freq 100000   runs as Ray tasks, resumable after a crash
    sb3-pg tune --ray auto --workers 8 --storage URL --study-name S -- --algo sb3pg_trpo --env CartPole-v1 --n-trials 10

Bad input (unknown algorithm, env or experiment, a misspelt hyperparameter, a missing config)
prints one line naming the problem and exits with status 2, before anything is written.
"""

import importlib
import sys
from collections.abc import Callable

from sb3_pg.zoo.cli import ZOO_COMMANDS
from sb3_pg.zoo.config import UsageError, closest

#: What the commands import from the zoo extra (``pip install -e ".[zoo]"`` in the sb3-pg checkout)
ZOO_EXTRA_MODULES = ("rl_zoo3", "yaml", "optuna", "sb3_contrib")

# What a bare `sb3-pg` trains: the thesis's Table 4.2 TRPO on CartPole-v0, in about a minute, with a
# progress bar, a line per evaluation and a closing block (--verbose 2: rl-zoo's logger tables too)
DEFAULT_TRAIN_ARGS = ["--experiment", "table4.2-cartpole", "--seed", "0", "--num-threads", "1", "-P", "--verbose", "0"]


def _check_zoo_extra() -> None:
    """:raises UsageError: naming the extra to install, if a module of it is missing"""
    missing = []
    for module in ZOO_EXTRA_MODULES:
        try:
            importlib.import_module(module)
        except ImportError:
            missing.append(module)
    if missing:
        raise UsageError(f"the sb3-pg command needs the zoo extra: pip install -e \".[zoo]\" in the sb3-pg checkout (missing: "
                         f"{', '.join(missing)})")


def _experiment_command(module: str) -> Callable[[list[str]], None]:
    """:return: the command whose ``main(argv)`` is in ``module`` of :mod:`sb3_pg.experiments`, imported when it runs"""

    def command(argv: list[str]) -> None:
        importlib.import_module(f"sb3_pg.experiments.{module}").main(argv)

    return command


COMMANDS: dict[str, Callable[[list[str]], None]] = {
    **ZOO_COMMANDS,
    "benchmark": _experiment_command("benchmark"),
    "speed": _experiment_command("speed.phases"),
    "tune": _experiment_command("tune"),
}


def main(argv: list[str] | None = None) -> None:
    """
    Entry point of ``sb3-pg`` and ``python -m sb3_pg``.

    :param argv: command and its arguments (default: ``sys.argv[1:]``); no command, or one that
        starts with ``-``, trains the embedded default with those arguments on top
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] in ("-h", "--help"):
        print(__doc__.strip())
        print("\ncommands:", ", ".join(COMMANDS))
        print("train, enjoy, record_video, record_training and the plot commands take rl_zoo3's flags "
              "(`sb3-pg train -h`); benchmark, speed and tune take their own (`sb3-pg benchmark -h`)")
        return
    if not argv or argv[0].startswith("-"):
        argv = ["train", *DEFAULT_TRAIN_ARGS, *argv]
    command, arguments = argv[0], argv[1:]
    try:
        if command not in COMMANDS:
            raise UsageError(f"unknown command {command!r}{closest(command, list(COMMANDS))}; one of {', '.join(COMMANDS)}")
        _check_zoo_extra()
        from sb3_pg.zoo import register

        register()
        COMMANDS[command](arguments)
    except UsageError as error:
        print(f"sb3-pg: error: {error}", file=sys.stderr)
        sys.exit(2)


if __name__ == "__main__":
    main()
