"""
Run command blocks of the README and docs/ as written, each in a fresh clone of this checkout with
this Python's venv, and print each one's exit code and time (issue 37's list; the blocks marked
``<!-- runnable -->`` run in CI through tests/test_docs_commands.py)::

    python scripts/run_doc_blocks.py README.md:152 docs/trpo.md:45

A block is named by its file and the line of its opening fence. A Python block runs as a script.
"""

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def block(clone: Path, where: str) -> tuple[str, str]:
    """:return: the language and code of the fenced block opening at ``FILE:LINE``"""
    name, line = where.rsplit(":", 1)
    lines = (clone / name).read_text().splitlines()
    opening = lines[int(line) - 1]
    if not opening.startswith("```"):
        raise SystemExit(f"{where}: not a fence: {opening!r}")
    end = next(k for k in range(int(line), len(lines)) if lines[k].startswith("```"))
    return opening[3:].strip(), "\n".join(lines[int(line) : end])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("blocks", nargs="+", metavar="FILE:LINE")
    parser.add_argument("--show", type=int, default=0, metavar="N", help="print the last N lines of each passing block's output")
    args = parser.parse_args()
    activate = f". {Path(sys.executable).parent / 'activate'}"
    with tempfile.TemporaryDirectory() as folder:
        clone = Path(folder) / "clone"
        subprocess.run(["git", "clone", "-q", str(ROOT), str(clone)], check=True)
        for where in args.blocks:
            language, code = block(clone, where)
            if language == "python":
                (clone / "block.py").write_text(code)
                command = f"{activate} && python block.py"
            else:
                command = f"{activate}\n{code}"
            started = time.time()
            done = subprocess.run(["bash", "-e", "-c", command], cwd=clone, capture_output=True, text=True)
            print(f"{where} ({language}): exit {done.returncode}, {time.time() - started:.0f} s", flush=True)
            if done.returncode:
                print("    " + (done.stdout + done.stderr)[-1500:].replace("\n", "\n    "), flush=True)
            elif args.show:  # what a user sees at its end
                print("    " + "\n    ".join(done.stdout.splitlines()[-args.show:]), flush=True)


if __name__ == "__main__":
    main()
