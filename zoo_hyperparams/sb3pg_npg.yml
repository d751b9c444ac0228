# NPG (sb3-pg), rl-zoo format: `sb3-pg train --algo sb3pg_npg --env ENV`.
# Thesis entries say which figure they reproduce; entries marked "ours" are not the thesis's.
# Value-by-value sources: docs/hyperparameters.md.

# ours: any env without an entry
default:
  n_timesteps: !!float 1e5
  policy: 'MlpPolicy'

# Fig. 3.1 (experiment fig3.1-npg-mountaincar): the Fig. 2.3 settings with the natural gradient:
# Linear policy, 20 whole episodes per batch, gamma 1, alpha_k = 1/k (beta = 1), 200 iterations.
# CG iterations and damping are not given: the thesis's code's 10 and 1e-3. n_envs 10 is ours.
MountainCarContinuous-v0:
  n_envs: 10
  n_timesteps: !!float 6e6
  policy: 'MlpPolicy'
  batch_episodes: 20
  gamma: 1.0
  gae_lambda: 1.0
  learning_rate: 1.0
  step_schedule: harmonic
  policy_kwargs: "dict(net_arch=dict(pi=[], vf=[20]), activation_fn=nn.Tanh)"
  # the thesis's code, where the text is silent (docs/hyperparameters.md)
  clip_actions: false
  bootstrap_time_limits: false
  critic_time_feature: true
  value_target_mixing: 0.1
  cg_damping: !!float 1e-3
  cg_max_steps: 10
  fisher_sample_fraction: 0.4
  callback:
    - sb3_pg.common.callbacks.StopTrainingOnIterations:
        max_iterations: 200

# Fig. 3.2 (experiment fig3.2-npg-cartpole): Fig. 2.4's settings (Mlp:32:elu, 8 envs x 250,
# 100 iterations, gamma 0.99) with the natural gradient "in the same fashion of the
# MountainCarContinuous-v0 experiments": alpha_k = 1/k (beta 1); the thesis varies gae_lambda in 0.96..1.0.
CartPole-v0:
  n_envs: 8
  n_timesteps: 200000
  policy: 'MlpPolicy'
  n_steps: 250
  gamma: 0.99
  gae_lambda: 0.97
  learning_rate: 1.0
  step_schedule: harmonic
  policy_kwargs: "dict(net_arch=dict(pi=[32], vf=[32]), activation_fn=nn.ELU)"
  # the thesis's code, where the text is silent (docs/hyperparameters.md)
  bootstrap_time_limits: false
  critic_time_feature: true
  value_target_mixing: 0.1
  cg_damping: !!float 1e-3
  cg_max_steps: 10
  fisher_sample_fraction: 0.4

# ours: KL-normalised natural steps
CartPole-v1:
  n_envs: 8
  n_timesteps: !!float 3e5
  policy: 'MlpPolicy'
  n_steps: 256
  gamma: 0.99
  gae_lambda: 0.97
  target_kl: 0.01
  policy_kwargs: "dict(net_arch=dict(pi=[64, 64], vf=[64, 64]), activation_fn=nn.Tanh)"

# ours
Acrobot-v1:
  n_envs: 8
  n_timesteps: !!float 3e5
  policy: 'MlpPolicy'
  n_steps: 256
  gamma: 0.99
  gae_lambda: 0.97
  target_kl: 0.01
  policy_kwargs: "dict(net_arch=dict(pi=[64, 64], vf=[64, 64]), activation_fn=nn.Tanh)"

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

# ours: sb3pg_trpo.yml's LunarLander-v3 entry without the line search (TRPO = NPG + Algorithm 4)
LunarLander-v3:
  gae_lambda: 0.98
  n_envs: 2
  n_timesteps: !!float 200000
  policy: 'MlpPolicy'
  n_steps: 512
  cg_damping: 0.01
  gamma: 0.99
  n_critic_updates: 15
  value_fitter: 'adam'
  value_target: 'lambda_return'
  normalize_advantage: true
  target_kl: 0.01
  critic_learning_rate: !!float 0.001

# ours: sb3pg_trpo.yml's LunarLanderContinuous-v3 entry without the line search (TRPO = NPG + Algorithm 4)
LunarLanderContinuous-v3:
  gae_lambda: 0.95
  normalize: true
  n_envs: 2
  n_timesteps: !!float 100000
  policy: 'MlpPolicy'
  n_steps: 1024
  n_critic_updates: 20
  value_fitter: 'adam'
  value_target: 'lambda_return'
  normalize_advantage: true
  target_kl: 0.02
  cg_damping: 0.2
  critic_learning_rate: !!float 0.001

# ours: sb3pg_trpo.yml's BipedalWalker-v3 entry without the line search (TRPO = NPG + Algorithm 4)
BipedalWalker-v3:
  gae_lambda: 0.95
  normalize: true
  n_envs: 2
  n_timesteps: !!float 1e+06
  policy: 'MlpPolicy'
  batch_size: 128
  n_steps: 1024
  gamma: 0.99
  sub_sampling_factor: 1
  cg_max_steps: 25
  cg_damping: 0.4
  n_critic_updates: 20
  value_fitter: 'adam'
  value_target: 'lambda_return'
  normalize_advantage: true
  target_kl: 0.04
  critic_learning_rate: !!float 0.001

# Tianshou's MuJoCo NPG settings (examples/mujoco/mujoco_npg.py), translated: sb3pg_trpo.yml's
# MuJoCo entry without the line search and with Tianshou's fixed natural step, theta += 0.1 F^-1 g
# (its trust_region_size; no KL normalisation), damping 0.1, 10 CG steps
HalfCheetah-v5: &tianshou-npg
  normalize: true
  n_envs: 16
  n_timesteps: !!float 1e6
  policy: 'MlpPolicy'
  n_steps: 64
  gamma: 0.99
  gae_lambda: 0.95
  normalize_advantage: true
  learning_rate: 0.1
  step_schedule: 'constant'
  cg_damping: 0.1
  cg_max_steps: 10
  value_fitter: 'adam'
  value_target: 'lambda_return'
  critic_learning_rate: lin_1e-3
  n_critic_updates: 20
  batch_size: 1024
  policy_kwargs: "dict(log_std_init=-0.5)"

Hopper-v5: *tianshou-npg
Walker2d-v5: *tianshou-npg
Ant-v5: *tianshou-npg
# The rest of Tianshou's MuJoCo table (its examples use this one setting for every task)
Reacher-v5: *tianshou-npg
InvertedPendulum-v5: *tianshou-npg
InvertedDoublePendulum-v5: *tianshou-npg
Humanoid-v5: *tianshou-npg

# ours: sb3pg_trpo.yml's Swimmer-v5 entry without the line search (TRPO = NPG + Algorithm 4)
Swimmer-v5:
  gae_lambda: 0.95
  normalize: true
  n_envs: 2
  n_timesteps: !!float 1e+06
  policy: 'MlpPolicy'
  batch_size: 128
  n_steps: 1024
  gamma: 0.9999
  sub_sampling_factor: 1
  cg_max_steps: 25
  cg_damping: 0.2
  n_critic_updates: 20
  value_fitter: 'adam'
  value_target: 'lambda_return'
  normalize_advantage: true
  target_kl: 0.02
  critic_learning_rate: !!float 0.001
