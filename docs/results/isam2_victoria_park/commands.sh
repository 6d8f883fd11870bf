#!/bin/sh
# The iSAM2 smoother's whole Victoria Park run beside LMKF (issue 23 sec. 6), from a checkout:
#   sh docs/results/isam2_victoria_park/commands.sh
# Writes whole_run.json (the benchmark's JSON line) and whole_run.log (its progress) here.
set -e
cd "$(dirname "$0")/../../.."
OUT=docs/results/isam2_victoria_park
PYTHONPATH=$PWD/tests/checkout nice -n 10 python -m lmkf_gym.experiments.cli bench smoother-victoria-park --json \
    > $OUT/whole_run.json 2> $OUT/whole_run.log
