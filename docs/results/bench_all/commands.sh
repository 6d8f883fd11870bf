#!/bin/sh
# lmkf-gym bench all --json, as measured on 2026-12-25 12:16-13:00 UTC at a load average of
# 13-18 on 2 cores (bench_all_loaded.jsonl: one JSON line per benchmark, then bench_all).
cd "$(dirname "$0")/../../.."
PYTHONPATH=$PWD/tests/checkout nice -n 10 python -m lmkf_gym.experiments.cli bench all --json \
    > docs/results/bench_all/bench_all_loaded.jsonl
