# Table 4.3, "Experiments II" (experiments table4.3-lunarlander, table4.3-ant): a larger trust
# region (delta 0.01) and smaller networks, gamma 0.99, lambda 0.98, 16 envs.
# LunarLander: Mlp:32:elu, 500 iterations of 10000 steps (16 x 625).
LunarLanderContinuous-v3:
  n_envs: 16
  n_timesteps: !!float 5e6
  policy: 'MlpPolicy'
  n_steps: 625
  gamma: 0.99
  gae_lambda: 0.98
  target_kl: 0.01
  policy_kwargs: "dict(net_arch=dict(pi=[32], vf=[32]), activation_fn=nn.ELU)"
  # the thesis's code, where the text is silent (docs/hyperparameters.md)
  clip_actions: false
  bootstrap_time_limits: false
  critic_time_feature: true
  value_target_mixing: 0.1
  cg_damping: !!float 1e-3
  cg_max_steps: 10
  fisher_sample_fraction: 0.5

# Ant (MuJoCo Ant-v5 for RoboschoolAnt-v1): Mlp:32-32:elu, 1000 iterations of 10000 steps
# (the 5000-step run is thesis/table4_3_ant5k.yml)
Ant-v5:
  n_envs: 16
  n_timesteps: !!float 1e7
  policy: 'MlpPolicy'
  n_steps: 625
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
