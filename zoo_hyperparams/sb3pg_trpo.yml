# TRPO (sb3-pg), rl-zoo format: `sb3-pg train --algo sb3pg_trpo --env ENV`.
# The classic-control thesis entries (MountainCarContinuous-v0, CartPole-v0) reproduce Table 4.2;
# every other entry is rl-zoo's tuned sb3-contrib TRPO entry translated to ours (docs/trpo.md):
# sb3-contrib's defaults made explicit (gae_lambda 0.95, normalised advantages, 10 line-search
# tries), its critic (Adam minibatches on the lambda-return), and target_kl and cg_damping x d
# for a d-dimensional Box action (its KL is the per-dimension mean, ours the true KL), so that
# one update is sb3-contrib's. rl-zoo has no MuJoCo -v5 entries: its -v4 ones are used.
# Table 4.2's Box2D and MuJoCo runs (10M-50M steps) are in thesis/table4_2.yml, Table 4.3's in
# thesis/table4_3*.yml (`sb3-pg experiments`). Value-by-value sources: docs/hyperparameters.md.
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

# rl-zoo 2.9.2's tuned sb3-contrib entry (CartPole-v1)
CartPole-v1:
  gae_lambda: 0.98
  n_envs: 2
  n_timesteps: !!float 100000
  policy: 'MlpPolicy'
  n_steps: 512
  batch_size: 512
  cg_damping: !!float 0.001
  gamma: 0.99
  learning_rate: !!float 0.001
  n_critic_updates: 20
  value_fitter: 'adam'
  value_target: 'lambda_return'
  normalize_advantage: true
  line_search_max_iter: 10
  target_kl: 0.01

# rl-zoo 2.9.2's tuned sb3-contrib entry (Acrobot-v1)
Acrobot-v1:
  gae_lambda: 0.95
  normalize: true
  n_envs: 2
  n_timesteps: !!float 100000
  policy: 'MlpPolicy'
  n_steps: 1024
  value_fitter: 'adam'
  value_target: 'lambda_return'
  normalize_advantage: true
  line_search_max_iter: 10
  target_kl: 0.01

# rl-zoo 2.9.2's tuned sb3-contrib entry (MountainCar-v0)
MountainCar-v0:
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
  line_search_max_iter: 10
  target_kl: 0.01

# rl-zoo 2.9.2's tuned sb3-contrib entry (Pendulum-v1)
Pendulum-v1:
  gae_lambda: 0.95
  n_envs: 2
  n_timesteps: !!float 100000
  policy: 'MlpPolicy'
  n_steps: 1024
  gamma: 0.9
  n_critic_updates: 15
  use_sde: true
  sde_sample_freq: 4
  value_fitter: 'adam'
  value_target: 'lambda_return'
  normalize_advantage: true
  line_search_max_iter: 10
  target_kl: 0.01

# rl-zoo 2.9.2's tuned sb3-contrib entry (LunarLander-v3)
LunarLander-v3:
  gae_lambda: 0.98
  n_envs: 2
  n_timesteps: !!float 200000
  policy: 'MlpPolicy'
  n_steps: 512
  cg_damping: 0.01
  gamma: 0.99
  learning_rate: !!float 0.001
  n_critic_updates: 15
  value_fitter: 'adam'
  value_target: 'lambda_return'
  normalize_advantage: true
  line_search_max_iter: 10
  target_kl: 0.01

# rl-zoo 2.9.2's tuned sb3-contrib entry (LunarLanderContinuous-v3), 2-d action: target_kl and cg_damping x 2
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
  line_search_max_iter: 10
  target_kl: 0.02
  cg_damping: 0.2

# rl-zoo 2.9.2's tuned sb3-contrib entry (BipedalWalker-v3), 4-d action: target_kl and cg_damping x 4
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
  learning_rate: !!float 0.001
  value_fitter: 'adam'
  value_target: 'lambda_return'
  normalize_advantage: true
  line_search_max_iter: 10
  target_kl: 0.04

# Tianshou's MuJoCo TRPO settings (examples/mujoco/mujoco_trpo.py, behind its published 1M-step
# results), translated (docs/hyperparameters.md): its 16 envs x 1024-step collect (64 steps per
# env), max_kl 0.01 (a true KL, as ours), its damping 0.1 and 10 CG steps, 10 step sizes shrunk by
# 0.8; its critic: 20 full-batch Adam steps on the lambda-return, learning rate 1e-3 decaying
# linearly; GAE 0.95, normalised advantages, running normalisation of observations and returns
# (ours: VecNormalize), log-std starting at -0.5. SB3's MlpPolicy is already its 64-64 tanh
# networks with orthogonal initialisation. rl-zoo's tuned sb3-contrib entries, translated, are
# zoo_hyperparams/benchmark/sb3pg_trpo.yml (lower here: docs/benchmarks.md, MuJoCo).
HalfCheetah-v5: &tianshou-trpo
  normalize: true
  n_envs: 16
  n_timesteps: !!float 1e6
  policy: 'MlpPolicy'
  n_steps: 64
  gamma: 0.99
  gae_lambda: 0.95
  normalize_advantage: true
  target_kl: 0.01
  cg_damping: 0.1
  cg_max_steps: 10
  line_search_shrinking_factor: 0.8
  line_search_max_iter: 10
  value_fitter: 'adam'
  value_target: 'lambda_return'
  learning_rate: lin_1e-3
  n_critic_updates: 20
  batch_size: 1024
  policy_kwargs: "dict(log_std_init=-0.5)"

# The same (Tianshou uses one setting for every MuJoCo task)
Hopper-v5: *tianshou-trpo
Walker2d-v5: *tianshou-trpo
Ant-v5: *tianshou-trpo
# The rest of Tianshou's MuJoCo table (its examples use this one setting for every task)
Reacher-v5: *tianshou-trpo
# Tianshou acts in [-1, 1] and scales to the box (its action_scaling); InvertedPendulum's box is
# [-3, 3]: acting in [-1, 1] too (RescaleAction) ended ahead of acting in the env's units, 5 seeds
# (final AverageReturn IQM 904 against 251: docs/benchmarks.md, issue 25)
InvertedPendulum-v5: &tianshou-trpo-unit-box
  <<: *tianshou-trpo
  env_wrapper:
    gymnasium.wrappers.RescaleAction:
      min_action: -1.0
      max_action: 1.0
InvertedDoublePendulum-v5: *tianshou-trpo
# Humanoid's box is [-0.4, 0.4]: acting in [-1, 1] ended ahead too, 5 seeds (final AverageReturn IQM
# 685 against 592, the deterministic evaluation 733 against 577: docs/benchmarks.md, issue 25)
Humanoid-v5: *tianshou-trpo-unit-box

# rl-zoo 2.9.2's tuned sb3-contrib entry (Swimmer-v4), 2-d action: target_kl and cg_damping x 2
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
  learning_rate: !!float 0.001
  value_fitter: 'adam'
  value_target: 'lambda_return'
  normalize_advantage: true
  line_search_max_iter: 10
  target_kl: 0.02

# The masking benchmark's tasks (docs/benchmarks.md, "Invalid-action masking"): the unmasked TRPO
# with the settings of sb3pg_trpo_mask.yml, for the share of invalid actions it sends
InvalidActionDiscrete-v0: &masked-task
  n_timesteps: !!float 1e5
  policy: 'MlpPolicy'
  callback: sb3_pg.envs.invalid_actions.InvalidActionShare
InvalidActionMultiDiscrete-v0: *masked-task
TicTacToe-v0: *masked-task
Knapsack-v0: *masked-task
