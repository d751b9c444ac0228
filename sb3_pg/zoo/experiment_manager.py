"""rl_zoo3's ExperimentManager, with our default YAMLs and bad input turned into a clean UsageError."""

import contextlib
import shutil
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any, ClassVar

import rl_zoo3.exp_manager
from gymnasium.error import DependencyNotInstalled
from rl_zoo3.callbacks import TrialEvalCallback
from rl_zoo3.exp_manager import ExperimentManager
from rl_zoo3.utils import ALGOS
from sb3_contrib.common.maskable.callbacks import MaskableEvalCallback
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import ProgressBarCallback
from stable_baselines3.common.logger import KVWriter, make_output_format
from stable_baselines3.common.vec_env import VecEnv

from sb3_pg.common.arguments import InvalidArgumentError, InvalidArgumentTypeError
from sb3_pg.common.split_vec_env import SplitVecEnv
from sb3_pg.zoo import CONTRIB_ALGOS, MASKABLE_ALGOS, ZOO_ALGOS
from sb3_pg.zoo.checkpoints import (
    AppendingCSVOutputFormat,
    CheckpointState,
    IterationCheckpoint,
    ResumedLogger,
    checkpoint_folder,
    read_state,
    remove_checkpoint,
    restore_logs,
    resumable_run,
)
from sb3_pg.zoo.config import UsageError, check_hyperparameters, default_config

#: What a run's setup raises for bad input rather than for a bug
BAD_INPUT = (UsageError, InvalidArgumentError, InvalidArgumentTypeError, DependencyNotInstalled)


class MaskableTrialEvalCallback(TrialEvalCallback, MaskableEvalCallback):
    """rl_zoo3's Optuna evaluation callback, evaluating with the env's action masks (sb3-contrib's ``MaskableEvalCallback``)."""


@contextlib.contextmanager
def masked_evaluation(algo: str) -> Iterator[None]:
    """
    While it is open, rl_zoo3's manager builds sb3-contrib's ``MaskableEvalCallback`` (and its
    Optuna variant) for a maskable ``algo``: SB3's ``EvalCallback`` would predict without the
    masks and send invalid actions to the eval env. rl_zoo3 has no hook for the class: the
    module-level names it looks up are the hook.
    """
    if algo not in MASKABLE_ALGOS:
        yield
        return
    module = rl_zoo3.exp_manager
    saved = module.EvalCallback, module.TrialEvalCallback
    module.EvalCallback, module.TrialEvalCallback = MaskableEvalCallback, MaskableTrialEvalCallback  # type: ignore[misc]
    try:
        yield
    finally:
        module.EvalCallback, module.TrialEvalCallback = saved  # type: ignore[misc]


class SB3PGExperimentManager(ExperimentManager):
    """
    rl_zoo3's experiment manager with four differences:

    - our algorithms (and ``ppo_mask``) read ``zoo_hyperparams/<algo>.yml`` when no ``-conf`` is
      given (rl_zoo3 would look inside its own package);
    - a maskable algorithm is evaluated with the env's masks (:func:`masked_evaluation`);
    - every hyperparameter key, from the YAML, ``-params`` or an Optuna trial, is checked against
      the algorithm's arguments before anything is built;
    - an error while setting up removes the run folder it had started; bad input (an argument
      an algorithm refuses, a missing optional dependency) becomes a :class:`UsageError`, and
      anything else (a bug) goes on with its traceback.

    With ``progress_csv``, every logged value (``train/...``, ``rollout/...``, ``time/...``) is
    also written, once per iteration, to ``progress.csv`` in the run folder. With
    ``checkpoint_freq``, a checkpoint is taken at most every ``checkpoint_freq`` steps
    (:mod:`sb3_pg.zoo.checkpoints`), and the same command after a kill resumes the latest run
    folder of the algorithm and env from its checkpoint instead of starting a new one. With
    ``env_processes`` above 1, the training envs step in that many processes
    (:class:`~sb3_pg.common.split_vec_env.SplitVecEnv`; the evaluation envs in this process).
    """

    #: ``progress_csv``, ``checkpoint_freq`` and ``env_processes`` when the constructor is not given them
    #: (see :meth:`with_options`)
    default_progress_csv: ClassVar[bool] = False
    default_checkpoint_freq: ClassVar[int] = 0
    default_env_processes: ClassVar[int] = 1

    def __init__(self, args, algo: str, env_id: str, *positional, config: str | None = None,
                 progress_csv: bool | None = None, checkpoint_freq: int | None = None, env_processes: int | None = None,
                 **kwargs):
        if config is None and (algo in ZOO_ALGOS or algo in CONTRIB_ALGOS):
            config = str(default_config(algo))
        kwargs["config"] = config
        super().__init__(args, algo, env_id, *positional, **kwargs)
        self.progress_csv = self.default_progress_csv if progress_csv is None else progress_csv
        self.checkpoint_freq = self.default_checkpoint_freq if checkpoint_freq is None else checkpoint_freq
        self.env_processes = self.default_env_processes if env_processes is None else env_processes
        if not isinstance(self.env_processes, int) or self.env_processes < 1:
            raise UsageError(f"env_processes must be an int >= 1, got {self.env_processes!r}")
        self.resumed: CheckpointState | None = None
        run = resumable_run(Path(self.log_path), str(self.env_name)) if self.checkpoint_freq else None
        if run is not None and not self.optimize_hyperparameters:
            # Continue the killed run in its own folder, from its checkpoint (rl-zoo's continue-training path)
            folder = checkpoint_folder(run)
            assert folder is not None
            self.save_path, self.params_path = str(run), f"{run}/{self.env_name}"
            self.resumed = read_state(folder)
            self.trained_agent, self.continue_training = str(folder / "model.zip"), True

    @classmethod
    def with_options(cls, progress_csv: bool, checkpoint_freq: int = 0, env_processes: int = 1) -> type["SB3PGExperimentManager"]:
        """:return: a subclass made with these options by default (rl_zoo3's ``train`` builds its manager itself)"""
        return type(cls.__name__, (cls,), {"default_progress_csv": progress_csv, "default_checkpoint_freq": checkpoint_freq,
                                           "default_env_processes": env_processes})

    def create_envs(self, n_envs: int, eval_env: bool = False, no_log: bool = False) -> VecEnv:
        """
        rl_zoo3's envs; with ``env_processes`` above 1, in a :class:`SplitVecEnv`: the training envs
        over that many processes, the evaluation envs all in this one (SB3's evaluation callback
        wants both of one type)
        """
        if self.env_processes == 1:
            return super().create_envs(n_envs, eval_env=eval_env, no_log=no_log)
        n_processes = 1 if eval_env else self.env_processes
        if n_envs < n_processes:
            raise UsageError(f"--env-processes {self.env_processes} needs at least as many envs, the entry has n_envs={n_envs}")
        vec_env_class, vec_env_kwargs = self.vec_env_class, self.vec_env_kwargs
        self.vec_env_class, self.vec_env_kwargs = SplitVecEnv, {"n_processes": n_processes}
        try:
            return super().create_envs(n_envs, eval_env=eval_env, no_log=no_log)
        finally:
            self.vec_env_class, self.vec_env_kwargs = vec_env_class, vec_env_kwargs

    @property
    def _progress_path(self) -> Path | None:
        return Path(self.save_path) / "progress.csv" if self.progress_csv else None

    def learn(self, model: BaseAlgorithm) -> None:
        """Train (the steps left, for a resumed run), with progress.csv and checkpoints as asked."""
        if self.progress_csv or self.resumed is not None:
            formats: list[KVWriter] = [AppendingCSVOutputFormat(str(self._progress_path))] if self.progress_csv else []
            if self.verbose >= 1:
                formats.append(make_output_format("stdout", self.save_path))
            if self.tensorboard_log is not None:
                formats.append(make_output_format("tensorboard", self.tensorboard_log))
            done = self.resumed.iterations if self.resumed is not None else 0
            model.set_logger(ResumedLogger(self.save_path, formats, done))
        callbacks = list(self.callbacks)
        if self.checkpoint_freq:
            callbacks.append(IterationCheckpoint(self.checkpoint_freq, Path(self.save_path), str(self.env_name),
                                                 self._progress_path, self.resumed))
        steps = self.n_timesteps
        if self.resumed is not None:
            steps = max(0, self.n_timesteps - model.num_timesteps)
            model._last_obs = None  # new envs: their episodes start again
        # rl-zoo's --log-interval: -1 the algorithm's default (1), below -1 no logs
        log_interval = 1 if self.log_interval == -1 else self.log_interval if self.log_interval > -1 else None
        try:
            model.learn(steps, callback=callbacks, log_interval=log_interval,  # type: ignore[arg-type]
                        reset_num_timesteps=self.resumed is None)
        except KeyboardInterrupt:  # as rl-zoo: stop, and save what was trained
            pass
        finally:
            for callback in callbacks:
                if isinstance(callback, ProgressBarCallback):
                    callback.on_training_end()  # close the bar
            if model.env is not None:
                model.env.close()

    def save_trained_model(self, model: BaseAlgorithm) -> None:
        super().save_trained_model(model)
        # The final model is saved: the run needs its checkpoint no more
        if self.checkpoint_freq:
            remove_checkpoint(Path(self.save_path))

    def create_callbacks(self):
        with masked_evaluation(self.algo):
            super().create_callbacks()

    def objective(self, trial: Any) -> float:
        with masked_evaluation(self.algo):
            return super().objective(trial)

    def setup_experiment(self):
        if self.resumed is not None:
            # Back to the checkpoint: the logs written after it go, and the monitors append
            restore_logs(Path(self.save_path), self.resumed, self._progress_path)
            self.monitor_kwargs = {**self.monitor_kwargs, "override_existing": False}
        return self._setup_or_clean_up()

    @staticmethod
    def _preprocess_schedules(hyperparams: dict[str, Any]) -> dict[str, Any]:
        # rl-zoo turns "lin_<rate>" into a schedule for learning_rate only; the critic's rate of
        # VanillaPG and NPG (critic_learning_rate) is one too
        hyperparams = ExperimentManager._preprocess_schedules(hyperparams)
        if isinstance(hyperparams.get("critic_learning_rate"), str):
            as_learning_rate = ExperimentManager._preprocess_schedules({"learning_rate": hyperparams["critic_learning_rate"]})
            hyperparams["critic_learning_rate"] = as_learning_rate["learning_rate"]
        return hyperparams

    def _warn_if_default_entry(self) -> None:
        # rl_zoo3 says "Using 'default' hyperparameters" on stdout among its other output; a user running an
        # env we have no entry for should see that it trains with the class defaults
        if not str(self.config).endswith((".yml", ".yaml")) or self._is_atari:
            return
        import yaml

        entries = yaml.safe_load(Path(self.config).read_text()) or {}
        if self.env_name.gym_id not in entries and "default" in entries:
            print(f"warning: {self.config} has no entry for {self.env_name.gym_id}: its 'default' one is used (the class "
                  "defaults, one env, no VecNormalize, unless it says otherwise)", file=sys.stderr, flush=True)

    def read_hyperparameters(self) -> tuple[dict[str, Any], dict[str, Any]]:
        self._warn_if_default_entry()
        try:
            hyperparams, saved_hyperparams = super().read_hyperparameters()
        except ValueError as error:
            if not str(error).startswith("Hyperparameters not found"):  # rl_zoo3's: no entry for this env
                raise
            raise UsageError(str(error)) from error
        from_params = self.custom_hyperparams or {}
        from_config = {key: value for key, value in hyperparams.items() if key not in from_params}
        check_hyperparameters(from_config, self.algo, ALGOS[self.algo], where=self.config)
        check_hyperparameters(from_params, self.algo, ALGOS[self.algo], where="-params")
        return hyperparams, saved_hyperparams

    def _setup_or_clean_up(self):
        created = _first_missing(Path(self.save_path))
        try:
            return super().setup_experiment()
        except Exception as error:
            if created is not None and created.exists():
                shutil.rmtree(created)
            if isinstance(error, UsageError) or not isinstance(error, BAD_INPUT):
                raise
            if isinstance(error, DependencyNotInstalled):  # e.g. Box2D or MuJoCo missing
                extra = "mujoco" if "mujoco" in str(error).lower() else "box2d"
                raise UsageError(f"{self.env_name.gym_id} needs an optional dependency: pip install \"sb3-pg[{extra}]\" "
                                 f"({str(error).splitlines()[0]})") from error
            raise UsageError(f"{self.algo} on {self.env_name.gym_id}: {error}") from error


def _first_missing(path: Path) -> Path | None:
    """:return: the outermost folder of ``path`` that does not exist yet (what a run would create)"""
    missing = None
    for folder in [path, *path.parents]:
        if folder.exists():
            break
        missing = folder
    return missing
