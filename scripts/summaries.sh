#!/usr/bin/env bash
# Every benchmark folder's summary.md, summary.csv, comparisons.csv and PNGs again, from the
# committed run records alone (docs/benchmarks/*/data; no training): the statistics of
# sb3_pg/experiments/statistics.py (rliable) and, per folder, the pairs docs/benchmarks.md compares.
# scripts/benchmarks.sh made the runs; this script is what turns them into the docs' tables.
set -euo pipefail
cd "$(dirname "$0")/.."
B=docs/benchmarks
Z=zoo_hyperparams/benchmark
S="sb3-pg benchmark --summarize-only"

# Thesis Fig. 2.3, 3.1, 4.3 (right): TRPO vs NPG vs Vanilla on MountainCarContinuous
$S --out $B/mountaincar --per-seed \
  --compare table4.2-mountaincar fig3.1-npg-mountaincar --compare table4.2-mountaincar alg1-mountaincar \
  --compare fig3.1-npg-mountaincar alg1-mountaincar
# Each of the thesis's code's settings back to SB3's / ours, against the full configuration
ABLATIONS=(clip_actions=True bootstrap_time_limits=True critic_time_feature=False value_target_mixing=0.0
           cg_damping=0.1 fisher_sample_fraction=None normalize_advantage=True)
PAIRS=()
for a in "${ABLATIONS[@]}"; do PAIRS+=(--compare "table4.2-mountaincar+$a" table4.2-mountaincar); done
$S --out $B/ablation_mountaincar "${PAIRS[@]}"
$S --out $B/table3.1
$S --out $B/fig3.2_cartpole
# Fig. 4.3 (left): TRPO vs Vanilla + Adam in each (gamma, lambda) cell
PAIRS=()
for g in 0.97 0.98 0.99 1.0; do
  for l in 0.97 0.98 0.99 1.0; do
    PAIRS+=(--compare table4.2-cartpole+gamma=$g+gae_lambda=$l fig2.6-cartpole-adam+gamma=$g+gae_lambda=$l)
  done
done
$S --out $B/fig4.3_cartpole "${PAIRS[@]}"
# Fig. 2.4: each step of gamma, per lambda
PAIRS=()
for l in 0.96 0.97 0.98 0.99; do
  PAIRS+=(--compare alg2-cartpole+gamma=0.98+gae_lambda=$l alg2-cartpole+gamma=0.97+gae_lambda=$l
          --compare alg2-cartpole+gamma=0.99+gae_lambda=$l alg2-cartpole+gamma=0.98+gae_lambda=$l
          --compare alg2-cartpole+gamma=0.999+gae_lambda=$l alg2-cartpole+gamma=0.99+gae_lambda=$l)
done
$S --out $B/fig2.4_cartpole "${PAIRS[@]}"
# Fig. 3.2 against Fig. 2.4: NPG + GAE vs Vanilla + GAE at gamma 0.99 (two folders)
for l in 0.96 0.97 0.98 0.99; do
  python scripts/compare_runs.py $B/fig3.2_cartpole fig3.2-npg-cartpole+gae_lambda=$l \
    $B/fig2.4_cartpole alg2-cartpole+gamma=0.99+gae_lambda=$l
done
python scripts/compare_runs.py $B/fig3.2_cartpole fig3.2-npg-cartpole+gae_lambda=1.0 \
  $B/fig2.4_cartpole alg2-cartpole+gamma=0.99+gae_lambda=0.99
$S --out $B/bipedalwalker --per-seed
$S --out $B/ant_table4.3 --per-seed
$S --out $B/lunarlander --per-seed --compare table4.3-lunarlander table4.2-lunarlander
# Ours vs sb3-contrib, rl-zoo's tuned settings
PAIRS=()
for env in CartPole-v1 Pendulum-v1 LunarLanderContinuous-v3 HalfCheetah-v5; do
  PAIRS+=(--compare sb3pg_trpo:$env@$Z/sb3pg_trpo.yml trpo:$env@$Z/trpo.yml)
done
$S --out $B/trpo_vs_contrib --x-axis timesteps "${PAIRS[@]}"
# MuJoCo at 1M steps: ours vs sb3-contrib, the wider start vs the default, TRPO vs NPG vs VanillaPG
RUNS=()
PAIRS=()
for env in HalfCheetah-v5 Hopper-v5 Walker2d-v5 Ant-v5; do
  RUNS+=(sb3pg_trpo:$env trpo:$env@$Z/trpo.yml)
  PAIRS+=(--compare sb3pg_trpo:$env trpo:$env@$Z/trpo.yml)
done
for env in HalfCheetah-v5 Hopper-v5; do
  RUNS+=(sb3pg_npg:$env sb3pg_vpg:$env sb3pg_trpo:$env@$Z/sb3pg_trpo.yml)
  PAIRS+=(--compare sb3pg_trpo:$env sb3pg_npg:$env --compare sb3pg_trpo:$env sb3pg_vpg:$env
          --compare sb3pg_npg:$env sb3pg_vpg:$env)
done
for env in Hopper-v5 Walker2d-v5; do
  RUNS+=("sb3pg_trpo:$env+policy_kwargs=dict(log_std_init=0.0)")
  PAIRS+=(--compare "sb3pg_trpo:$env+policy_kwargs=dict(log_std_init=0.0)" sb3pg_trpo:$env)
done
for env in Swimmer-v5 Reacher-v5 InvertedPendulum-v5 InvertedDoublePendulum-v5 Humanoid-v5; do
  RUNS+=(sb3pg_trpo:$env)
done
# Tianshou's TRPO beside ours (issue 25), on every task of its table
for env in HalfCheetah-v5 Hopper-v5 Walker2d-v5 Ant-v5 Swimmer-v5 Reacher-v5 InvertedPendulum-v5 \
    InvertedDoublePendulum-v5 Humanoid-v5; do
  RUNS+=(tianshou_trpo:$env)
  PAIRS+=(--compare sb3pg_trpo:$env tianshou_trpo:$env)
done
# Tianshou's NPG and REINFORCE beside ours; issue 25's candidates: return scaling, acting in [-1, 1]
# (InvertedPendulum's and Humanoid's entries before it), sb3-contrib's batch and critic on Hopper
RS="+return_scaling=True+normalize=dict(norm_obs=True, norm_reward=False)"
for env in HalfCheetah-v5 Hopper-v5; do
  RUNS+=(tianshou_npg:$env tianshou_reinforce:$env)
  PAIRS+=(--compare sb3pg_npg:$env tianshou_npg:$env --compare sb3pg_vpg:$env tianshou_reinforce:$env)
done
for env in HalfCheetah-v5 Hopper-v5 InvertedPendulum-v5 InvertedDoublePendulum-v5; do
  RUNS+=("sb3pg_trpo:$env$RS")
done
RUNS+=("sb3pg_trpo:InvertedPendulum-v5+env_wrapper=None" "sb3pg_trpo:Humanoid-v5+env_wrapper=None" "sb3pg_trpo:Humanoid-v5$RS")
PAIRS+=(--compare sb3pg_trpo:Humanoid-v5 "sb3pg_trpo:Humanoid-v5+env_wrapper=None")
# sb3-contrib on Swimmer (rl-zoo's one tuned entry of the five)
RUNS+=(trpo:Swimmer-v5@$Z/trpo.yml)
PAIRS+=(--compare sb3pg_trpo:Swimmer-v5 trpo:Swimmer-v5@$Z/trpo.yml)
PAIRS+=(--compare sb3pg_trpo:InvertedPendulum-v5 "sb3pg_trpo:InvertedPendulum-v5+env_wrapper=None")
$S --out $B/mujoco --x-axis timesteps --eval-episodes 10 --seeds 0 1 2 3 4 --runs "${RUNS[@]}" "${PAIRS[@]}"
python scripts/mujoco_tables.py
python scripts/mujoco_tables.py --docs docs/benchmarks.md   # the suite tables, in place
$S --out $B/batched_rollout --x-axis timesteps \
  --compare sb3pg_trpo:CartPole-v1@$Z/sb3pg_trpo.yml "sb3pg_trpo:CartPole-v1@$Z/sb3pg_trpo.yml+batched_rollout=False"
# Pendulum's batched runs against SB3's rollout's (trpo_vs_contrib's seeds 0-4)
python scripts/compare_runs.py $B/batched_rollout sb3pg_trpo:Pendulum-v1@$Z/sb3pg_trpo.yml \
  $B/trpo_vs_contrib sb3pg_trpo:Pendulum-v1@$Z/sb3pg_trpo.yml
$S --out $B/resume --x-axis timesteps
# Before issue 10: our earlier settings
P=$B/previous_settings
$S --out $P/mountaincar --per-seed
$S --out $P/table3.1
$S --out $P/fig3.2_cartpole
$S --out $P/fig4.3_cartpole
$S --out $P/fig2.4_cartpole --per-seed
# Invalid-action masking: MaskableTRPO against MaskablePPO and against the unmasked TRPO, then its tables
$S --out $B/masking --x-axis timesteps \
  --compare sb3pg_trpo_mask:TicTacToe-v0 ppo_mask:TicTacToe-v0 --compare sb3pg_trpo_mask:TicTacToe-v0 sb3pg_trpo:TicTacToe-v0 \
  --compare sb3pg_trpo_mask:InvalidActionDiscrete-v0 ppo_mask:InvalidActionDiscrete-v0 \
  --compare sb3pg_trpo_mask:InvalidActionMultiDiscrete-v0 ppo_mask:InvalidActionMultiDiscrete-v0 \
  --compare sb3pg_trpo_mask:Knapsack-v0 ppo_mask:Knapsack-v0 --compare sb3pg_trpo_mask:Knapsack-v0 sb3pg_trpo:Knapsack-v0
python scripts/masking_tables.py > $B/masking/tables.md
