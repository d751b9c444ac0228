"""What a new user sees: the main job's short report and the commands it names, plot_train without a display."""

import os
import shlex
import subprocess
import sys

import pytest

# Whole commands in subprocesses, as a user types them: with the docs check
pytestmark = pytest.mark.e2e


def _sb3_pg(args, cwd, **env):
    done = subprocess.run([sys.executable, "-m", "sb3_pg", *args], cwd=cwd, capture_output=True, text=True, timeout=600,
                          env={**os.environ, **env})
    return done.returncode, done.stdout + done.stderr


def test_the_main_job_reports_in_a_few_lines_and_its_next_commands_work(tmp_path):
    # The embedded default with a small budget (the README's runs it whole: its docs check)
    code, output = _sb3_pg(["-n", "4000", "--eval-freq", "2000"], tmp_path)
    assert code == 0, output[-3000:]
    lines = output.splitlines()
    assert len(lines) <= 60, output
    # No logger table (--verbose 2 has them), one line per evaluation, the closing block
    assert "policy_loss" not in output and "Default hyperparameters" not in output
    assert sum(line.startswith("eval at step ") for line in lines) == 2, output
    assert "Trained sb3pg_trpo on CartPole-v0: 4000 steps in" in output and "mean return" in output
    assert "Saved to logs/sb3pg_trpo/CartPole-v0_1/CartPole-v0.zip" in output
    commands = {line.split(":", 1)[0].strip(): line.split(":", 1)[1].strip() for line in lines if line.startswith("  ")
                and line.split(":", 1)[1].strip().startswith("sb3-pg ")}
    assert set(commands) == {"watch it", "plot it", "train it more"}, commands
    # Each command it names runs as printed (enjoy without rendering and short; plot_train on a
    # machine without a display saves its PNG and says where)
    code, played = _sb3_pg([*shlex.split(commands["watch it"])[1:], "--no-render", "-n", "300"], tmp_path)
    assert code == 0 and "Mean reward" in played, played[-2000:]
    code, plotted = _sb3_pg(shlex.split(commands["plot it"])[1:], tmp_path, MPLBACKEND="Agg")
    assert code == 0 and "saved the plot to logs/plot_train_CartPole-v0.png (no display" in plotted, plotted[-2000:]
    assert (tmp_path / "logs" / "plot_train_CartPole-v0.png").stat().st_size > 10_000
    code, plotted = _sb3_pg([*shlex.split(commands["plot it"])[1:], "--out", "curve.png"], tmp_path)
    assert code == 0 and "saved the plot to curve.png" in plotted and (tmp_path / "curve.png").stat().st_size > 10_000
    code, trained = _sb3_pg([*shlex.split(commands["train it more"])[1:], "-n", "2000", "--verbose", "0"], tmp_path)
    assert code == 0 and "Trained sb3pg_trpo on CartPole-v0" in trained, trained[-2000:]


def test_verbose_2_keeps_rl_zoos_tables_and_evaluation_lines(tmp_path):
    code, output = _sb3_pg(["-n", "2000", "--eval-freq", "2000", "--verbose", "2"], tmp_path)
    assert code == 0, output[-3000:]
    assert "policy_loss" in output and "Eval num_timesteps=2000" in output
