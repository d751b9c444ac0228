# RecurrentTRPO (sb3-pg), rl-zoo format: `sb3-pg train --algo sb3pg_trpo_lstm --env ENV`.
# Translated from rl-zoo 2.9.2's tuned RecurrentPPO entries (rl_zoo3/hyperparams/ppo_lstm.yml), its
# POMDP tasks (rl_zoo3 registers them: the observation without its velocities, MaskVelocityWrapper).
# Kept as they are: the env (normalize, n_envs, n_timesteps, the policy and its policy_kwargs, gSDE),
# the batch (n_steps; PendulumNoVel's and MountainCarContinuousNoVel's excepted, below), gamma and gae_lambda; PPO's advantage normalisation and TD(lambda) value
# target (normalize_advantage, value_target: lambda_return: what RecurrentPPO does).
# PPO's learning_rate, n_epochs and batch_size drive one Adam over actor and critic; here the critic
# has its own fit, value_fitter: 'adam', with PPO's rate, epochs and minibatch size (learning_rate,
# n_critic_updates, batch_size; minibatches of whole sequences). The policy step is TRPO's trust region, sb3-contrib's TRPO defaults (target_kl 0.01).
# Dropped (no such thing here): clip_range, ent_coef, vf_coef, max_grad_norm.
# PendulumNoVel-v1's batch is not ppo_lstm.yml's: its 4 envs x 1024 steps leave a trust-region method
# 25 policy steps in the 1e5-step budget, where PPO takes 10 epochs of minibatch steps on each batch;
# RecurrentTRPO ended at -976 and -952 (seeds 0, 1) with it. RecurrentTRPO tuned on seeds 10 and 11 (not the
# benchmark's 0-4; docs/benchmarks/recurrent_tuning), the final AverageReturn: n_steps 256 (100 policy steps) -262 / -243,
# 256 with target_kl 0.03 -286 / -282, 512 with target_kl 0.03 -282 / -241, 1024 with target_kl 0.05
# -312 / -333; n_steps 256 for all three algorithms here (they share the batch) and the feed-forward entry.
# MountainCarContinuousNoVel-v0's batch is not ppo_lstm.yml's either: its 8 envs x 1024 steps leave 36
# policy steps in the 3e5-step budget. RecurrentTRPO on seeds 10 and 11 (docs/benchmarks/recurrent_tuning),
# the final AverageReturn: n_steps 1024 92.2 / 87.5, 256 92.7 / 90.3, 128 93.1 / 92.8 (293 policy
# steps); n_steps 128 for all three algorithms and the feed-forward entry.
# LunarLanderContinuousNoVel: ppo_lstm.yml's entry names -v2; gymnasium 1.x has -v3 (rl_zoo3 registers
# LunarLanderContinuousNoVel-v3), with the same settings (ppo_lstm.yml's lunar defaults, PPO's default rate 3e-4).

# any env without an entry
default:
  n_timesteps: !!float 1e5
  policy: 'MlpLstmPolicy'

PendulumNoVel-v1:
  normalize: true
  n_envs: 4
  n_timesteps: !!float 1e5
  policy: 'MlpLstmPolicy'
  n_steps: 256  # ppo_lstm.yml's 1024: see the header
  gae_lambda: 0.95
  gamma: 0.9
  use_sde: true
  sde_sample_freq: 4
  policy_kwargs: "dict(ortho_init=False, activation_fn=nn.ReLU, lstm_hidden_size=64, enable_critic_lstm=True,
                       net_arch=dict(pi=[64], vf=[64]))"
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
  policy: 'MlpLstmPolicy'
  n_steps: 32
  gae_lambda: 0.8
  gamma: 0.98
  policy_kwargs: "dict(ortho_init=False, activation_fn=nn.ReLU, lstm_hidden_size=64, enable_critic_lstm=True,
                       net_arch=dict(pi=[64], vf=[64]))"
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
  policy: 'MlpLstmPolicy'
  n_steps: 128  # ppo_lstm.yml's 1024: see the header
  gamma: 0.9999
  gae_lambda: 0.9
  use_sde: true
  sde_sample_freq: 8
  policy_kwargs: "dict(log_std_init=0.0, ortho_init=False, lstm_hidden_size=32, enable_critic_lstm=True,
                       net_arch=dict(pi=[64], vf=[64]))"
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
  policy: 'MlpLstmPolicy'
  n_steps: 512
  gae_lambda: 0.98
  gamma: 0.999
  policy_kwargs: "dict(ortho_init=False, activation_fn=nn.ReLU, lstm_hidden_size=64, enable_critic_lstm=True,
                       net_arch=dict(pi=[64], vf=[64]))"
  normalize_advantage: true
  value_target: 'lambda_return'
  value_fitter: 'adam'
  n_critic_updates: 4
  batch_size: 128
  learning_rate: !!float 3e-4
  target_kl: 0.01
