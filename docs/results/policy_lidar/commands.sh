#!/bin/bash
# How docs/results/policy_lidar/*.csv and agents/policies/lmkf_d1_lidar_seed0 were made
# (2026-12-23, ~16 min on the 2 cores): the committed level-1 policy, trained on the oracle's
# detections, driving on lidar-mode LMKF estimates; then a policy trained on lidar-mode estimates
# with the policy study's recipe. Run from the checkout's root; writes runs/policy_lidar/.
set -euo pipefail
export MUJOCO_GL=egl
O=runs/policy_lidar
mkdir -p $O
EVAL="lmkf-gym evaluate --estimator lmkf --world-split test --difficulty 1 --episodes 100 --workers 2 --json"
CLUTTER='{"clutter_per_100m": 10}'
P=agents/policies/lmkf_d1_seed0
$EVAL --policy $P --episodes-csv $O/lmkf_d1_seed0__oracle.csv
$EVAL --policy $P --landmarks lidar --episodes-csv $O/lmkf_d1_seed0__lidar.csv
$EVAL --policy $P --landmarks lidar --world-kwargs "$CLUTTER" --episodes-csv $O/lmkf_d1_seed0__lidar_clutter10.csv
lmkf-gym imitate --estimator lmkf --difficulty 1 --episodes 40 --epochs 30 --cross-track-weight 1.0 \
  --landmarks lidar --out $O/bc
lmkf-gym train --algo ppo --estimator lmkf --difficulty 1 --timesteps 150000 --envs 2 --seed 0 \
  --checkpoint-every 75000 --cross-track-weight 1.0 --lr 5e-5 --init-policy $O/bc --landmarks lidar --out $O/ppo
$EVAL --policy $O/ppo --landmarks lidar --episodes-csv $O/lmkf_d1_lidar_seed0__lidar.csv
$EVAL --policy $O/ppo --landmarks lidar --world-kwargs "$CLUTTER" --episodes-csv $O/lmkf_d1_lidar_seed0__lidar_clutter10.csv
