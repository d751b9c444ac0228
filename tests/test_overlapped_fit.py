"""
The critic fit beside the next rollout (``overlap_critic_fit``): the same parameters, optimizer
state and logs as the sequential fit, iteration for iteration, for each algorithm and each kind
of critic; a model that callbacks and ``save`` see whole; off, with a warning, where it would
not be exact.
"""

import multiprocessing
import warnings

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.callbacks import BaseCallback, CheckpointCallback
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from stable_baselines3.common.vec_env import VecNormalize

from sb3_pg import NPG, TRPO, MaskableTRPO, VanillaPG
from sb3_pg.common.policy_parts import critic_parameters
from tests.helpers import MlpTrunk, SideEnv, recording_logger
from tests.masked_envs import MaskRecordingEnv

ITERATIONS = 4

#: name -> (algorithm, env id or factory, n_envs, arguments); each a different path through the fit
CASES = {
    "vpg-lbfgs": (VanillaPG, "Pendulum-v1", 1, dict(n_steps=128)),
    "npg-adam-mixing": (NPG, "Pendulum-v1", 1, dict(n_steps=128, value_fitter="adam", n_critic_updates=3, batch_size=32,
                                                    value_target_mixing=0.1, critic_learning_rate=3e-3)),
    "trpo-adam-4-envs-vecnormalize": (TRPO, "Pendulum-v1", 4, dict(n_steps=32, value_fitter="adam", n_critic_updates=4,
                                                                   batch_size=64, value_target="lambda_return",
                                                                   normalize_advantage=True, learning_rate=lambda p: 1e-3 * p)),
    "trpo-time-feature": (TRPO, "Pendulum-v1", 2, dict(n_steps=64, critic_time_feature=True, value_fitter="adam",
                                                       n_critic_updates=2, batch_size=32)),
    "trpo-episode-batches": (TRPO, "CartPole-v1", 2, dict(batch_episodes=3, value_fitter="adam", n_critic_updates=2,
                                                          batch_size=16)),
    "npg-shared-trunk": (NPG, "CartPole-v1", 1, dict(n_steps=64, value_fitter="adam", n_critic_updates=2, batch_size=16,
                                                     policy_kwargs=dict(features_extractor_class=MlpTrunk,
                                                                        share_features_extractor=True, net_arch=[8]))),
    "masked-trpo": (MaskableTRPO, lambda: MaskRecordingEnv("multidiscrete"), 2, dict(n_steps=32, value_fitter="adam",
                                                                                    n_critic_updates=2, batch_size=16)),
    "trpo-cnn-shared": (TRPO, lambda: SideEnv(__import__("gymnasium").spaces.Discrete(2)), 1,
                        dict(n_steps=32, policy="CnnPolicy", value_fitter="adam", n_critic_updates=2, batch_size=16)),
}


class PendingDuringRollout(BaseCallback):
    """Counts the rollout steps at which a critic fit was still running."""

    def __init__(self):
        super().__init__()
        self.steps_with_fit_running = 0

    def _on_step(self) -> bool:
        overlapped = self.model.overlapped_fit
        self.steps_with_fit_running += int(overlapped is not None and overlapped.pending)
        return True


def build(case: str, overlap: bool):
    algo, env_id, n_envs, kwargs = CASES[case]
    kwargs = dict(kwargs)
    policy = kwargs.pop("policy", "MlpPolicy")
    env = make_vec_env(env_id, n_envs=n_envs, seed=0)
    if case.endswith("vecnormalize"):
        env = VecNormalize(env)
    kwargs.setdefault("policy_kwargs", dict(net_arch=[16]))
    return algo(policy, env, seed=0, overlap_critic_fit=overlap, **kwargs)


def train(case: str, overlap: bool):
    model = build(case, overlap)
    logger, output = recording_logger()
    model.set_logger(logger)
    callback = PendingDuringRollout()
    # Episode batches: 3 CartPole episodes of a near-random policy are 40-80 steps
    steps_per_batch = model.n_steps * model.n_envs if model.batch_episodes is None else 60
    model.learn(ITERATIONS * steps_per_batch, callback=callback)
    assert model._n_updates >= 3
    return model, output.rows, callback.steps_with_fit_running


def same(a, b) -> bool:
    """Bitwise equality of tensors, and of the lists, tuples, dicts and numbers that hold them."""
    if isinstance(a, th.Tensor):
        return isinstance(b, th.Tensor) and th.equal(a, b)
    if isinstance(a, (list, tuple)):
        return type(a) is type(b) and len(a) == len(b) and all(same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(same(a[key], b[key]) for key in a)
    return a == b


def assert_same_state(first, second):
    for (name, a), (_, b) in zip(first.policy.state_dict().items(), second.policy.state_dict().items(), strict=True):
        assert th.equal(a, b), name
    optimizer_a, optimizer_b = first.critic_optimizer.state_dict(), second.critic_optimizer.state_dict()
    assert optimizer_a["state"], "the critic's optimizer has state: it was stepped"
    assert same(optimizer_a, optimizer_b)


@pytest.mark.parametrize("case", list(CASES))
def test_overlapped_fit_repeats_the_sequential_fit(case):
    overlapped, rows, steps_with_fit_running = train(case, overlap=True)
    sequential, sequential_rows, sequential_running = train(case, overlap=False)
    assert overlapped.overlapped_fit is not None and sequential.overlapped_fit is None
    # It did overlap: a fit was running during the steps of every batch after the first
    assert steps_with_fit_running >= overlapped._n_updates - 1
    assert sequential_running == 0
    assert overlapped.num_timesteps == sequential.num_timesteps
    assert_same_state(overlapped, sequential)
    assert len(rows) == len(sequential_rows) >= ITERATIONS
    for row, sequential_row in zip(rows, sequential_rows, strict=True):
        keys = {key for key in row if not key.startswith("time/")}
        assert keys == {key for key in sequential_row if not key.startswith("time/")}
        assert "train/value_loss" in keys or row is rows[0]
        for key in keys:
            assert row[key] == sequential_row[key] or (np.isnan(row[key]) and np.isnan(sequential_row[key])), key
    # The worker process ends with learn()
    assert not [p for p in multiprocessing.active_children() if p.name == "sb3pg-critic-fit"]


class CriticWatcher(BaseCallback):
    """Snapshots the model's critic at every step, by rollout."""

    def __init__(self):
        super().__init__()
        self.by_rollout: list[list[th.Tensor]] = []

    def _on_rollout_start(self) -> None:
        self.by_rollout.append([])

    def _on_step(self) -> bool:
        flat = th.cat([p.detach().reshape(-1).clone() for p in critic_parameters(self.model.policy)])
        self.by_rollout[-1].append(flat)
        return True


def test_callbacks_see_one_critic_through_a_rollout_the_previous_one():
    overlapped, watcher = build("trpo-adam-4-envs-vecnormalize", overlap=True), CriticWatcher()
    overlapped.learn(3 * 32 * 4, callback=watcher)
    sequential, sequential_watcher = build("trpo-adam-4-envs-vecnormalize", overlap=False), CriticWatcher()
    sequential.learn(3 * 32 * 4, callback=sequential_watcher)
    for k, snapshots in enumerate(watcher.by_rollout):
        # Never a half-fitted critic: the same one at every step of a rollout
        assert all(th.equal(s, snapshots[0]) for s in snapshots)
        if k > 0:
            # ... the one the previous batch's values were computed with: the sequential run's
            # critic one rollout earlier, not yet the one fitted on that batch
            assert th.equal(snapshots[0], sequential_watcher.by_rollout[k - 1][0])
            assert not th.equal(snapshots[0], sequential_watcher.by_rollout[k][0])
    # The fitted critic is in place once the rollout has ended, as sequentially
    assert th.equal(*(th.cat([p.reshape(-1) for p in critic_parameters(m.policy)]) for m in (overlapped, sequential)))


def test_a_checkpoint_saved_during_a_rollout_holds_the_fitted_critic(tmp_path):
    saved = {}
    for overlap in (True, False):
        model = build("npg-adam-mixing", overlap)
        folder = tmp_path / str(overlap)
        # Saved at the 200th step: in the middle of the second rollout (128 steps each)
        model.learn(3 * 128, callback=CheckpointCallback(save_freq=200, save_path=str(folder), name_prefix="model"))
        (path,) = folder.glob("model_*.zip")
        saved[overlap] = NPG.load(path)
    assert_same_state(saved[True], saved[False])


class DropoutTrunk(BaseFeaturesExtractor):
    def __init__(self, observation_space):
        super().__init__(observation_space, features_dim=8)
        self.net = th.nn.Sequential(th.nn.Linear(observation_space.shape[0], 8), th.nn.Dropout(0.1))

    def forward(self, obs):
        return self.net(obs)


@pytest.mark.parametrize("algo", [VanillaPG, NPG, TRPO])
@pytest.mark.parametrize(("kwargs", "reason"), [
    (dict(batched_rollout=False), "batched_rollout=False runs the policy's critic at every step"),
    (dict(policy_kwargs=dict(features_extractor_class=DropoutTrunk, net_arch=[8])), "is a Dropout"),
])
def test_off_with_a_warning_where_it_would_not_be_exact(algo, kwargs, reason):
    with pytest.warns(UserWarning, match=f"overlap_critic_fit=True is off for this {algo.__name__}: .*{reason}"):
        model = algo("MlpPolicy", "CartPole-v1", n_steps=32, overlap_critic_fit=True, **kwargs)
    assert model.overlapped_fit is None
    model.learn(64)  # and it trains, fitting sequentially
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert algo("MlpPolicy", "CartPole-v1", n_steps=32, **kwargs).overlapped_fit is None  # the default: off, silently


def test_off_by_default_on_when_asked_and_kept_through_save_and_load(tmp_path):
    default = TRPO("MlpPolicy", "CartPole-v1", n_steps=32, policy_kwargs=dict(net_arch=[8]))
    assert not default.overlap_critic_fit and default.overlapped_fit is None
    model = TRPO("MlpPolicy", "CartPole-v1", n_steps=32, overlap_critic_fit=True, policy_kwargs=dict(net_arch=[8]))
    assert model.overlapped_fit is not None
    model.learn(64)
    model.save(tmp_path / "model")
    loaded = TRPO.load(tmp_path / "model", env=make_vec_env("CartPole-v1"))
    assert loaded.overlapped_fit is not None and loaded.overlapped_fit.policy is loaded.policy
    loaded.learn(64)
    off = TRPO("MlpPolicy", "CartPole-v1", n_steps=32)
    off.save(tmp_path / "off")
    assert TRPO.load(tmp_path / "off").overlapped_fit is None


def test_with_more_than_one_torch_thread_the_fit_runs_here_with_one_warning():
    model = TRPO("MlpPolicy", "CartPole-v1", n_steps=32, seed=0, overlap_critic_fit=True, policy_kwargs=dict(net_arch=[8]))
    th.set_num_threads(2)
    try:
        with pytest.warns(UserWarning, match="overlap_critic_fit=True is off for now: torch runs 2 threads") as record:
            model.learn(4 * 32)
    finally:
        th.set_num_threads(1)
    assert sum("overlap_critic_fit" in str(w.message) for w in record) == 1
    assert not [p for p in multiprocessing.active_children() if p.name == "sb3pg-critic-fit"]
    # The same numbers as the sequential fit (with two threads, as this one)
    th.set_num_threads(2)
    try:
        sequential = TRPO("MlpPolicy", "CartPole-v1", n_steps=32, seed=0, overlap_critic_fit=False,
                          policy_kwargs=dict(net_arch=[8])).learn(4 * 32)
    finally:
        th.set_num_threads(1)
    assert_same_state(model, sequential)
