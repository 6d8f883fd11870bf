#!/bin/sh
# Issue 21 sec. 4: the batched env's targets measured side by side in one run, from the
# repository root. Timed quiet: /work/tools/quiet.sh pauses the other jobs' python processes of
# nice >= 5 (in this run also the console scripts such as lmkf-gym, which its comm match
# misses), started when no other python process of nice < 5 was running; when.txt holds the
# start and end (UTC, /proc/loadavg).
/work/tools/quiet.sh lmkf-gym bench env --batched --steps 1000 --repeats 3 --ppo-steps 16384 --json \
    > docs/results/bench_batched/bench.json
python -m lmkf_gym.experiments.bench.batched_env report docs/results/bench_batched/bench.json \
    > docs/results/bench_batched/report.txt
# Earlier (2026-12-25 12:36 UTC, the physics-only thread pool of then, load 16): a cProfile of
# the batched env at N = 16; cProfile sees only the calling thread, so with today's threaded
# step the per-part profile is docs/results/batched_env/profile.txt instead.
#   PYTHONPATH=tests/checkout python docs/results/bench_batched/profile_native16.py > docs/results/bench_batched/profile_native16.txt
