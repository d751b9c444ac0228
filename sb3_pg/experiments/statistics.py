"""
The benchmark's statistics, computed with ``rliable`` (Agarwal et al., NeurIPS 2021): the
interquartile mean (IQM) and the mean of a configuration's runs with 95% stratified-bootstrap
confidence intervals, and the probability that one configuration's run beats another's with
its own interval.

One rule turns an interval into a verdict word (:func:`verdict`): A is **ahead** of B where the
whole 95% interval of P(A > B) lies above 0.5, **behind** where it lies below, and **level**
otherwise; with fewer than :data:`MIN_RUNS_FOR_VERDICT` runs on a side, **too few runs** (two
runs each that happen to be ordered give an interval of one point). With 5 seeds a side the
interval is wide: "level" means the runs do not decide.

Every interval is a percentile bootstrap of :data:`BOOTSTRAP_REPS` resamples from a fixed random
state, so a summary is the same on every run of the same records. With fewer than 4 runs the IQM
trims nothing and equals the mean.
"""

import warnings
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from sb3_pg.experiments.progress import series

#: Bootstrap resamples per interval (rliable's default for performance profiles)
BOOTSTRAP_REPS = 2000
CONFIDENCE = 0.95
#: Runs a side below which no verdict is given
MIN_RUNS_FOR_VERDICT = 3
#: The random state each interval starts from
BOOTSTRAP_SEED = 0


def _rliable():
    # rliable (and its arch, pandas) only where statistics are asked for
    from rliable import library, metrics

    return library, metrics


def _random_state() -> np.random.RandomState:
    return np.random.RandomState(BOOTSTRAP_SEED)


def _seeded(function: Callable[..., Any], *args: Any, **kwargs: Any) -> Any:
    """``function`` with numpy's global random state at :data:`BOOTSTRAP_SEED`, restored after"""
    # rliable's stratified bootstrap draws its indices from numpy's global state, not from the
    # random_state it is given (which arch's independent bootstrap uses); arch warns that the
    # RandomState argument will become a Generator one: rliable passes it so
    state = np.random.get_state()
    np.random.seed(BOOTSTRAP_SEED)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", FutureWarning)
            return function(*args, **kwargs)
    finally:
        np.random.set_state(state)


def _scores(values: Sequence[float]) -> np.ndarray:
    # rliable's layout: runs x tasks (one task here)
    scores = np.asarray(values, dtype=float)
    return scores[~np.isnan(scores)].reshape(-1, 1)


def interval_estimates(values: Sequence[float]) -> dict[str, float]:
    """
    :param values: one score per run (``nan`` ignored)
    :return: ``iqm``, ``iqm_low``, ``iqm_high``, ``mean``, ``mean_low``, ``mean_high`` (``nan``
        with no run; the interval collapses to the point with one)
    """
    scores = _scores(values)
    keys = ("iqm", "iqm_low", "iqm_high", "mean", "mean_low", "mean_high")
    if len(scores) == 0:
        return dict.fromkeys(keys, float("nan"))
    library, metrics = _rliable()
    point, interval = _seeded(
        library.get_interval_estimates, {"x": scores}, lambda s: np.array([metrics.aggregate_iqm(s), metrics.aggregate_mean(s)]),
        reps=BOOTSTRAP_REPS, confidence_interval_size=CONFIDENCE, random_state=_random_state())
    (iqm, mean), ((iqm_low, mean_low), (iqm_high, mean_high)) = point["x"], interval["x"]
    return dict(iqm=float(iqm), iqm_low=float(iqm_low), iqm_high=float(iqm_high),
                mean=float(mean), mean_low=float(mean_low), mean_high=float(mean_high))


def probability_of_improvement(first: Sequence[float], second: Sequence[float]) -> tuple[float, float, float]:
    """
    :return: P(a run of ``first`` scores above one of ``second``; ties count half) and its 95%
        interval, from independent resamples of each side's runs (``nan`` if a side has none)
    """
    x, y = _scores(first), _scores(second)
    if len(x) == 0 or len(y) == 0:
        return float("nan"), float("nan"), float("nan")
    library, metrics = _rliable()
    point, interval = _seeded(
        library.get_interval_estimates, {"pair": (x, y)}, metrics.probability_of_improvement,
        reps=BOOTSTRAP_REPS, confidence_interval_size=CONFIDENCE, random_state=_random_state())
    low, high = np.ravel(interval["pair"])
    return float(point["pair"]), float(low), float(high)


def verdict(low: float, high: float, runs_each: int = MIN_RUNS_FOR_VERDICT) -> str:
    """
    :param runs_each: the fewer of the two sides' runs
    :return: the verdict word of a 95% interval of P(A > B): ``ahead``, ``behind``, ``level``, or
        ``too few runs``
    """
    if runs_each < MIN_RUNS_FOR_VERDICT:
        return "too few runs"
    if low > 0.5:
        return "ahead"
    if high < 0.5:
        return "behind"
    return "level"


def format_interval(point: float, low: float, high: float, digits: int = 1) -> str:
    """:return: ``point [low, high]``, or ``-`` for no value"""
    if np.isnan(point):
        return "-"
    return f"{point:.{digits}f} [{low:.{digits}f}, {high:.{digits}f}]"


def iqm_text(values: Sequence[float], digits: int = 1) -> str:
    """:return: the runs' IQM with its 95% interval as ``iqm [low, high]`` (``-`` for no run)"""
    estimate = interval_estimates(values)
    return format_interval(estimate["iqm"], estimate["iqm_low"], estimate["iqm_high"], digits)


def comparison(first: Sequence[float], second: Sequence[float]) -> dict[str, Any]:
    """
    :return: ``p``, ``low``, ``high`` (:func:`probability_of_improvement`) and ``verdict``
        (:func:`verdict`, on the runs each side has a value for; ``""`` where a side has none)
    """
    p, low, high = probability_of_improvement(first, second)
    runs_each = min(int(np.sum(~np.isnan(np.asarray(first, dtype=float)))),
                    int(np.sum(~np.isnan(np.asarray(second, dtype=float)))))
    return dict(p=p, low=low, high=high, verdict="" if np.isnan(p) else verdict(low, high, runs_each))


def normalized(scores: np.ndarray, low: np.ndarray, high: np.ndarray) -> np.ndarray:
    """:return: ``(scores - low) / (high - low)`` per task (the last axis): 0 at ``low``, 1 at ``high``"""
    return (np.asarray(scores, dtype=float) - low) / (high - low)


def aggregate_estimates(score_dict: dict[str, np.ndarray]) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """
    :param score_dict: per configuration, normalised scores, runs x tasks
    :return: rliable's point estimates and 95% stratified-bootstrap intervals of the median, IQM,
        mean and optimality gap over runs and tasks
    """
    library, metrics = _rliable()

    def aggregates(scores: np.ndarray) -> np.ndarray:
        return np.array([metrics.aggregate_median(scores), metrics.aggregate_iqm(scores),
                         metrics.aggregate_mean(scores), metrics.aggregate_optimality_gap(scores)])

    return _seeded(library.get_interval_estimates, score_dict, aggregates, reps=BOOTSTRAP_REPS,
                                          confidence_interval_size=CONFIDENCE, random_state=_random_state())


def performance_profiles(score_dict: dict[str, np.ndarray], taus: np.ndarray) -> tuple[dict, dict]:
    """:return: rliable's score-distribution profiles (fraction of runs above each tau) and their 95% intervals"""
    library, _ = _rliable()
    return _seeded(library.create_performance_profile, score_dict, taus, reps=BOOTSTRAP_REPS,
                    confidence_interval_size=CONFIDENCE)


AGGREGATE_NAMES = ["Median", "IQM", "Mean", "Optimality Gap"]


def curves_on_grid(found: list[dict], end: float = 1_000_000, points: int = 200) -> tuple[np.ndarray, np.ndarray]:
    """
    :param found: The runs (each with its ``progress`` columns)
    :param end: The last timestep of the grid
    :param points: Grid points in ``(0, end]``
    :return: the grid, and each run's AverageReturn interpolated onto it (runs x points; ``nan``
        before a run's first episode ended)
    """
    grid = np.linspace(0, end, points + 1)[1:]
    curves = []
    for run in found:
        x, y = series(run["progress"], "time/total_timesteps"), series(run["progress"], "rollout/ep_rew_mean")
        ok = ~np.isnan(y)
        curves.append(np.interp(grid, x[ok], y[ok], left=np.nan))
    return grid, np.array(curves)


def best_point_of_mean_curve(found: list[dict], end: float = 1_000_000, points: int = 200) -> float:
    """
    Tianshou's published metric on our curves: the seeds' AverageReturn interpolated onto a grid of
    timesteps up to ``end``, averaged over the seeds, and the highest point of that mean curve.

    :param found: The runs (each with its ``progress`` columns)
    :param end: The last timestep of the grid
    :param points: Grid points in ``(0, end]``
    :return: the highest point of the mean curve
    """
    _, curves = curves_on_grid(found, end, points)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # grid points before any seed's first episode
        return float(np.nanmax(np.nanmean(curves, axis=0)))


def timesteps_to_reach(found: list[dict], target: float, end: float = 1_000_000, points: int = 200) -> float:
    """
    :param found: The runs (each with its ``progress`` columns)
    :param target: A return, e.g. another configuration's final IQM
    :param end: The last timestep of the grid
    :param points: Grid points in ``(0, end]``
    :return: the first grid timestep at which the IQM over the runs of their interpolated AverageReturn
        reaches ``target`` (``nan``: never within ``end``; with fewer than 4 runs the IQM is their mean)
    """
    grid, curves = curves_on_grid(found, end, points)
    reached = [step for step, column in zip(grid, curves.T, strict=True)
               if not np.isnan(column).any() and _iqm_of(column) >= target]
    return float(reached[0]) if reached else float("nan")


def _iqm_of(values: np.ndarray) -> float:
    # The interquartile mean as rliable computes it (the mean of the middle half; of all, below 4 values)
    _, metrics = _rliable()
    return float(metrics.aggregate_iqm(values.reshape(-1, 1)))
