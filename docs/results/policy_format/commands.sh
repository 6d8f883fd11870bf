#!/usr/bin/env bash
# The committed policies (agents/policies/) rewritten from stable-baselines3's pickles into the
# data-only format (agents/policy_files.py), 2026-12-25, from a checkout of commit a5c0392.
set -euo pipefail
# 1. the old loader's actions on a fixed batch of observations (tests/agents/test_policy_files.py
#    checks the converted policies against them)
python docs/results/policy_format/expected_actions.py agents/policies tests/agents/data/policy_actions.npz
# 2. convert in place (these files are the project's own), then remove the pickles
for d in $(find agents/policies -name policy.zip -printf '%h\n' | sort); do
  lmkf-gym convert-policy "$d" --out "$d" --trust-pickle
  git rm -q "$d/policy.zip" "$d/vecnormalize.pkl"
done
# 3. a check of the converted lmkf_d1_seed0 end to end (2026-12-25: 10 of 10 episode rows identical
#    to the first 10 of docs/results/policy_lidar/lmkf_d1_seed0__oracle.csv, made with the pickles)
lmkf-gym evaluate --policy agents/policies/lmkf_d1_seed0 --estimator lmkf --world-split test --difficulty 1 \
  --episodes 10 --json --episodes-csv /tmp/oracle10.csv
python - <<'PY'
import csv
keys = ["world_seed", "success", "collision", "time_s", "steps", "return", "mean_cross_track_m"]
new = list(csv.DictReader(open("/tmp/oracle10.csv")))
old = list(csv.DictReader(open("docs/results/policy_lidar/lmkf_d1_seed0__oracle.csv")))[:10]
print(sum(all(a[k] == b[k] for k in keys) for a, b in zip(new, old)), "of", len(new), "rows identical")
PY
