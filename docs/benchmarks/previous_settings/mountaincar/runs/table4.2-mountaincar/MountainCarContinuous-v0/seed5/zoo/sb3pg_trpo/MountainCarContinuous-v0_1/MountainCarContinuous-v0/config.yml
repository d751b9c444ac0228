!!python/object/apply:collections.OrderedDict
- - - batch_episodes
    - 20
  - - callback
    - - sb3_pg.common.callbacks.StopTrainingOnIterations:
          max_iterations: 100
  - - gae_lambda
    - 1.0
  - - gamma
    - 1.0
  - - n_envs
    - 10
  - - n_timesteps
    - 3000000.0
  - - policy
    - MlpPolicy
  - - policy_kwargs
    - dict(net_arch=dict(pi=[], vf=[20]), activation_fn=nn.Tanh)
  - - target_kl
    - 0.001
