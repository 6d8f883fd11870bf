#!/bin/sh
# Per-episode CSVs for tables of docs/results/policy_results.md that had none, re-evaluated with
# the committed policies on today's code (MuJoCo 4.1.0): the same worlds, not the same bits as
# the tables' original runs (see "Re-evaluated on 2026-12-22"). Each evaluation is skipped when
# its CSV exists (resumable). Run from the repository root.
set -e
OUT=${OUT:-docs/results/policy_tables}
ev() {  # ev NAME ARGS...: lmkf-gym evaluate ARGS into $OUT/NAME.csv and NAME.json
  name=$1; shift
  [ -e "$OUT/$name.csv" ] && return 0
  lmkf-gym evaluate "$@" --world-split test --workers 1 --json --episodes-csv "$OUT/$name.csv.tmp" > "$OUT/$name.json"
  mv "$OUT/$name.csv.tmp" "$OUT/$name.csv"
}
# the truth upper bound at level 0 (agents/policies/truth_d0_imitation_seed0)
ev truth_d0_imitation_seed0__truth__d0 --policy agents/policies/truth_d0_imitation_seed0 --estimator truth \
    --difficulty 0 --episodes 100
# the level-0 table of the 2026-12-16 afternoon (PPO from scratch, 301,056 steps; the follower)
ev lmkf_seed0__lmkf__d0 --policy agents/policies/lmkf_seed0 --estimator lmkf --difficulty 0 --episodes 100
ev truth_seed0__truth__d0 --policy agents/policies/truth_seed0 --estimator truth --difficulty 0 --episodes 100
ev follower__lmkf__d0 --policy follower --follower-speed 2 --estimator lmkf --difficulty 0 --episodes 100
# the level-0 "policy fixed, the estimate varied" table of the 2026-12-16 afternoon (lmkf_seed0 on
# every other estimator; its lmkf row is the first 50 episodes of lmkf_seed0__lmkf__d0.csv)
for E in ekf_compass lmkf_corr lmkf_nosteer ekf ckf ickf dead_reckoning; do
  ev lmkf_seed0__${E}__d0 --policy agents/policies/lmkf_seed0 --estimator $E --difficulty 0 --episodes 50
done
for E in unfs isam2; do
  ev lmkf_seed0__${E}__d0 --policy agents/policies/lmkf_seed0 --estimator $E --difficulty 0 --episodes 30
done
