#!/bin/sh
# Issue 24 sec. 1, stage 1: curriculum 0 -> 1 -> 2 for every estimator. Levels 0 -> 1 are the
# committed level-1 study policies (agents/policies/study_d1/<est>_seed<S>: follower imitation on
# level-1 worlds + PPO at level 1, docs/results/policy_results.md); this stage continues PPO on
# level 2 from them through the batched env (16 sub-envs, rollouts 4096, minibatch 1024, 5 epochs),
# the same budget as the level-1 stage (151,552 steps), the same shaping (cross-track 1.0, lr 1e-4).
# Run from the repository root (PYTHONPATH=tests/checkout, or an installed lmkf-gym).
set -e
OUT=${OUT:-runs/l2}
EST=${EST:-lmkf}
SEED=${SEED:-0}
mkdir -p "$OUT"
/usr/bin/time -v lmkf-gym train --estimator "$EST" --difficulty 2 --timesteps 151552 --envs 16 --seed "$SEED" \
    --cross-track-weight 1.0 --lr 1e-4 --init-policy "agents/policies/study_d1/${EST}_seed${SEED}" \
    --checkpoint-every 40960 --out "$OUT/${EST}_seed${SEED}" > "$OUT/${EST}_seed${SEED}.log" 2> "$OUT/${EST}_seed${SEED}.time"
# the final policy on the same 100 held-out test worlds of level 2 (the follower on the same
# estimate and worlds: follower.sh); level 1 likewise (--difficulty 1, run after level 2 with
# --policy agents/policies/study_d2/${EST}_seed${SEED}, the same files)
lmkf-gym evaluate --policy "$OUT/${EST}_seed${SEED}" --estimator "$EST" --world-split test --difficulty 2 \
    --episodes 100 --workers 1 --json --episodes-csv "$OUT/${EST}_seed${SEED}__${EST}__d2.csv" > "$OUT/${EST}_seed${SEED}__d2.json"
