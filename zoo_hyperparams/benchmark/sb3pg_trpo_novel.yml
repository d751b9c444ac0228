# Our feed-forward TRPO on the recurrent benchmark's tasks (issue 38: what memory adds), rl-zoo format:
# `sb3-pg benchmark --runs sb3pg_trpo:CartPoleNoVel-v1@zoo_hyperparams/benchmark/sb3pg_trpo_novel.yml`.
# Each entry is zoo_hyperparams/sb3pg_trpo_lstm.yml's (translated from rl-zoo's ppo_lstm.yml) with the
# LSTM taken out: MlpPolicy, the same MLP heads (net_arch, activation, ortho_init, log_std_init), batch,
# critic fit and trust region.
# PendulumNoVel-v1: n_steps 256, MountainCarContinuousNoVel-v0: n_steps 128, as the recurrent entries
# (zoo_hyperparams/sb3pg_trpo_lstm.yml says why).

# any env without an entry
default:
  n_timesteps: !!float 1e5
  policy: 'MlpPolicy'

PendulumNoVel-v1:
  normalize: true
  n_envs: 4
  n_timesteps: !!float 1e5
  policy: 'MlpPolicy'
  n_steps: 256  # ppo_lstm.yml's 1024: see the header
  gae_lambda: 0.95
  gamma: 0.9
  use_sde: true
  sde_sample_freq: 4
  policy_kwargs: "dict(ortho_init=False, activation_fn=nn.ReLU, net_arch=dict(pi=[64], vf=[64]))"
  normalize_advantage: true
  value_target: 'lambda_return'
  value_fitter: 'adam'
  n_critic_updates: 10
  batch_size: 128
  learning_rate: !!float 1e-3
  target_kl: 0.01

CartPoleNoVel-v1:
  normalize: true
  n_envs: 8
  n_timesteps: !!float 1e5
  policy: 'MlpPolicy'
  n_steps: 32
  gae_lambda: 0.8
  gamma: 0.98
  policy_kwargs: "dict(ortho_init=False, activation_fn=nn.ReLU, net_arch=dict(pi=[64], vf=[64]))"
  normalize_advantage: true
  value_target: 'lambda_return'
  value_fitter: 'adam'
  n_critic_updates: 20
  batch_size: 256
  learning_rate: lin_0.001
  target_kl: 0.01

MountainCarContinuousNoVel-v0:
  normalize: true
  n_envs: 8
  n_timesteps: !!float 3e5
  policy: 'MlpPolicy'
  n_steps: 128  # ppo_lstm.yml's 1024: see the header
  gamma: 0.9999
  gae_lambda: 0.9
  use_sde: true
  sde_sample_freq: 8
  policy_kwargs: "dict(log_std_init=0.0, ortho_init=False, net_arch=dict(pi=[64], vf=[64]))"
  normalize_advantage: true
  value_target: 'lambda_return'
  value_fitter: 'adam'
  n_critic_updates: 10
  batch_size: 256
  learning_rate: !!float 7.77e-05
  target_kl: 0.01

LunarLanderContinuousNoVel-v3:
  normalize: true
  n_envs: 32
  n_timesteps: !!float 5e6
  policy: 'MlpPolicy'
  n_steps: 512
  gae_lambda: 0.98
  gamma: 0.999
  policy_kwargs: "dict(ortho_init=False, activation_fn=nn.ReLU, net_arch=dict(pi=[64], vf=[64]))"
  normalize_advantage: true
  value_target: 'lambda_return'
  value_fitter: 'adam'
  n_critic_updates: 4
  batch_size: 128
  learning_rate: !!float 3e-4
  target_kl: 0.01
