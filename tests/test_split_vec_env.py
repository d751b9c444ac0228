"""SplitVecEnv: the envs of one VecEnv stepped in a few processes give what SB3's DummyVecEnv gives
for the same env functions, seeds and actions; its per-env methods reach the right envs; a
worker's error is raised here; closing stops the workers; `sb3-pg train --env-processes`."""

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

from sb3_pg import TRPO
from sb3_pg.common.split_vec_env import SplitVecEnv

#: fork keeps these tests fast; the default start method (forkserver) has a test of its own
FORK = {"start_method": "fork"}


def _pair(env_id: str, n_envs: int, n_processes: int, seed: int = 3, **split_kwargs):
    dummy = make_vec_env(env_id, n_envs=n_envs, seed=seed)
    split = make_vec_env(env_id, n_envs=n_envs, seed=seed, vec_env_cls=SplitVecEnv,
                         vec_env_kwargs={"n_processes": n_processes, **FORK, **split_kwargs})
    return dummy, split


def _same_infos(a: list[dict], b: list[dict]) -> None:
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        assert x.keys() == y.keys()
        for key in x:
            if key == "episode":  # Monitor's return and length; its "t" is the wall time
                assert (x[key]["r"], x[key]["l"]) == (y[key]["r"], y[key]["l"])
            else:
                np.testing.assert_array_equal(np.asarray(x[key]), np.asarray(y[key]), err_msg=key)


@pytest.mark.parametrize("n_processes", [2, 3])
def test_steps_resets_and_episode_ends_are_dummy_vec_envs(n_processes):
    # CartPole's episodes end within the 300 steps: terminal observations, resets and Monitor's
    # episode infos all cross the process boundary
    dummy, split = _pair("CartPole-v1", 5, n_processes)
    try:
        assert split.shares == [(0, 2), (2, 4), (4, 5)] if n_processes == 3 else [(0, 3), (3, 5)]
        np.testing.assert_array_equal(dummy.reset(), split.reset())
        _same_infos(dummy.reset_infos, split.reset_infos)
        rng = np.random.default_rng(0)
        ends = 0
        for _ in range(300):
            actions = rng.integers(0, 2, size=5)
            (obs_a, rew_a, done_a, info_a), (obs_b, rew_b, done_b, info_b) = dummy.step(actions), split.step(actions)
            np.testing.assert_array_equal(obs_a, obs_b)
            np.testing.assert_array_equal(rew_a, rew_b)
            np.testing.assert_array_equal(done_a, done_b)
            _same_infos(info_a, info_b)
            ends += int(done_b[2:].sum())
        assert ends > 0, "episodes ended in the worker processes' envs"
        dummy.seed(11), split.seed(11)
        np.testing.assert_array_equal(dummy.reset(), split.reset())
    finally:
        dummy.close(), split.close()


class _DictCartPole(gym.ObservationWrapper):
    """CartPole whose observation is a dict: the positions and the velocities"""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        box = env.observation_space
        self.observation_space = gym.spaces.Dict({"positions": gym.spaces.Box(box.low[::2], box.high[::2]),
                                                  "velocities": gym.spaces.Box(box.low[1::2], box.high[1::2])})

    def observation(self, observation):
        return {"positions": observation[::2], "velocities": observation[1::2]}


def test_dict_observations_are_concatenated_key_by_key():
    def make():
        return Monitor(_DictCartPole(gym.make("CartPole-v1")))

    dummy, split = DummyVecEnv([make] * 4), SplitVecEnv([make] * 4, n_processes=2, **FORK)
    try:
        for env in (dummy, split):
            env.seed(5)
        first_a, first_b = dummy.reset(), split.reset()
        assert first_a.keys() == first_b.keys() == {"positions", "velocities"}
        assert first_b["positions"].shape == (4, 2)
        for _ in range(30):
            actions = np.arange(4) % 2
            a, b = dummy.step(actions)[0], split.step(actions)[0]
            for key in a:
                np.testing.assert_array_equal(a[key], b[key])
    finally:
        dummy.close(), split.close()


def test_trpo_learns_the_same_numbers_with_either_vec_env():
    def learn(vec_env_cls, **kwargs):
        env = VecNormalize(make_vec_env("Pendulum-v1", n_envs=4, seed=0, vec_env_cls=vec_env_cls, vec_env_kwargs=kwargs))
        model = TRPO("MlpPolicy", env, n_steps=64, seed=0, n_critic_updates=3)
        model.learn(768)
        env.close()
        return th.nn.utils.parameters_to_vector(model.policy.parameters()).detach()

    assert th.equal(learn(DummyVecEnv), learn(SplitVecEnv, n_processes=2, **FORK))


def test_per_env_methods_reach_the_envs_at_the_indices():
    dummy, split = _pair("CartPole-v1", 5, 3)
    try:
        for env in (dummy, split):
            env.reset()
        for indices in (None, 0, [1, 4], [4, 1, 2], range(2, 5)):
            # each env's seed tells the envs apart (the base seed 3 plus its index)
            assert split.get_attr("np_random_seed", indices) == dummy.get_attr("np_random_seed", indices)
            assert split.env_method("get_episode_rewards", indices=indices) == dummy.env_method(
                "get_episode_rewards", indices=indices)
        assert split.get_attr("np_random_seed", [4, 1, 2]) == [7, 4, 5]
        split.set_attr("marker", "set", indices=[1, 4])
        assert split.get_attr("marker", [1, 4]) == ["set", "set"]
        for index in (0, 3):  # set on those two only: the same error from this process's env and a worker's
            with pytest.raises(AttributeError, match="marker"):
                split.get_attr("marker", [index])
        assert split.env_is_wrapped(Monitor) == [True] * 5
        assert split.env_is_wrapped(gym.wrappers.RescaleAction, indices=[0, 3]) == [False, False]
        with pytest.raises(IndexError, match="out of range"):
            split.get_attr("spec", [5])
    finally:
        dummy.close(), split.close()


def test_an_error_in_a_worker_is_raised_here_and_the_env_goes_on():
    split = make_vec_env("CartPole-v1", n_envs=4, seed=0, vec_env_cls=SplitVecEnv, vec_env_kwargs={"n_processes": 2, **FORK})
    try:
        split.reset()
        with pytest.raises(AttributeError, match="no_such_method") as raised:
            split.env_method("no_such_method", indices=[3])
        assert "raised in a SplitVecEnv worker process" in str(raised.value.__cause__)
        # the worker answered the error and serves the next command
        obs, *_ = split.step(np.zeros(4, dtype=np.int64))
        assert obs.shape == (4, 4)
    finally:
        split.close()


def test_closing_stops_the_worker_processes_started_by_the_default_method():
    split = make_vec_env("CartPole-v1", n_envs=3, vec_env_cls=SplitVecEnv, vec_env_kwargs={"n_processes": 3})
    processes = list(split.processes)
    assert len(processes) == 2 and all(process.is_alive() for process in processes)
    split.reset()
    split.close()
    assert not any(process.is_alive() for process in processes)
    split.close()  # a second close is a no-op


@pytest.mark.parametrize("n_processes", [0, 4, 1.5, True])
def test_n_processes_outside_one_to_the_number_of_envs_is_refused(n_processes):
    with pytest.raises(ValueError, match="n_processes must be an int from 1 to the number of envs"):
        SplitVecEnv([lambda: gym.make("CartPole-v1")] * 3, n_processes=n_processes)


def _main():
    pytest.importorskip("rl_zoo3", reason="the sb3-pg command needs the zoo extra")  # (the lowest-versions CI step)
    from sb3_pg.cli import main

    return main


@pytest.mark.e2e
def test_sb3_pg_train_with_env_processes_trains_in_a_split_vec_env(tmp_path, monkeypatch):
    main = _main()
    from sb3_pg.zoo.experiment_manager import SB3PGExperimentManager

    built = {}
    create_envs = SB3PGExperimentManager.create_envs

    def noting(self, n_envs, eval_env=False, no_log=False):
        env = create_envs(self, n_envs, eval_env=eval_env, no_log=no_log)
        built["eval" if eval_env else "train"] = env.unwrapped if hasattr(env, "unwrapped") else env
        return env

    monkeypatch.setattr(SB3PGExperimentManager, "create_envs", noting)
    main(["train", "--algo", "sb3pg_trpo", "--env", "CartPole-v1", "-n", "1024", "-f", str(tmp_path), "--eval-freq", "512",
          "--eval-episodes", "1", "--verbose", "0", "--env-processes", "2"])
    assert isinstance(built["train"], SplitVecEnv) and built["train"].shares == [(0, 1), (1, 2)]
    assert isinstance(built["eval"], SplitVecEnv) and built["eval"].processes == []  # evaluated in this process
    assert (tmp_path / "sb3pg_trpo" / "CartPole-v1_1" / "CartPole-v1.zip").is_file()


@pytest.mark.parametrize("flags, message", [
    (["--env-processes", "0"], "--env-processes must be >= 1"),
    (["--env-processes", "2", "--vec-env", "subproc"], "cannot go with --vec-env subproc"),
    (["--env-processes", "3"], "needs at least as many envs, the entry has n_envs=2"),
])
def test_env_processes_that_cannot_be_are_refused(tmp_path, capsys, flags, message):
    main = _main()
    with pytest.raises(SystemExit) as exit_:
        main(["train", "--algo", "sb3pg_trpo", "--env", "CartPole-v1", "-n", "1024", "-f", str(tmp_path), "--verbose", "0",
              *flags])
    assert exit_.value.code == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "sb3pg_trpo").exists() or not any((tmp_path / "sb3pg_trpo").iterdir())
