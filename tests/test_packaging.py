"""What an install gives: the sb3-pg command without the zoo extra, the lower bounds CI tests."""

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def _missing_zoo_extra_code() -> str:
    # In a venv without the zoo extra the modules are really absent; elsewhere the command runs
    # with them made unimportable (None in sys.modules: import raises ImportError)
    return "import sys; sys.modules['rl_zoo3'] = sys.modules['yaml'] = None; from sb3_pg.cli import main; main()"


@pytest.mark.parametrize("command", [["experiments"], ["train", "--algo", "sb3pg_trpo"], []])
def test_the_command_without_the_zoo_extra_names_it(command):
    result = subprocess.run([sys.executable, "-c", _missing_zoo_extra_code(), *command], capture_output=True, text=True,
                            timeout=120)
    assert result.returncode == 2, result.stderr[-2000:]
    assert result.stderr.startswith('sb3-pg: error: the sb3-pg command needs the zoo extra: pip install -e ".[zoo]" in the '
                                    'sb3-pg checkout')
    assert "rl_zoo3" in result.stderr and "yaml" in result.stderr and result.stderr.count("\n") == 1


def test_lowest_versions_are_the_lower_bounds():
    result = subprocess.run([sys.executable, str(ROOT / "scripts" / "lowest_versions.py"), "extra", "sb3-contrib"],
                            capture_output=True, text=True, check=True)
    pins = dict(pin.split("==") for pin in result.stdout.split())
    # FloatSchedule, which the algorithms import, first exists in stable-baselines3 2.7.0
    assert pins["stable-baselines3"] == "2.7.0" and pins["sb3-contrib"] == "2.7.0"
    assert {"gymnasium", "torch", "numpy", "tensorboard", "tqdm", "rich"} <= set(pins)


def test_benchmark_ray_without_ray_names_the_extra(tmp_path):
    pytest.importorskip("rl_zoo3")  # the command's own extra first (the lowest-versions step has none)
    code = ("import sys; sys.modules['ray'] = None; from sb3_pg.cli import main; "
            f"main(['benchmark', '--ray', 'auto', '--runs', 'sb3pg_trpo:CartPole-v1', '--out', {str(tmp_path)!r}])")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert result.returncode == 2
    assert result.stderr == ('sb3-pg: error: --ray needs Ray: pip install "ray>=2.61" (or pip install -e ".[ray]" in the sb3-pg '
                             'checkout)\n')


@pytest.mark.e2e
def test_the_sdist_and_the_wheel_carry_no_benchmark_data(built_package):
    # docs/benchmarks/ (the run records, summaries and PNGs) stays in the repository
    import tarfile
    import zipfile

    sdist, wheel = built_package
    with tarfile.open(sdist) as archive:
        sdist_names = archive.getnames()
    wheel_names = zipfile.ZipFile(wheel).namelist()
    for names in (sdist_names, wheel_names):
        assert not [n for n in names if "docs/" in n or n.endswith((".runs.gz", ".png", ".csv"))]
    assert "sb3_pg/experiments/records.py" in wheel_names and "sb3_pg/zoo_hyperparams/sb3pg_trpo.yml" in wheel_names
