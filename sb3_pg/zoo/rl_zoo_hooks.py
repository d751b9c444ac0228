"""
Every place sb3-pg swaps a module-level name of rl_zoo3, in one module, and why.

rl_zoo3's commands take no arguments for the classes and helpers they use: ``train()`` builds
``ExperimentManager`` itself, the manager builds ``EvalCallback`` / ``TrialEvalCallback``, and
``enjoy()`` calls ``get_model_path``, ``create_test_env`` and ``ALGOS[algo].load``. Each looks the
name up in its own module when it runs, so that lookup is the only hook there is: each context
manager here sets one such name for as long as it is open and puts rl_zoo3's back after. Nothing
else of sb3-pg writes to rl_zoo3's modules (``register`` adds entries to its public tables).
"""

import contextlib
import types
from collections.abc import Callable, Iterator
from typing import Any

from sb3_pg.zoo.config import UsageError


@contextlib.contextmanager
def swapped(module: Any, name: str, value: Any) -> Iterator[None]:
    """While open, ``module.name`` is ``value``; rl_zoo3's own after."""
    saved = getattr(module, name)
    setattr(module, name, value)
    try:
        yield
    finally:
        setattr(module, name, saved)


def experiment_manager(manager_class: type) -> contextlib.AbstractContextManager[None]:
    """While open, rl_zoo3's ``train()`` builds ``manager_class`` as its experiment manager."""
    import rl_zoo3.train

    return swapped(rl_zoo3.train, "ExperimentManager", manager_class)


@contextlib.contextmanager
def evaluation_callbacks(eval_callback: type, trial_eval_callback: type) -> Iterator[None]:
    """While open, rl_zoo3's experiment manager builds these evaluation callbacks (the masked ones, for a maskable algorithm)."""
    import rl_zoo3.exp_manager

    with swapped(rl_zoo3.exp_manager, "EvalCallback", eval_callback), \
            swapped(rl_zoo3.exp_manager, "TrialEvalCallback", trial_eval_callback):
        yield


def model_lookup_as_usage_error() -> contextlib.AbstractContextManager[None]:
    """While open, ``enjoy``'s "folder was not found" / "no model found" are a :class:`UsageError` (bad input, not a bug)."""
    import rl_zoo3.enjoy

    get_model_path = rl_zoo3.enjoy.get_model_path

    def lookup(*args: Any, **kwargs: Any) -> tuple[str, str, str]:
        try:
            return get_model_path(*args, **kwargs)
        except (ValueError, AssertionError) as error:
            raise UsageError(str(error) or type(error).__name__) from error

    return swapped(rl_zoo3.enjoy, "get_model_path", lookup)


@contextlib.contextmanager
def enjoy_loads(algo: str, wrap: Callable[[Any, Any], Any]) -> Iterator[None]:
    """
    While open, ``enjoy`` plays ``wrap(model, env)`` for ``algo``: the model it loads and the env
    it created for it (the masked player gives the model that env's masks at each step).
    """
    import rl_zoo3.enjoy

    envs: list[Any] = []
    algo_class = rl_zoo3.enjoy.ALGOS[algo]
    create_test_env = rl_zoo3.enjoy.create_test_env

    def create_and_keep(*args: Any, **kwargs: Any) -> Any:
        envs.append(create_test_env(*args, **kwargs))
        return envs[-1]

    loader = types.SimpleNamespace(load=lambda *args, **kwargs: wrap(algo_class.load(*args, **kwargs), envs[-1]))
    with swapped(rl_zoo3.enjoy, "create_test_env", create_and_keep):
        rl_zoo3.enjoy.ALGOS[algo] = loader  # type: ignore[assignment]  # enjoy calls only its load()
        try:
            yield
        finally:
            rl_zoo3.enjoy.ALGOS[algo] = algo_class
