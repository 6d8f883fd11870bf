#!/bin/sh
# Per-episode CSVs for tables of docs/results/policy_results.md that had none, re-evaluated with
# the committed policies on today's code (MuJoCo 4.1.0): the same worlds, not the same bits as
# the tables' original runs (see "Re-evaluated on 2026-12-22").
set -e
OUT=${OUT:-docs/results/policy_tables}
# the truth upper bound at level 0 (agents/policies/truth_d0_imitation_seed0)
lmkf-gym evaluate --policy agents/policies/truth_d0_imitation_seed0 --estimator truth --world-split test \
    --difficulty 0 --episodes 100 --workers 1 --json --episodes-csv "$OUT/truth_d0_imitation_seed0__truth__d0.csv" \
    > "$OUT/truth_d0_imitation_seed0__truth__d0.json"
