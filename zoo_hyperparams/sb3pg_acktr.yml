# ACKTR (sb3-pg), rl-zoo format: `sb3-pg train --algo sb3pg_acktr --env ENV`.
# learning_rate is eta_max, the cap of the step size, and target_kl the trust region delta of the
# K-FAC quadratic (the true KL, summed over action dimensions): the step is
# min(eta_max, sqrt(2 delta / x^T F_kfac x)) x (docs/acktr.md). Sources, entry by entry:
# - the classic-control thesis entries (MountainCarContinuous-v0, CartPole-v0): our TRPO's
#   Table 4.2 entries (batch, network, delta, the thesis's code where the text is silent), the
#   natural direction from K-FAC instead of CG and no line search, eta_max 1 (the trust region
#   sets every step);
# - CartPole-v1: our TRPO's (rl-zoo's tuned sb3-contrib entry, translated), the same way;
# - the nine MuJoCo tasks: OpenAI baselines' continuous-control ACKTR (acktr/run_mujoco.py and
#   acktr_cont.py): one env, 2500 steps a batch, gamma 0.99, lambda 0.97, 64-64 tanh Gaussian
#   policy with its log std from 0, observations normalised by a running mean and std (its
#   ZFilter; rewards not), standardised advantages, K-FAC's damping 0.01, factors inverted every
#   2 updates, and its adaptive step size that keeps the mean KL near desired_kl = 0.002 written as
#   the trust region target_kl 0.002 with eta_max 1 (the paper's rule). K-FAC's stats decay is
#   0.95, not baselines' 0.99: its adaptive step size made up for the lag of a slow average (the
#   factors of the policy 100 updates back, whose std was larger), the paper's rule does not (with
#   0.99, seed 0 of HalfCheetah took steps of 5x delta by the exact KL). Its critic (a 64-64 ELU
#   network fitted by K-FAC for 25 full-batch steps at rate 0.001) as our Adam fit of the
#   lambda-return, 25 full-batch steps at 0.001, with the policy's tanh (SB3 has one activation
#   for both networks).

# ours: any env without an entry
default:
  n_timesteps: !!float 1e6
  policy: 'MlpPolicy'

# Table 4.2, MountainCar: Linear policy, 20 whole episodes per batch, 10 envs, delta 0.001, no GAE
MountainCarContinuous-v0:
  n_envs: 10
  n_timesteps: !!float 3e6
  policy: 'MlpPolicy'
  batch_episodes: 20
  gamma: 1.0
  gae_lambda: 1.0
  target_kl: 0.001
  learning_rate: 1.0
  policy_kwargs: "dict(net_arch=dict(pi=[], vf=[20]), activation_fn=nn.Tanh)"
  # the thesis's code, where the text is silent (docs/hyperparameters.md)
  clip_actions: false
  bootstrap_time_limits: false
  critic_time_feature: true
  value_target_mixing: 0.1
  fisher_sample_fraction: 0.5
  callback:
    - sb3_pg.common.callbacks.StopTrainingOnIterations:
        max_iterations: 100

# Table 4.2, CartPole: Mlp:32:elu, 8 envs x 250 = 2000 steps, 100 iterations, delta 0.001
CartPole-v0:
  n_envs: 8
  n_timesteps: 200000
  policy: 'MlpPolicy'
  n_steps: 250
  gamma: 0.99
  gae_lambda: 0.97
  target_kl: 0.001
  learning_rate: 1.0
  policy_kwargs: "dict(net_arch=dict(pi=[32], vf=[32]), activation_fn=nn.ELU)"
  # the thesis's code, where the text is silent (docs/hyperparameters.md)
  bootstrap_time_limits: false
  critic_time_feature: true
  value_target_mixing: 0.1
  fisher_sample_fraction: 0.5

# Our TRPO's CartPole-v1 entry (rl-zoo's tuned sb3-contrib one), the natural direction from K-FAC
CartPole-v1:
  gae_lambda: 0.98
  n_envs: 2
  n_timesteps: !!float 100000
  policy: 'MlpPolicy'
  n_steps: 512
  batch_size: 512
  gamma: 0.99
  critic_learning_rate: !!float 0.001
  n_critic_updates: 20
  value_fitter: 'adam'
  value_target: 'lambda_return'
  normalize_advantage: true
  target_kl: 0.01
  learning_rate: 1.0

# OpenAI baselines' continuous ACKTR (see the top of this file)
HalfCheetah-v5: &baselines-acktr
  normalize: "dict(norm_obs=True, norm_reward=False)"
  n_envs: 1
  n_timesteps: !!float 1e6
  policy: 'MlpPolicy'
  n_steps: 2500
  gamma: 0.99
  gae_lambda: 0.97
  normalize_advantage: true
  target_kl: 0.002
  learning_rate: 1.0
  kfac_stat_decay: 0.95
  kfac_damping: 0.01
  kfac_inverse_update_freq: 2
  value_fitter: 'adam'
  value_target: 'lambda_return'
  critic_learning_rate: !!float 1e-3
  n_critic_updates: 25
  batch_size: 2500
  policy_kwargs: "dict(net_arch=dict(pi=[64, 64], vf=[64, 64]), activation_fn=nn.Tanh, log_std_init=0.0)"

Hopper-v5: *baselines-acktr
Walker2d-v5: *baselines-acktr
Ant-v5: *baselines-acktr
Swimmer-v5: *baselines-acktr
Reacher-v5: *baselines-acktr
InvertedPendulum-v5: *baselines-acktr
InvertedDoublePendulum-v5: *baselines-acktr
Humanoid-v5: *baselines-acktr
