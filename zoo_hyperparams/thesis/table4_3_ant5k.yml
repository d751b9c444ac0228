# Table 4.3 (experiment table4.3-ant-5k): the Ant run with 5000-step batches, the one trial that
# passed +2000 in the thesis. 5000 steps do not split over 16 envs: 16 x 312 = 4992 here.
# 1000 iterations; otherwise as thesis/table4_3.yml.
Ant-v5:
  n_envs: 16
  n_timesteps: 4992000
  policy: 'MlpPolicy'
  n_steps: 312
  gamma: 0.99
  gae_lambda: 0.98
  target_kl: 0.01
  policy_kwargs: "dict(net_arch=dict(pi=[32, 32], vf=[32, 32]), activation_fn=nn.ELU)"
  # the thesis's code, where the text is silent (docs/hyperparameters.md)
  clip_actions: false
  bootstrap_time_limits: false
  critic_time_feature: true
  value_target_mixing: 0.1
  cg_damping: !!float 1e-3
  cg_max_steps: 10
  fisher_sample_fraction: 0.5
