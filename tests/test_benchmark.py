"""sb3-pg benchmark: run specs, resumability, the summary's numbers, the plots."""

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from sb3_pg.experiments.benchmark import main
from sb3_pg.experiments.specs import Spec, parse_spec, run_folder
from sb3_pg.experiments.summaries import summarize
from sb3_pg.zoo.config import UsageError


def test_parse_spec_forms():
    exp = parse_spec("table4.2-cartpole+gae_lambda=0.99")
    assert (exp.algo, exp.env) == ("sb3pg_trpo", "CartPole-v0")
    assert exp.train_args == ("--experiment", "table4.2-cartpole", "-params", "gae_lambda:0.99")
    pair = parse_spec("trpo:Pendulum-v1@my.yml+n_envs=1+gamma=0.9")
    assert (pair.algo, pair.env) == ("trpo", "Pendulum-v1")
    assert pair.train_args == ("--algo", "trpo", "--env", "Pendulum-v1", "-conf", "my.yml", "-params", "n_envs:1", "gamma:0.9")
    with pytest.raises(UsageError, match="neither an experiment name nor ALGO:ENV"):
        parse_spec("table4.2-cartpol")
    with pytest.raises(UsageError, match="must be key=value"):
        parse_spec("trpo:CartPole-v1+gamma")


def _run(label, env, seed, returns, steps_per_iteration=100, algo="sb3pg_trpo"):
    returns = np.asarray(returns, dtype=float)
    progress = {"rollout/ep_rew_mean": returns, "time/iterations": np.arange(1, len(returns) + 1),
                "time/total_timesteps": steps_per_iteration * np.arange(1, len(returns) + 1)}
    return dict(label=label, algo=algo, env=env, seed=seed, timesteps=int(progress["time/total_timesteps"][-1]), wall_time_s=10.0,
                fps=50.0, progress=progress)


def _bootstrap_interval(values, statistic, reps=20_000, seed=1):
    # The oracle: a percentile bootstrap written here, not rliable's
    rng = np.random.default_rng(seed)
    values = np.asarray(values, dtype=float)
    draws = [statistic(rng.choice(values, len(values))) for _ in range(reps)]
    return np.percentile(draws, 2.5), np.percentile(draws, 97.5)


def _iqm(values):
    # The middle half of the sorted values (n divisible by 4, or the trimmed mean of scipy's definition)
    values = np.sort(np.asarray(values, dtype=float))
    cut = int(0.25 * len(values))
    return values[cut:len(values) - cut].mean()


def test_summary_numbers(tmp_path):
    runs = {("a", "CartPole-v0"): [_run("a", "CartPole-v0", 0, [10, 196, 190]), _run("a", "CartPole-v0", 1, [10, 50, 200]),
                                   _run("a", "CartPole-v0", 2, [10, 20, 30])],
            ("b", "Pendulum-v1"): [_run("b", "Pendulum-v1", 0, [-900, -500])]}
    rows = {row["label"]: row for row in summarize(tmp_path, runs)}
    finals = np.array([190.0, 200.0, 30.0])
    # Three runs: the IQM trims nothing
    assert rows["a"]["final_return_mean"] == pytest.approx(finals.mean())
    assert rows["a"]["final_return_iqm"] == pytest.approx(finals.mean())
    low, high = _bootstrap_interval(finals, np.mean)
    assert rows["a"]["final_return_mean_low"] == pytest.approx(low, abs=4.0)
    assert rows["a"]["final_return_mean_high"] == pytest.approx(high, abs=4.0)
    # One run: the interval is the point
    assert rows["b"]["final_return_mean_low"] == rows["b"]["final_return_mean_high"] == -500.0
    # Solved = AverageReturn above 195 at some iteration: seed 0 at 200 steps, seed 1 at 300, seed 2 never
    assert rows["a"]["solved_fraction"] == pytest.approx(2 / 3)
    assert rows["a"]["timesteps_to_solve_mean"] == pytest.approx(250)
    assert rows["b"]["threshold"] is None and math.isnan(rows["b"]["solved_fraction"])
    table = (tmp_path / "summary.md").read_text()
    row_a = next(line for line in table.splitlines() if line.startswith("| a |"))
    cells = [c.strip() for c in row_a.strip("|").split("|")]
    assert cells[:3] == ["a", "CartPole-v0", "3"] and cells[3].startswith("140.0 [") and cells[4].startswith("140.0 [")
    assert cells[5:8] == ["190 200 30", "2/3 (> 195)", "250"]
    assert "| b | Pendulum-v1 | 1 | -500.0 [-500.0, -500.0] |" in table and "n/a" in table
    # The iteration at which each seed first passed the threshold (1-based), "-" for never
    assert rows["a"]["iterations_to_solve"] == "2 3 -" and "| 2 3 - |" in table
    assert (tmp_path / "summary.csv").read_text().startswith("label,env,seeds,final_return_iqm")


def test_iqm_and_its_interval_against_a_hand_bootstrap():
    from sb3_pg.experiments.statistics import interval_estimates

    values = [140.8, 48.9, 108.4, 88.6, 90.9, 95.7, 59.6, 95.4, 82.7, 166.5, 104.5, 92.9]
    estimates = interval_estimates(values)
    # The middle six of twelve
    assert estimates["iqm"] == pytest.approx(_iqm(values)) == pytest.approx(np.mean([88.6, 90.9, 92.9, 95.4, 95.7, 104.5]))
    assert estimates["mean"] == pytest.approx(np.mean(values))
    for key, statistic in (("iqm", _iqm), ("mean", np.mean)):
        # Two bootstraps of 2000 and 20000 resamples: endpoints within 2 (the intervals are 30 wide)
        low, high = _bootstrap_interval(values, statistic)
        assert estimates[f"{key}_low"] == pytest.approx(low, abs=2.0) and estimates[f"{key}_high"] == pytest.approx(high, abs=2.0)
    # The same records, the same interval; numpy's global random state left as it was
    np.random.seed(7)
    expected = np.random.rand()
    np.random.seed(7)
    assert interval_estimates(values) == estimates and np.random.rand() == expected
    # nan (a run with no evaluation) is left out
    assert interval_estimates([*values, float("nan")]) == estimates


def test_probability_of_improvement_and_the_verdict_rule():
    from sb3_pg.experiments.statistics import probability_of_improvement, verdict

    a, b = [5.0, 6.0, 7.0, 8.0, 9.0], [1.0, 2.0, 6.0, 3.0, 4.0]
    # The oracle: the share of pairs (x from a, y from b) with x > y, ties counted half
    pairs = [(x > y) + 0.5 * (x == y) for x in a for y in b]
    p, low, high = probability_of_improvement(a, b)
    assert p == pytest.approx(np.mean(pairs)) and low <= p <= high
    assert verdict(low, high) == "ahead"
    p, low, high = probability_of_improvement(b, a)
    assert p == pytest.approx(1 - np.mean(pairs)) and verdict(low, high) == "behind"
    p, low, high = probability_of_improvement([1.0, 3.0, 5.0, 7.0, 9.0], [2.0, 4.0, 6.0, 8.0, 10.0])
    assert p == pytest.approx(0.4) and low < 0.5 < high and verdict(low, high) == "level"
    assert verdict(0.5, 0.9) == "level" and verdict(0.51, 0.9) == "ahead" and verdict(0.1, 0.49) == "behind"
    assert verdict(1.0, 1.0, runs_each=2) == "too few runs"


def test_comparisons_table_and_csv(tmp_path):
    ours = [_run("ours", "Pendulum-v1", seed, [0, value]) for seed, value in enumerate([5.0, 6.0, 7.0, 8.0, 9.0])]
    theirs = [_run("theirs", "Pendulum-v1", seed, [0, value]) for seed, value in enumerate([1.0, 2.0, 6.0, 3.0, 4.0])]
    for run, value in zip(ours + theirs, [50, 60, 70, 80, 90, 55, 65, 75, 85, 95], strict=True):
        run["evaluation"] = {"mean_return": float(value)}
    summarize(tmp_path, {("ours", "Pendulum-v1"): ours, ("theirs", "Pendulum-v1"): theirs}, [("ours", "theirs")])
    table = (tmp_path / "summary.md").read_text()
    (line,) = [line for line in table.splitlines() if line.startswith("| ours | theirs |")]
    cells = [c.strip() for c in line.strip("|").split("|")]
    assert cells[2:4] == ["Pendulum-v1", "5 / 5"] and cells[4].startswith("0.94 [") and cells[5] == "ahead"
    # Evaluations interleaved: 0.4 of pairs, level
    assert cells[6].startswith("0.40 [") and cells[7] == "level"
    header, row = (tmp_path / "comparisons.csv").read_text().splitlines()
    assert header.startswith("first,second,env,") and row.startswith("ours,theirs,Pendulum-v1,5,5,0.94")


def test_mean_kl_is_read_where_each_library_logs_it(tmp_path):
    ours, contrib = _run("ours", "Pendulum-v1", 0, [1, 2, 3]), _run("theirs", "Pendulum-v1", 0, [1, 2, 3], algo="trpo")
    # SB3 writes each update's train/ values one row later (a final row for the last update)
    ours["progress"]["train/kl_divergence"] = np.array([np.nan, 0.01, 0.02])
    contrib["progress"]["train/kl_divergence_loss"] = np.array([np.nan, 0.003, 0.005])
    rows = {row["label"]: row for row in summarize(tmp_path, {("ours", "Pendulum-v1"): [ours],
                                                              ("theirs", "Pendulum-v1"): [contrib]})}
    assert rows["ours"]["mean_kl"] == pytest.approx(0.015)
    assert rows["theirs"]["mean_kl"] == pytest.approx(0.004)


@pytest.mark.e2e
def test_benchmark_runs_in_parallel_records_resumes_and_plots(tmp_path, capsys):
    from sb3_pg.experiments.records import KEPT_COLUMNS, find_record, record_path

    args = ["--runs", "sb3pg_vpg:CartPole-v1+n_envs=1+n_steps=128", "sb3pg_npg:CartPole-v1+n_envs=1+n_steps=128",
            "--seeds", "0", "-n", "256", "--n-jobs", "2", "--out", str(tmp_path), "--per-seed"]
    main(args)
    specs = [parse_spec(text) for text in args[1:3]]
    records = [find_record(tmp_path, spec.folder, spec.env, 0) for spec in specs]
    assert [r["result"]["timesteps"] for r in records] == [256, 256] and all(r["result"]["iterations"] == 2 for r in records)
    # Recorded: the kept progress columns only, the working folders gone
    assert "train/entropy" in records[1]["progress"] and set(records[1]["progress"]) <= set(KEPT_COLUMNS)
    assert len(records[1]["progress"]["time/iterations"]) == 3  # two iterations and the last update's row
    assert not (tmp_path / "runs").exists() or not any((tmp_path / "runs").rglob("*.csv"))
    assert (tmp_path / "CartPole-v1_iterations.png").stat().st_size > 10_000
    assert (tmp_path / "CartPole-v1_iterations_per_seed.png").is_file()

    # Recorded runs are not run again; one missing from its record is
    done = record_path(tmp_path, specs[0].folder, specs[0].env)
    stamp = done.stat().st_mtime_ns
    record_path(tmp_path, specs[1].folder, specs[1].env).unlink()
    capsys.readouterr()
    main(args)
    out = capsys.readouterr().out
    assert done.stat().st_mtime_ns == stamp
    assert "done sb3pg_npg" in out and "done sb3pg_vpg" not in out
    assert find_record(tmp_path, specs[1].folder, specs[1].env, 0) is not None


@pytest.mark.e2e
def test_keep_runs_keeps_the_working_folders(tmp_path):
    spec = "sb3pg_npg:CartPole-v1+n_envs=1+n_steps=128"
    main(["--runs", spec, "--seeds", "0", "-n", "256", "--out", str(tmp_path), "--keep-runs"])
    folder = run_folder(tmp_path, parse_spec(spec), 0)
    assert list(folder.glob("zoo/*/*/*.monitor.csv")) and (folder / "result.json").exists()
    header = next(iter(folder.glob("zoo/*/*/progress.csv"))).read_text().splitlines()[0]
    assert "train/cg_iterations" in header and "train/entropy" in header and "train/explained_variance" in header


@pytest.mark.e2e
def test_a_record_reproduces_the_working_folders_summary_and_plots_bit_for_bit(tmp_path):
    # The same runs summarised and plotted from their working folders, then from their records alone
    args = ["--runs", "sb3pg_trpo:CartPole-v1+n_envs=1+n_steps=128", "sb3pg_vpg:CartPole-v1+n_envs=1+n_steps=128",
            "--seeds", "0", "1", "-n", "384", "--n-jobs", "2", "--per-seed", "--x-axis", "timesteps",
            "--compare", "sb3pg_trpo:CartPole-v1+n_envs=1+n_steps=128", "sb3pg_vpg:CartPole-v1+n_envs=1+n_steps=128"]
    import shutil

    from sb3_pg.experiments.plots import plot
    from sb3_pg.experiments.summaries import collect

    full, compact = tmp_path / "full" / "bench", tmp_path / "compact" / "bench"  # one name: the title
    main([*args, "--out", str(compact), "--keep-runs"])  # trains, records, keeps the working folders
    shutil.copytree(compact / "runs", full / "runs")
    runs = collect(full, [parse_spec(args[1]), parse_spec(args[2])], [0, 1])  # no records there: the folders
    assert all("progress" in r and "train/cg_iterations" in r["progress"] for r in runs[(args[1], "CartPole-v1")])
    summarize(full, runs, [(args[1], args[2])])
    plot(full, runs, "timesteps", True)
    shutil.rmtree(compact / "runs")
    main([*args, "--out", str(compact), "--summarize-only"])  # from the records alone
    outputs = ["summary.md", "summary.csv", "comparisons.csv", "CartPole-v1_timesteps.png", "CartPole-v1_timesteps_per_seed.png"]
    for name in outputs:
        assert (compact / name).read_bytes() == (full / name).read_bytes(), name


@pytest.mark.e2e
def test_failed_run_is_reported_and_left_out(tmp_path, capsys):
    spec = "sb3pg_trpo:CartPole-v1+target_kl=-1"
    with pytest.raises(UsageError, match="no finished runs"):
        main(["--runs", spec, "--seeds", "0", "-n", "64", "--out", str(tmp_path)])
    out = capsys.readouterr().out
    # The cause on the console, not only in the run's stdout.txt: the command's one-line error and its last lines
    assert "FAILED" in out and "sb3-pg: error:" in out and "target_kl must be" in out and "the last lines of" in out, out
    assert not (run_folder(tmp_path, parse_spec(spec), 0) / "result.json").exists()


@pytest.mark.e2e
def test_a_budget_rounded_up_to_whole_batches_says_so(tmp_path, capsys):
    main(["--runs", "sb3pg_vpg:CartPole-v1+n_envs=1+n_steps=128", "--seeds", "0", "-n", "200", "--out", str(tmp_path)])
    out = capsys.readouterr().out
    assert "256 steps (-n 200 rounded up to whole batches of 128 steps)" in out, out


def test_spec_folder_is_a_safe_name():
    assert Spec("trpo:Pendulum-v1@a/b.yml+x=1", "trpo", "Pendulum-v1", ()).folder == "trpo_Pendulum-v1_a_b.yml_x=1"


def test_speed_pair_starts_from_the_same_weights_and_times_every_phase():
    import torch as th

    from sb3_pg.experiments.speed.phases import build_pair, iteration_times

    ours, theirs = build_pair("Pendulum-v1", 64, [8, 8])
    for mine, contrib in zip(ours.policy.state_dict().values(), theirs.policy.state_dict().values(), strict=True):
        assert th.equal(mine, contrib)
    assert ours.target_kl == theirs.target_kl * 1 and ours.value_fitter == "adam" and ours.batch_size == theirs.batch_size
    times = iteration_times("CartPole-v1", 64, 1, [8])
    # The phases are timed inside the one train() they are parts of, and the floor's loop holds
    # both the env step and the actor's forward
    assert times["ours_train"] >= times["ours_policy_step"] + times["ours_value_fit"] > 0
    assert 0 < times["env_step"] < times["floor"] and 0 < times["actor"] < times["floor"]


def test_speed_at_an_entry_translates_it_for_sb3_contrib_and_times_every_phase():
    import torch as th

    from sb3_pg import TRPO
    from sb3_pg.experiments.speed.entries import contrib_arguments, contrib_defaults, entry_times

    model = TRPO("MlpPolicy", "Pendulum-v1", target_kl=0.02, cg_damping=0.3, value_fitter="adam", value_target="lambda_return",
                 n_steps=64, batch_size=32, n_critic_updates=3)
    arguments = contrib_arguments(model)
    # sb3-contrib's KL is the mean over action dimensions (Pendulum: one), ours their sum
    assert arguments["target_kl"] == 0.02 and arguments["cg_damping"] == 0.3
    assert arguments["n_steps"] == 64 and arguments["batch_size"] == 32 and arguments["n_critic_updates"] == 3
    assert contrib_defaults("HalfCheetah-v5")["target_kl"] == pytest.approx(0.06)  # 6 action dimensions
    with pytest.raises(ValueError, match="value_fitter='adam'"):
        contrib_arguments(TRPO("MlpPolicy", "Pendulum-v1", n_steps=64))
    times = entry_times("sb3pg_trpo", "CartPole-v1", 1, overrides=dict(n_envs=1, n_steps=64, batch_size=64,
                                                                          n_critic_updates=2))
    assert times["n_envs"] == 1 and times["n_steps"] == 64
    # Each phase inside the run it is part of, all positive; the env-only floor below every rollout
    assert times["sequential_rollout"] > times["batch_pass"] > 0 and times["gae"] > 0
    # The three phases are timed inside the train() call they are part of (medians of sums need not order)
    assert times["train_other"] >= 0 and times["sequential_train"] > times["policy_step"] > 0
    assert 0 < times["env_only"] < min(times["sequential_rollout"], times["ours_rollout"], times["contrib_rollout"])
    # (medians of their own: with a 2-epoch critic the two are too close to order)
    assert times["contrib_train"] > 0 and times["contrib_policy_step"] > 0
    assert th.get_num_threads() == 1


def test_speed_times_episode_batches_per_env_step():
    from sb3_pg.experiments.speed.phases import episode_times

    times = episode_times("CartPole-v1", 4, 5, 1)
    assert times["ours"] > 0 and times["sb3"] > 0
    # 4 envs, 5 episodes: the envs whose second episode was not counted step on, discarded
    assert 0 < times["discarded"] < 1


def test_series_aligns_train_values_with_their_iteration():
    from sb3_pg.experiments.progress import series

    nan = float("nan")
    # Rows as SB3 writes them for 3 iterations plus sb3-pg's final dump of the last update
    progress = {"time/iterations": np.array([1, 2, 3, nan]), "rollout/ep_rew_mean": np.array([10, 20, 30, nan]),
                "train/kl_divergence": np.array([nan, 0.1, 0.2, 0.3])}
    assert series(progress, "rollout/ep_rew_mean").tolist() == [10, 20, 30]
    assert series(progress, "train/kl_divergence").tolist() == [0.1, 0.2, 0.3]
    assert np.isnan(series(progress, "train/entropy")).all() and len(series(progress, "train/entropy")) == 3
    # Without the final row (sb3-contrib) the last update is missing
    contrib = {key: value[:3] for key, value in progress.items()}
    assert series(contrib, "train/kl_divergence")[:2].tolist() == [0.1, 0.2]
    assert np.isnan(series(contrib, "train/kl_divergence")[2])


def test_algos_times_envs_with_a_config_folder(tmp_path, monkeypatch):
    import sb3_pg.experiments.benchmark as benchmark

    (tmp_path / "conf").mkdir()
    (tmp_path / "conf" / "trpo.yml").write_text("CartPole-v1:\n  n_timesteps: 100\n  policy: MlpPolicy\n")
    seen = []
    monkeypatch.setattr(benchmark, "run_one", lambda out, spec, seed, n, *rest: seen.append((spec.label, seed)))
    with pytest.raises(UsageError, match="no finished runs"):
        main(["--algos", "sb3pg_trpo", "trpo", "--envs", "CartPole-v1", "Pendulum-v1", "--conf-dir", str(tmp_path / "conf"),
              "--seeds", "0", "1", "--out", str(tmp_path / "out")])
    conf = tmp_path / "conf" / "trpo.yml"
    labels = {label for label, _ in seen}
    assert labels == {"sb3pg_trpo:CartPole-v1", f"trpo:CartPole-v1@{conf}", "sb3pg_trpo:Pendulum-v1", f"trpo:Pendulum-v1@{conf}"}
    assert len(seen) == 8
    with pytest.raises(UsageError, match="go together"):
        main(["--algos", "trpo", "--out", str(tmp_path / "out")])


@pytest.mark.e2e
def test_evaluation_of_a_recurrent_run_on_an_rl_zoo_env(tmp_path):
    # rl-zoo registers its own envs (the velocity-free ones) in the process that imports it: the
    # benchmark's evaluation needs them in its own process too (a fresh one here, as a user runs it)
    import pickle

    import rl_zoo3.import_envs  # noqa: F401  (this process's oracle makes the env too)
    from rl_zoo3.utils import ALGOS

    from sb3_pg.zoo import register

    spec = "sb3pg_vpg_lstm:CartPoleNoVel-v1+n_envs=1+n_steps=64"
    done = subprocess.run([sys.executable, "-m", "sb3_pg", "benchmark", "--runs", spec, "--seeds", "3", "-n", "128",
                           "--out", str(tmp_path), "--eval-episodes", "3", "--keep-runs"],
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    parsed = parse_spec(spec)
    folder = run_folder(tmp_path, parsed, 3)
    evaluation = json.loads((folder / "evaluation.json").read_text())
    register()
    (model_path,) = folder.glob(f"zoo/*/*/{parsed.env}.zip")
    model = ALGOS[parsed.algo].load(model_path, device="cpu")
    obs_rms = pickle.loads((model_path.parent / parsed.env / "vecnormalize.pkl").read_bytes()).obs_rms
    # The LSTM states carried through each episode and reset at its start
    expected = _manual_returns(model, parsed.env, 10_000 + 3, 3, obs_rms, recurrent=True)
    np.testing.assert_allclose(evaluation["returns"], expected, rtol=1e-5)


def _manual_returns(model, env_id, seed, n_episodes, obs_rms=None, clip_obs=10.0, epsilon=1e-8, rescaled=False,
                    recurrent=False):
    # An independent evaluation: a plain gymnasium loop, the VecEnv's seeding (seed, then no reseed)
    import gymnasium as gym

    env = gym.make(env_id)
    returns = []
    for episode in range(n_episodes):
        obs, _ = env.reset(seed=seed if episode == 0 else None)
        total, done, state, start = 0.0, False, None, True
        while not done:
            if obs_rms is not None:
                obs = np.clip((obs - obs_rms.mean) / np.sqrt(obs_rms.var + epsilon), -clip_obs, clip_obs).astype(np.float32)
            if recurrent:
                action, state = model.predict(obs, state=state, episode_start=np.array([start]), deterministic=True)
                start = False
            else:
                action, _ = model.predict(obs, deterministic=True)
            if rescaled:  # from the model's [-1, 1] to the env's box
                low, high = env.action_space.low, env.action_space.high
                action = low + (np.asarray(action) + 1.0) * 0.5 * (high - low)
            obs, reward, terminated, truncated, _ = env.step(action)
            total += float(reward)
            done = terminated or truncated
        returns.append(total)
    return returns


RESCALED = "+env_wrapper={'gymnasium.wrappers.RescaleAction': {'min_action': -1.0, 'max_action': 1.0}}"


@pytest.mark.parametrize("spec", ["sb3pg_trpo:CartPole-v1+n_envs=1+n_steps=64",
                                  "trpo:Pendulum-v1+n_envs=1+n_steps=64+normalize=True",
                                  "sb3pg_trpo:Pendulum-v1+n_envs=1+n_steps=64" + RESCALED])
@pytest.mark.e2e
def test_evaluation_of_the_final_policy(tmp_path, spec):
    import pickle

    from rl_zoo3.utils import ALGOS

    from sb3_pg.experiments.records import find_record, record_path
    from sb3_pg.zoo import register

    main(["--runs", spec, "--seeds", "3", "-n", "128", "--out", str(tmp_path), "--eval-episodes", "3", "--keep-runs"])
    parsed = parse_spec(spec)
    folder = run_folder(tmp_path, parsed, 3)
    evaluation = json.loads((folder / "evaluation.json").read_text())
    assert find_record(tmp_path, parsed.folder, parsed.env, 3)["evaluation"] == evaluation
    register()
    (model_path,) = folder.glob(f"zoo/*/*/{parsed.env}.zip")
    model = ALGOS[parsed.algo].load(model_path, device="cpu")
    stats = model_path.parent / parsed.env / "vecnormalize.pkl"
    obs_rms = pickle.loads(stats.read_bytes()).obs_rms if "normalize" in spec else None
    assert stats.exists() == ("normalize" in spec)
    # A run trained through rl-zoo's env_wrapper is evaluated through it: here its actions in [-1, 1], scaled to the box
    expected = _manual_returns(model, parsed.env, 10_000 + 3, 3, obs_rms, rescaled="RescaleAction" in spec)
    np.testing.assert_allclose(evaluation["returns"], expected, rtol=1e-5)
    assert evaluation["mean_return"] == pytest.approx(np.mean(expected))
    table = (tmp_path / "summary.md").read_text()
    mean = f"{np.mean(expected):.1f}"
    assert "deterministic evaluation" in table and f"| {mean} [{mean}, {mean}] | {mean} [{mean}, {mean}] (1) |" in table
    # Like a run, a recorded evaluation is not repeated
    stamp = record_path(tmp_path, parsed.folder, parsed.env).stat().st_mtime_ns
    main(["--runs", spec, "--seeds", "3", "-n", "128", "--out", str(tmp_path), "--eval-episodes", "3"])
    assert record_path(tmp_path, parsed.folder, parsed.env).stat().st_mtime_ns == stamp


def test_plot_keeps_each_configurations_colour_in_every_panel(tmp_path, monkeypatch):
    """A configuration without a diagnostic (sb3-contrib logs no entropy) must not shift the others' colours."""
    from matplotlib.colors import to_hex

    from sb3_pg.experiments import plots as benchmark_plots

    without_kl = _run("a", "CartPole-v1", 0, [10, 20, 30])
    with_kl = _run("b", "CartPole-v1", 0, [15, 25, 35])
    with_kl["progress"]["train/kl_divergence"] = np.array([np.nan, 0.01, 0.02, 0.03])
    colours = {}

    def record(plt, fig, path):
        for ax in fig.axes:
            for line in ax.get_lines():
                if line.get_label().startswith(("a ", "b ")):
                    colours[(ax.get_title(), line.get_label()[0])] = to_hex(line.get_color())
        plt.close(fig)
        return path

    monkeypatch.setattr(benchmark_plots, "save_png", record)
    benchmark_plots.plot(tmp_path, {("a", "CartPole-v1"): [without_kl], ("b", "CartPole-v1"): [with_kl]}, "timesteps", False)
    returns = "CartPole-v1: AverageReturn"
    assert colours[(returns, "a")] != colours[(returns, "b")]
    assert colours[("kl_divergence", "b")] == colours[(returns, "b")]
    assert ("kl_divergence", "a") not in colours


def test_a_committed_folder_is_remade_bit_for_bit_from_its_records(tmp_path):
    # docs/benchmarks/lunarlander as scripts/summaries.sh makes it, from a copy of its records alone
    import shutil
    from pathlib import Path

    committed = Path(__file__).resolve().parent.parent / "docs" / "benchmarks" / "lunarlander"
    out = tmp_path / "lunarlander"
    shutil.copytree(committed / "data", out / "data")
    main(["--summarize-only", "--out", str(out), "--per-seed", "--compare", "table4.3-lunarlander", "table4.2-lunarlander"])
    made = sorted(p.name for p in out.iterdir() if p.is_file())
    assert made == sorted(p.name for p in committed.iterdir() if p.is_file())
    for name in made:
        assert (out / name).read_bytes() == (committed / name).read_bytes(), name


def test_normalised_aggregates_and_profiles_against_hand_counts():
    from sb3_pg.experiments.statistics import aggregate_estimates, normalized, performance_profiles

    # Two configurations, 4 runs x 2 tasks, normalised by (random, reference) per task
    raw = {"a": np.array([[10.0, 200.0], [20.0, 400.0], [30.0, 600.0], [40.0, 800.0]]),
           "b": np.array([[0.0, 100.0], [10.0, 100.0], [10.0, 300.0], [20.0, 500.0]])}
    low, high = np.array([0.0, 100.0]), np.array([40.0, 900.0])
    scores = {name: normalized(values, low, high) for name, values in raw.items()}
    assert scores["a"][:, 0].tolist() == [0.25, 0.5, 0.75, 1.0] and scores["a"][0, 1] == pytest.approx(0.125)
    points, intervals = aggregate_estimates(scores)
    flat = np.sort(scores["a"].ravel())
    # median, IQM (the middle four of eight), mean, optimality gap (the mean shortfall below 1)
    expected = [np.median(flat), flat[2:6].mean(), flat.mean(), np.mean(np.maximum(1 - flat, 0))]
    assert points["a"] == pytest.approx(expected)
    assert np.all(intervals["a"][0] <= points["a"] + 1e-12) and np.all(points["a"] <= intervals["a"][1] + 1e-12)
    taus = np.array([0.0, 0.3, 0.6, 1.0])
    profiles, _ = performance_profiles(scores, taus)
    assert profiles["b"] == pytest.approx([np.mean(scores["b"] > tau) for tau in taus])


def test_best_point_of_the_mean_curve_is_tianshous_metric_on_our_curves():
    from sb3_pg.experiments.statistics import best_point_of_mean_curve

    # Two seeds on the same 1000-step grid: one rises then falls, the other rises; their mean peaks at 600 steps
    up_down = _run("a", "X", 0, [0, 10, 20, 30, 40, 50, 60, 50, 40, 30], steps_per_iteration=100)
    rising = _run("a", "X", 1, [0, 2, 4, 6, 8, 10, 12, 14, 16, 18], steps_per_iteration=100)
    mean = (np.array([0, 10, 20, 30, 40, 50, 60, 50, 40, 30]) + np.array([0, 2, 4, 6, 8, 10, 12, 14, 16, 18])) / 2
    assert best_point_of_mean_curve([up_down, rising], end=1000, points=10) == pytest.approx(mean.max())


def test_timesteps_to_reach_a_target_is_the_first_point_of_the_iqm_curve():
    from sb3_pg.experiments.statistics import timesteps_to_reach

    # Four seeds on a 1000-step grid (100 steps an iteration): the IQM of four is the mean of the middle two
    curves = [[0, 10, 20, 30, 40, 50, 60, 70, 80, 90], [0, 0, 0, 0, 0, 0, 0, 0, 0, 0],
              [5, 15, 25, 35, 45, 55, 65, 75, 85, 95], [100, 100, 100, 100, 100, 100, 100, 100, 100, 100]]
    found = [_run("a", "X", seed, returns, steps_per_iteration=100) for seed, returns in enumerate(curves)]
    middle = np.sort(np.array(curves, dtype=float), axis=0)[1:3].mean(axis=0)  # the IQM at each point, by hand
    target = 40.0
    expected = 100 * (int(np.flatnonzero(middle >= target)[0]) + 1)
    assert timesteps_to_reach(found, target, end=1000, points=10) == expected == 500  # 42.5 at the fifth point
    assert np.isnan(timesteps_to_reach(found, 1000.0, end=1000, points=10))


def test_solved_is_one_rule_above_the_env_specs_threshold(tmp_path):
    # The thesis's rule, "greater than", in every table: exactly at the threshold is not solved
    from sb3_pg.envs.masked import REWARD_THRESHOLDS, register_masked_envs
    from sb3_pg.experiments.summaries import reached_threshold, solved_threshold

    assert reached_threshold(np.array([0.4, 0.5, 0.51]), 0.5).tolist() == [False, False, True]
    register_masked_envs()
    assert {env: solved_threshold(env) for env in REWARD_THRESHOLDS} == REWARD_THRESHOLDS
    assert solved_threshold("CartPole-v0") == 195.0 and solved_threshold("CartPole-v1") == 475.0
    # The summary counts a run at exactly 195 as not solved, one above as solved
    runs = {("flat", "CartPole-v0"): [_run("flat", "CartPole-v0", 0, [100.0, 195.0, 195.0])],
            ("above", "CartPole-v0"): [_run("above", "CartPole-v0", 0, [100.0, 195.0, 195.5])]}
    rows = {row["label"]: row for row in summarize(tmp_path, runs)}
    assert rows["flat"]["solved_fraction"] == 0.0 and rows["above"]["solved_fraction"] == 1.0


def test_a_summary_knows_rl_zoos_own_tasks_in_a_fresh_process():
    # The summary of a benchmark of rl-zoo's velocity-free tasks runs where rl_zoo3 has not registered them yet
    done = subprocess.run([sys.executable, "-c", "from sb3_pg.experiments.summaries import solved_threshold; "
                           "print(solved_threshold('CartPoleNoVel-v1'))"], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-1500:]
    assert done.stdout.strip() == "None"  # rl_zoo3 registers them without a reward threshold
