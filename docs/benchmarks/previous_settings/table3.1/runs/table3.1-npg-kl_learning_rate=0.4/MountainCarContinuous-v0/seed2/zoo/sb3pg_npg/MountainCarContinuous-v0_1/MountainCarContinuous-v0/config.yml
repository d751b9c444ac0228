!!python/object/apply:collections.OrderedDict
- - - batch_episodes
    - 20
  - - callback
    - - sb3_pg.common.callbacks.StopTrainingOnIterations:
          max_iterations: 1
  - - gae_lambda
    - 1.0
  - - gamma
    - 1.0
  - - learning_rate
    - 0.4
  - - n_envs
    - 10
  - - n_timesteps
    - 100000.0
  - - policy
    - MlpPolicy
  - - policy_kwargs
    - dict(net_arch=dict(pi=[32], vf=[32]), activation_fn=nn.ELU)
