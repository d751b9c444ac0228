"""sb3-pg benchmark: run specs, resumability, the summary's numbers, the plots."""

import json
import math

import numpy as np
import pytest

from sb3_pg.zoo.benchmark import Spec, main, parse_spec, run_folder, summarize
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


def test_summary_numbers(tmp_path):
    runs = {("a", "CartPole-v0"): [_run("a", "CartPole-v0", 0, [10, 196, 190]), _run("a", "CartPole-v0", 1, [10, 50, 200]),
                                   _run("a", "CartPole-v0", 2, [10, 20, 30])],
            ("b", "Pendulum-v1"): [_run("b", "Pendulum-v1", 0, [-900, -500])]}
    rows = {row["label"]: row for row in summarize(tmp_path, runs)}
    finals = np.array([190.0, 200.0, 30.0])
    assert rows["a"]["final_return_mean"] == pytest.approx(finals.mean())
    assert rows["a"]["final_return_se"] == pytest.approx(finals.std(ddof=1) / math.sqrt(3))
    # Solved = AverageReturn above 195 at some iteration: seed 0 at 200 steps, seed 1 at 300, seed 2 never
    assert rows["a"]["solved_fraction"] == pytest.approx(2 / 3)
    assert rows["a"]["timesteps_to_solve_mean"] == pytest.approx(250)
    assert rows["b"]["threshold"] is None and math.isnan(rows["b"]["solved_fraction"])
    table = (tmp_path / "summary.md").read_text()
    assert "| a | CartPole-v0 | 3 | 140.0 +- 55.1 | 190 200 30 | 2/3 (> 195) | 250 |" in table
    assert "| b | Pendulum-v1 | 1 | -500.0 +- nan |" in table and "n/a" in table
    # The iteration at which each seed first passed the threshold (1-based), "-" for never
    assert rows["a"]["iterations_to_solve"] == "2 3 -" and "| 2 3 - |" in table
    assert (tmp_path / "summary.csv").read_text().startswith("label,env,seeds,final_return_mean")


def test_mean_kl_is_read_where_each_library_logs_it(tmp_path):
    ours, contrib = _run("ours", "Pendulum-v1", 0, [1, 2, 3]), _run("theirs", "Pendulum-v1", 0, [1, 2, 3], algo="trpo")
    # SB3 writes each update's train/ values one row later (a final row for the last update)
    ours["progress"]["train/kl_divergence"] = np.array([np.nan, 0.01, 0.02])
    contrib["progress"]["train/kl_divergence_loss"] = np.array([np.nan, 0.003, 0.005])
    rows = {row["label"]: row for row in summarize(tmp_path, {("ours", "Pendulum-v1"): [ours],
                                                              ("theirs", "Pendulum-v1"): [contrib]})}
    assert rows["ours"]["mean_kl"] == pytest.approx(0.015)
    assert rows["theirs"]["mean_kl"] == pytest.approx(0.004)


def test_benchmark_runs_in_parallel_resumes_and_plots(tmp_path, capsys):
    args = ["--runs", "sb3pg_vpg:CartPole-v1+n_envs=1+n_steps=128", "sb3pg_npg:CartPole-v1+n_envs=1+n_steps=128",
            "--seeds", "0", "-n", "256", "--n-jobs", "2", "--out", str(tmp_path), "--per-seed"]
    main(args)
    specs = [parse_spec(text) for text in args[1:3]]
    results = [json.loads((run_folder(tmp_path, spec, 0) / "result.json").read_text()) for spec in specs]
    assert [r["timesteps"] for r in results] == [256, 256] and all(r["iterations"] == 2 for r in results)
    for spec in specs:
        folder = run_folder(tmp_path, spec, 0)
        assert list(folder.glob("zoo/*/*/*.monitor.csv")) and list(folder.glob("zoo/*/*/progress.csv"))
    header = next(iter(run_folder(tmp_path, specs[1], 0).glob("zoo/*/*/progress.csv"))).read_text().splitlines()[0]
    assert "train/cg_iterations" in header and "train/entropy" in header and "train/explained_variance" in header
    assert (tmp_path / "CartPole-v1_iterations.png").stat().st_size > 10_000
    assert (tmp_path / "CartPole-v1_iterations_per_seed.png").is_file()

    # Finished runs are not run again; an unfinished one (no result.json) is
    done = run_folder(tmp_path, specs[0], 0) / "result.json"
    stamp = done.stat().st_mtime_ns
    (run_folder(tmp_path, specs[1], 0) / "result.json").unlink()
    capsys.readouterr()
    main(args)
    out = capsys.readouterr().out
    assert done.stat().st_mtime_ns == stamp
    assert "done sb3pg_npg" in out and "done sb3pg_vpg" not in out
    assert len(list(run_folder(tmp_path, specs[1], 0).glob("zoo/*/*/progress.csv"))) == 1


def test_failed_run_is_reported_and_left_out(tmp_path, capsys):
    spec = "sb3pg_trpo:CartPole-v1+target_kl=-1"
    with pytest.raises(UsageError, match="no finished runs"):
        main(["--runs", spec, "--seeds", "0", "-n", "64", "--out", str(tmp_path)])
    assert "FAILED" in capsys.readouterr().out
    assert not (run_folder(tmp_path, parse_spec(spec), 0) / "result.json").exists()


def test_spec_folder_is_a_safe_name():
    assert Spec("trpo:Pendulum-v1@a/b.yml+x=1", "trpo", "Pendulum-v1", ()).folder == "trpo_Pendulum-v1_a_b.yml_x=1"


def test_speed_pair_starts_from_the_same_weights_and_times_every_phase():
    import torch as th

    from sb3_pg.zoo.speed import build_pair, iteration_times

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
    from sb3_pg.zoo.speed_entry import contrib_arguments, contrib_defaults, entry_times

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
    assert times["sequential_train"] >= times["policy_gradient"] + times["policy_step"] + times["critic_fit"]
    assert 0 < times["env_only"] < min(times["sequential_rollout"], times["ours_rollout"], times["contrib_rollout"])
    # (medians of their own: with a 2-epoch critic the two are too close to order)
    assert times["contrib_train"] > 0 and times["contrib_policy_step"] > 0
    assert th.get_num_threads() == 1


def test_speed_times_episode_batches_per_env_step():
    from sb3_pg.zoo.speed import episode_times

    times = episode_times("CartPole-v1", 4, 5, 1)
    assert times["ours"] > 0 and times["sb3"] > 0
    # 4 envs, 5 episodes: the envs whose second episode was not counted step on, discarded
    assert 0 < times["discarded"] < 1


def test_series_aligns_train_values_with_their_iteration():
    from sb3_pg.zoo.benchmark import series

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
    import sb3_pg.zoo.benchmark as benchmark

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


def _manual_returns(model, env_id, seed, n_episodes, obs_rms=None, clip_obs=10.0, epsilon=1e-8):
    # An independent evaluation: a plain gymnasium loop, the VecEnv's seeding (seed, then no reseed)
    import gymnasium as gym

    env = gym.make(env_id)
    returns = []
    for episode in range(n_episodes):
        obs, _ = env.reset(seed=seed if episode == 0 else None)
        total, done = 0.0, False
        while not done:
            if obs_rms is not None:
                obs = np.clip((obs - obs_rms.mean) / np.sqrt(obs_rms.var + epsilon), -clip_obs, clip_obs).astype(np.float32)
            action, _ = model.predict(obs, deterministic=True)
            obs, reward, terminated, truncated, _ = env.step(action)
            total += float(reward)
            done = terminated or truncated
        returns.append(total)
    return returns


@pytest.mark.parametrize("spec", ["sb3pg_trpo:CartPole-v1+n_envs=1+n_steps=64",
                                  "trpo:Pendulum-v1+n_envs=1+n_steps=64+normalize=True"])
def test_evaluation_of_the_final_policy(tmp_path, spec):
    import pickle

    from rl_zoo3.utils import ALGOS

    from sb3_pg.zoo import register

    main(["--runs", spec, "--seeds", "3", "-n", "128", "--out", str(tmp_path), "--eval-episodes", "3"])
    parsed = parse_spec(spec)
    folder = run_folder(tmp_path, parsed, 3)
    evaluation = json.loads((folder / "evaluation.json").read_text())
    register()
    (model_path,) = folder.glob(f"zoo/*/*/{parsed.env}.zip")
    model = ALGOS[parsed.algo].load(model_path, device="cpu")
    stats = model_path.parent / parsed.env / "vecnormalize.pkl"
    obs_rms = pickle.loads(stats.read_bytes()).obs_rms if "normalize" in spec else None
    assert stats.exists() == ("normalize" in spec)
    expected = _manual_returns(model, parsed.env, 10_000 + 3, 3, obs_rms)
    np.testing.assert_allclose(evaluation["returns"], expected, rtol=1e-5)
    assert evaluation["mean_return"] == pytest.approx(np.mean(expected))
    table = (tmp_path / "summary.md").read_text()
    assert "deterministic evaluation" in table and f"{np.mean(expected):.1f} +- nan (1)" in table
    # Like a run, a finished evaluation is not repeated
    stamp = (folder / "evaluation.json").stat().st_mtime_ns
    main(["--runs", spec, "--seeds", "3", "-n", "128", "--out", str(tmp_path), "--eval-episodes", "3"])
    assert (folder / "evaluation.json").stat().st_mtime_ns == stamp


def test_plot_keeps_each_configurations_colour_in_every_panel(tmp_path, monkeypatch):
    """A configuration without a diagnostic (sb3-contrib logs no entropy) must not shift the others' colours."""
    from matplotlib.colors import to_hex

    from sb3_pg.zoo import benchmark_plots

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

    monkeypatch.setattr(benchmark_plots, "_save", record)
    benchmark_plots.plot(tmp_path, {("a", "CartPole-v1"): [without_kl], ("b", "CartPole-v1"): [with_kl]}, "timesteps", False)
    returns = "CartPole-v1: AverageReturn"
    assert colours[(returns, "a")] != colours[(returns, "b")]
    assert colours[("kl_divergence", "b")] == colours[(returns, "b")]
    assert ("kl_divergence", "a") not in colours
