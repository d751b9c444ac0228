# ACKTR on our TRPO's MuJoCo entry (zoo_hyperparams/sb3pg_trpo.yml, Tianshou's settings): the same
# batch (16 envs x 64 steps), GAE, normalisation, network start and Adam critic, and the same K-FAC
# direction as TRPO's fisher='kfac' (decay 0.95, damping 0.1: TRPO's cg_damping, which its
# kfac_damping=None takes, inverses every update); what differs is the step: ACKTR's
# min(eta_max, sqrt(2 delta / x^T F_kfac x)) with delta = target_kl 0.01 and eta_max 1, no line
# search. The benchmark's second ACKTR configuration (issue 35): the default entries
# (zoo_hyperparams/sb3pg_acktr.yml, OpenAI baselines' settings) take far smaller steps per sample.
# The nine tasks: each takes our TRPO's entry for it (sb3pg_trpo.yml), so the unit-box wrapper of
# InvertedPendulum and Humanoid, and Swimmer's own (rl-zoo's tuned) entry.
HalfCheetah-v5: &trpo-entry
  normalize: true
  n_envs: 16
  n_timesteps: !!float 1e6
  policy: 'MlpPolicy'
  n_steps: 64
  gamma: 0.99
  gae_lambda: 0.95
  normalize_advantage: true
  target_kl: 0.01
  learning_rate: 1.0
  kfac_stat_decay: 0.95
  kfac_damping: 0.1
  kfac_inverse_update_freq: 1
  value_fitter: 'adam'
  value_target: 'lambda_return'
  critic_learning_rate: lin_1e-3
  n_critic_updates: 20
  batch_size: 1024
  policy_kwargs: "dict(log_std_init=-0.5)"

Hopper-v5: *trpo-entry
Walker2d-v5: *trpo-entry
Ant-v5: *trpo-entry
Reacher-v5: *trpo-entry
InvertedPendulum-v5: &trpo-entry-unit-box
  <<: *trpo-entry
  env_wrapper:
    gymnasium.wrappers.RescaleAction:
      min_action: -1.0
      max_action: 1.0
InvertedDoublePendulum-v5: *trpo-entry
Humanoid-v5: *trpo-entry-unit-box

# Our TRPO's Swimmer entry (rl-zoo's tuned sb3-contrib one): its damping 0.2 and KL bound 0.02,
# its Adam critic's rate as the critic's, ACKTR's step as above
Swimmer-v5:
  gae_lambda: 0.95
  normalize: true
  n_envs: 2
  n_timesteps: !!float 1e+06
  policy: 'MlpPolicy'
  batch_size: 128
  n_steps: 1024
  gamma: 0.9999
  n_critic_updates: 20
  critic_learning_rate: !!float 0.001
  value_fitter: 'adam'
  value_target: 'lambda_return'
  normalize_advantage: true
  target_kl: 0.02
  learning_rate: 1.0
  kfac_stat_decay: 0.95
  kfac_damping: 0.2
  kfac_inverse_update_freq: 1
