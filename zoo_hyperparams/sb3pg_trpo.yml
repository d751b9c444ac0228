# TRPO (sb3-pg), rl-zoo format: `sb3-pg train --algo sb3pg_trpo --env ENV`.
# Thesis entries reproduce Table 4.2 (Table 4.3 is in thesis/table4_3*.yml); entries marked
# "ours" are not the thesis's. Value-by-value sources: docs/hyperparameters.md.
# Everywhere: Algorithm 4's line search with Table 4.1 (accept ratio 0.1, backtrack ratio 0.8,
# 15 backtracks = 16 step sizes), the default of TRPO itself; target_kl is delta (true KL).

# ours: any env without an entry
default:
  n_timesteps: !!float 1e6
  policy: 'MlpPolicy'

# Table 4.2, MountainCar (experiment table4.2-mountaincar): Linear policy, 20 whole episodes per
# batch, 10 envs, delta 0.001, no GAE (gamma 1, lambda 1), 100 iterations
MountainCarContinuous-v0:
  n_envs: 10
  n_timesteps: !!float 3e6
  policy: 'MlpPolicy'
  batch_episodes: 20
  gamma: 1.0
  gae_lambda: 1.0
  target_kl: 0.001
  policy_kwargs: "dict(net_arch=dict(pi=[], vf=[20]), activation_fn=nn.Tanh)"
  # the thesis's code, where the text is silent (docs/hyperparameters.md)
  clip_actions: false
  bootstrap_time_limits: false
  critic_time_feature: true
  value_target_mixing: 0.1
  cg_damping: !!float 1e-3
  cg_max_steps: 10
  fisher_sample_fraction: 0.5
  callback:
    - sb3_pg.common.callbacks.StopTrainingOnIterations:
        max_iterations: 100

# Table 4.2, CartPole (experiment table4.2-cartpole; the default of `sb3-pg`): Mlp:32:elu,
# 8 envs x 250 = 2000 steps, 100 iterations, delta 0.001; the thesis varies gamma, lambda in
# 0.97..1 (gamma 0.99, lambda 0.97 here)
CartPole-v0:
  n_envs: 8
  n_timesteps: 200000
  policy: 'MlpPolicy'
  n_steps: 250
  gamma: 0.99
  gae_lambda: 0.97
  target_kl: 0.001
  policy_kwargs: "dict(net_arch=dict(pi=[32], vf=[32]), activation_fn=nn.ELU)"
  # the thesis's code, where the text is silent (docs/hyperparameters.md)
  bootstrap_time_limits: false
  critic_time_feature: true
  value_target_mixing: 0.1
  cg_damping: !!float 1e-3
  cg_max_steps: 10
  fisher_sample_fraction: 0.5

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

# ours: Table 4.2's CartPole settings on the 500-step task, and a larger trust region
CartPole-v1: &ours-cartpole
  n_envs: 8
  n_timesteps: !!float 3e5
  policy: 'MlpPolicy'
  n_steps: 250
  gamma: 0.99
  gae_lambda: 0.97
  target_kl: 0.01
  policy_kwargs: "dict(net_arch=dict(pi=[32], vf=[32]), activation_fn=nn.ELU)"

# ours
Acrobot-v1:
  <<: *ours-cartpole

# ours
Pendulum-v1:
  n_envs: 8
  n_timesteps: !!float 1e6
  policy: 'MlpPolicy'
  n_steps: 256
  gamma: 0.95
  gae_lambda: 0.95
  target_kl: 0.01
  policy_kwargs: "dict(net_arch=dict(pi=[64, 64], vf=[64, 64]), activation_fn=nn.Tanh)"
