# NPG (sb3-pg), rl-zoo format: `sb3-pg train --algo sb3pg_npg --env ENV`.
# Thesis entries say which figure they reproduce; entries marked "ours" are not the thesis's.
# Value-by-value sources: docs/hyperparameters.md.

# ours: any env without an entry
default:
  n_timesteps: !!float 1e5
  policy: 'MlpPolicy'

# Fig. 3.1 (experiment fig3.1-npg-mountaincar): the Fig. 2.3 settings with the natural gradient:
# Linear policy, 20 whole episodes per batch, gamma 1, alpha_k = 1/k (beta = 1), 200 iterations.
# CG iterations and damping are not given (ours: 15 and 0.1). n_envs 10 is ours.
MountainCarContinuous-v0:
  n_envs: 10
  n_timesteps: !!float 6e6
  policy: 'MlpPolicy'
  batch_episodes: 20
  gamma: 1.0
  gae_lambda: 1.0
  learning_rate: 1.0
  step_schedule: harmonic
  policy_kwargs: "dict(net_arch=dict(pi=[], vf=[20]), activation_fn=nn.Tanh)"
  callback:
    - sb3_pg.common.callbacks.StopTrainingOnIterations:
        max_iterations: 200

# Fig. 3.2 (experiment fig3.2-npg-cartpole): Fig. 2.4's settings (Mlp:32:elu, 8 envs x 250,
# 100 iterations, gamma 0.99) with the natural gradient; the thesis varies gae_lambda in
# 0.96..1.0. beta is not given: ours 0.1 (Table 3.1: mean KL 0.006 after one step), alpha_k = beta/k.
CartPole-v0:
  n_envs: 8
  n_timesteps: 200000
  policy: 'MlpPolicy'
  n_steps: 250
  gamma: 0.99
  gae_lambda: 0.97
  learning_rate: 0.1
  step_schedule: harmonic
  policy_kwargs: "dict(net_arch=dict(pi=[32], vf=[32]), activation_fn=nn.ELU)"

# ours: KL-normalised natural steps
CartPole-v1:
  n_envs: 8
  n_timesteps: !!float 3e5
  policy: 'MlpPolicy'
  n_steps: 256
  gamma: 0.99
  gae_lambda: 0.97
  target_kl: 0.01
  policy_kwargs: "dict(net_arch=dict(pi=[64, 64], vf=[64, 64]), activation_fn=nn.Tanh)"

# ours
Acrobot-v1:
  n_envs: 8
  n_timesteps: !!float 3e5
  policy: 'MlpPolicy'
  n_steps: 256
  gamma: 0.99
  gae_lambda: 0.97
  target_kl: 0.01
  policy_kwargs: "dict(net_arch=dict(pi=[64, 64], vf=[64, 64]), activation_fn=nn.Tanh)"

# ours
Pendulum-v1:
  n_envs: 8
  n_timesteps: !!float 1e6
  policy: 'MlpPolicy'
  n_steps: 256
  gamma: 0.95
  gae_lambda: 0.95
  target_kl: 0.01
  policy_kwargs: "dict(net_arch=dict(pi=[64, 64], vf=[64, 64]), activation_fn=nn.Tanh)"
