# Table 3.1 (experiment table3.1-npg-kl), NPG on MountainCarContinuous-v0: one natural-gradient
# update with alpha = beta; train/kl_divergence is the mean KL the table reports. Vary beta with
# `-params learning_rate:0.3` (the thesis: 0.1 to 0.6). The architecture is not given (the text
# points at "the two other architectures" of Fig. 2.3): ours Mlp:32:elu. 20-episode batch as Fig. 2.3.
MountainCarContinuous-v0:
  n_envs: 10
  n_timesteps: !!float 1e5
  policy: 'MlpPolicy'
  batch_episodes: 20
  gamma: 1.0
  gae_lambda: 1.0
  learning_rate: 0.1
  policy_kwargs: "dict(net_arch=dict(pi=[32], vf=[32]), activation_fn=nn.ELU)"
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
        max_iterations: 1
