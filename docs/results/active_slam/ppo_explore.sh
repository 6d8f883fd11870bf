#!/bin/sh
# A learned explorer per (estimator, seed): train (demonstrations of the information-greedy
# explorer on train worlds, cloning, PPO through the batched env), then its 100 held-out test
# worlds (episode i = reset(seed=i), paired with baselines.sh) for the clone (bc) and after PPO
# (STAGES="bc ppo", the default; STAGES=ppo evaluates only the policy after PPO).
# RECIPE (base, the default, or toc) as in ppo_explore.py; results in ppo/ or ppo_RECIPE/.
# The policies stay in runs/explore/ (not committed; this script retrains them).
#   sh docs/results/active_slam/ppo_explore.sh ESTIMATOR SEED [PPO_STEPS [RECIPE]]
set -e
est=$1; seed=$2; steps=${3:-150000}; recipe=${4:-base}
N=${N:-100}
suffix=""; [ "$recipe" = base ] || suffix="_$recipe"
OUT=docs/results/active_slam/ppo$suffix
python docs/results/active_slam/ppo_explore.py $est $seed $steps $recipe
for stage in ${STAGES:-bc ppo}; do
  /usr/bin/time -f "eval $stage $est seed $seed $recipe %U user-s %e wall-s" \
    python -m lmkf_gym.experiments.cli evaluate --task explore --difficulty 0 --world-split test \
      --policy runs/explore/${est}_seed${seed}$suffix/$stage --estimator $est --episodes $N --json \
      --episodes-csv $OUT/${stage}_${est}_seed${seed}.csv > $OUT/${stage}_${est}_seed${seed}.json.tmp
  mv $OUT/${stage}_${est}_seed${seed}.json.tmp $OUT/${stage}_${est}_seed${seed}.json
done
