# ACKTR on our TRPO's MuJoCo entry (zoo_hyperparams/sb3pg_trpo.yml, Tianshou's settings): the same
# batch (16 envs x 64 steps), GAE, normalisation, network start and Adam critic, and the same K-FAC
# direction as TRPO's fisher='kfac' (decay 0.95, damping 0.1: TRPO's cg_damping, which its
# kfac_damping=None takes, inverses every update); what differs is the step: ACKTR's
# min(eta_max, sqrt(2 delta / x^T F_kfac x)) with delta = target_kl 0.01 and eta_max 1, no line
# search. The benchmark's second ACKTR configuration (issue 35): the default entries
# (zoo_hyperparams/sb3pg_acktr.yml, OpenAI baselines' settings) take far smaller steps per sample.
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
