# Algorithm 1, Fig. 2.2 (experiment alg1-cartpole), VanillaPG on CartPole-v0: Mlp:32:elu,
# 20 whole episodes per batch, gamma 1, plain SGD with alpha_k = 1 / (floor(k / delta) + 1),
# 200 iterations. The thesis plots several delta ("SGD delta") without their values:
# pick one with `-params schedule_delta:N`. n_envs 10 is ours.
CartPole-v0:
  n_envs: 10
  n_timesteps: !!float 1e6
  policy: 'MlpPolicy'
  batch_episodes: 20
  gamma: 1.0
  gae_lambda: 1.0
  learning_rate: 1.0
  step_schedule: harmonic
  schedule_delta: 1
  policy_kwargs: "dict(net_arch=dict(pi=[32], vf=[32]), activation_fn=nn.ELU, optimizer_class=th.optim.SGD)"
  # the thesis's code, where the text is silent (docs/hyperparameters.md)
  bootstrap_time_limits: false
  critic_time_feature: true
  value_target_mixing: 0.1
  callback:
    - sb3_pg.common.callbacks.StopTrainingOnIterations:
        max_iterations: 200
