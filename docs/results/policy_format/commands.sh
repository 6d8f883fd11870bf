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
