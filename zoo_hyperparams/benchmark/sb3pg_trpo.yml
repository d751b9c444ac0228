# sb3-pg's TRPO with the settings of benchmark/trpo.yml (sb3-contrib, rl-zoo tuned), translated
# where the two differ (docs/trpo.md): sb3-contrib's defaults made explicit (gae_lambda 0.95,
# normalize_advantage, 10 line-search tries), its critic (Adam minibatches on the lambda-return),
# and, for a d-dimensional Box action, target_kl and cg_damping x d: sb3-contrib's KL is the mean
# over action dimensions of the per-dimension KL, ours the true (summed) KL, and scaling both by d
# gives the very same update.
# Only accept_ratio (0.1, Table 4.1) has no sb3-contrib counterpart.
CartPole-v1:
  n_envs: 2
  n_timesteps: !!float 1e5
  policy: 'MlpPolicy'
  n_steps: 512
  batch_size: 512
  cg_damping: !!float 1e-3
  gae_lambda: 0.98
  gamma: 0.99
  learning_rate: !!float 1e-3
  n_critic_updates: 20
  target_kl: 0.01
  value_fitter: adam
  value_target: lambda_return
  normalize_advantage: true
  line_search_max_iter: 10

# 1-d action: target_kl and cg_damping x 1
Pendulum-v1:
  n_envs: 2
  n_timesteps: !!float 1e5
  policy: 'MlpPolicy'
  n_steps: 1024
  gamma: 0.9
  gae_lambda: 0.95
  n_critic_updates: 15
  use_sde: True
  sde_sample_freq: 4
  target_kl: 0.01
  value_fitter: adam
  value_target: lambda_return
  normalize_advantage: true
  line_search_max_iter: 10

# 2-d action: target_kl 0.01 x 2, cg_damping 0.1 x 2
LunarLanderContinuous-v3:
  normalize: true
  n_envs: 2
  n_timesteps: !!float 1e5
  policy: 'MlpPolicy'
  n_steps: 1024
  gae_lambda: 0.95
  n_critic_updates: 20
  cg_damping: 0.2
  target_kl: 0.02
  value_fitter: adam
  value_target: lambda_return
  normalize_advantage: true
  line_search_max_iter: 10

# 6-d action: target_kl 0.04 x 6, cg_damping 0.1 x 6
HalfCheetah-v5: &mujoco
  normalize: true
  n_envs: 2
  n_timesteps: !!float 1e6
  policy: 'MlpPolicy'
  batch_size: 128
  n_steps: 1024
  gamma: 0.99
  gae_lambda: 0.95
  sub_sampling_factor: 1
  cg_max_steps: 25
  cg_damping: 0.6
  n_critic_updates: 20
  learning_rate: !!float 1e-3
  target_kl: 0.24
  value_fitter: adam
  value_target: lambda_return
  normalize_advantage: true
  line_search_max_iter: 10

# rl-zoo's Hopper-v4, Walker2d-v4, Ant-v4 (HalfCheetah's with target_kl 0.01), translated:
# 3-d action: target_kl 0.01 x 3, cg_damping 0.1 x 3
Hopper-v5:
  <<: *mujoco
  cg_damping: 0.3
  target_kl: 0.03

# 6-d action
Walker2d-v5:
  <<: *mujoco
  cg_damping: 0.6
  target_kl: 0.06

# 8-d action
Ant-v5:
  <<: *mujoco
  cg_damping: 0.8
  target_kl: 0.08

# rl-zoo's Swimmer-v4 (the MuJoCo defaults with gamma 0.9999), translated: 2-d action
Swimmer-v5:
  <<: *mujoco
  gamma: 0.9999
  cg_damping: 0.2
  target_kl: 0.02
