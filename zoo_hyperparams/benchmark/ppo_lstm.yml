# sb3-contrib's RecurrentPPO on the recurrent benchmark's LunarLander task (issue 38), rl-zoo format:
# `sb3-pg benchmark --runs ppo_lstm:LunarLanderContinuousNoVel-v3@zoo_hyperparams/benchmark/ppo_lstm.yml`.
# rl_zoo3's ppo_lstm.yml tunes LunarLanderContinuousNoVel-v2 (its lunar defaults); gymnasium 1.x has only -v3,
# which rl_zoo3 registers, and for which ppo_lstm.yml has no entry (its default, MlpPolicy, is no RecurrentPPO
# policy). This is ppo_lstm.yml's -v2 entry unchanged, under the -v3 name (tests/test_zoo.py compares the two).
# The benchmark's other tasks take ppo_lstm.yml's own entries.

LunarLanderContinuousNoVel-v3:
  normalize: True
  n_envs: 32
  n_timesteps: !!float 5e6
  policy: 'MlpLstmPolicy'
  n_steps: 512
  batch_size: 128
  gae_lambda: 0.98
  gamma: 0.999
  n_epochs: 4
  ent_coef: 0.01
  policy_kwargs: "dict(
                    ortho_init=False,
                    activation_fn=nn.ReLU,
                    lstm_hidden_size=64,
                    enable_critic_lstm=True,
                    net_arch=dict(pi=[64], vf=[64])
                  )"
