"""
Learning-curve PNGs of ``sb3-pg benchmark`` in the thesis's style: per env, the AverageReturn
and the update diagnostics, mean +- 1 standard error over seeds, one colour per configuration;
optionally each seed's curve.
"""

import math
import warnings
from pathlib import Path

import numpy as np

from sb3_pg.experiments.progress import DIAGNOSTICS, series
from sb3_pg.experiments.summaries import solved_threshold


def _curve_matrix(results: list[dict], key: str, x_axis: str) -> tuple[np.ndarray, np.ndarray]:
    # Seeds on one x grid: iterations are shared as they are; timesteps are interpolated
    if x_axis == "iterations":
        n = min(len(series(r["progress"], key)) for r in results)
        return np.arange(1, n + 1), np.array([series(r["progress"], key)[:n] for r in results])
    end = min(series(r["progress"], "time/total_timesteps")[-1] for r in results)
    grid = np.linspace(0, end, 200)
    ys = []
    for r in results:
        x, y = series(r["progress"], "time/total_timesteps"), series(r["progress"], key)
        ok = ~np.isnan(y)
        ys.append(np.interp(grid, x[ok], y[ok], left=np.nan) if ok.any() else np.full_like(grid, np.nan))
    return grid, np.array(ys)


def plot(out: Path, runs: dict[tuple[str, str], list[dict]], x_axis: str, per_seed: bool) -> list[Path]:
    """Mean +- 1 standard error over seeds, one line per configuration; per-seed panels if asked."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written = []
    for env in sorted({env for _, env in runs}):
        labelled = [(label, results) for (label, e), results in runs.items() if e == env]
        keys = ["rollout/ep_rew_mean"] + [k for k in DIAGNOSTICS if any(k in r["progress"] for _, rs in labelled for r in rs)]
        n_cols = min(3, len(keys))
        n_rows = math.ceil(len(keys) / n_cols)
        fig, axes = plt.subplots(n_rows, n_cols, figsize=(5.0 * n_cols, 3.8 * n_rows), squeeze=False)
        for ax in axes.flat[len(keys):]:
            ax.axis("off")
        # More axes than keys: the spare ones were switched off above
        for ax, key in zip(axes.flat, keys, strict=False):
            # One colour per configuration in every panel, also where a configuration lacks a key
            for index, (label, results) in enumerate(labelled):
                usable = [r for r in results if key in r["progress"]]
                if not usable:
                    continue
                x, ys = _curve_matrix(usable, key, x_axis)
                counts = np.sum(~np.isnan(ys), axis=0)
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", RuntimeWarning)  # iterations no seed has a value for yet
                    mean = np.where(counts == len(ys), np.nanmean(ys, axis=0), np.nan)  # only where every seed has one
                    se = np.nanstd(ys, axis=0, ddof=1) / np.sqrt(counts) if len(ys) > 1 else 0 * mean
                colour = f"C{index % 10}"
                ax.plot(x, mean, color=colour, label=f"{label} ({len(usable)})")
                ax.fill_between(x, mean - se, mean + se, color=colour, alpha=0.25)
            threshold = solved_threshold(env)
            if key == "rollout/ep_rew_mean" and threshold is not None:
                ax.axhline(threshold, color="grey", linestyle=":", linewidth=1)
            ax.set_title(key.split("/")[1] if key != "rollout/ep_rew_mean" else f"{env}: AverageReturn", fontsize=9)
            ax.set_xlabel(x_axis)
        axes[0][0].legend(fontsize=7)
        written.append(save_png(plt, fig, out / f"{env}_{x_axis}.png"))
        if per_seed:
            fig, axes = plt.subplots(1, len(labelled), figsize=(4.2 * len(labelled), 3.4), squeeze=False, sharey=True)
            for ax, (label, results) in zip(axes[0], labelled, strict=True):
                for r in sorted(results, key=lambda r: r["seed"]):
                    x, ys = _curve_matrix([r], "rollout/ep_rew_mean", x_axis)
                    ax.plot(x, ys[0], linewidth=1, label=f"seed {r['seed']}")
                ax.set_title(label, fontsize=8)
                ax.set_xlabel(x_axis)
            axes[0][0].set_ylabel("AverageReturn")
            axes[0][0].legend(fontsize=6)
            written.append(save_png(plt, fig, out / f"{env}_{x_axis}_per_seed.png"))
    return written


def save_png(plt, fig, path: Path, laid_out: bool = False) -> Path:
    """
    Save and close ``fig`` as a 256-colour PNG at ``path``; :return: the path

    :param laid_out: the figure has its own layout (rliable's): cropped to what it draws instead
    """
    import io

    from PIL import Image

    if not laid_out:
        fig.tight_layout()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=110, bbox_inches="tight" if laid_out else None)
    plt.close(fig)
    # A 256-colour palette: a third of the bytes of matplotlib's RGBA for the same lines and bands
    # (the benchmark folders are committed); Pillow's median cut is deterministic
    Image.open(buffer).convert("RGB").quantize(256).save(path, optimize=True)
    return path
