"""Tianshou's TRPO, NPG and REINFORCE as benchmark peers (sb3_pg.experiments.peers.tianshou_peer)."""

import math
import warnings

import numpy as np
import pytest

from sb3_pg.experiments.benchmark import main
from sb3_pg.experiments.progress import read_progress, series
from sb3_pg.experiments.specs import parse_spec, run_folder
from sb3_pg.zoo.config import UsageError

pytest.importorskip("tianshou")


def test_a_peer_spec_takes_no_config_or_overrides():
    spec = parse_spec("tianshou_trpo:Hopper-v5")
    assert (spec.algo, spec.env) == ("tianshou_trpo", "Hopper-v5")
    with pytest.raises(UsageError, match="example's settings"):
        parse_spec("tianshou_trpo:Hopper-v5+gamma=0.9")


def test_the_examples_settings_are_built():
    import torch

    from sb3_pg.experiments.peers.tianshou_peer import build

    trpo = build("tianshou_trpo", "Hopper-v5", 1_000_000)
    assert (trpo.max_kl, trpo.backtrack_coeff, trpo.max_backtracks, trpo.optim_critic_iters) == (0.01, 0.8, 10, 20)
    assert trpo.gamma == 0.99 and trpo.gae_lambda == 0.95 and trpo.return_scaling and trpo.advantage_normalization
    actor = trpo.policy.actor
    assert torch.all(actor.sigma_param == -0.5)
    hidden = [m for m in actor.preprocess.modules() if isinstance(m, torch.nn.Linear)]
    assert [m.out_features for m in hidden] == [64, 64]
    # The mean's last layer scaled by 0.01 at the start: initial means near 0
    (mean_layer,) = [m for m in actor.mu.modules() if isinstance(m, torch.nn.Linear)]
    assert mean_layer.weight.abs().max() < 0.05 and torch.all(mean_layer.bias == 0)
    npg = build("tianshou_npg", "Hopper-v5", 1_000_000)
    assert npg.trust_region_size == 0.1 and not hasattr(npg, "max_kl")
    reinforce = build("tianshou_reinforce", "Hopper-v5", 1_000_000)
    assert reinforce.discounted_return_computation.return_standardization
    assert reinforce.policy.action_bound_method == "tanh" and trpo.policy.action_bound_method == "clip"
    # Clipped to [-1, 1], then scaled to the box: on Humanoid's [-0.4, 0.4], a raw 1 is the bound 0.4
    assert trpo.policy.action_scaling
    humanoid = build("tianshou_trpo", "Humanoid-v5", 1_000_000)
    np.testing.assert_allclose(humanoid.policy.map_action(np.array([[1.5] * 17, [-0.5] * 17])),
                               np.array([[0.4] * 17, [-0.2] * 17]), rtol=1e-6)


@pytest.mark.e2e
def test_a_peer_run_writes_our_progress_columns_and_is_evaluated(tmp_path):
    spec_text = "tianshou_trpo:Pendulum-v1"
    args = ["--runs", spec_text, "--seeds", "0", "-n", "4096", "--eval-episodes", "2", "--out", str(tmp_path), "--keep-runs"]
    main(args)
    spec = parse_spec(spec_text)
    folder = run_folder(tmp_path, spec, 0)
    (progress_file,) = folder.glob("zoo/tianshou_trpo/Pendulum-v1_1/progress.csv")
    progress = read_progress(progress_file)
    assert series(progress, "time/total_timesteps").tolist() == [1024, 2048, 3072, 4096]
    returns = series(progress, "rollout/ep_rew_mean")
    # Pendulum's episodes are 200 steps: none of the 16 envs ends one in the first three collects (64 steps each)
    assert np.isnan(returns[:3]).all() and -2000 < returns[3] < 0
    from sb3_pg.experiments.records import find_record

    record = find_record(tmp_path, spec.folder, spec.env, 0)
    assert record["result"]["timesteps"] == 4096 and len(record["evaluation"]["returns"]) == 2
    # The same seed again: the same run (CPU)
    again = tmp_path / "again"
    main([*args[:-3], "--out", str(again), "--keep-runs"])
    (repeated,) = run_folder(again, spec, 0).glob("zoo/*/*/progress.csv")
    assert series(read_progress(repeated), "rollout/ep_rew_mean")[3] == returns[3]
    assert not math.isnan(find_record(again, spec.folder, spec.env, 0)["evaluation"]["mean_return"])


@pytest.mark.e2e
@pytest.mark.parametrize("algo", ["tianshou_npg", "tianshou_reinforce"])  # actions clipped, squashed by tanh
def test_the_deterministic_evaluation_equals_tianshous_own_test_collector(tmp_path, algo):
    import gymnasium as gym
    import torch
    from tianshou.data import Collector, CollectStats
    from tianshou.env import DummyVectorEnv, VectorEnvNormObs

    from sb3_pg.experiments.peers.tianshou_peer import build, evaluate, train

    folder = train(algo, "Pendulum-v1", 3, tmp_path, 2048)
    ours, lengths = evaluate(folder, 1, 123)
    # The oracle: Tianshou's test path (its collector on a normalised env with the run's statistics frozen)
    algorithm = build(algo, "Pendulum-v1", 2048)
    state = torch.load(folder / "policy.pth", weights_only=False)
    algorithm.load_state_dict(state["model"])
    envs = VectorEnvNormObs(DummyVectorEnv([lambda: gym.make("Pendulum-v1")]), update_obs_rms=False)
    envs.set_obs_rms(state["obs_rms"])
    collector = Collector[CollectStats](algorithm, envs)
    collector.reset(gym_reset_kwargs={"seed": 123})
    stats = collector.collect(n_episode=1)
    assert lengths == [200]
    assert ours[0] == pytest.approx(float(stats.returns[0]), rel=1e-5)


def _actor_pairs(policy, actor):
    """(ours, Tianshou's) of each actor parameter: the same 64-64 tanh MLP, mean layer and log-std"""
    ours = policy.mlp_extractor.policy_net
    theirs = actor.preprocess.model.model
    return [(ours[0].weight, theirs[0].weight), (ours[0].bias, theirs[0].bias), (ours[2].weight, theirs[2].weight),
            (ours[2].bias, theirs[2].bias), (policy.action_net.weight, actor.mu.model[0].weight),
            (policy.action_net.bias, actor.mu.model[0].bias), (policy.log_std, actor.sigma_param.view(-1))]


@pytest.mark.parametrize("peer", ["tianshou_trpo", "tianshou_npg"])
def test_one_update_from_the_same_weights_on_the_same_batch_is_tianshous(peer):
    """
    The term-by-term check of the policy step (issue 25): our TRPO (NPG) at the settings of Tianshou's
    example, and Tianshou's own update code, from the same actor on the same batch and advantages,
    end at the same actor. Tianshou accepts a line-search step on any improvement: accept_ratio ~0 here.
    """
    import torch
    from stable_baselines3.common.env_util import make_vec_env
    from tianshou.data import Batch

    from sb3_pg import NPG, TRPO
    from sb3_pg.experiments.peers.tianshou_peer import build
    from tests.helpers import collect_one_rollout

    common = dict(n_steps=64, gamma=0.99, gae_lambda=0.95, normalize_advantage=True, cg_damping=0.1, cg_max_steps=10,
                  cg_residual_tol=1e-10, value_target="lambda_return", value_fitter="adam", seed=0,
                  policy_kwargs=dict(log_std_init=-0.5))
    env = make_vec_env("Hopper-v5", n_envs=4, seed=0)
    if peer == "tianshou_trpo":
        ours = TRPO("MlpPolicy", env, target_kl=0.01, line_search_shrinking_factor=0.8, line_search_max_iter=10,
                    accept_ratio=1e-9, **common)
    else:
        ours = NPG("MlpPolicy", env, learning_rate=0.1, **common)
    collect_one_rollout(ours)
    theirs = build(peer, "Hopper-v5", 10**6)
    with torch.no_grad():
        for mine, their in _actor_pairs(ours.policy, theirs.policy.actor):
            their.copy_(mine)
    data = next(ours.rollout_buffer.get(batch_size=None))
    advantages = (data.advantages - data.advantages.mean()) / data.advantages.std()  # Tianshou's normalisation
    batch = Batch(obs=data.observations.numpy(), act=data.actions, adv=advantages, logp_old=data.old_log_prob,
                  returns=data.returns, info=Batch())
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # Tianshou warns where its line search backtracks
        theirs._update_with_batch(batch, batch_size=None, repeat=1)
    before = [mine.detach().clone() for mine, _ in _actor_pairs(ours.policy, theirs.policy.actor)]
    ours.train()
    moved = False
    for (mine, their), start in zip(_actor_pairs(ours.policy, theirs.policy.actor), before, strict=True):
        torch.testing.assert_close(mine.detach(), their.detach(), rtol=1e-4, atol=1e-6)
        moved |= not torch.equal(mine.detach(), start)
    assert moved
