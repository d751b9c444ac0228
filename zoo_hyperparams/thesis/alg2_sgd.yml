# Algorithm 2, Fig. 2.4 (experiment alg2-cartpole), VanillaPG + GAE on CartPole-v0: Mlp:32:elu,
# plain SGD with alpha_k = 1/k, 8 envs x 250 = 2000 steps, 100 iterations. The thesis runs 16
# (gamma, lambda) pairs, 7 trials each (gamma in 0.98, 0.99, 0.999, ...): pick one with
# `-params gamma:0.98 gae_lambda:0.97`.
CartPole-v0:
  n_envs: 8
  n_timesteps: 200000
  policy: 'MlpPolicy'
  n_steps: 250
  gamma: 0.99
  gae_lambda: 0.97
  learning_rate: 1.0
  step_schedule: harmonic
  policy_kwargs: "dict(net_arch=dict(pi=[32], vf=[32]), activation_fn=nn.ELU, optimizer_class=th.optim.SGD)"
  # the thesis's code, where the text is silent (docs/hyperparameters.md)
  bootstrap_time_limits: false
  critic_time_feature: true
  value_target_mixing: 0.1
