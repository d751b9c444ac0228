"""
The critic's fit of batch ``k`` run in a worker process while batch ``k + 1`` is collected.

The batched rollout samples with the actor alone and needs the critic only after its last step
(for the batch's values and the timeout bootstraps), so the fit of batch ``k`` can run during
the steps of batch ``k + 1`` and give the same numbers as fitting first. The fit runs in a
process forked from the training process (a copy of the policy; a thread would share the
interpreter lock with the rollout, whose Python it then slows as much as it saves: measured in
docs/benchmarks.md). Each fit sends the policy's state, the critic optimizer's state and the
batch, and the reply brings the fitted critic and optimizer state, which
:meth:`OverlappedCriticFit.result` copies into the model: until then the model's critic stays
the one the advantages of batch ``k`` were computed with, so anything that reads the model
during the rollout (a callback, an evaluation) sees one consistent critic, never one half fitted.

Exact where the policy's forward is neither random nor stateful in training mode (no dropout,
no batch norm: :func:`overlap_blocker`): the worker runs the same kernels, with the same number
of torch threads, on the same numbers (sent as numpy arrays, bit for bit), and the Adam fit's
shuffles are drawn before it starts (:class:`~sb3_pg.common.critic.CriticBatch`).
"""

import multiprocessing
import os
import pickle
import traceback
from collections.abc import Callable
from multiprocessing.connection import Connection
from typing import Any

import numpy as np
import torch as th
from stable_baselines3.common.policies import ActorCriticPolicy
from torch import nn

from sb3_pg.common.critic import CriticBatch, CriticFit
from sb3_pg.common.policy_parts import critic_parameters
from sb3_pg.common.schedules import as_schedule

#: Modules whose forward in training mode draws random numbers or updates running statistics
MODE_DEPENDENT_MODULES: tuple[type[nn.Module], ...] = (nn.modules.dropout._DropoutNd, nn.modules.batchnorm._NormBase)


def overlap_blocker(policy: ActorCriticPolicy, batched_rollout: bool) -> str | None:
    """
    :param policy: The actor-critic policy
    :param batched_rollout: Whether the rollout samples with the actor alone
    :return: why fitting the critic during the next rollout would not give the sequential
        result, or ``None`` where it does (whether its worker can run is :func:`worker_blocker`'s
        question, asked at each fit)
    """
    if not batched_rollout:
        return "batched_rollout=False runs the policy's critic at every step of the rollout"
    for name, module in policy.named_modules():
        if isinstance(module, MODE_DEPENDENT_MODULES):
            return (f"the policy's {name or 'module'} is a {type(module).__name__}, random or stateful in training mode, "
                    f"so a fit beside the rollout would not repeat the sequential result")
    return None


def worker_blocker() -> str | None:
    """:return: why the fit's worker process cannot be forked here and now, or ``None`` where it can"""
    if "fork" not in multiprocessing.get_all_start_methods():
        return "the fit's worker process is forked, and this platform cannot fork"
    if multiprocessing.current_process().daemon:
        return "this is a daemonic process (a multiprocessing pool's worker), which may not start the fit's worker process"
    if th.get_num_threads() != 1:
        # A forked child cannot use the parent's OpenMP thread pool (it would hang), and fewer
        # threads than the parent's may sum in another order
        return (f"torch runs {th.get_num_threads()} threads (the worker process is forked, which needs one: "
                f"torch.set_num_threads(1), as rl-zoo's --num-threads 1)")
    return None


def _map_leaves(value: Any, leaf: type, convert: Callable[[Any], Any]) -> Any:
    """:return: ``value`` with each ``leaf`` inside its dicts, lists, tuples and :class:`CriticBatch` fields converted"""
    if isinstance(value, leaf):
        return convert(value)
    if isinstance(value, dict):
        return {key: _map_leaves(item, leaf, convert) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return type(value)(_map_leaves(item, leaf, convert) for item in value)
    if isinstance(value, CriticBatch):
        return CriticBatch(**{key: _map_leaves(item, leaf, convert) for key, item in vars(value).items()})
    return value


def to_arrays(value: Any) -> Any:
    """:return: ``value`` with each tensor replaced by a numpy copy (pickled fast, and bit for bit)"""
    return _map_leaves(value, th.Tensor, lambda tensor: _Array(tensor.detach().cpu().numpy().copy()))


def to_tensors(value: Any) -> Any:
    """The inverse of :func:`to_arrays`."""
    return _map_leaves(value, _Array, lambda array: th.from_numpy(array.array))


class _Array:
    """A tensor's values on the way between the processes (a marker: numpy arrays stay arrays)."""

    def __init__(self, array: np.ndarray):
        self.array = array


def _send(connection: Connection, message: Any) -> None:
    connection.send_bytes(pickle.dumps(to_arrays(message), protocol=pickle.HIGHEST_PROTOCOL))


def _receive(connection: Connection) -> Any:
    return to_tensors(pickle.loads(connection.recv_bytes()))


def _serve(connection: Connection, policy: ActorCriticPolicy, value_fitter: str, n_updates: int) -> None:
    """The worker: fit the (forked) policy's critic to each batch it is sent, until told to stop or the pipe closes."""
    try:
        _fit_each(connection, policy, value_fitter, n_updates)
    finally:
        # Without Python's exit: it would flush streams whose locks a thread of the parent may
        # have held when it forked (a progress bar's)
        os._exit(0)


def _fit_each(connection: Connection, policy: ActorCriticPolicy, value_fitter: str, n_updates: int) -> None:
    fit = CriticFit(policy, value_fitter, 1.0 if value_fitter == "adam" else None, n_updates)
    while True:
        try:
            job = _receive(connection)
        except EOFError:  # the training process ended
            return
        if job is None:
            return
        state, optimizer_state, learning_rate, batch = job
        try:
            policy.load_state_dict(state)
            policy.set_training_mode(True)
            fit.optimizer.load_state_dict(optimizer_state)
            if learning_rate is not None:
                fit.learning_rate_schedule = as_schedule(learning_rate)  # the rate the model's schedule gives now
            logs = fit.fit_batch(batch)
            reply: tuple = ("fitted", [p.detach() for p in critic_parameters(policy)], fit.optimizer.state_dict(), logs)
        except Exception:  # sent back, raised in the training process
            reply = ("failed", traceback.format_exc())
        _send(connection, reply)


class OverlappedCriticFit:
    """
    One critic fit at a time in a worker process forked from this one.

    :param policy: The model's policy (its critic receives each fit's result)
    :param critic_fit: The model's :class:`~sb3_pg.common.critic.CriticFit` (its optimizer
        receives the fitted state); the worker fits with the same settings
    """

    def __init__(self, policy: ActorCriticPolicy, critic_fit: CriticFit):
        self.policy = policy
        self.critic_fit = critic_fit
        self._process: Any = None
        self._connection: Connection | None = None
        self._pending = False

    @property
    def pending(self) -> bool:
        """Whether a fit was submitted and its result not yet taken."""
        return self._pending

    def _worker(self) -> Connection:
        if self._connection is None:
            context = multiprocessing.get_context("fork")
            mine, theirs = context.Pipe()
            fit = self.critic_fit
            # The action distribution stays here: a value fit never reads it
            self._process = context.Process(target=_serve, name="sb3pg-critic-fit", daemon=True,
                                            args=(theirs, self.policy, fit.value_fitter, fit.n_updates))
            self._process.start()
            theirs.close()
            self._connection = mine
        return self._connection

    def submit(self, batch: CriticBatch) -> bool:
        """
        Start fitting the critic to ``batch`` from the model's current critic and optimizer state.

        :return: whether it started; ``False`` where the worker cannot run now (:func:`worker_blocker`):
            then fit it here
        """
        if self._pending:
            raise RuntimeError("a critic fit is already running: take its result first")
        if self._connection is None and worker_blocker() is not None:
            return False
        schedule = self.critic_fit.learning_rate_schedule
        learning_rate = schedule(batch.progress_remaining) if schedule is not None else None
        # The actor too: a shared features extractor is read by the critic's forward
        _send(self._worker(), (self.policy.state_dict(), self.critic_fit.optimizer.state_dict(), learning_rate, batch))
        self._pending = True
        return True

    def result(self) -> dict[str, Any] | None:
        """
        Wait for the running fit, copy its critic and optimizer state into the model's.

        :return: the fit's logs (as :meth:`CriticFit.fit` returns them), ``None`` where none was running
        :raises RuntimeError: where the fit failed (with the worker's traceback) or the worker died
        """
        if not self._pending:
            return None
        self._pending = False
        assert self._connection is not None
        try:
            reply = _receive(self._connection)
        except EOFError as error:
            self.close()
            raise RuntimeError("the critic fit's worker process ended before it replied") from error
        if reply[0] == "failed":
            raise RuntimeError(f"the critic fit failed in its worker process:\n{reply[1]}")
        _, fitted, optimizer_state, logs = reply
        with th.no_grad():
            for mine, values in zip(critic_parameters(self.policy), fitted, strict=True):
                mine.copy_(values)
        self.critic_fit.optimizer.load_state_dict(optimizer_state)
        return logs

    def close(self) -> None:
        """Stop the worker process (call :meth:`result` first: a fit not taken is lost)."""
        if self._connection is not None:
            try:
                _send(self._connection, None)
            except OSError:  # it has ended already
                pass
            self._connection.close()
        if self._process is not None:
            self._process.join(timeout=10)
            if self._process.is_alive():
                self._process.kill()
                self._process.join()
        self._process, self._connection, self._pending = None, None, False
