import importlib.metadata
import subprocess
import sys
from pathlib import Path

import pytest
import torch as th

REPO = Path(__file__).resolve().parent.parent


@pytest.fixture(autouse=True)
def _one_thread():
    # Reproducible and fast on a small CPU machine
    th.set_num_threads(1)


@pytest.fixture(scope="session")
def built_package(tmp_path_factory) -> tuple[Path, Path]:
    """:return: the sdist and the wheel of this checkout, built once for the whole test run (``python -m build``)"""
    try:  # the distribution, not an import: setuptools' build/ folder at the root imports as "build"
        importlib.metadata.version("build")
    except importlib.metadata.PackageNotFoundError:
        pytest.skip("needs the build package (the tests extra)")
    out = tmp_path_factory.mktemp("dist")
    built = subprocess.run([sys.executable, "-m", "build", "--sdist", "--wheel", "--outdir", str(out), str(REPO)],
                           capture_output=True, text=True, timeout=600)
    assert built.returncode == 0, built.stdout[-2000:] + built.stderr[-2000:]
    (sdist,) = out.glob("*.tar.gz")
    (wheel,) = out.glob("*.whl")
    return sdist, wheel
