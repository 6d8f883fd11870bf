#!/bin/sh
# The waypoint follower (2 m/s) on the same estimate and the same 100 held-out level-2 (then
# level-1) test worlds as the level-2 policies (commands.sh): the paired reference.
set -e
OUT=${OUT:-docs/results/policy_level2/eval}
for L in 2 1; do
  for EST in lmkf ekf_compass; do
    lmkf-gym evaluate --policy follower --follower-speed 2 --estimator "$EST" --world-split test --difficulty $L \
        --episodes 100 --workers 1 --json --episodes-csv "$OUT/follower__${EST}__d$L.csv" > "$OUT/follower__${EST}__d$L.json"
  done
done
