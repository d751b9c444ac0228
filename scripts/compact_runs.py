"""
Turn the finished runs' working folders of benchmark folders into their compact records
(:mod:`sb3_pg.experiments.records`), check that nothing a summary or a plot reads is lost, and
remove the working folders::

    python scripts/compact_runs.py docs/benchmarks            # every benchmark folder below
    python scripts/compact_runs.py docs/benchmarks/mujoco --keep --skip sb3pg_trpo_Humanoid-v5

The check, per benchmark folder: its runs read from the working folders and read from the
records hold the same results, evaluations and kept progress columns (``nan`` where ``nan``),
and the learning-curve PNGs plotted from each (iterations and timesteps, per seed too) are the
same bytes. A folder that fails keeps its working folders. Unfinished runs (no ``result.json``:
a run in flight, a checkpoint to resume) are left as they are.
"""

import argparse
import shutil
import sys
import tempfile
from pathlib import Path

import numpy as np

from sb3_pg.experiments import records as run_records
from sb3_pg.experiments.plots import plot
from sb3_pg.experiments.summaries import run_from_folder


def finished_runs(bench: Path, skip: set[str]) -> list[Path]:
    """:return: the working folders ``runs/<folder>/<env>/seed<k>`` with a ``result.json``"""
    return sorted(path.parent for path in bench.glob("runs/*/*/seed*/result.json") if path.parents[2].name not in skip)


def same_run(full: dict, compact: dict) -> bool:
    """:return: whether the record holds everything of the working folder that is read"""
    if {k: v for k, v in full.items() if k != "progress"} != {k: v for k, v in compact.items() if k != "progress"}:
        return False
    kept = {k: v for k, v in full["progress"].items() if k in run_records.KEPT_COLUMNS}
    return kept.keys() == compact["progress"].keys() and all(
        np.array_equal(kept[k], compact["progress"][k], equal_nan=True) for k in kept)


def grouped(runs: list[tuple[Path, dict]]) -> dict[tuple[str, str], list[dict]]:
    by_config: dict[tuple[str, str], list[dict]] = {}
    for _, run in runs:
        by_config.setdefault((run["label"], run["env"]), []).append(run)
    return by_config


def plots_agree(full: dict, compact: dict) -> bool:
    """:return: whether every learning-curve PNG of the folder's runs is the same from both"""
    with tempfile.TemporaryDirectory() as a, tempfile.TemporaryDirectory() as b:
        for x_axis in ("iterations", "timesteps"):
            written_a = plot(Path(a), full, x_axis, True)
            written_b = plot(Path(b), compact, x_axis, True)
            if [p.name for p in written_a] != [p.name for p in written_b]:
                return False
            if any(pa.read_bytes() != pb.read_bytes() for pa, pb in zip(written_a, written_b, strict=True)):
                return False
    return True


def compact(bench: Path, skip: set[str], keep: bool) -> bool:
    """Record, check and (unless ``keep``) remove one benchmark folder's finished runs; :return: whether it checked out"""
    folders = finished_runs(bench, skip)
    if not folders:
        return True
    full = [(folder, run_from_folder(folder)) for folder in folders]
    for folder, run in full:
        config_folder, env, seed = folder.parents[1].name, folder.parent.name, int(folder.name.removeprefix("seed"))
        evaluation = run.get("evaluation")
        result = {k: v for k, v in run.items() if k not in ("progress", "evaluation")}
        run_records.add_record(bench, config_folder, run["label"], run["algo"], env, seed, result, evaluation, run["progress"])
    from_records = []
    for folder, _ in full:
        record = run_records.find_record(bench, folder.parents[1].name, folder.parent.name, int(folder.name.removeprefix("seed")))
        assert record is not None
        from_records.append((folder, run_records.as_run(record)))
    runs_ok = all(same_run(a, b) for (_, a), (_, b) in zip(full, from_records, strict=True))
    plots_ok = plots_agree(grouped(full), grouped(from_records))
    print(f"{bench}: {len(full)} runs, records {'equal' if runs_ok else 'DIFFER'}, plots {'equal' if plots_ok else 'DIFFER'}",
          flush=True)
    if runs_ok and plots_ok and not keep:
        for folder in folders:
            shutil.rmtree(folder)
        for path in sorted(bench.glob("runs/**/"), key=lambda p: len(p.parts), reverse=True):
            if path.is_dir() and not any(path.iterdir()):
                path.rmdir()
    return runs_ok and plots_ok


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("folders", nargs="+", type=Path, help="benchmark folders, or folders holding them")
    parser.add_argument("--skip", nargs="*", default=[], help="configuration folders (under runs/) to leave as they are")
    parser.add_argument("--keep", action="store_true", help="record and check, but keep the working folders")
    args = parser.parse_args()
    benches = sorted({path.parent for folder in args.folders for path in [*folder.glob("**/runs"), folder / "runs"]
                      if path.is_dir()})
    ok = [compact(bench, set(args.skip), args.keep) for bench in benches]
    sys.exit(0 if all(ok) else 1)


if __name__ == "__main__":
    main()
