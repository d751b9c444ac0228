!!python/object/apply:collections.OrderedDict
- - - callback
    - sb3_pg.common.callbacks.InvalidActionShare
  - - n_timesteps
    - 100000.0
  - - policy
    - MlpPolicy
