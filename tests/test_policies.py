"""Every SB3 policy class with every algorithm: images, dicts, custom extractors, shared or not."""

import gymnasium as gym
import numpy as np
import pytest
import torch as th

from sb3_pg import NPG, TRPO, VanillaPG
from sb3_pg.common.policy_parts import actor_parameters, critic_parameters
from tests.helpers import MlpTrunk, SideEnv

ALGOS = [VanillaPG, NPG, TRPO]


POLICIES = {
    "mlp": ("MlpPolicy", dict(vector_only=True), dict(net_arch=[8])),
    "cnn": ("CnnPolicy", {}, dict(net_arch=[], features_extractor_kwargs=dict(features_dim=8))),
    "cnn_separate": ("CnnPolicy", {},
                     dict(net_arch=[], share_features_extractor=False, features_extractor_kwargs=dict(features_dim=8))),
    "multi_input": ("MultiInputPolicy", dict(dict_obs=True),
                    dict(net_arch=[8], features_extractor_kwargs=dict(cnn_output_dim=8))),
    "custom_shared": ("MlpPolicy", dict(vector_only=True), dict(net_arch=[8], features_extractor_class=MlpTrunk)),
    "custom_separate": ("MlpPolicy", dict(vector_only=True),
                        dict(net_arch=[8], features_extractor_class=MlpTrunk, share_features_extractor=False)),
}
ACTIONS = {
    "discrete": (gym.spaces.Discrete(2), {}),
    "box": (gym.spaces.Box(-1, 1, (1,), dtype=np.float32), {}),
    "gsde": (gym.spaces.Box(-1, 1, (1,), dtype=np.float32), dict(use_sde=True, sde_sample_freq=4)),
}


def _snapshot(module):
    return {name: (p, p.detach().clone()) for name, p in module.named_parameters()}


@pytest.mark.parametrize("algo", ALGOS)
@pytest.mark.parametrize("policy_name", list(POLICIES))
@pytest.mark.parametrize("action_name", list(ACTIONS))
def test_every_policy_trains_keeps_its_parameters_and_moves_its_trunk(algo, policy_name, action_name):
    policy, env_kwargs, policy_kwargs = POLICIES[policy_name]
    action_space, algo_kwargs = ACTIONS[action_name]
    extra = dict(target_kl=0.05) if algo is not VanillaPG else {}
    model = algo(policy, SideEnv(action_space, **env_kwargs), n_steps=32, seed=0, policy_kwargs=policy_kwargs,
                 **algo_kwargs, **extra)
    before = _snapshot(model.policy)
    model.learn(3 * 32)
    assert model._n_updates == 3
    after = dict(model.policy.named_parameters())
    assert after.keys() == before.keys()
    for name, (param, _) in before.items():
        # The same Parameter objects, still trainable: nothing was swapped for a detached copy
        assert after[name] is param and isinstance(param, th.nn.Parameter) and param.requires_grad, name
        assert th.isfinite(param).all(), name
    value_of = {id(param): value for param, value in before.values()}
    trunk = list(model.policy.pi_features_extractor.named_parameters())
    moved = {name: not th.equal(p.detach(), value_of[id(p)]) for name, p in trunk}
    if trunk:
        # The actor's step moves the trunk the actor reads
        assert all(moved.values()), moved
    if not model.policy.share_features_extractor:
        vf = list(model.policy.vf_features_extractor.parameters())
        # The critic's own extractor moves by the value fit, and is not the actor's
        assert vf and all(not th.equal(p.detach(), value_of[id(p)]) for p in vf)
        assert not {id(p) for p in vf} & {id(p) for p in actor_parameters(model.policy)}
    assert {id(p) for p in actor_parameters(model.policy)} | {id(p) for p in critic_parameters(model.policy)} == {
        id(p) for p in model.policy.parameters()
    }


@pytest.mark.e2e
@pytest.mark.parametrize("algo", [NPG, TRPO])
def test_cnn_policy_learns_what_the_image_shows(algo):
    # Chance is 4 per 8-step episode; a policy that reads the square's side gets 8
    env = SideEnv(gym.spaces.Discrete(2))
    model = algo("CnnPolicy", env, n_steps=256, seed=0, gamma=0.9, target_kl=0.02,
                 policy_kwargs=dict(net_arch=[], features_extractor_kwargs=dict(features_dim=16)))
    model.learn(4096)
    rewards = []
    obs, _ = env.reset(seed=123)
    for _ in range(200):
        action, _ = model.predict(obs, deterministic=True)
        obs, reward, _, _, _ = env.step(action)
        rewards.append(reward)
    assert np.mean(rewards) > 0.9


def test_trpo_update_with_cnn_policy_equals_sb3_contribs():
    # The MLP comparison of tests/test_npg_trpo.py with a CNN trunk shared by actor and critic:
    # the settings translated as docs/trpo.md says (Discrete actions: no KL scaling)
    import copy

    from sb3_contrib import TRPO as ContribTRPO

    policy_kwargs = dict(net_arch=[], features_extractor_kwargs=dict(features_dim=8))
    common = dict(n_steps=128, cg_max_steps=15, cg_damping=0.1, target_kl=0.01, batch_size=128, seed=0,
                  learning_rate=1e-3, policy_kwargs=policy_kwargs)
    ours = TRPO("CnnPolicy", SideEnv(gym.spaces.Discrete(2)), value_fitter="adam", line_search_max_iter=10,
                value_target="lambda_return", normalize_advantage=True, gae_lambda=0.95, **common)
    theirs = ContribTRPO("CnnPolicy", SideEnv(gym.spaces.Discrete(2)), **common)
    theirs.policy.load_state_dict(ours.policy.state_dict())
    ours.accept_ratio = 0.0  # sb3-contrib accepts any gain
    ours.n_critic_updates = theirs.n_critic_updates = 0
    ours._setup_learn(10**6, None)
    ours.collect_rollouts(ours.env, ours._init_callback(None), ours.rollout_buffer, ours.n_steps)
    theirs._setup_learn(10**6, None)
    theirs.rollout_buffer = copy.deepcopy(ours.rollout_buffer)
    start = [p.detach().clone() for p in actor_parameters(ours.policy)]
    ours.train()
    theirs.train()
    assert theirs.logger.name_to_value["train/is_line_search_success"] == 1.0
    trunk = {id(p) for p in ours.policy.features_extractor.parameters()}
    for mine, contrib, before in zip(actor_parameters(ours.policy), actor_parameters(theirs.policy), start, strict=True):
        assert th.allclose(mine, contrib, rtol=1e-4, atol=1e-6)
        if id(mine) in trunk:
            assert not th.equal(mine.detach(), before)  # both moved the CNN
