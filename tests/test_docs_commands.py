"""
The docs check: every command block of README.md and docs/*.md marked runnable (an HTML comment
``<!-- runnable -->`` on the line before the fence) runs as written, in order, in a fresh clone of
this repository with the venv the README's install block makes there; a Python block runs with
that venv's Python. A block fails the check with a non-zero exit. The exit code and time of each
are printed (``pytest -s``).

End to end (it installs the package and trains): ``pytest -m e2e``, a step of its own in ``.ci/run``.
"""

import re
import shutil
import subprocess
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.e2e

ROOT = Path(__file__).resolve().parents[1]
MARK = "<!-- runnable -->"
FENCE = re.compile(r"^```(\w+)\s*$")


def runnable_blocks(path: Path) -> list[tuple[str, str, int]]:
    """:return: ``(language, code, line)`` of each block of ``path`` marked runnable, in order"""
    lines = path.read_text().splitlines()
    blocks = []
    for i, line in enumerate(lines):
        if line.strip() != MARK:
            continue
        opening = FENCE.match(lines[i + 1]) if i + 1 < len(lines) else None
        if opening is None:
            raise AssertionError(f"{path}:{i + 1}: {MARK} must be followed by a fenced block")
        end = next(j for j in range(i + 2, len(lines)) if lines[j].startswith("```"))
        blocks.append((opening.group(1), "\n".join(lines[i + 2 : end]), i + 2))
    return blocks


def _in_order(root: Path) -> list[tuple[str, str, str]]:
    """:return: ``(where, language, code)`` of each runnable block, the README's install block first (the rest run in its venv)"""
    blocks = [(f"{path.relative_to(root)}:{line}", language, code)
              for path in [root / "README.md", *sorted((root / "docs").glob("*.md"))]
              for language, code, line in runnable_blocks(path)]
    install = [block for block in blocks if block[2].startswith("python3 -m venv .venv")]
    assert len(install) == 1, "one runnable install block in the README"
    return install + [block for block in blocks if block is not install[0]]


def test_the_marked_blocks_are_found():
    blocks = _in_order(ROOT)
    assert blocks[0][0].startswith("README.md:") and len(blocks) >= 5


def test_every_runnable_block_of_the_docs_runs_in_a_fresh_clone(tmp_path):
    clone = tmp_path / "clone"
    subprocess.run(["git", "clone", "-q", str(ROOT), str(clone)], check=True, timeout=120)
    report = []
    for where, language, code in _in_order(clone):
        if language == "python":
            (clone / "block.py").write_text(code)
            command = ". .venv/bin/activate && python block.py"
        else:
            command = code if code.startswith("python3 -m venv") else f". .venv/bin/activate\n{code}"
        started = time.time()
        done = subprocess.run(["bash", "-e", "-c", command], cwd=clone, capture_output=True, text=True, timeout=1800)
        report.append(f"{where}: exit {done.returncode}, {time.time() - started:.0f} s")
        print(report[-1], flush=True)
        assert done.returncode == 0, f"{where} failed:\n{code}\n{(done.stdout + done.stderr)[-4000:]}"
    print("\n".join(report))
    shutil.rmtree(clone / ".venv", ignore_errors=True)
