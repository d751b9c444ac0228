# sb3-contrib's MaskablePPO (rl_zoo3 has no name for it; sb3-pg registers it), rl-zoo format: `sb3-pg train --algo ppo_mask --env ENV`.
# The masking benchmark's tasks (docs/benchmarks.md, "Invalid-action masking"): rl-zoo-style
# defaults, that is the class defaults (one env, MlpPolicy 64-64), the same budget for every
# algorithm, and the share of invalid actions the agent sent logged as rollout/invalid_action_share.
# The tasks are registered by sb3-pg (sb3_pg.envs.masked).

# any env without an entry
default:
  n_timesteps: !!float 1e5
  policy: 'MlpPolicy'

InvalidActionDiscrete-v0: &masked-task
  n_timesteps: !!float 1e5
  policy: 'MlpPolicy'
  callback: sb3_pg.envs.invalid_actions.InvalidActionShare

InvalidActionMultiDiscrete-v0: *masked-task
TicTacToe-v0: *masked-task
Knapsack-v0: *masked-task
