"""
:class:`SplitVecEnv`: the envs of one VecEnv split over a few processes, each stepping its share in
sequence (SB3's ``DummyVecEnv`` on a slice), the first share in this process.

SB3's ``SubprocVecEnv`` gives every env a process of its own: with 16 MuJoCo envs on a 2-core
machine that is 16 processes taking turns on 2 cores, and a pipe round trip per env per step.
Here ``n_processes`` (2 for 2 cores) processes step ``n_envs / n_processes`` envs each: one round
trip per worker per step, and while the workers step their shares this process steps its own.

The envs, their order, seeds and options are ``DummyVecEnv``'s: env ``i`` is built by
``env_fns[i]`` and seeded as ``DummyVecEnv`` seeds it, so the same ``env_fns`` and actions give
the same observations, rewards, dones and infos (``tests/test_split_vec_env.py``).
"""

import multiprocessing as mp
import pickle
import time
import traceback
import warnings
from collections.abc import Callable, Sequence
from multiprocessing.connection import Connection
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv
from stable_baselines3.common.vec_env.base_vec_env import CloudpickleWrapper, VecEnvIndices, VecEnvObs, VecEnvStepReturn


def _serve(remote: Connection, parent_remote: Connection, env_fns: CloudpickleWrapper) -> None:
    """A worker: build its share of the envs, then answer commands until ``close``"""
    parent_remote.close()
    envs: DummyVecEnv | None = None
    while True:
        try:
            _wait_for(remote)
            command, data = remote.recv()
        except EOFError:  # the parent is gone
            break
        try:
            if command == "build":
                envs = DummyVecEnv(env_fns.var)
                result: Any = None
            elif command == "close":
                if envs is not None:
                    envs.close()
                remote.send(("ok", None))
                break
            else:
                assert envs is not None, "built first"
                result = _answer(envs, command, data)
        except Exception as error:  # (sent to the parent, which raises it there)
            remote.send(("error", _sendable(error)))
        else:
            remote.send(("ok", result))
    remote.close()


class WorkerTraceback(Exception):
    """The traceback of an error raised in a worker process (a traceback does not pickle): the cause of the error raised here"""


#: Seconds a process polls a pipe before it blocks on it. A blocked process on a virtual machine can
#: wait long to be woken (its vCPU halted); between two steps the wait is short, so it polls
SPIN_SECONDS = 0.002


def _wait_for(remote: Connection) -> None:
    deadline = time.perf_counter() + SPIN_SECONDS
    while not remote.poll():
        if time.perf_counter() > deadline:
            remote.poll(None)
            return


def _sendable(error: Exception) -> tuple[Exception | None, str]:
    """``error`` (``None`` where it does not pickle) and its traceback's text"""
    text = "raised in a SplitVecEnv worker process:\n" + "".join(traceback.format_exception(error))
    try:
        pickle.loads(pickle.dumps(error))
    except Exception:
        return None, text
    return error, text


def _raise(sent: tuple[Exception | None, str]) -> None:
    error, text = sent
    raise (error if error is not None else RuntimeError(text)) from WorkerTraceback(text)


def _answer(envs: DummyVecEnv, command: str, data: Any) -> Any:
    if command == "step":
        return envs.step(data)
    if command == "reset":
        envs._seeds, envs._options = data
        return envs.reset(), envs.reset_infos
    if command == "get_attr":
        return envs.get_attr(*data)
    if command == "set_attr":
        return envs.set_attr(*data)
    if command == "env_method":
        name, args, kwargs, indices = data
        return envs.env_method(name, *args, indices=indices, **kwargs)
    if command == "env_is_wrapped":
        return envs.env_is_wrapped(*data)
    if command == "get_images":
        return envs.get_images()
    if command == "spaces":
        return envs.observation_space, envs.action_space, envs.metadata
    raise ValueError(f"unknown command {command!r}")


def _concatenate(parts: Sequence[VecEnvObs]) -> VecEnvObs:
    """The chunks' batched observations as one batch (arrays, or dicts or tuples of them)"""
    first = parts[0]
    if isinstance(first, dict):
        return {key: np.concatenate([part[key] for part in parts]) for key in first}  # type: ignore[call-overload]
    if isinstance(first, tuple):
        return tuple(np.concatenate([part[i] for part in parts]) for i in range(len(first)))  # type: ignore[index]
    return np.concatenate(parts)  # type: ignore[arg-type]


class SplitVecEnv(VecEnv):
    """
    A VecEnv whose envs are stepped in ``n_processes`` processes, each stepping its share of them
    in sequence; the first share steps in this process while the others step in worker processes.

    :param env_fns: Functions that build the envs, as for SB3's ``DummyVecEnv``
    :param n_processes: How many processes step the envs, this one included (at most ``len(env_fns)``);
        shares differ in size by at most one env, the first shares the larger
    :param start_method: The ``multiprocessing`` start method of the workers (default: ``forkserver``
        where available, else ``spawn``, as SB3's ``SubprocVecEnv``)
    """

    def __init__(self, env_fns: list[Callable[[], gym.Env]], n_processes: int = 2, start_method: str | None = None):
        if not isinstance(n_processes, int) or isinstance(n_processes, bool) or not 1 <= n_processes <= len(env_fns):
            raise ValueError(f"n_processes must be an int from 1 to the number of envs ({len(env_fns)}), got {n_processes!r}")
        bounds = np.cumsum([0] + [len(share) for share in np.array_split(np.arange(len(env_fns)), n_processes)])
        #: ``[start, stop)`` of each process's envs, this process's first
        self.shares = [(int(bounds[k]), int(bounds[k + 1])) for k in range(n_processes)]
        if start_method is None:
            start_method = "forkserver" if "forkserver" in mp.get_all_start_methods() else "spawn"
        context = mp.get_context(start_method)
        self.remotes: list[Connection] = []
        self.processes: list[Any] = []
        self.closed = False
        try:
            for start, stop in self.shares[1:]:
                remote, work_remote = context.Pipe()
                process = context.Process(  # type: ignore[attr-defined]
                    target=_serve, args=(work_remote, remote, CloudpickleWrapper(env_fns[start:stop])), daemon=True)
                process.start()
                work_remote.close()
                self.remotes.append(remote)
                self.processes.append(process)
            for remote in self.remotes:  # the workers build their envs while this process builds its own
                remote.send(("build", None))
            start, stop = self.shares[0]
            self.local = DummyVecEnv(env_fns[start:stop])
            self._gather()
            for observation_space, action_space, _ in self._ask_all("spaces", None):
                if observation_space != self.local.observation_space or action_space != self.local.action_space:
                    raise ValueError(f"the envs' spaces differ: {self.local.observation_space}, {self.local.action_space} "
                                     f"and {observation_space}, {action_space}")
        except BaseException:
            self._stop_workers()
            raise
        super().__init__(len(env_fns), self.local.observation_space, self.local.action_space)
        self.metadata = self.local.metadata

    # -- talking to the workers

    def _gather(self) -> list[Any]:
        """Each worker's answer to the command sent last; a worker's error is raised here"""
        answers = []
        for remote in self.remotes:
            _wait_for(remote)
            answers.append(remote.recv())
        errors = [payload for status, payload in answers if status == "error"]
        if errors:
            _raise(errors[0])
        return [payload for _, payload in answers]

    def _ask_all(self, command: str, data: Any) -> list[Any]:
        for remote in self.remotes:
            remote.send((command, data))
        return self._gather()

    def _by_share(self, indices: VecEnvIndices) -> tuple[list[int], list[tuple[int, list[int]]]]:
        """:return: the env indices asked for, and ``(share, its indices within it)`` for each share holding some"""
        wanted = list(self._get_indices(indices))
        if any(not 0 <= i < self.num_envs for i in wanted):
            raise IndexError(f"env indices {wanted} out of range for {self.num_envs} envs")
        targets = []
        for share, (start, stop) in enumerate(self.shares):
            local = [i - start for i in wanted if start <= i < stop]
            if local:
                targets.append((share, local))
        return wanted, targets

    def _call(self, indices: VecEnvIndices, command: str, local_call: Callable[[list[int]], Any],
              data: Callable[[list[int]], Any]) -> list[Any]:
        """Run a per-env command on the envs at ``indices``; :return: the results in the order of ``indices``"""
        wanted, targets = self._by_share(indices)
        for share, local in targets:
            if share > 0:
                self.remotes[share - 1].send((command, data(local)))
        answers: dict[int, Any] = {}
        errors = []
        for share, local in targets:
            try:
                if share == 0:
                    payload = local_call(local)
                else:
                    status, payload = self.remotes[share - 1].recv()
                    if status == "error":
                        _raise(payload)
            except Exception as error:  # (raised once every worker has answered)
                errors.append(error)
                continue
            start = self.shares[share][0]
            answers.update(zip((start + i for i in local), payload or [None] * len(local), strict=True))
        if errors:
            raise errors[0]
        return [answers[i] for i in wanted]

    # -- the VecEnv interface

    def step_async(self, actions: np.ndarray) -> None:
        for remote, (start, stop) in zip(self.remotes, self.shares[1:], strict=True):
            remote.send(("step", actions[start:stop]))
        start, stop = self.shares[0]
        self.local.step_async(actions[start:stop])

    def step_wait(self) -> VecEnvStepReturn:
        try:
            local = self.local.step_wait()
        except BaseException:
            self._gather()  # the workers' answers to this step, so that the next command reads its own
            raise
        parts = [local, *self._gather()]
        return (_concatenate([part[0] for part in parts]), np.concatenate([part[1] for part in parts]),
                np.concatenate([part[2] for part in parts]), [info for part in parts for info in part[3]])

    def reset(self) -> VecEnvObs:
        for remote, (start, stop) in zip(self.remotes, self.shares[1:], strict=True):
            remote.send(("reset", (self._seeds[start:stop], self._options[start:stop])))
        start, stop = self.shares[0]
        self.local._seeds, self.local._options = self._seeds[start:stop], self._options[start:stop]
        observations = [self.local.reset()]
        reset_infos = list(self.local.reset_infos)
        for observation, infos in self._gather():
            observations.append(observation)
            reset_infos.extend(infos)
        self.reset_infos = reset_infos
        self._reset_seeds()
        self._reset_options()
        return _concatenate(observations)

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        self.local.close()
        self._stop_workers()

    def _stop_workers(self) -> None:
        for remote in self.remotes:
            try:
                remote.send(("close", None))
                remote.recv()
            except (BrokenPipeError, EOFError, OSError):
                pass  # the worker is gone already
        for process in self.processes:
            process.join(timeout=10)
            if process.is_alive():
                process.terminate()
        for remote in self.remotes:
            remote.close()

    def get_images(self) -> Sequence[np.ndarray | None]:
        if self.render_mode != "rgb_array":
            warnings.warn(f"The render mode is {self.render_mode}, but this method assumes it is `rgb_array` to obtain images.")
            return [None] * self.num_envs
        return [*self.local.get_images(), *[image for images in self._ask_all("get_images", None) for image in images]]

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        return self._call(indices, "get_attr", lambda local: self.local.get_attr(attr_name, local),
                          lambda local: (attr_name, local))

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        self._call(indices, "set_attr", lambda local: self.local.set_attr(attr_name, value, local),
                   lambda local: (attr_name, value, local))

    def env_method(self, method_name: str, *method_args: Any, indices: VecEnvIndices = None, **method_kwargs: Any) -> list[Any]:
        return self._call(indices, "env_method",
                          lambda local: self.local.env_method(method_name, *method_args, indices=local, **method_kwargs),
                          lambda local: (method_name, method_args, method_kwargs, local))

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None) -> list[bool]:
        return self._call(indices, "env_is_wrapped", lambda local: self.local.env_is_wrapped(wrapper_class, local),
                          lambda local: (wrapper_class, local))
