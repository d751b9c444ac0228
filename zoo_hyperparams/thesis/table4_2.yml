# Table 4.2's Box2D and MuJoCo runs (experiments table4.2-bipedalwalker, table4.2-lunarlander,
# table4.2-halfcheetah, table4.2-ant): 10M to 50M steps each, so not the default entries of their
# envs (zoo_hyperparams/sb3pg_trpo.yml has 1M-step ones). Every entry: Algorithm 4's line search
# with Table 4.1 (TRPO's defaults), target_kl is delta (true KL).

# Table 4.2, Box2D (experiments table4.2-bipedalwalker, table4.2-lunarlander): Mlp:100-50-25:elu,
# 16 envs x 625 = 10000 steps, delta 0.001; the thesis varies gamma in {0.98, 0.99} and lambda in
# {0.97, 0.98, 0.99}. BipedalWalker 1000 iterations; its one solved trial used 0.98 / 0.97.
BipedalWalker-v3:
  n_envs: 16
  n_timesteps: !!float 1e7
  policy: 'MlpPolicy'
  n_steps: 625
  gamma: 0.98
  gae_lambda: 0.97
  target_kl: 0.001
  policy_kwargs: "dict(net_arch=dict(pi=[100, 50, 25], vf=[100, 50, 25]), activation_fn=nn.ELU)"
  # the thesis's code, where the text is silent (docs/hyperparameters.md)
  clip_actions: false
  bootstrap_time_limits: false
  critic_time_feature: true
  value_target_mixing: 0.1
  cg_damping: !!float 1e-3
  cg_max_steps: 10
  fisher_sample_fraction: 0.5

# LunarLander 500 iterations; its best trial (184) used gamma 0.98, lambda 0.99
LunarLanderContinuous-v3:
  n_envs: 16
  n_timesteps: !!float 5e6
  policy: 'MlpPolicy'
  n_steps: 625
  gamma: 0.98
  gae_lambda: 0.99
  target_kl: 0.001
  policy_kwargs: "dict(net_arch=dict(pi=[100, 50, 25], vf=[100, 50, 25]), activation_fn=nn.ELU)"
  # the thesis's code, where the text is silent (docs/hyperparameters.md)
  clip_actions: false
  bootstrap_time_limits: false
  critic_time_feature: true
  value_target_mixing: 0.1
  cg_damping: !!float 1e-3
  cg_max_steps: 10
  fisher_sample_fraction: 0.5

# Table 4.2, MuJoCo stand-ins for the Roboschool tasks (experiments table4.2-halfcheetah,
# table4.2-ant): 16 envs x 625 = 10000 steps, 5000 iterations, delta 0.001. The thesis tried
# "several architectures" without listing them: Mlp:64-64:elu and gamma 0.99, lambda 0.98 are ours.
HalfCheetah-v5: &thesis-mujoco
  n_envs: 16
  n_timesteps: !!float 5e7
  policy: 'MlpPolicy'
  n_steps: 625
  gamma: 0.99
  gae_lambda: 0.98
  target_kl: 0.001
  policy_kwargs: "dict(net_arch=dict(pi=[64, 64], vf=[64, 64]), activation_fn=nn.ELU)"
  # the thesis's code, where the text is silent (docs/hyperparameters.md)
  clip_actions: false
  bootstrap_time_limits: false
  critic_time_feature: true
  value_target_mixing: 0.1
  cg_damping: !!float 1e-3
  cg_max_steps: 10
  fisher_sample_fraction: 0.5

Ant-v5:
  <<: *thesis-mujoco
