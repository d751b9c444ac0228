"""The sb3-pg command over rl_zoo3: real tiny trainings, enjoy, tuning, YAML entries, bad input."""

import os
import subprocess
import sys
import zipfile
from pathlib import Path

import gymnasium as gym
import numpy as np
import optuna
import pytest
import yaml
from rl_zoo3.utils import ALGOS

from sb3_pg import ACKTR, NPG, TRPO, VanillaPG
from sb3_pg.cli import main
from sb3_pg.envs.masked import MASKED_TASKS
from sb3_pg.zoo import CONTRIB_ALGOS, MASKABLE_ALGOS, ZOO_ALGOS, register
from sb3_pg.zoo.config import EXPERIMENTS, hyperparams_dir
from sb3_pg.zoo.samplers import (
    convert_params,
    sample_acktr_params,
    sample_npg_params,
    sample_trpo_params,
    sample_vpg_params,
)

REPO = Path(__file__).resolve().parent.parent
ENV = {**os.environ, "OMP_NUM_THREADS": "1", "MPLBACKEND": "Agg"}


def sb3_pg(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "sb3_pg", *args], cwd=cwd, env=ENV, capture_output=True, text=True,
                          timeout=300)


@pytest.mark.e2e
@pytest.mark.parametrize("algo", [algo for algo in ZOO_ALGOS if algo not in MASKABLE_ALGOS])
def test_train_then_enjoy_through_the_command(tmp_path, algo):
    trained = sb3_pg("train", "--algo", algo, "--env", "CartPole-v1", "-n", "512", "--seed", "3", "-f", "logs",
                     "--eval-freq", "256", "--eval-episodes", "2", "--num-threads", "1",
                     "-params", "n_envs:2", "n_steps:128", cwd=tmp_path)
    assert trained.returncode == 0, trained.stderr[-2000:]
    run = tmp_path / "logs" / algo / "CartPole-v1_1"
    model = ZOO_ALGOS[algo].load(run / "CartPole-v1.zip")
    assert type(model) is ZOO_ALGOS[algo] and model.num_timesteps == 512
    assert model.n_steps == 128 and model.n_envs == 2
    # rl-zoo's own bookkeeping: config, monitor files, evaluations
    saved = yaml.load((run / "CartPole-v1" / "config.yml").read_text(), Loader=yaml.UnsafeLoader)
    assert dict(saved)["n_steps"] == 128
    assert (run / "evaluations.npz").is_file() and list(run.glob("*.monitor.csv"))

    played = sb3_pg("enjoy", "--algo", algo, "--env", "CartPole-v1", "-f", "logs", "-n", "300", "--no-render",
                    "--num-threads", "1", cwd=tmp_path)
    assert played.returncode == 0, played.stderr[-2000:]
    assert "Mean reward" in played.stdout


@pytest.mark.e2e
@pytest.mark.parametrize("algo", MASKABLE_ALGOS)
def test_maskable_train_evaluate_and_enjoy_send_no_invalid_action(tmp_path, algo):
    # MaskRecording-v0 raises on an invalid action: in training, in rl-zoo's evaluation and in enjoy
    env = {**ENV, "PYTHONPATH": str(REPO)}
    common = ["--env", "MaskRecording-v0", "--gym-packages", "tests.masked_envs", "-f", "logs", "--num-threads", "1"]
    trained = subprocess.run([sys.executable, "-m", "sb3_pg", "train", "--algo", algo, *common, "-n", "256", "--seed", "1",
                              "--eval-freq", "128", "--eval-episodes", "2", "-params", "n_steps:64"],
                             cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert trained.returncode == 0, trained.stderr[-2000:]
    run = tmp_path / "logs" / algo / "MaskRecording-v0_1"
    assert (run / "evaluations.npz").is_file()
    model = ALGOS[algo].load(run / "MaskRecording-v0.zip")
    assert model.num_timesteps == 256
    played = subprocess.run([sys.executable, "-m", "sb3_pg", "enjoy", "--algo", algo, *common, "-n", "100", "--no-render"],
                            cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert played.returncode == 0, played.stderr[-2000:]
    assert "invalid action" not in played.stderr


@pytest.mark.e2e
def test_tuning_a_maskable_algorithm_evaluates_its_trials_with_masks(tmp_path):
    # An invalid action in a trial's evaluation raises in MaskRecording-v0; rl-zoo would prune that trial
    env = {**ENV, "PYTHONPATH": str(REPO)}
    storage = tmp_path / "study.log"
    tuned = subprocess.run([sys.executable, "-m", "sb3_pg", "train", "--algo", "sb3pg_trpo_mask", "--env", "MaskRecording-v0",
                            "--gym-packages", "tests.masked_envs", "-f", "logs", "-optimize", "--n-trials", "1", "-n", "256",
                            "--n-evaluations", "1", "--eval-episodes", "2", "--sampler", "random", "--pruner", "none",
                            "--no-optim-plots", "--num-threads", "1", "--storage", str(storage), "--study-name", "masked"],
                           cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert tuned.returncode == 0, tuned.stderr[-2000:]
    study = optuna.load_study(study_name="masked", storage=optuna.storages.JournalStorage(
        optuna.storages.journal.JournalFileBackend(str(storage))))
    assert [trial.state for trial in study.trials] == [optuna.trial.TrialState.COMPLETE], tuned.stdout[-2000:]


@pytest.mark.e2e
def test_record_video_of_a_maskable_agent_is_refused_with_what_to_run(tmp_path):
    done = sb3_pg("record_video", "--algo", "sb3pg_trpo_mask", "--env", "TicTacToe-v0", cwd=tmp_path)
    assert done.returncode == 2 and "sb3-pg enjoy --algo sb3pg_trpo_mask" in done.stderr


@pytest.mark.e2e
def test_default_command_trains_where_enjoy_finds_it(tmp_path):
    # The README's main job with a shorter budget: thesis Table 4.2, TRPO on CartPole-v0
    trained = sb3_pg("-n", "4000", "-f", "logs", "--eval-freq", "-1", cwd=tmp_path)
    assert trained.returncode == 0, trained.stderr[-2000:]
    model = TRPO.load(tmp_path / "logs" / "sb3pg_trpo" / "CartPole-v0_1" / "CartPole-v0.zip")
    assert model.target_kl == 0.001 and model.n_envs == 8 and model.n_steps == 250
    assert model.policy.mlp_extractor.policy_net[0].out_features == 32
    played = sb3_pg("enjoy", "--algo", "sb3pg_trpo", "--env", "CartPole-v0", "-f", "logs", "-n", "200", "--no-render",
                    cwd=tmp_path)
    assert played.returncode == 0, played.stderr[-2000:]
    recorded = sb3_pg("record_video", "--algo", "sb3pg_trpo", "--env", "CartPole-v0", "-f", "logs", "-n", "50", cwd=tmp_path)
    assert recorded.returncode == 0, recorded.stderr[-2000:]
    assert list((tmp_path / "logs" / "sb3pg_trpo" / "CartPole-v0_1" / "videos").glob("*.mp4"))


@pytest.fixture(params=["journal_file", "postgresql"])
def optuna_storage(request, tmp_path):
    """:return: (the --storage argument, the same storage as an Optuna object)"""
    if request.param == "journal_file":
        path = str(tmp_path / "study.log")
        yield path, optuna.storages.JournalStorage(optuna.storages.journal.JournalFileBackend(path))
        return
    from tests.postgres import postgres_server

    with postgres_server() as url:
        yield url, url


@pytest.mark.e2e
def test_two_workers_share_one_optuna_storage(tmp_path, optuna_storage):
    storage, storage_object = optuna_storage
    args = ["train", "--algo", "sb3pg_trpo", "--env", "CartPole-v1", "-f", "logs", "-optimize", "--storage", str(storage),
            "--study-name", "shared", "--n-trials", "1", "--max-total-trials", "2", "-n", "512", "--n-evaluations", "1",
            "--eval-episodes", "2", "--sampler", "random", "--pruner", "none", "--no-optim-plots", "--num-threads", "1",
            "-params", "n_envs:1"]
    # Created once before the workers start, as the README says: two workers creating a new RDB
    # schema at the same moment collide (PostgreSQL: duplicate key in pg_type)
    optuna.create_study(study_name="shared", storage=storage_object, direction="maximize")
    workers = [subprocess.Popen([sys.executable, "-m", "sb3_pg", *args], cwd=tmp_path, env=ENV,
                                stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True) for _ in range(2)]
    outputs = [worker.communicate(timeout=300)[0] for worker in workers]
    assert [worker.returncode for worker in workers] == [0, 0], outputs[0][-2000:] + outputs[1][-2000:]
    study = optuna.load_study(study_name="shared", storage=storage_object)
    complete = [trial for trial in study.trials if trial.state == optuna.trial.TrialState.COMPLETE]
    assert len(complete) == 2
    assert complete[0].params != complete[1].params  # each worker sampled its own trial

    # A stored trial reloads as hyperparameters (rl-zoo's --trial-id path goes through our converter)
    reloaded = sb3_pg("train", "--algo", "sb3pg_trpo", "--env", "CartPole-v1", "-f", "again", "--storage", str(storage),
                      "--study-name", "shared", "--trial-id", str(complete[1].number), "-n", "64", "--eval-freq", "-1",
                      "-params", "n_envs:1", cwd=tmp_path)
    assert reloaded.returncode == 0, reloaded.stderr[-2000:]
    model = TRPO.load(tmp_path / "again" / "sb3pg_trpo" / "CartPole-v1_1" / "CartPole-v1.zip")
    assert model.target_kl == pytest.approx(complete[1].params["target_kl"])
    assert model.n_steps == 2 ** complete[1].params["n_steps_pow"]


def test_register_alone_makes_rl_zoos_own_envs_and_ours_known():
    # A fresh interpreter: this one may have imported rl_zoo3.import_envs already
    code = ("import gymnasium as gym\n"
            "known = lambda env_id: env_id in gym.envs.registry\n"
            "before = [known('CartPoleNoVel-v1'), known('MountainCarContinuousNoVel-v0')]\n"
            "from sb3_pg.zoo import register\n"
            "register()\n"
            "from sb3_pg.envs.masked import MASKED_TASKS\n"
            "print(before, [known('CartPoleNoVel-v1'), known('MountainCarContinuousNoVel-v0')],"
            " all(known(task) for task in MASKED_TASKS))\n")
    done = subprocess.run([sys.executable, "-c", code], env=ENV, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["[False,", "False]", "[True,", "True]", "True"]


@pytest.mark.parametrize("sampler, algo_class", [(sample_vpg_params, VanillaPG), (sample_npg_params, NPG),
                                                 (sample_trpo_params, TRPO), (sample_acktr_params, ACKTR)])
def test_sampler_and_converter_agree_and_build_a_model(sampler, algo_class):
    study = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=0))
    trial = study.ask()
    sampled = sampler(trial, 1, 1, {})
    assert convert_params(trial.params) == sampled
    model = algo_class("MlpPolicy", "CartPole-v1", **{**sampled, "n_steps": 32})
    # Every sampled value is what the model runs with
    for key, value in sampled.items():
        if key == "policy_kwargs":
            assert model.policy.net_arch == value["net_arch"] and model.policy.activation_fn is value["activation_fn"]
        elif key != "n_steps":
            assert getattr(model, key) == value, key
    assert {"gamma", "gae_lambda", "policy_kwargs", "n_critic_updates"} <= set(sampled)


def yaml_entries():
    register()
    entries = []
    files = {EXPERIMENTS[name].config: EXPERIMENTS[name].algo for name in EXPERIMENTS}
    files.update({f"{algo}.yml": algo for algo in [*ZOO_ALGOS, *CONTRIB_ALGOS]})
    files.update({"benchmark/sb3pg_trpo.yml": "sb3pg_trpo", "benchmark/trpo.yml": "trpo",
                  "benchmark/sb3pg_acktr.yml": "sb3pg_acktr", "benchmark/sb3pg_trpo_novel.yml": "sb3pg_trpo",
                  "benchmark/ppo_lstm.yml": "ppo_lstm"})
    for config, algo in sorted(files.items()):
        envs = [(env_id, hyperparams) for env_id, hyperparams in yaml.safe_load((hyperparams_dir() / config).read_text()).items()
                if env_id != "default"]
        # The first env of each file in the fast suite, every other one end to end
        for position, (env_id, hyperparams) in enumerate(envs):
            marks = [pytest.mark.e2e] if position > 0 else []
            entries.append(pytest.param(algo, config, env_id, hyperparams, id=f"{config}:{env_id}", marks=marks))
    return entries


def test_every_shipped_yaml_is_named_by_an_experiment_or_an_algorithm():
    shipped = {str(path.relative_to(hyperparams_dir())) for path in hyperparams_dir().rglob("*.yml")}
    named = {exp.config for exp in EXPERIMENTS.values()} | {f"{algo}.yml" for algo in [*ZOO_ALGOS, *CONTRIB_ALGOS]}
    assert shipped == named | {"benchmark/sb3pg_trpo.yml", "benchmark/trpo.yml", "benchmark/sb3pg_acktr.yml",
                               "benchmark/sb3pg_trpo_novel.yml", "benchmark/ppo_lstm.yml"}
    for name, exp in EXPERIMENTS.items():
        assert exp.env in yaml.safe_load(exp.path.read_text()), name


@pytest.mark.parametrize("algo, config, env_id, hyperparams", yaml_entries())
def test_every_yaml_entry_builds_and_runs(tmp_path, monkeypatch, algo, config, env_id, hyperparams):
    monkeypatch.chdir(tmp_path)
    n_envs = hyperparams.get("n_envs", 1)
    # A few steps, not a training: one short rollout (one episode per batch in episode mode)
    short = ["batch_episodes:1"] if "batch_episodes" in hyperparams else ["n_steps:8"]
    main(["train", "--algo", algo, "--env", env_id, "-conf", str(hyperparams_dir() / config), "-n", str(8 * n_envs),
          "-f", "logs", "--eval-freq", "-1", "--seed", "0", "--num-threads", "1", "--verbose", "0", "-params", *short])
    model = ALGOS[algo].load(tmp_path / "logs" / algo / f"{env_id}_1" / f"{env_id}.zip")
    assert model.num_timesteps >= 8 * n_envs and model.n_envs == n_envs
    for key in ("gamma", "gae_lambda", "target_kl"):
        if key in hyperparams:
            assert getattr(model, key) == hyperparams[key]


def test_benchmark_configs_differ_only_where_the_meaning_differs():
    # Ours is sb3-contrib's rl-zoo entry plus the translation of docs/trpo.md, nothing else
    import gymnasium as gym

    ours = yaml.safe_load((hyperparams_dir() / "benchmark/sb3pg_trpo.yml").read_text())
    theirs = yaml.safe_load((hyperparams_dir() / "benchmark/trpo.yml").read_text())
    assert ours.keys() == theirs.keys()
    translation = {"value_fitter": "adam", "value_target": "lambda_return", "normalize_advantage": True,
                   "line_search_max_iter": 10}
    for env_id in ours:
        space = gym.make(env_id).action_space
        action_dim = int(np.prod(space.shape)) if isinstance(space, gym.spaces.Box) else 1
        expected = {"gae_lambda": 0.95, **theirs[env_id], **translation,
                    "target_kl": theirs[env_id].get("target_kl", 0.01) * action_dim}
        if action_dim > 1:  # the default damping is written out only where it is scaled
            expected["cg_damping"] = theirs[env_id].get("cg_damping", 0.1) * action_dim
        assert ours[env_id].keys() == expected.keys(), env_id
        for key, value in expected.items():
            assert ours[env_id][key] == (pytest.approx(value) if isinstance(value, float) else value), (env_id, key)


def test_the_recurrent_benchmarks_ppo_lstm_entry_is_rl_zoos_tuned_one_under_the_current_version():
    # rl_zoo3's ppo_lstm.yml tunes LunarLanderContinuousNoVel-v2; gymnasium 1.x has -v3 only
    import rl_zoo3

    register()
    ours = yaml.safe_load((hyperparams_dir() / "benchmark/ppo_lstm.yml").read_text())
    zoo = yaml.load(open(os.path.join(os.path.dirname(rl_zoo3.__file__), "hyperparams", "ppo_lstm.yml")),
                    Loader=yaml.UnsafeLoader)
    assert "LunarLanderContinuousNoVel-v3" not in zoo and list(ours) == ["LunarLanderContinuousNoVel-v3"]
    assert ours["LunarLanderContinuousNoVel-v3"] == zoo["LunarLanderContinuousNoVel-v2"]
    assert gym.spec("LunarLanderContinuousNoVel-v3") is not None


def test_default_entries_are_rl_zoos_tuned_sb3_contrib_entries_translated():
    # Every default entry of sb3pg_trpo.yml but the classic-control thesis ones (and `default`)
    # is rl-zoo's own trpo.yml entry (its -v4 one for a MuJoCo -v5 env) plus the translation
    import os

    import gymnasium as gym
    import rl_zoo3

    ours = yaml.safe_load((hyperparams_dir() / "sb3pg_trpo.yml").read_text())
    zoo = yaml.load(open(os.path.join(os.path.dirname(rl_zoo3.__file__), "hyperparams", "trpo.yml")), Loader=yaml.UnsafeLoader)
    thesis = {"default", "MountainCarContinuous-v0", "CartPole-v0"}
    translation = {"value_fitter": "adam", "value_target": "lambda_return", "normalize_advantage": True,
                   "line_search_max_iter": 10}
    assert {"LunarLanderContinuous-v3", "BipedalWalker-v3", "Swimmer-v5"} <= set(ours)
    for env_id in set(ours) - thesis - set(TIANSHOU_MUJOCO_ENVS) - set(MASKED_TASKS):
        theirs = zoo[env_id.replace("-v5", "-v4")]
        space = gym.make(env_id).action_space
        action_dim = int(np.prod(space.shape)) if isinstance(space, gym.spaces.Box) else 1
        expected = {"gae_lambda": 0.95, **theirs, **translation, "target_kl": theirs.get("target_kl", 0.01) * action_dim}
        if action_dim > 1:
            expected["cg_damping"] = theirs.get("cg_damping", 0.1) * action_dim
        assert ours[env_id].keys() == expected.keys(), env_id
        for key, value in expected.items():
            assert ours[env_id][key] == (pytest.approx(value) if isinstance(value, float) else value), (env_id, key)
        assert ours[env_id]["n_timesteps"] <= 1e6, env_id  # no default entry is a multi-hour run


#: Tianshou's examples/mujoco/mujoco_{trpo,npg}.py defaults (its published MuJoCo settings), on the
#: tasks of its MuJoCo table with Tianshou's settings as their entries (Swimmer's is rl-zoo's tuned one)
TIANSHOU_MUJOCO_ENVS = ("HalfCheetah-v5", "Hopper-v5", "Walker2d-v5", "Ant-v5", "Reacher-v5", "InvertedPendulum-v5",
                        "InvertedDoublePendulum-v5", "Humanoid-v5")
#: Every task of Tianshou's MuJoCo table, on v5
TIANSHOU_MUJOCO_TABLE = (*TIANSHOU_MUJOCO_ENVS, "Swimmer-v5")
TIANSHOU = dict(num_train_envs=16, collection_step_num_env_steps=1024, gamma=0.99, gae_lambda=0.95, lr=1e-3,
                optim_critic_iters=20, max_kl=0.01, backtrack_coeff=0.8, max_backtracks=10, damping=0.1,
                cg_steps=10, trust_region_size=0.1, sigma_init=-0.5)


@pytest.mark.parametrize("algo", ["sb3pg_trpo", "sb3pg_npg", "sb3pg_vpg"])
def test_mujoco_default_entries_are_tianshous_settings_translated(algo):
    # docs/hyperparameters.md's rule: one collect = one batch, its critic's full-batch Adam
    # iterations = our Adam epochs over one minibatch of the whole batch, the same linearly
    # decaying critic learning rate; TRPO's max_kl is a true KL there too
    ours = yaml.load((hyperparams_dir() / f"{algo}.yml").read_text(), Loader=yaml.UnsafeLoader)
    t = TIANSHOU
    batch = t["collection_step_num_env_steps"]
    common = dict(normalize=True, n_envs=t["num_train_envs"], n_timesteps=1e6, policy="MlpPolicy",
                  n_steps=batch // t["num_train_envs"], gamma=t["gamma"], gae_lambda=t["gae_lambda"],
                  normalize_advantage=True, value_fitter="adam", value_target="lambda_return",
                  n_critic_updates=t["optim_critic_iters"], batch_size=batch,
                  policy_kwargs=f"dict(log_std_init={t['sigma_init']})")
    critic_lr = ("lin", t["lr"])  # rl-zoo's "lin_<rate>": linear from the rate to 0
    expected = {
        "sb3pg_trpo": dict(common, target_kl=t["max_kl"], cg_damping=t["damping"], cg_max_steps=t["cg_steps"],
                           line_search_shrinking_factor=t["backtrack_coeff"], line_search_max_iter=t["max_backtracks"],
                           learning_rate=critic_lr),
        "sb3pg_npg": dict(common, learning_rate=t["trust_region_size"], step_schedule="constant",
                          cg_damping=t["damping"], cg_max_steps=t["cg_steps"], critic_learning_rate=critic_lr),
        "sb3pg_vpg": dict(common, learning_rate=t["lr"], critic_learning_rate=critic_lr),
    }[algo]
    assert common["n_steps"] * common["n_envs"] == batch
    def schedules_parsed(entry):
        return {key: ("lin", float(value[4:])) if isinstance(value, str) and value.startswith("lin_") else value
                for key, value in entry.items()}

    for env_id in TIANSHOU_MUJOCO_ENVS:
        entry = dict(ours[env_id])
        if (algo, env_id) in ACTING_IN_UNIT_BOX:
            # Tianshou's action scaling: the policy acts in [-1, 1], the wrapper scales to the box
            assert entry.pop("env_wrapper") == {"gymnasium.wrappers.RescaleAction": {"min_action": -1.0, "max_action": 1.0}}
            box = gym.make(env_id).action_space
            assert not (np.all(box.low == -1) and np.all(box.high == 1)), env_id
        assert schedules_parsed(entry) == expected, env_id


#: Where an entry acts in [-1, 1] as Tianshou does (its box is not [-1, 1]) on the evidence of 5 seeds
#: (docs/benchmarks.md, issue 25): TRPO on InvertedPendulum and Humanoid
ACTING_IN_UNIT_BOX = {("sb3pg_trpo", "InvertedPendulum-v5"), ("sb3pg_trpo", "Humanoid-v5")}


def test_an_entry_acting_in_the_unit_box_trains_and_saves_in_it(tmp_path):
    main(["train", "--algo", "sb3pg_trpo", "--env", "InvertedPendulum-v5", "-n", "1024", "-f", str(tmp_path),
          "--seed", "0", "-params", "n_envs:2", "n_steps:512", "--eval-freq", "-1"])
    (model_path,) = tmp_path.glob("sb3pg_trpo/*/InvertedPendulum-v5.zip")
    model = TRPO.load(model_path)
    assert model.action_space.low.tolist() == [-1.0] and model.action_space.high.tolist() == [1.0]


@pytest.mark.parametrize("algo", ["sb3pg_trpo", "sb3pg_npg", "sb3pg_vpg"])
def test_no_task_of_tianshous_mujoco_table_falls_to_the_default_entry(algo):
    import gymnasium as gym

    ours = yaml.load((hyperparams_dir() / f"{algo}.yml").read_text(), Loader=yaml.UnsafeLoader)
    for env_id in TIANSHOU_MUJOCO_TABLE:
        gym.spec(env_id)  # a real env id
        assert env_id in ours and ours[env_id] != ours["default"], env_id
        assert ours[env_id]["normalize"] is True and ours[env_id]["n_envs"] > 1, env_id


@pytest.mark.e2e
def test_an_env_without_an_entry_says_so_in_one_line(tmp_path):
    config = tmp_path / "only_default.yml"
    config.write_text("default:\n  n_timesteps: 64\n  policy: 'MlpPolicy'\n")
    trained = sb3_pg("train", "--algo", "sb3pg_trpo", "--env", "Pendulum-v1", "-conf", str(config), "-n", "64",
                     "-params", "n_steps:32", "-f", str(tmp_path / "logs"), cwd=tmp_path)
    assert trained.returncode == 0, trained.stderr[-2000:]
    warned = [line for line in trained.stderr.splitlines() if "no entry for Pendulum-v1" in line]
    assert warned == [f"warning: {config} has no entry for Pendulum-v1: its 'default' one is used (the class defaults, "
                      "one env, no VecNormalize, unless it says otherwise)"]
    # An env with an entry: no such line
    with_entry = sb3_pg("train", "--algo", "sb3pg_trpo", "--env", "CartPole-v1", "-n", "64", "-params", "n_steps:32",
                        "-f", str(tmp_path / "logs"), cwd=tmp_path)
    assert with_entry.returncode == 0 and "has no entry" not in with_entry.stderr


def run_main(capsys, *args):
    with pytest.raises(SystemExit) as raised:
        main(list(args))
    err = capsys.readouterr().err
    return raised.value.code, err


@pytest.mark.parametrize("args, message", [
    (["train", "--algo", "sb3pg_trop", "--env", "CartPole-v1"], "unknown algorithm 'sb3pg_trop' (did you mean 'sb3pg_trpo'?)"),
    (["train", "--algo", "sb3pg_trpo", "--env", "CartPol-v1"], "unknown environment 'CartPol-v1' (did you mean 'CartPole-v1'?)"),
    (["train", "--algo", "sb3pg_trpo", "--env", "CartPole-v1", "-params", "target_kll:0.1"],
     "'target_kll' is not a hyperparameter of sb3pg_trpo (did you mean 'target_kl'?)"),
    (["train", "--algo", "sb3pg_trpo", "--env", "CartPole-v1", "-conf", "missing.yml"], "config file 'missing.yml' not found"),
    (["train", "--experiment", "table4.2-cartpol"], "unknown experiment 'table4.2-cartpol' (did you mean 'table4.2-cartpole'?)"),
    (["train", "--experiment", "table4.2-cartpole", "--env", "CartPole-v1"], "runs --env CartPole-v0, not CartPole-v1"),
    (["trian"], "unknown command 'trian' (did you mean 'train'?)"),
    (["enjoy", "--algo", "sb3pg_npgg", "--env", "CartPole-v1"], "did you mean 'sb3pg_npg'?"),
    (["enjoy", "--algo", "sb3pg_npg", "--env", "CartPole-v1", "-f", "nowhere"], "folder was not found"),
])
def test_bad_input_is_one_line_exit_2_and_writes_nothing(tmp_path, monkeypatch, capsys, args, message):
    monkeypatch.chdir(tmp_path)
    code, err = run_main(capsys, *args, *(["-f", "logs"] if args[0] == "train" else []))
    assert code == 2
    assert err.count("\n") == 1 and err.startswith("sb3-pg: error: ") and message in err, err
    assert list(tmp_path.iterdir()) == []


def test_misspelt_key_in_a_yaml_file_and_missing_entry(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    config = tmp_path / "mine.yml"
    config.write_text("CartPole-v1:\n  n_timesteps: 1000\n  policy: MlpPolicy\n  n_critic_update: 5\n")
    code, err = run_main(capsys, "train", "--algo", "sb3pg_vpg", "--env", "CartPole-v1", "-conf", str(config), "-f", "logs")
    expected = f"{config}: 'n_critic_update' is not a hyperparameter of sb3pg_vpg (did you mean 'n_critic_updates'?)"
    assert code == 2 and expected in err
    code, err = run_main(capsys, "train", "--algo", "sb3pg_vpg", "--env", "CartPole-v0", "-conf", str(config), "-f", "logs")
    assert code == 2 and "Hyperparameters not found for sb3pg_vpg-CartPole-v0" in err and err.count("\n") == 1
    assert sorted(path.name for path in tmp_path.iterdir()) == ["mine.yml"]


def test_bad_value_removes_the_run_folder_it_started(tmp_path, monkeypatch, capsys):
    # The value passes the key check and fails in the constructor, after rl-zoo made the run folder
    monkeypatch.chdir(tmp_path)
    (tmp_path / "logs").mkdir()
    code, err = run_main(capsys, "train", "--algo", "sb3pg_trpo", "--env", "CartPole-v1", "-f", "logs",
                         "-params", "target_kl:-1", "n_envs:1")
    assert code == 2 and "target_kl must be a finite number > 0, got -1" in err and err.count("\n") == 1
    assert list((tmp_path / "logs").iterdir()) == []


def test_a_bug_in_a_run_keeps_its_traceback_and_removes_the_run_folder(tmp_path, monkeypatch, capsys):
    # A ValueError that is not an argument check's (here: one raised while building the model)
    # is not bad input: it goes on with its traceback instead of becoming exit 2
    def broken_setup(self):
        raise ValueError("a bug, not bad input")

    monkeypatch.chdir(tmp_path)
    (tmp_path / "logs").mkdir()
    monkeypatch.setattr(TRPO, "_setup_model", broken_setup)
    with pytest.raises(ValueError, match="a bug, not bad input"):
        main(["train", "--algo", "sb3pg_trpo", "--env", "CartPole-v1", "-f", "logs", "-params", "n_envs:1"])
    assert list((tmp_path / "logs").iterdir()) == []


@pytest.mark.e2e
def test_no_traceback_from_the_real_command(tmp_path):
    result = sb3_pg("train", "--algo", "sb3pg_trpo", "--env", "CartPole-v9", cwd=tmp_path)
    assert result.returncode == 2
    assert result.stderr.startswith("sb3-pg: error: unknown environment 'CartPole-v9' (did you mean 'CartPole-v")
    assert result.stderr.count("\n") == 1


def test_contrib_trpo_keeps_its_rl_zoo_name(tmp_path, monkeypatch):
    from sb3_contrib import TRPO as ContribTRPO

    monkeypatch.chdir(tmp_path)
    main(["train", "--algo", "trpo", "--env", "CartPole-v1", "-n", "256", "-f", "logs", "--eval-freq", "-1",
          "--verbose", "0", "-params", "n_envs:1", "n_steps:256"])
    assert type(ContribTRPO.load(tmp_path / "logs" / "trpo" / "CartPole-v1_1" / "CartPole-v1.zip")) is ContribTRPO


@pytest.mark.e2e
def test_wheel_ships_the_yamls_and_one_version(built_package):
    _, wheel = built_package
    names = set(zipfile.ZipFile(wheel).namelist())
    shipped = {f"sb3_pg/zoo_hyperparams/{path.relative_to(hyperparams_dir())}" for path in hyperparams_dir().rglob("*.yml")}
    assert shipped and shipped <= names
    assert {"sb3_pg/cli.py", "sb3_pg/zoo/cli.py", "sb3_pg/experiments/benchmark.py", "sb3_pg/envs/masked.py"} <= names
    # The version is written once, in sb3_pg/version.txt, and the wheel, the package and its metadata agree
    import sb3_pg

    version = (REPO / "sb3_pg" / "version.txt").read_text().strip()
    assert "sb3_pg/version.txt" in names and wheel.name.startswith(f"sb3_pg-{version}-")
    assert sb3_pg.__version__ == version


@pytest.mark.e2e
def test_tensorboard_subproc_envs_and_progress_bar_flags(tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    trained = sb3_pg("train", "--algo", "sb3pg_trpo", "--env", "CartPole-v1", "-n", "512", "-f", "logs", "-tb", "tb",
                     "--vec-env", "subproc", "-P", "--eval-freq", "-1", "-params", "n_envs:2", "n_steps:128", cwd=tmp_path)
    assert trained.returncode == 0, trained.stderr[-2000:]
    assert "512/512" in trained.stdout + trained.stderr  # the progress bar's last state
    (events,) = (tmp_path / "tb").rglob("events.out.tfevents.*")
    scalars = EventAccumulator(str(events)).Reload()
    assert len(scalars.Scalars("train/kl_divergence")) == 2 and len(scalars.Scalars("train/improvement_ratio")) == 2


@pytest.mark.parametrize("key", ["learning_rate", "critic_learning_rate"])
def test_lin_schedules_are_read_for_the_policy_and_the_critic_learning_rate(key):
    from sb3_pg.zoo.experiment_manager import SB3PGExperimentManager

    schedule = SB3PGExperimentManager._preprocess_schedules({key: "lin_1e-3", "n_steps": 64})[key]
    assert [schedule(p) for p in (1.0, 0.5, 0.0)] == pytest.approx([1e-3, 5e-4, 0.0])


#: Our recurrent entries' tasks and ppo_lstm.yml's names for them; the tasks whose batch is ours (see the files' headers)
NOVEL_TASKS = {"CartPoleNoVel-v1": "CartPoleNoVel-v1", "PendulumNoVel-v1": "PendulumNoVel-v1",
               "MountainCarContinuousNoVel-v0": "MountainCarContinuousNoVel-v0",
               "LunarLanderContinuousNoVel-v3": "LunarLanderContinuousNoVel-v2"}
OWN_BATCHES = {"PendulumNoVel-v1": 256, "MountainCarContinuousNoVel-v0": 128}


@pytest.mark.parametrize("algo", ["sb3pg_vpg_lstm", "sb3pg_npg_lstm", "sb3pg_trpo_lstm"])
@pytest.mark.parametrize("env", list(NOVEL_TASKS))
def test_the_recurrent_entries_are_rl_zoos_ppo_lstm_entries_translated(algo, env):
    import inspect

    import rl_zoo3
    from sb3_contrib import RecurrentPPO

    ppo = yaml.safe_load((Path(rl_zoo3.__file__).parent / "hyperparams" / "ppo_lstm.yml").read_text())[NOVEL_TASKS[env]]
    ours = yaml.safe_load((REPO / "zoo_hyperparams" / f"{algo}.yml").read_text())[env]
    defaults = {name: p.default for name, p in inspect.signature(RecurrentPPO.__init__).parameters.items()}
    # Kept: the env, the policy and its network, gSDE, gamma and lambda, the batch (but where the header says)
    for key in ("normalize", "n_envs", "n_timesteps", "policy", "gamma", "gae_lambda", "use_sde", "sde_sample_freq"):
        assert ours.get(key) == ppo.get(key), key
    assert "".join(ours["policy_kwargs"].split()) == "".join(ppo["policy_kwargs"].split())
    assert ours["n_steps"] == OWN_BATCHES.get(env, ppo["n_steps"])
    # PPO's one Adam: the critic's own fit takes its epochs, minibatches and rate
    assert ours["value_fitter"] == "adam" and ours["n_critic_updates"] == ppo.get("n_epochs", defaults["n_epochs"])
    assert ours["batch_size"] == ppo.get("batch_size", defaults["batch_size"])
    rate = ppo.get("learning_rate", defaults["learning_rate"])
    assert ours["learning_rate" if algo == "sb3pg_trpo_lstm" else "critic_learning_rate"] == rate
    if algo == "sb3pg_vpg_lstm":
        assert ours["learning_rate"] == rate  # VanillaPG's Adam step over the actor
    # What RecurrentPPO does to the advantages and the value target
    assert ours["normalize_advantage"] is True and ours["value_target"] == "lambda_return"
    assert not {"clip_range", "ent_coef", "vf_coef", "max_grad_norm", "n_epochs"} & set(ours)
