#!/bin/sh
# Issue 21 sec. 4: the batched env's targets measured side by side in one run, from the
# repository root, on main 4a70c2a (the whole-step threads; "hot"'s per-env Python parts 1-4).
# Timed quiet: /work/tools/quiet.sh pauses the other jobs' python processes of nice >= 5 (in
# these runs also the console scripts such as lmkf-gym, which its comm match misses), started
# when no other python process of nice < 5 was running; when*.txt hold the start and end (UTC,
# /proc/loadavg). Other engineers' tests (nice 0, not paused) still started during both runs:
#   run 1 (bench.json, report.txt): 15:26:10-15:27:33 UTC; a test run started at 15:27:04, in
#     the PPO rows (the env rows before it: the one-env row at 1.00 of a core, the ceiling and
#     the threads' gain at their highest);
#   run 2 (bench_run2.json, report_run2.txt): 15:33:26-15:34:46 UTC; another job held a core
#     during the env rows (the threads gain 0.91x at N = 16, the ceiling 6,063 against 8,916);
#   run 3 (bench_run3.json, report_run3.txt): 15:48:06-15:49:29 UTC on d8e4a4a (the same env
#     code), no other job seen running.
/work/tools/quiet.sh lmkf-gym bench env --batched --steps 1000 --repeats 3 --ppo-steps 16384 --json \
    > docs/results/bench_batched/bench.json
python -m lmkf_gym.experiments.bench.batched_env report docs/results/bench_batched/bench.json \
    > docs/results/bench_batched/report.txt
# (runs 2 and 3: the same two commands into bench_run2.json / report_run2.txt, bench_run3.json / report_run3.txt)
# Earlier (2026-12-25 12:36 UTC, the physics-only thread pool of then, load 16): a cProfile of
# the batched env at N = 16; cProfile sees only the calling thread, so with today's threaded
# step the per-part profile is docs/results/batched_env/profile.txt instead.
#   PYTHONPATH=tests/checkout python docs/results/bench_batched/profile_native16.py > docs/results/bench_batched/profile_native16.txt
