# VanillaPG (sb3-pg), rl-zoo format: `sb3-pg train --algo sb3pg_vpg --env ENV`.
# Thesis entries say which table or figure they reproduce; entries marked "ours" are not the
# thesis's. Value-by-value sources: docs/hyperparameters.md. Other thesis configurations on these
# envs are in thesis/*.yml (`sb3-pg experiments` lists them by name).

# ours: any env without an entry
default:
  n_timesteps: !!float 1e5
  policy: 'MlpPolicy'

# Fig. 2.6 (experiment fig2.6-cartpole-adam): Algorithm 2, Mlp:64-64:elu, Adam lr 1e-2,
# 8 envs x 250 = 2000 steps, 100 iterations, gamma 0.99; the thesis varies gae_lambda in 0.96..0.99
CartPole-v0:
  n_envs: 8
  n_timesteps: 200000
  policy: 'MlpPolicy'
  n_steps: 250
  gamma: 0.99
  gae_lambda: 0.97
  learning_rate: 0.01
  policy_kwargs: "dict(net_arch=dict(pi=[64, 64], vf=[64, 64]), activation_fn=nn.ELU)"
  # the thesis's code, where the text is silent (docs/hyperparameters.md)
  bootstrap_time_limits: false
  critic_time_feature: true
  value_target_mixing: 0.1

# Algorithm 1, Fig. 2.3 (experiment alg1-mountaincar): Linear policy (baseline 20 tanh units),
# 20 whole episodes per batch, gamma 1 (A_t = R_t - b(s_t)), plain SGD with alpha_k = 1/k,
# 200 iterations. n_envs 10 is ours; n_timesteps only caps the run (the callback counts iterations).
MountainCarContinuous-v0:
  n_envs: 10
  n_timesteps: !!float 6e6
  policy: 'MlpPolicy'
  batch_episodes: 20
  gamma: 1.0
  gae_lambda: 1.0
  learning_rate: 1.0
  step_schedule: harmonic
  schedule_delta: 1
  policy_kwargs: "dict(net_arch=dict(pi=[], vf=[20]), activation_fn=nn.Tanh, optimizer_class=th.optim.SGD)"
  # the thesis's code, where the text is silent (docs/hyperparameters.md)
  clip_actions: false
  bootstrap_time_limits: false
  critic_time_feature: true
  value_target_mixing: 0.1
  callback:
    - sb3_pg.common.callbacks.StopTrainingOnIterations:
        max_iterations: 200

# ours
CartPole-v1:
  n_envs: 8
  n_timesteps: !!float 3e5
  policy: 'MlpPolicy'
  n_steps: 256
  gamma: 0.99
  gae_lambda: 0.97
  learning_rate: 0.01
  policy_kwargs: "dict(net_arch=dict(pi=[64, 64], vf=[64, 64]), activation_fn=nn.ELU)"

# ours
Acrobot-v1:
  n_envs: 8
  n_timesteps: !!float 3e5
  policy: 'MlpPolicy'
  n_steps: 256
  gamma: 0.99
  gae_lambda: 0.97
  learning_rate: 0.003
  normalize_advantage: true
  policy_kwargs: "dict(net_arch=dict(pi=[64, 64], vf=[64, 64]), activation_fn=nn.Tanh)"

# ours
Pendulum-v1:
  n_envs: 8
  n_timesteps: !!float 1e6
  policy: 'MlpPolicy'
  n_steps: 256
  gamma: 0.95
  gae_lambda: 0.95
  learning_rate: 0.001
  normalize_advantage: true
  policy_kwargs: "dict(net_arch=dict(pi=[64, 64], vf=[64, 64]), activation_fn=nn.Tanh)"

# ours: sb3pg_trpo.yml's LunarLander-v3 batch and critic; one Adam step (lr 1e-3) per batch on the policy
LunarLander-v3:
  gae_lambda: 0.98
  n_envs: 2
  n_timesteps: !!float 200000
  policy: 'MlpPolicy'
  n_steps: 512
  gamma: 0.99
  n_critic_updates: 15
  value_fitter: 'adam'
  value_target: 'lambda_return'
  normalize_advantage: true
  learning_rate: !!float 0.001
  critic_learning_rate: !!float 0.001

# ours: sb3pg_trpo.yml's LunarLanderContinuous-v3 batch and critic; one Adam step (lr 1e-3) per batch on the policy
LunarLanderContinuous-v3:
  gae_lambda: 0.95
  normalize: true
  n_envs: 2
  n_timesteps: !!float 100000
  policy: 'MlpPolicy'
  n_steps: 1024
  n_critic_updates: 20
  value_fitter: 'adam'
  value_target: 'lambda_return'
  normalize_advantage: true
  learning_rate: !!float 0.001
  critic_learning_rate: !!float 0.001

# ours: sb3pg_trpo.yml's BipedalWalker-v3 batch and critic; one Adam step (lr 1e-3) per batch on the policy
BipedalWalker-v3:
  gae_lambda: 0.95
  normalize: true
  n_envs: 2
  n_timesteps: !!float 1e+06
  policy: 'MlpPolicy'
  batch_size: 128
  n_steps: 1024
  gamma: 0.99
  n_critic_updates: 20
  value_fitter: 'adam'
  value_target: 'lambda_return'
  normalize_advantage: true
  learning_rate: !!float 0.001
  critic_learning_rate: !!float 0.001

# ours: sb3pg_trpo.yml's MuJoCo batch, normalisation and critic (Tianshou's); one Adam step per
# batch on the policy, learning rate 1e-3 (Tianshou's MuJoCo REINFORCE uses the same optimiser and rate)
HalfCheetah-v5: &mujoco-vpg
  normalize: true
  n_envs: 16
  n_timesteps: !!float 1e6
  policy: 'MlpPolicy'
  n_steps: 64
  gamma: 0.99
  gae_lambda: 0.95
  normalize_advantage: true
  learning_rate: !!float 1e-3
  value_fitter: 'adam'
  value_target: 'lambda_return'
  critic_learning_rate: lin_1e-3
  n_critic_updates: 20
  batch_size: 1024
  policy_kwargs: "dict(log_std_init=-0.5)"

Hopper-v5: *mujoco-vpg
Walker2d-v5: *mujoco-vpg
Ant-v5: *mujoco-vpg
# The rest of Tianshou's MuJoCo table (its examples use this one setting for every task)
Reacher-v5: *mujoco-vpg
InvertedPendulum-v5: *mujoco-vpg
InvertedDoublePendulum-v5: *mujoco-vpg
Humanoid-v5: *mujoco-vpg

# ours: sb3pg_trpo.yml's Swimmer-v5 batch and critic; one Adam step (lr 1e-3) per batch on the policy
Swimmer-v5:
  gae_lambda: 0.95
  normalize: true
  n_envs: 2
  n_timesteps: !!float 1e+06
  policy: 'MlpPolicy'
  batch_size: 128
  n_steps: 1024
  gamma: 0.9999
  n_critic_updates: 20
  value_fitter: 'adam'
  value_target: 'lambda_return'
  normalize_advantage: true
  learning_rate: !!float 0.001
  critic_learning_rate: !!float 0.001
