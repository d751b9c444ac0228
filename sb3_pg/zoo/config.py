"""
Where the shipped rl-zoo YAMLs are, the thesis experiments by name, and the checks that turn a
bad config into a one-line :class:`UsageError` before anything is written.
"""

import difflib
import importlib
import inspect
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import sb3_pg


class UsageError(Exception):
    """Bad command-line input or config: the CLI prints the message on one line and exits with 2."""


def import_extra(module: str, message: str) -> Any:
    """
    :return: the imported ``module``
    :raises UsageError: with ``message`` (which names the extra to install), where it is not installed
    """
    try:
        return importlib.import_module(module)
    except ImportError as error:
        raise UsageError(message) from error


def hyperparams_dir() -> Path:
    """
    The folder of shipped YAMLs: ``sb3_pg/zoo_hyperparams`` in an installed wheel,
    ``zoo_hyperparams/`` at the top of the source tree in an editable install.
    """
    package = Path(sb3_pg.__file__).parent
    for candidate in (package / "zoo_hyperparams", package.parent / "zoo_hyperparams"):
        if candidate.is_dir():
            return candidate
    raise FileNotFoundError(f"sb3-pg's zoo_hyperparams folder is missing (looked beside {package})")


def default_config(algo: str) -> Path:
    """:return: the default YAML of one of our algorithms, ``zoo_hyperparams/<algo>.yml``"""
    return hyperparams_dir() / f"{algo}.yml"


@dataclass(frozen=True)
class Experiment:
    """
    One thesis experiment: a single command trains it.

    :param algo: rl-zoo name of the algorithm
    :param env: gymnasium id (the key in the YAML)
    :param config: YAML file, relative to ``zoo_hyperparams/``
    :param source: where in the thesis the settings come from
    :param grid: hyperparameters the thesis varies across runs, with the values it lists
        (pass one with ``-params``, e.g. ``-params gae_lambda:0.96``)
    """

    algo: str
    env: str
    config: str
    source: str
    grid: str = ""

    @property
    def path(self) -> Path:
        return hyperparams_dir() / self.config


# The thesis's experiment configurations (../shared/thesis-tables.md), by name; the values and
# what the thesis left unsaid are in docs/hyperparameters.md
EXPERIMENTS: dict[str, Experiment] = {
    "alg1-cartpole": Experiment("sb3pg_vpg", "CartPole-v0", "thesis/alg1.yml", "Algorithm 1, Fig. 2.2 (Mlp:32:elu)",
                                "schedule_delta (SGD delta, values not given)"),
    "alg1-cartpole-linear": Experiment("sb3pg_vpg", "CartPole-v0", "thesis/alg1_linear.yml", "Algorithm 1, Fig. 2.2 (Linear)",
                                       "schedule_delta (SGD delta, values not given)"),
    "alg1-mountaincar": Experiment("sb3pg_vpg", "MountainCarContinuous-v0", "sb3pg_vpg.yml", "Algorithm 1, Fig. 2.3 (Linear)"),
    "alg2-cartpole": Experiment("sb3pg_vpg", "CartPole-v0", "thesis/alg2_sgd.yml", "Algorithm 2, Fig. 2.4 (Mlp:32:elu, SGD 1/k)",
                                "gamma in {0.98, 0.99, 0.999, ...}, gae_lambda (16 pairs, not all given)"),
    "fig2.6-cartpole-adam": Experiment("sb3pg_vpg", "CartPole-v0", "sb3pg_vpg.yml", "Fig. 2.6 (Mlp:64-64:elu, Adam 1e-2)",
                                       "gae_lambda in {0.96, 0.97, 0.98, 0.99}"),
    "fig3.1-npg-mountaincar": Experiment("sb3pg_npg", "MountainCarContinuous-v0", "sb3pg_npg.yml",
                                         "Fig. 3.1 (Fig. 2.3 settings, natural gradient, Linear)"),
    "table3.1-npg-kl": Experiment("sb3pg_npg", "MountainCarContinuous-v0", "thesis/table3_1.yml",
                                  "Table 3.1 (one NPG update, alpha = beta)", "learning_rate (beta) in {0.1, ..., 0.6}"),
    "fig3.2-npg-cartpole": Experiment("sb3pg_npg", "CartPole-v0", "sb3pg_npg.yml", "Fig. 3.2 (NPG + GAE, Mlp:32:elu)",
                                      "gae_lambda in {0.96, 0.97, 0.98, 0.99, 1.0}"),
    "table4.2-mountaincar": Experiment("sb3pg_trpo", "MountainCarContinuous-v0", "sb3pg_trpo.yml", "Table 4.2 (Linear, no GAE)"),
    "table4.2-cartpole": Experiment("sb3pg_trpo", "CartPole-v0", "sb3pg_trpo.yml", "Table 4.2, Fig. 4.3 (Mlp:32:elu)",
                                    "gamma, gae_lambda in {0.97, 0.98, 0.99, 1}"),
    "table4.2-bipedalwalker": Experiment("sb3pg_trpo", "BipedalWalker-v3", "thesis/table4_2.yml", "Table 4.2 (Mlp:100-50-25:elu)",
                                         "gamma in {0.98, 0.99}, gae_lambda in {0.97, 0.98, 0.99}"),
    "table4.2-lunarlander": Experiment("sb3pg_trpo", "LunarLanderContinuous-v3", "thesis/table4_2.yml",
                                       "Table 4.2 (Mlp:100-50-25:elu)",
                                       "gamma in {0.98, 0.99}, gae_lambda in {0.97, 0.98, 0.99}"),
    "table4.2-halfcheetah": Experiment("sb3pg_trpo", "HalfCheetah-v5", "thesis/table4_2.yml", "Table 4.2 (architecture ours)"),
    "table4.2-ant": Experiment("sb3pg_trpo", "Ant-v5", "thesis/table4_2.yml", "Table 4.2 (architecture ours)"),
    "table4.3-lunarlander": Experiment("sb3pg_trpo", "LunarLanderContinuous-v3", "thesis/table4_3.yml", "Table 4.3 (Mlp:32:elu)"),
    "table4.3-ant": Experiment("sb3pg_trpo", "Ant-v5", "thesis/table4_3.yml", "Table 4.3 (Mlp:32-32:elu, batch 10000)"),
    "table4.3-ant-5k": Experiment("sb3pg_trpo", "Ant-v5", "thesis/table4_3_ant5k.yml", "Table 4.3 (Mlp:32-32:elu, batch 5000)"),
}


def closest(name: str, candidates: list[str]) -> str:
    """:return: ``" (did you mean 'x'?)"`` for the nearest candidate, or ``""`` when none is near"""
    match = difflib.get_close_matches(name, candidates, n=1, cutoff=0.5)
    return f" (did you mean {match[0]!r}?)" if match else ""


def experiment(name: str) -> Experiment:
    """:raises UsageError: for a name that is not in :data:`EXPERIMENTS`"""
    if name not in EXPERIMENTS:
        raise UsageError(f"unknown experiment {name!r}{closest(name, list(EXPERIMENTS))}; `sb3-pg experiments` lists them")
    return EXPERIMENTS[name]


def load_entry(config: str, env_id: str, algo: str) -> dict[str, Any]:
    """
    Read the hyperparameters rl-zoo would use for ``env_id`` from a YAML file (the env's entry,
    else ``default``).

    :raises UsageError: missing or unreadable file, or no entry for the env
    """
    import yaml  # the zoo extra's (the sb3-pg command checks it is there)

    path = Path(config)
    if not path.is_file():
        raise UsageError(f"config file {config!r} not found")
    try:
        entries = yaml.safe_load(path.read_text())
    except yaml.YAMLError as error:
        raise UsageError(f"config file {config!r} is not valid YAML: {str(error).splitlines()[0]}") from error
    if not isinstance(entries, dict):
        raise UsageError(f"config file {config!r} must map env ids to hyperparameters")
    if env_id in entries:
        return dict(entries[env_id] or {})
    if "default" in entries:
        return dict(entries["default"] or {})
    raise UsageError(f"no hyperparameters for {algo} on {env_id!r} in {config}{closest(env_id, list(entries))}")


# Keys that rl-zoo's ExperimentManager consumes itself instead of passing to the algorithm
ZOO_KEYS = {"n_timesteps", "n_envs", "normalize", "frame_stack", "env_wrapper", "vec_env_wrapper", "callback",
            "monitor_kwargs", "env_kwargs", "noise_type", "noise_std"}
# Arguments rl-zoo passes to the algorithm itself; a YAML entry must not set them
ZOO_SUPPLIED = {"self", "env", "tensorboard_log", "seed", "verbose", "device", "_init_setup_model"}


def allowed_hyperparameters(algo_class: type) -> set[str]:
    """:return: the keys a YAML entry may hold for ``algo_class``"""
    parameters = set(inspect.signature(algo_class).parameters) - ZOO_SUPPLIED
    return parameters | ZOO_KEYS


def check_hyperparameters(hyperparams: dict[str, Any], algo: str, algo_class: type, where: str) -> None:
    """:raises UsageError: naming the first key that ``algo_class`` does not take, and the closest valid one"""
    allowed = allowed_hyperparameters(algo_class)
    for key in hyperparams:
        if key not in allowed:
            raise UsageError(f"{where}: {key!r} is not a hyperparameter of {algo}{closest(key, sorted(allowed))}")
