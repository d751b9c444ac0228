"""rl_zoo3's ExperimentManager, with our default YAMLs and bad input turned into a clean UsageError."""

import contextlib
import inspect
import io
import os
import shutil
import signal
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any, ClassVar

from gymnasium.error import DependencyNotInstalled
from rl_zoo3.callbacks import TrialEvalCallback
from rl_zoo3.exp_manager import ExperimentManager
from rl_zoo3.utils import ALGOS
from sb3_contrib.common.maskable.callbacks import MaskableEvalCallback
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, EvalCallback, ProgressBarCallback
from stable_baselines3.common.logger import KVWriter, make_output_format
from stable_baselines3.common.utils import get_latest_run_id
from stable_baselines3.common.vec_env import VecEnv

from sb3_pg.common.arguments import InvalidArgumentError, InvalidArgumentTypeError
from sb3_pg.common.split_vec_env import SplitVecEnv
from sb3_pg.zoo import CONTRIB_ALGOS, MASKABLE_ALGOS, ZOO_ALGOS, rl_zoo_hooks
from sb3_pg.zoo.checkpoints import (
    AppendingCSVOutputFormat,
    CheckpointState,
    IterationCheckpoint,
    ResumedLogger,
    checkpoint_folder,
    mark_finished,
    monitor_start_time,
    read_state,
    remove_checkpoint,
    restore_logs,
    resumable_run,
    save_atomically,
)
from sb3_pg.zoo.config import UsageError, check_hyperparameters, default_config
from sb3_pg.zoo.run_reports import EvaluationLine, PurgingTensorBoardOutputFormat, closing_lines, report_interrupted
from sb3_pg.zoo.run_state import (
    identity_differences,
    restore_eval_callback,
    restore_random_state,
    resumed_env_seed,
    run_identity,
)

#: What a run's setup raises for bad input rather than for a bug
BAD_INPUT = (UsageError, InvalidArgumentError, InvalidArgumentTypeError, DependencyNotInstalled)


class MaskableTrialEvalCallback(TrialEvalCallback, MaskableEvalCallback):
    """rl_zoo3's Optuna evaluation callback, evaluating with the env's action masks (sb3-contrib's ``MaskableEvalCallback``)."""


def masked_evaluation(algo: str) -> contextlib.AbstractContextManager[None]:
    """
    While it is open, rl_zoo3's manager builds sb3-contrib's ``MaskableEvalCallback`` (and its
    Optuna variant) for a maskable ``algo``: SB3's ``EvalCallback`` would predict without the
    masks and send invalid actions to the eval env (:mod:`sb3_pg.zoo.rl_zoo_hooks`).
    """
    if algo not in MASKABLE_ALGOS:
        return contextlib.nullcontext()
    return rl_zoo_hooks.evaluation_callbacks(MaskableEvalCallback, MaskableTrialEvalCallback)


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
    folder of the algorithm and env from its checkpoint instead of starting a new one; another
    command (another seed, budget, hyperparameter or env argument) is refused before anything is
    written. A run interrupted by Ctrl-C (or SIGTERM) saves what it trained, as rl-zoo does, but
    is not finished: its checkpoint stays, and the process exits with 128 + the signal. With
    ``env_processes`` above 1, the training envs step in that many processes
    (:class:`~sb3_pg.common.split_vec_env.SplitVecEnv`; the evaluation envs in this process).
    """

    #: ``progress_csv``, ``checkpoint_freq`` and ``env_processes`` when the constructor is not given them
    #: (see :meth:`with_options`)
    default_progress_csv: ClassVar[bool] = False
    default_checkpoint_freq: ClassVar[int] = 0
    default_env_processes: ClassVar[int] = 1
    #: Whether the command gave ``--seed`` (rl_zoo3 draws one where it did not: a resume then takes the run's)
    default_seed_given: ClassVar[bool] = True

    def __init__(self, args, algo: str, env_id: str, *positional, config: str | None = None,
                 progress_csv: bool | None = None, checkpoint_freq: int | None = None, env_processes: int | None = None,
                 seed_given: bool | None = None, **kwargs):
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
        self.resumed_folder: Path | None = None
        #: What defines this run (set when the hyperparameters are read)
        self.run_identity: dict[str, str] = {}
        self.tensorboard_folder: str | None = None
        #: The signal that stopped training (SIGINT for Ctrl-C), if one did
        self.interrupted_by: int | None = None
        #: When training started (the closing lines' time)
        self._learn_started = time.time()
        run = resumable_run(Path(self.log_path), str(self.env_name)) if self.checkpoint_freq else None
        if run is not None and not self.optimize_hyperparameters:
            # Continue the killed run in its own folder, from its checkpoint (rl-zoo's continue-training path)
            folder = checkpoint_folder(run)
            assert folder is not None
            self.save_path, self.params_path = str(run), f"{run}/{self.env_name}"
            self.resumed, self.resumed_folder = read_state(folder), folder
            self.trained_agent, self.continue_training = str(folder / "model.zip"), True
            given = self.default_seed_given if seed_given is None else seed_given
            if not given and "--seed" in self.resumed.identity:  # the seed rl_zoo3 drew is not the run's
                self.seed = int(self.resumed.identity["--seed"])

    @classmethod
    def with_options(cls, progress_csv: bool, checkpoint_freq: int = 0, env_processes: int = 1,
                     seed_given: bool = True) -> type["SB3PGExperimentManager"]:
        """:return: a subclass made with these options by default (rl_zoo3's ``train`` builds its manager itself)"""
        return type(cls.__name__, (cls,), {"default_progress_csv": progress_csv, "default_checkpoint_freq": checkpoint_freq,
                                           "default_env_processes": env_processes, "default_seed_given": seed_given})

    def create_envs(self, n_envs: int, eval_env: bool = False, no_log: bool = False) -> VecEnv:
        """
        rl_zoo3's envs; with ``env_processes`` above 1, in a :class:`SplitVecEnv`: the training envs
        over that many processes, the evaluation envs all in this one (SB3's evaluation callback
        wants both of one type)
        """
        env = self._create_envs(n_envs, eval_env, no_log)
        if self.resumed is not None and not eval_env and not no_log:
            # The monitors append to their files: their rows' times go on from the files' start, not from 0
            start = monitor_start_time(Path(self.save_path))
            if start is not None:
                env.env_method("set_wrapper_attr", "t_start", start)
        return env

    def _create_envs(self, n_envs: int, eval_env: bool, no_log: bool) -> VecEnv:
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

    def _tensorboard_folder(self, model: BaseAlgorithm) -> str | None:
        """:return: the run's own TensorBoard folder (SB3's ``<tb>/<env>/<name>_<k>``; a resumed run's own again)"""
        if self.tensorboard_log is None:
            return None
        if self.resumed is not None and self.resumed.tensorboard_folder is not None:
            return self.resumed.tensorboard_folder
        name = inspect.signature(model.learn).parameters["tb_log_name"].default
        return os.path.join(self.tensorboard_log, f"{name}_{get_latest_run_id(self.tensorboard_log, name) + 1}")

    def _set_logger(self, model: BaseAlgorithm) -> None:
        """progress.csv, the console and TensorBoard, each run in a folder of its own, continued on resume"""
        formats: list[KVWriter] = [AppendingCSVOutputFormat(str(self._progress_path))] if self.progress_csv else []
        if self.verbose >= 1:
            formats.append(make_output_format("stdout", self.save_path))
        self.tensorboard_folder = self._tensorboard_folder(model)
        if self.tensorboard_folder is not None:
            # A resume drops what the interrupted attempt wrote after its checkpoint (TensorBoard's purge step)
            purge = model.num_timesteps + 1 if self.resumed is not None else None
            formats.append(PurgingTensorBoardOutputFormat(self.tensorboard_folder, purge))
        done = self.resumed.iterations if self.resumed is not None else 0
        model.set_logger(ResumedLogger(self.save_path, formats, done))

    def _eval_callbacks(self) -> list[EvalCallback]:
        found: list[EvalCallback] = []

        def visit(callback: BaseCallback) -> None:
            if isinstance(callback, EvalCallback):
                found.append(callback)
            elif isinstance(callback, CallbackList):
                for inner in callback.callbacks:
                    visit(inner)

        for callback in self.callbacks:
            visit(callback)
        return found

    def _resume(self, model: BaseAlgorithm, eval_callbacks: list[EvalCallback]) -> None:
        """Where the checkpoint left off: its random states, its evaluations, envs on new episodes"""
        assert self.resumed is not None and self.resumed_folder is not None
        restore_random_state(model, self.resumed_folder)
        assert model.env is not None
        # load(seed=...) seeded the envs as at step 0: their episodes would replay the run's first ones
        model.env.seed(resumed_env_seed(self.seed, model.num_timesteps))
        model._last_obs = None  # new envs: their episodes start again
        for callback, state in zip(eval_callbacks, self.resumed.eval_callbacks, strict=False):
            restore_eval_callback(callback, state)
        print(f"resuming from step {model.num_timesteps} of {self.n_timesteps} (checkpoint {self.resumed_folder})",
              flush=True)

    def learn(self, model: BaseAlgorithm) -> None:
        """Train (the steps left, for a resumed run), with progress.csv and checkpoints as asked."""
        if self.progress_csv or self.resumed is not None or self.tensorboard_log is not None:
            self._set_logger(model)
        callbacks = list(self.callbacks)
        eval_callbacks = self._eval_callbacks()
        if self.checkpoint_freq:
            callbacks.append(IterationCheckpoint(self.checkpoint_freq, Path(self.save_path), str(self.env_name),
                                                 self._progress_path, self.resumed, identity=self.run_identity,
                                                 eval_callbacks=eval_callbacks, tensorboard_folder=self.tensorboard_folder))
        steps = self.n_timesteps
        if self.resumed is not None:
            steps = max(0, self.n_timesteps - model.num_timesteps)
            self._resume(model, eval_callbacks)
        self._learn_started = time.time()
        # rl-zoo's --log-interval: -1 the algorithm's default (1), below -1 no logs
        log_interval = 1 if self.log_interval == -1 else self.log_interval if self.log_interval > -1 else None
        try:
            with _sigterm_as_interrupt():
                model.learn(steps, callback=callbacks, log_interval=log_interval,  # type: ignore[arg-type]
                            reset_num_timesteps=self.resumed is None)
        except KeyboardInterrupt as interrupt:  # as rl-zoo: stop, and save what was trained (not as finished)
            self.interrupted_by = interrupt.args[0] if interrupt.args and isinstance(interrupt.args[0], int) else signal.SIGINT
        finally:
            for callback in callbacks:
                if isinstance(callback, ProgressBarCallback):
                    callback.on_training_end()  # close the bar
            if model.env is not None:
                model.env.close()

    def save_trained_model(self, model: BaseAlgorithm) -> None:
        """
        rl-zoo's save (the model, its ``VecNormalize`` statistics), each file written beside and
        moved in place; then, for a run that trained its budget, ``finished.json`` and the
        checkpoint removed; for an interrupted one, the checkpoint kept and the process ended
        with 128 + the signal.
        """
        run = Path(self.save_path)
        print(f"Saving to {self.save_path}")
        save_atomically(run / f"{self.env_name}.zip", lambda path: model.save(path))
        if hasattr(model, "save_replay_buffer") and self.save_replay_buffer:
            print("Saving replay buffer")
            save_atomically(run / "replay_buffer.pkl", lambda path: model.save_replay_buffer(path))
        if self.normalize:
            vec_normalize = model.get_vec_normalize_env()
            assert vec_normalize is not None
            save_atomically(Path(self.params_path) / "vecnormalize.pkl", lambda path: vec_normalize.save(str(path)))
        if self.interrupted_by is not None:
            report_interrupted(Path(self.save_path), self.checkpoint_freq, model.num_timesteps, self.n_timesteps)
            raise SystemExit(128 + int(self.interrupted_by))
        mark_finished(run, model.num_timesteps, self.n_timesteps)
        # The final model is saved: the run needs its checkpoint no more
        if self.checkpoint_freq:
            remove_checkpoint(run)
        elapsed = time.time() - self._learn_started
        print("\n".join(closing_lines(self.algo, self.env_name.gym_id, Path(self.save_path), Path(self.log_path).parent,
                                     elapsed, self._eval_callbacks(), model)), flush=True)

    def create_callbacks(self):
        with masked_evaluation(self.algo):
            super().create_callbacks()
        if self.verbose < 2:
            # One line per evaluation (rl-zoo's EvalCallback prints three; --verbose 2 keeps them)
            for callback in self._eval_callbacks():
                callback.verbose = 0
                callback.callback = EvaluationLine()
                callback.callback.parent = callback

    def objective(self, trial: Any) -> float:
        with masked_evaluation(self.algo):
            return super().objective(trial)

    def setup_experiment(self):
        return self._setup_or_clean_up()

    def _check_and_restore(self) -> None:
        """A resume: refused under another command (before anything is written); else the logs cut back to the checkpoint"""
        assert self.resumed is not None
        differences = identity_differences(self.resumed.identity, self.run_identity) if self.resumed.identity else []
        if differences:
            raise UsageError(f"{self.save_path} holds an unfinished run of another command; resuming it under this one "
                             "would mix two runs:\n  " + "\n  ".join(differences) + "\nResume it with the command that "
                             f"started it, or start afresh: another log folder (-f), or remove {self.save_path}")
        # Back to the checkpoint: the logs written after it go, and the monitors append
        restore_logs(Path(self.save_path), self.resumed, self._progress_path)
        self.monitor_kwargs = {**self.monitor_kwargs, "override_existing": False}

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
            # rl_zoo3 prints every hyperparameter: at --verbose 0, they are in config.yml instead
            with contextlib.redirect_stdout(io.StringIO()) if self.verbose == 0 else contextlib.nullcontext():
                hyperparams, saved_hyperparams = super().read_hyperparameters()
        except ValueError as error:
            if not str(error).startswith("Hyperparameters not found"):  # rl_zoo3's: no entry for this env
                raise
            raise UsageError(str(error)) from error
        from_params = self.custom_hyperparams or {}
        from_config = {key: value for key, value in hyperparams.items() if key not in from_params}
        check_hyperparameters(from_config, self.algo, ALGOS[self.algo], where=self.config)
        check_hyperparameters(from_params, self.algo, ALGOS[self.algo], where="-params")
        budget = self.n_timesteps if self.n_timesteps > 0 else int(hyperparams.get("n_timesteps", 0))
        self.run_identity = run_identity(self.algo, self.env_name.gym_id, self.seed, budget, saved_hyperparams,
                                         self.env_kwargs)
        if self.resumed is not None:
            self._check_and_restore()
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
                raise UsageError(f"{self.env_name.gym_id} needs an optional dependency: pip install \"gymnasium[{extra}]\" "
                                 f"({str(error).splitlines()[0]})") from error
            raise UsageError(f"{self.algo} on {self.env_name.gym_id}: {error}") from error


@contextlib.contextmanager
def _sigterm_as_interrupt() -> Iterator[None]:
    """While open, SIGTERM stops training as Ctrl-C does (a scheduler's stop keeps the run resumable)."""

    def interrupt(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt(signum)

    try:
        previous = signal.signal(signal.SIGTERM, interrupt)
    except ValueError:  # not the main thread: SIGTERM keeps its handler
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _first_missing(path: Path) -> Path | None:
    """:return: the outermost folder of ``path`` that does not exist yet (what a run would create)"""
    missing = None
    for folder in [path, *path.parents]:
        if folder.exists():
            break
        missing = folder
    return missing
