#!/bin/sh
# The 100-world baseline table (issue 25 sec. 3): every baseline x estimator on the first 100
# held-out test worlds of LMKF/CarExplore-v0, level 0, default 120 s budget; episode i =
# reset(seed=i), so every agent and estimator sees the same worlds and noise (paired). A pair
# whose JSON holds N episodes is not rerun. CPU and wall seconds of each go to stderr.
# Run from the repository root (PYTHONPATH to the checkout, MUJOCO_GL set).
set -e
N=${N:-100}
OUT=docs/results/active_slam
CLI="python -m lmkf_gym.experiments.cli evaluate --task explore --difficulty 0 --world-split test"
for est in ${ESTIMATORS:-lmkf lmkf_corr ekf_compass ekf}; do
  for agent in random frontier info_greedy; do
    grep -qs "\"episodes\": $N," $OUT/${agent}_${est}.json && continue
    /usr/bin/time -f "$agent $est %U user-s %e wall-s" $CLI --policy $agent --estimator $est --episodes $N --json \
         --episodes-csv $OUT/${agent}_${est}.csv > $OUT/${agent}_${est}.json.tmp
    mv $OUT/${agent}_${est}.json.tmp $OUT/${agent}_${est}.json
  done
done
