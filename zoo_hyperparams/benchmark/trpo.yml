# sb3-contrib's TRPO with rl-baselines3-zoo's tuned settings (rl_zoo3 2.9.2, hyperparams/trpo.yml),
# for the side-by-side in docs/benchmarks.md. rl-zoo has no MuJoCo -v5 entries: its -v4 settings
# (all "Tuned") are used for HalfCheetah-v5, Hopper-v5, Walker2d-v5 and Ant-v5. Everything not
# listed is sb3-contrib's default.
CartPole-v1:
  n_envs: 2
  n_timesteps: !!float 1e5
  policy: 'MlpPolicy'
  n_steps: 512
  batch_size: 512
  cg_damping: !!float 1e-3
  gae_lambda: 0.98
  gamma: 0.99
  learning_rate: !!float 1e-3
  n_critic_updates: 20

Pendulum-v1:
  n_envs: 2
  n_timesteps: !!float 1e5
  policy: 'MlpPolicy'
  n_steps: 1024
  gamma: 0.9
  n_critic_updates: 15
  use_sde: True
  sde_sample_freq: 4

LunarLanderContinuous-v3:
  normalize: true
  n_envs: 2
  n_timesteps: !!float 1e5
  policy: 'MlpPolicy'
  n_steps: 1024
  n_critic_updates: 20

HalfCheetah-v5: &mujoco
  normalize: true
  n_envs: 2
  n_timesteps: !!float 1e6
  policy: 'MlpPolicy'
  batch_size: 128
  n_steps: 1024
  gamma: 0.99
  gae_lambda: 0.95
  sub_sampling_factor: 1
  cg_max_steps: 25
  cg_damping: 0.1
  n_critic_updates: 20
  learning_rate: !!float 1e-3
  target_kl: 0.04

# rl-zoo's Hopper-v4, Walker2d-v4 and Ant-v4: HalfCheetah's without target_kl (default 0.01)
Hopper-v5: &mujoco-default-kl
  <<: *mujoco
  target_kl: 0.01

Walker2d-v5:
  <<: *mujoco-default-kl

Ant-v5:
  <<: *mujoco-default-kl

# rl-zoo's Swimmer-v4 ("Tuned"): the MuJoCo defaults with gamma 0.9999 (issue 25: rl-zoo's one tuned
# entry among the five tasks added; its Humanoid-v4 entry is not marked tuned)
Swimmer-v5:
  <<: *mujoco-default-kl
  gamma: 0.9999
