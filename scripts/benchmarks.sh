#!/usr/bin/env bash
# Every learning benchmark in docs/benchmarks.md, in the order they were run. Each command is
# resumable (finished runs are skipped), so this script can be stopped and started again.
# Two worker processes, one torch thread each (a 2-core machine).
set -euo pipefail
cd "$(dirname "$0")/.."
JOBS=${JOBS:-2}
B=docs/benchmarks

# The thesis's classic-control experiments with the thesis's code's settings where the text is
# silent (issue 10). The runs before that, with our earlier settings, are in
# docs/benchmarks/previous_settings/ (made by the same commands at commit 39fc70d).

# Thesis Fig. 2.3, 3.1 and 4.3 (right): Vanilla (Algorithm 1), NPG and TRPO on
# MountainCarContinuous-v0, Linear policy, 20 episodes per iteration, the thesis's iterations
# (200, 200, 100), 7 seeds as the thesis
sb3-pg benchmark --out $B/mountaincar --n-jobs $JOBS --seeds 0 1 2 3 4 5 6 --per-seed --runs \
  table4.2-mountaincar fig3.1-npg-mountaincar alg1-mountaincar

# Which of the thesis's code's settings the MountainCar TRPO result depends on: each one back to
# its SB3 / earlier value, the others kept, 7 seeds each. The full configuration's runs are the
# mountaincar ones (the same command), copied rather than run twice
mkdir -p $B/ablation_mountaincar/runs && cp -rn $B/mountaincar/runs/table4.2-mountaincar $B/ablation_mountaincar/runs/
sb3-pg benchmark --out $B/ablation_mountaincar --n-jobs $JOBS --seeds 0 1 2 3 4 5 6 --runs \
  table4.2-mountaincar table4.2-mountaincar+clip_actions=True table4.2-mountaincar+bootstrap_time_limits=True \
  table4.2-mountaincar+critic_time_feature=False table4.2-mountaincar+value_target_mixing=0.0 \
  table4.2-mountaincar+cg_damping=0.1 table4.2-mountaincar+fisher_sample_fraction=None \
  table4.2-mountaincar+normalize_advantage=True

# Thesis Table 3.1: mean KL after one NPG update, alpha = beta, 7 seeds
sb3-pg benchmark --out $B/table3.1 --n-jobs $JOBS --seeds 0 1 2 3 4 5 6 --runs \
  table3.1-npg-kl+learning_rate=0.1 table3.1-npg-kl+learning_rate=0.2 table3.1-npg-kl+learning_rate=0.3 \
  table3.1-npg-kl+learning_rate=0.4 table3.1-npg-kl+learning_rate=0.5 table3.1-npg-kl+learning_rate=0.6

# Thesis Fig. 3.2: NPG + GAE on CartPole-v0, alpha_k = 1/k (beta 1), gamma 0.99, lambda in {0.96, ..., 1}
sb3-pg benchmark --out $B/fig3.2_cartpole --n-jobs $JOBS --seeds 0 1 2 3 4 5 6 --runs \
  fig3.2-npg-cartpole+gae_lambda=0.96 fig3.2-npg-cartpole+gae_lambda=0.97 fig3.2-npg-cartpole+gae_lambda=0.98 \
  fig3.2-npg-cartpole+gae_lambda=0.99 fig3.2-npg-cartpole+gae_lambda=1.0

# Thesis Fig. 4.3 (left): TRPO (Table 4.2, Mlp:32:elu) vs VanillaPG + Adam (Mlp:64-64:elu) on
# CartPole-v0 over gamma x lambda in {0.97, 0.98, 0.99, 1}^2, 7 seeds each
GRID=()
for g in 0.97 0.98 0.99 1.0; do
  for l in 0.97 0.98 0.99 1.0; do
    GRID+=(table4.2-cartpole+gamma=$g+gae_lambda=$l fig2.6-cartpole-adam+gamma=$g+gae_lambda=$l)
  done
done
sb3-pg benchmark --out $B/fig4.3_cartpole --n-jobs $JOBS --seeds 0 1 2 3 4 5 6 --runs "${GRID[@]}"

# Thesis Fig. 2.4: Algorithm 2, Mlp:32:elu, SGD 1/k, 16 (gamma, lambda) pairs, 7 seeds each. The
# text names gamma 0.98, 0.99, 0.999; 0.97 and lambda in {0.96, ..., 0.99} (Fig. 2.6's) are ours
GRID=()
for g in 0.97 0.98 0.99 0.999; do
  for l in 0.96 0.97 0.98 0.99; do
    GRID+=(alg2-cartpole+gamma=$g+gae_lambda=$l)
  done
done
sb3-pg benchmark --out $B/fig2.4_cartpole --n-jobs $JOBS --seeds 0 1 2 3 4 5 6 --runs "${GRID[@]}"

# Beyond the thesis: Table 4.2's BipedalWalker-v3 TRPO (Mlp:100-50-25:elu, delta 0.001, gamma
# 0.98, lambda 0.97: the thesis's one solved trial in 7), 1000 iterations of 10000 steps, with the
# thesis's code's settings: do they change "solved in 1 of 7"?
sb3-pg benchmark --out $B/bipedalwalker --n-jobs $JOBS --seeds 0 --per-seed --eval-episodes 10 --runs table4.2-bipedalwalker
# ... and its seeds 1-6 (issue 20), 72 minutes each here: with checkpoints, resumed across sessions
# by running the same command again; then the summary of all seven
sb3-pg benchmark --out $B/bipedalwalker --n-jobs $JOBS --seeds 1 2 3 4 5 6 --per-seed --eval-episodes 10 \
  --checkpoint-freq 250000 --runs table4.2-bipedalwalker
sb3-pg benchmark --out $B/bipedalwalker --summarize-only --seeds 0 1 2 3 4 5 6 --per-seed --eval-episodes 10 \
  --runs table4.2-bipedalwalker

# Thesis Table 4.3's Ant (Mlp:32-32:elu, delta 0.01, 16 envs x 625 = 10,000 steps, 1000
# iterations: 10M steps a trial), 3 trials; checkpointed, resumed across sessions (issue 20)
sb3-pg benchmark --out $B/ant_table4.3 --n-jobs $JOBS --seeds 0 1 2 --per-seed --eval-episodes 10 \
  --checkpoint-freq 250000 --runs table4.3-ant

# Our TRPO vs sb3-contrib's with rl-zoo's tuned settings (benchmark/*.yml), same budget and seeds
Z=zoo_hyperparams/benchmark
RUNS=()
for env in CartPole-v1 Pendulum-v1 LunarLanderContinuous-v3 HalfCheetah-v5; do
  RUNS+=(sb3pg_trpo:$env@$Z/sb3pg_trpo.yml trpo:$env@$Z/trpo.yml)
done
sb3-pg benchmark --out $B/trpo_vs_contrib --n-jobs $JOBS --seeds 0 1 2 3 4 -n 100000 --x-axis timesteps --runs "${RUNS[@]}"

# MuJoCo at 1M steps (issue 11): sb3-contrib's TRPO with rl-zoo's tuned settings and ours with its
# default entry (Tianshou's MuJoCo settings, translated), 5 seeds; our NPG and VanillaPG (default
# entries) on HalfCheetah and Hopper, 3 seeds; a deterministic evaluation of every final policy.
# About 50 runs of 4-18 minutes: resumable, split over sessions. The last command summarises them all.
MUJOCO=()
for env in HalfCheetah-v5 Hopper-v5 Walker2d-v5 Ant-v5; do
  MUJOCO+=(sb3pg_trpo:$env trpo:$env@$Z/trpo.yml)
done
sb3-pg benchmark --out $B/mujoco --n-jobs $JOBS --seeds 0 1 2 3 4 --x-axis timesteps --eval-episodes 10 --runs "${MUJOCO[@]}"
OTHERS=(sb3pg_npg:HalfCheetah-v5 sb3pg_npg:Hopper-v5 sb3pg_vpg:HalfCheetah-v5 sb3pg_vpg:Hopper-v5)
sb3-pg benchmark --out $B/mujoco --n-jobs $JOBS --seeds 0 1 2 --x-axis timesteps --eval-episodes 10 --runs "${OTHERS[@]}"
# How the default entries were chosen: ours with rl-zoo's translated sb3-contrib settings (the
# default entries before), seed 0, against the same seed of the default entry
TUNING=(sb3pg_trpo:HalfCheetah-v5@$Z/sb3pg_trpo.yml sb3pg_trpo:Hopper-v5@$Z/sb3pg_trpo.yml)
sb3-pg benchmark --out $B/mujoco --n-jobs $JOBS --seeds 0 --x-axis timesteps --eval-episodes 10 --runs "${TUNING[@]}"
# Hopper-v5 and Walker2d-v5, where ours was behind sb3-contrib or level with it: the default entry
# with a wider start (log-std 0, std 1: SB3's and rl-zoo's, against Tianshou's -0.5), 5 seeds
WIDER=("sb3pg_trpo:Hopper-v5+policy_kwargs=dict(log_std_init=0.0)" "sb3pg_trpo:Walker2d-v5+policy_kwargs=dict(log_std_init=0.0)")
sb3-pg benchmark --out $B/mujoco --n-jobs $JOBS --seeds 0 1 2 3 4 --x-axis timesteps --eval-episodes 10 --runs "${WIDER[@]}"
sb3-pg benchmark --out $B/mujoco --summarize-only --seeds 0 1 2 3 4 --x-axis timesteps --eval-episodes 10 \
  --runs "${MUJOCO[@]}" "${OTHERS[@]}" "${TUNING[@]}" "${WIDER[@]}"
# The MuJoCo section's comparison, along-the-way and diagnostics tables
python scripts/mujoco_tables.py
# The rest of Tianshou's MuJoCo table (issue 25): ours TRPO (default entries) on the five other tasks,
# 5 seeds, with checkpoints; Tianshou's TRPO (its example's settings) on the four above, 5 seeds, and on
# the five, 3 seeds; Tianshou's NPG and REINFORCE against ours, 3 seeds; sb3-contrib on Swimmer (rl-zoo's
# one tuned entry of the five). Runs land in docs/benchmarks/mujoco as they finish
SUITE=(Swimmer-v5 Reacher-v5 InvertedPendulum-v5 InvertedDoublePendulum-v5 Humanoid-v5)
sb3-pg benchmark --out $B/mujoco --n-jobs $JOBS --seeds 0 1 2 3 4 --x-axis timesteps --eval-episodes 10 \
  --checkpoint-freq 250000 --runs "${SUITE[@]/#/sb3pg_trpo:}"
sb3-pg benchmark --out $B/mujoco --n-jobs $JOBS --seeds 0 1 2 3 4 --x-axis timesteps --eval-episodes 10 \
  --runs tianshou_trpo:HalfCheetah-v5 tianshou_trpo:Hopper-v5 tianshou_trpo:Walker2d-v5 tianshou_trpo:Ant-v5
sb3-pg benchmark --out $B/mujoco --n-jobs $JOBS --seeds 0 1 2 --x-axis timesteps --eval-episodes 10 \
  --runs "${SUITE[@]/#/tianshou_trpo:}" tianshou_npg:HalfCheetah-v5 tianshou_npg:Hopper-v5 \
  tianshou_reinforce:HalfCheetah-v5 tianshou_reinforce:Hopper-v5
sb3-pg benchmark --out $B/mujoco --n-jobs $JOBS --seeds 0 1 2 3 4 --x-axis timesteps --eval-episodes 10 \
  --checkpoint-freq 250000 --runs trpo:Swimmer-v5@$Z/trpo.yml
# Issue 25 item 4: Tianshou's return scaling in place of VecNormalize's reward scaling (return_scaling=True,
# norm_reward=False), the one algorithmic difference left between the two TRPOs, 5 seeds
RS="+return_scaling=True+normalize=dict(norm_obs=True, norm_reward=False)"
sb3-pg benchmark --out $B/mujoco --n-jobs $JOBS --seeds 0 1 2 3 4 --x-axis timesteps --eval-episodes 10 \
  --runs "sb3pg_trpo:HalfCheetah-v5$RS" "sb3pg_trpo:Hopper-v5$RS" "sb3pg_trpo:InvertedPendulum-v5$RS" \
  "sb3pg_trpo:InvertedDoublePendulum-v5$RS"
# Acting in [-1, 1] as Tianshou does (RescaleAction): InvertedPendulum's and Humanoid's entries now do (their
# runs are the SUITE's above); the entries before, in the env's units. sb3-contrib's batch and critic
# (rl-zoo's tuned entry translated) on Hopper
sb3-pg benchmark --out $B/mujoco --n-jobs $JOBS --seeds 0 1 2 3 4 --x-axis timesteps --eval-episodes 10 \
  --checkpoint-freq 250000 --runs "sb3pg_trpo:InvertedPendulum-v5+env_wrapper=None" "sb3pg_trpo:Humanoid-v5+env_wrapper=None" \
  "sb3pg_trpo:Hopper-v5@$Z/sb3pg_trpo.yml"
# Humanoid with every known difference from Tianshou's TRPO removed at once: its entry (acting in [-1, 1])
# with return scaling (not run yet: docs/benchmarks.md, Humanoid)
sb3-pg benchmark --out $B/mujoco --n-jobs $JOBS --seeds 0 1 2 3 4 --x-axis timesteps --eval-episodes 10 \
  --checkpoint-freq 250000 --runs "sb3pg_trpo:Humanoid-v5$RS"
# Training FPS, ours against Tianshou's TRPO, in turn in one command (the other runs paused)
python scripts/fps_vs_tianshou.py Hopper-v5 --steps 102400 --rounds 3 --out $B/fps_vs_tianshou
# ... with each library's env stack alone, and ours with its envs in two processes (--env-processes 2), and where
# ours goes at that entry
python scripts/fps_vs_tianshou.py Hopper-v5 --steps 102400 --rounds 3 --env-processes 2 --out $B/fps_vs_tianshou/env_processes
sb3-pg speed --entries Hopper-v5 --iterations 2 --out $B/fps_vs_tianshou/env_processes

# Invalid-action masking (issue 21): the three maskable algorithms, sb3-contrib's MaskablePPO and our
# unmasked TRPO on the three masked tasks, their default entries (100k steps), 5 seeds; the tables of
# docs/benchmarks.md from the records, and the FPS of MaskableTRPO against MaskablePPO in turn
MASKED=(TicTacToe-v0 InvalidActionDiscrete-v0 InvalidActionMultiDiscrete-v0 Knapsack-v0)
MASK_RUNS=()
for t in "${MASKED[@]}"; do for a in sb3pg_trpo_mask ppo_mask sb3pg_trpo sb3pg_npg_mask sb3pg_vpg_mask; do MASK_RUNS+=("$a:$t"); done; done
# and MaskableTRPO with 4x the updates (n_steps 512) or 5x the trust region on the identity tasks
for t in InvalidActionDiscrete-v0 InvalidActionMultiDiscrete-v0; do
  MASK_RUNS+=("sb3pg_trpo_mask:$t+n_steps=512" "sb3pg_trpo_mask:$t+target_kl=0.05")
done
sb3-pg benchmark --out $B/masking --n-jobs $JOBS --seeds 0 1 2 3 4 --x-axis timesteps --eval-episodes 50 --runs "${MASK_RUNS[@]}"
python scripts/masking_tables.py
python scripts/fps_masked.py TicTacToe-v0 --steps 40960 --rounds 3 --out $B/fps_masked
python scripts/fps_masked.py InvalidActionDiscrete-v0 --steps 40960 --rounds 3 --out $B/fps_masked

# Thesis Tables 4.2 and 4.3: TRPO on LunarLanderContinuous, 500 iterations of 10000 steps:
# Mlp:100-50-25:elu with delta 0.001 (gamma 0.98, lambda 0.99) vs Mlp:32:elu with delta 0.01; 2 seeds
sb3-pg benchmark --out $B/lunarlander --n-jobs $JOBS --seeds 0 1 --per-seed --runs table4.3-lunarlander table4.2-lunarlander

# The batched rollout against SB3's (batched_rollout=False): the CartPole-v1 and Pendulum-v1 rows
# of trpo_vs_contrib again, 10 seeds
sb3-pg benchmark --out $B/batched_rollout --n-jobs $JOBS --seeds 0 1 2 3 4 5 6 7 8 9 -n 100000 --x-axis timesteps --runs \
  sb3pg_trpo:CartPole-v1@$Z/sb3pg_trpo.yml "sb3pg_trpo:CartPole-v1@$Z/sb3pg_trpo.yml+batched_rollout=False" \
  sb3pg_trpo:Pendulum-v1@$Z/sb3pg_trpo.yml

# A MuJoCo 1M run killed with SIGKILL after its checkpoint past 500k steps and resumed (issue 20)
python scripts/kill_and_resume.py --out $B/resume --kill-after 500000 -- --runs sb3pg_trpo:Hopper-v5 --seeds 0 \
  --x-axis timesteps --eval-episodes 10 --checkpoint-freq 100000

# Speed (one process; see docs/benchmarks.md for the machine's load when it was run)
sb3-pg speed --envs CartPole-v1 HalfCheetah-v5 --iterations 10 --scaling --out $B/speed
sb3-pg speed --envs CartPole-v1 --iterations 10 --episodes --out $B/speed_episodes
# Speed at the default entries and with sb3-contrib's one-env defaults (issue 24)
sb3-pg speed --entries HalfCheetah-v5 Hopper-v5 CartPole-v1 --iterations 5 --out $B/speed_entries
sb3-pg speed --entries CartPole-v1 HalfCheetah-v5 --contrib-defaults --iterations 5 --out $B/speed_contrib_defaults
# K-FAC (issue 35): ACKTR with its default entries (OpenAI baselines' continuous ACKTR, translated) on the
# nine tasks, and our TRPO's default entry with the natural direction from K-FAC (fisher='kfac') on four,
# 5 seeds each at 1M steps, with checkpoints; two queues (one per core), resumable across sessions
KFAC_SUITE=(HalfCheetah-v5 Hopper-v5 Walker2d-v5 Ant-v5 Swimmer-v5 Reacher-v5 InvertedPendulum-v5 InvertedDoublePendulum-v5
            Humanoid-v5)
sb3-pg benchmark --out $B/mujoco --n-jobs $JOBS --seeds 0 1 2 3 4 --x-axis timesteps --eval-episodes 10 \
  --checkpoint-freq 250000 --runs "${KFAC_SUITE[@]/#/sb3pg_acktr:}"
sb3-pg benchmark --out $B/mujoco --n-jobs $JOBS --seeds 0 1 2 3 4 --x-axis timesteps --eval-episodes 10 \
  --checkpoint-freq 250000 --runs "sb3pg_trpo:HalfCheetah-v5+fisher='kfac'" "sb3pg_trpo:Hopper-v5+fisher='kfac'" \
  "sb3pg_trpo:Walker2d-v5+fisher='kfac'" "sb3pg_trpo:Ant-v5+fisher='kfac'"
# ACKTR's second configuration (issue 35): on our TRPO's MuJoCo entries (zoo_hyperparams/benchmark/sb3pg_acktr.yml), the nine tasks
C=$Z/sb3pg_acktr.yml
ON_TRPO_ENTRY=("${KFAC_SUITE[@]/#/sb3pg_acktr:}")
sb3-pg benchmark --out $B/mujoco --n-jobs $JOBS --seeds 0 1 2 3 4 --x-axis timesteps --eval-episodes 10 \
  --checkpoint-freq 250000 --runs "${ON_TRPO_ENTRY[@]/%/@$C}"
# Recurrent policies (issue 38): RecurrentTRPO, RecurrentNPG, RecurrentVanillaPG against sb3-contrib's RecurrentPPO
# (rl-zoo's tuned ppo_lstm entries) and our feed-forward TRPO on the same tasks, rl-zoo's budgets, 5 seeds
NOVEL=(CartPoleNoVel-v1 PendulumNoVel-v1 MountainCarContinuousNoVel-v0 LunarLanderContinuousNoVel-v3)
for ENV in "${NOVEL[@]}"; do
  # rl_zoo3's ppo_lstm.yml names LunarLanderContinuousNoVel -v2: its entry under -v3 in $Z/ppo_lstm.yml
  PPO_LSTM="ppo_lstm:$ENV"
  [ "$ENV" = LunarLanderContinuousNoVel-v3 ] && PPO_LSTM="ppo_lstm:$ENV@$Z/ppo_lstm.yml"
  sb3-pg benchmark --out $B/recurrent --n-jobs $JOBS --seeds 0 1 2 3 4 --x-axis timesteps --eval-episodes 10 \
    --checkpoint-freq 100000 --runs "sb3pg_trpo_lstm:$ENV" "sb3pg_npg_lstm:$ENV" "sb3pg_vpg_lstm:$ENV" "$PPO_LSTM" \
    "sb3pg_trpo:$ENV@$Z/sb3pg_trpo_novel.yml" --compare "sb3pg_trpo_lstm:$ENV" "$PPO_LSTM" \
    --compare "sb3pg_trpo_lstm:$ENV" "sb3pg_trpo:$ENV@$Z/sb3pg_trpo_novel.yml"
done
python scripts/recurrent_tables.py   # docs/recurrent.md's tables
python scripts/recurrent_speed.py --env CartPoleNoVel-v1 --iterations 10 --rounds 2 --algos sb3pg_trpo_lstm sb3pg_npg_lstm sb3pg_vpg_lstm ppo_lstm
