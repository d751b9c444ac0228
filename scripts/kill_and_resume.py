"""
Kill a benchmark run with SIGKILL once its checkpoint has passed a given step, resume it with the
same command, and record what the kill cost (issue 20's check)::

    python scripts/kill_and_resume.py --out docs/benchmarks/resume --kill-after 500000 \\
        -- --runs sb3pg_trpo:Hopper-v5 --seeds 0 --x-axis timesteps --eval-episodes 10 --checkpoint-freq 100000

Writes ``<out>/kill_and_resume.json``: the checkpoint the run resumed from, the last row written
before the kill, the rows and timesteps after the resume.
"""

import argparse
import csv
import itertools
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path


def _rows(progress: Path) -> list[dict]:
    with open(progress, newline="") as f:
        return list(csv.DictReader(f))


def _logged(rows: list[dict]) -> list[tuple[int, int]]:
    return [(int(r["time/iterations"]), int(float(r["time/total_timesteps"]))) for r in rows if r["time/iterations"]]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--kill-after", type=int, required=True, help="kill once the checkpoint has at least this many steps")
    own, benchmark_args = sys.argv[1 : sys.argv.index("--")], sys.argv[sys.argv.index("--") + 1 :]
    args = parser.parse_args(own)
    # --keep-runs: the resumed run's logs are read below
    command = [sys.executable, "-m", "sb3_pg", "benchmark", *benchmark_args, "--out", str(args.out), "--keep-runs"]
    first = subprocess.Popen(command, start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    pointer = None
    while first.poll() is None:
        found = list(args.out.glob("runs/*/*/seed*/zoo/*/*/checkpoint.json"))
        if found and json.loads(found[0].read_text())["num_timesteps"] >= args.kill_after:
            pointer = found[0]
            break
        time.sleep(1)
    if pointer is None:
        raise SystemExit("the run ended before its checkpoint reached --kill-after")
    time.sleep(20)  # into the next stretch of work, which the kill then loses
    os.killpg(first.pid, signal.SIGKILL)
    first.wait()
    run = pointer.parent
    checkpoint = json.loads(pointer.read_text())["num_timesteps"]
    before = _logged(_rows(run / "progress.csv"))
    resumed = subprocess.run(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    rows = _rows(run / "progress.csv")
    after = _logged(rows)
    record = {
        "command": " ".join(command[1:]),
        "checkpoint_timesteps": checkpoint,
        "last_row_before_kill": {"iteration": before[-1][0], "timesteps": before[-1][1]},
        "rows_before_kill": len(before),
        "steps_lost_at_least": before[-1][1] - checkpoint,
        "rows_after_resume": len(after),
        "iterations_consecutive": [i for i, _ in after] == list(range(1, len(after) + 1)),
        "timesteps_strictly_increasing": all(b > a for (_, a), (_, b) in itertools.pairwise(after)),
        "final_timesteps": after[-1][1],
        "final_average_return": float([r["rollout/ep_rew_mean"] for r in rows if r["rollout/ep_rew_mean"]][-1]),
        "resume_exit_code": resumed.returncode,
    }
    (args.out / "kill_and_resume.json").write_text(json.dumps(record, indent=1))
    print(json.dumps(record, indent=1))


if __name__ == "__main__":
    main()
