#!/bin/sh
# Regenerates docs/results/active_slam/*.csv and *.json (issue 25): each agent on the held-out
# test worlds of LMKF/CarExplore-v0, level 0, default 120 s budget; episode i = reset(seed=i),
# so every agent and estimator sees the same worlds and noise. Run from the repository root.
set -e
# episode counts as run on 2026-12-25 (2 shared cores at load 14-19): the agents on lmkf on the
# first 30 test worlds, the other estimators on the first 10 (the target asks for 100)
N_LMKF=${N_LMKF:-30}
N_RANDOM=${N_RANDOM:-30}
N_OTHER=${N_OTHER:-10}
OUT=docs/results/active_slam
CLI="python -m lmkf_gym.experiments.cli evaluate --task explore --difficulty 0 --world-split test"
for agent in frontier info_greedy; do
  $CLI --policy $agent --estimator lmkf --episodes $N_LMKF --json \
       --episodes-csv $OUT/${agent}_lmkf.csv > $OUT/${agent}_lmkf.json
done
$CLI --policy random --estimator lmkf --episodes $N_RANDOM --json \
     --episodes-csv $OUT/random_lmkf.csv > $OUT/random_lmkf.json
for est in lmkf_corr ekf_compass ekf; do
  for agent in frontier info_greedy; do
    $CLI --policy $agent --estimator $est --episodes $N_OTHER --json \
         --episodes-csv $OUT/${agent}_${est}.csv > $OUT/${agent}_${est}.json
  done
done
python docs/results/active_slam/ppo_smoke.py 8192 > $OUT/ppo_smoke.txt
# one PPO seed on lmkf, 61,440 steps, its episodes on the first 10 test worlds -> ppo0_lmkf.csv
python docs/results/active_slam/ppo_train.py lmkf 0 61440 10 > $OUT/ppo_train_lmkf_seed0.txt
python docs/results/active_slam/figures.py   # the figure (one world) and the tables of active_slam.md
