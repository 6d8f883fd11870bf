#!/bin/sh
# Issue 24 sec. 2: the level-2 study, seed by seed, one process at a time, resumable (every stage
# skips what it finished: a run's done.json, an evaluation's CSV). The recipe of every run:
#   stage 1 (levels 0 -> 1): the follower imitated on 40 level-1 training worlds (seed S: worlds
#     100000 S + i), then PPO at level 1 with the level-1 study's settings (151,552 steps, 2 sub-envs
#     of the batched env, rollouts 2 x 1024, minibatch 256, 10 epochs, lr 5e-5, cross-track 1.0):
#     the recipe of agents/policies/study_d1/<est>_seed{0,1,2} (trained on 2026-12-16 with SB3's
#     SubprocVecEnv, which gives the same weights as the batched env with the same sub-envs);
#     finished runs are copied to agents/policies/study_d1/ (without their checkpoints);
#   stage 2 (level 2): PPO from stage 1 through the batched env (16 sub-envs, rollouts 4096,
#     minibatch 1024, 5 epochs), 151,552 steps, lr 1e-4, cross-track 1.0, collision penalty
#     $PENALTY; then the final policy on the same 100 held-out test worlds of level 2 and of level 1
#     (episode i = reset(seed=i) of the test split), each policy on its own estimator (policy-study
#     always evaluates a policy on its own; --eval-estimators lmkf only keeps the lmkf policies
#     from being evaluated under every other estimator too), its per-episode CSVs copied to eval/,
#     its log to time/ (the wall seconds of each evaluation).
# Usage (from the repository root, PYTHONPATH=tests/checkout or an installed lmkf-gym):
#   JOBS="lmkf:1 ekf_compass:1 lmkf:2 ..." nice -n 10 sh docs/results/policy_level2/study.sh
# (STAGES=1: stage 1 only.)
set -e
STAGES=${STAGES:-12}
OUT=${OUT:-runs/level2_study}
PENALTY=${PENALTY:-100}
DOCS=docs/results/policy_level2
D1=agents/policies/study_d1
D2=agents/policies/study_d2
mkdir -p "$OUT" "$DOCS/eval" "$DOCS/time"
for job in $JOBS; do
  EST=${job%%:*}; S=${job##*:}
  if [ ! -e "$D1/${EST}_seed$S/done.json" ]; then
    /usr/bin/time -v lmkf-gym policy-study --out "$OUT/stage1" --estimators "$EST" --seeds "$S" --train-difficulty 1 \
        --imitate-episodes 40 --imitate-epochs 30 --cross-track-weight 1.0 --lr 5e-5 --timesteps 150000 \
        --checkpoint-every 75000 --envs 2 --n-steps 1024 --batch-size 256 --epochs 10 --eval-levels \
        > "$OUT/stage1_${EST}_seed$S.log" 2> "$DOCS/time/stage1_${EST}_seed$S.time"
    mkdir -p "$D1/${EST}_seed$S.tmp"
    cp "$OUT/stage1/train/${EST}_seed$S"/*.* "$D1/${EST}_seed$S.tmp/"
    cp "$OUT/stage1/train/${EST}_seed${S}_imitation/config.json" "$D1/${EST}_seed$S.tmp/imitation_config.json"
    mv "$D1/${EST}_seed$S.tmp" "$D1/${EST}_seed$S"
  fi
  [ "$STAGES" = 1 ] && continue
  /usr/bin/time -v lmkf-gym policy-study --out "$OUT/stage2" --estimators "$EST" --seeds "$S" --train-difficulty 2 \
      --init-from "$D1" --timesteps 151552 --envs 16 --lr 1e-4 --cross-track-weight 1.0 --collision-penalty "$PENALTY" \
      --checkpoint-every 40960 --eval-levels 2 1 --eval-estimators lmkf --episodes 100 --workers 1 \
      > "$OUT/stage2_${EST}_seed$S.log" 2> "$DOCS/time/stage2_${EST}_seed$S.time"
  if [ ! -e "$D2/${EST}_seed$S/done.json" ]; then
    mkdir -p "$D2/${EST}_seed$S.tmp"
    cp "$OUT/stage2/train/${EST}_seed$S"/*.* "$D2/${EST}_seed$S.tmp/"
    mv "$D2/${EST}_seed$S.tmp" "$D2/${EST}_seed$S"
  fi
  grep -v ' steps/s ' "$OUT/stage2_${EST}_seed$S.log" > "$DOCS/time/stage2_${EST}_seed$S.log" || true
  cp "$OUT/stage2/eval/${EST}_seed${S}__${EST}__d2.csv" "$OUT/stage2/eval/${EST}_seed${S}__${EST}__d1.csv" "$DOCS/eval/"
done
