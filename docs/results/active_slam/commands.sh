#!/bin/sh
# Regenerates docs/results/active_slam/ (issue 25), one job after the other, in the order run on
# 2026-12-25: the learned explorer of recipe base on lmkf (seed 0, its clone evaluated too), the
# baselines on lmkf (the target's reference), recipe toc on lmkf seed 0, the figures, recipe toc
# on lmkf seeds 1-4, then what the session did not reach: the baselines on the other estimators
# and toc explorers on them (seed s of every estimator before seed s+1), and the tables. Every run
# is skipped when its result file exists, so an interrupted queue continues where it stopped.
# Run from the repository root (PYTHONPATH to the checkout, MUJOCO_GL set), e.g.
#   nice -n 10 sh docs/results/active_slam/commands.sh > runs/logs/active_slam.log 2>&1
set -e
OUT=docs/results/active_slam
STEPS=${STEPS:-150000}
SEEDS=${SEEDS:-"1 2 3 4"}
OTHER=${OTHER:-"lmkf_corr ekf_compass ekf"}
learned() {   # estimator seed recipe stages
  dir=$OUT/ppo; [ "$3" = base ] || dir=$OUT/ppo_$3
  [ -f $dir/ppo_$1_seed$2.json ] || STAGES="$4" sh $OUT/ppo_explore.sh $1 $2 $STEPS $3
}
learned lmkf 0 base "bc ppo"
ESTIMATORS=lmkf sh $OUT/baselines.sh
learned lmkf 0 toc ppo
[ -f $OUT/map_error_time.png ] || python $OUT/figures.py
for seed in $SEEDS; do learned lmkf $seed toc ppo; done
ESTIMATORS="$OTHER" sh $OUT/baselines.sh
for seed in 0 $SEEDS; do
  for est in $OTHER; do learned $est $seed toc ppo; done
done
python $OUT/figures.py --tables
