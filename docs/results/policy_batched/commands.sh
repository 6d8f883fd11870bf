#!/bin/sh
# Issue 21 sec. 4: the level-1 recipe (imitation start) trained through the batched env.
# Run from the repository root of a checkout (PYTHONPATH=tests/checkout, or an installed lmkf-gym).
set -e
OUT=${OUT:-runs/policy_batched}
mkdir -p "$OUT"
# 1. imitation of the waypoint follower (40 level-1 training worlds, DART noise 0.1)
/usr/bin/time -v lmkf-gym imitate --difficulty 1 --episodes 40 --epochs 30 --cross-track-weight 1.0 \
    --out "$OUT/bc_l1" > "$OUT/imitate.log" 2> "$OUT/imitate.time"
# 2. PPO from it through the batched env (16 sub-envs in one process; the batched recipe:
#    rollouts of 4096, minibatch 1024, 5 epochs), 151,552 steps as the policy study's level-1 budget
/usr/bin/time -v lmkf-gym train --estimator lmkf --difficulty 1 --timesteps 151552 --envs 16 --seed 0 \
    --cross-track-weight 1.0 --lr 1e-4 --init-policy "$OUT/bc_l1" --checkpoint-every 40960 \
    --out "$OUT/l1_batched_seed0" > "$OUT/train.log" 2> "$OUT/train.time"
# 3. the final policy on the 100 held-out level-1 test worlds
lmkf-gym evaluate --policy "$OUT/l1_batched_seed0" --estimator lmkf --world-split test --difficulty 1 \
    --episodes 100 --workers 2 --json --episodes-csv "$OUT/lmkf_d1_batched_seed0__test.csv" > "$OUT/evaluate.json"
