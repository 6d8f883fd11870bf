#!/bin/sh
# Issue 21 sec. 4: the batched env's targets measured side by side in one run (2026-12-25,
# 12:26-12:36 UTC, load average 16-17 on the 2 cores: other engineers' jobs), and its profile.
lmkf-gym bench env --batched --steps 4000 --repeats 2 --ppo-steps 16384 --json > docs/results/bench_batched/bench.json
PYTHONPATH=tests/checkout python docs/results/bench_batched/profile_native16.py > docs/results/bench_batched/profile_native16.txt
