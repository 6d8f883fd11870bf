#!/bin/sh
# The batched env's per-part costs and the physics of N cars (docs/envs.md, "The batched env").
# From the repository root; output in profile.txt. Timed quiet: /work/tools/quiet.sh pauses the
# other jobs' python processes of nice >= 5 (and, in these runs, also the console scripts such
# as lmkf-gym that its comm match misses), started when no other python process of nice < 5 ran.
/work/tools/quiet.sh env PYTHONPATH=tests/checkout MUJOCO_GL=egl python docs/results/batched_env/profile_parts.py 1 16 64 \
    > docs/results/batched_env/profile.txt 2>&1
# (the same again 16 minutes later into profile_run2.txt: another job ran during its N = 16 rows
# in profile_run2.txt, during its N = 64 rows in profile.txt; the last two lines: start and end)
# Ways of sharing the step among the 2 threads, side by side (output in shares.txt; the last
# two lines: start and end, UTC and /proc/loadavg), against envs/vector.py of 46df783 (the
# physics-only pool):  git show 46df783:envs/vector.py > /tmp/vector_before.py
/work/tools/quiet.sh env PYTHONPATH=tests/checkout MUJOCO_GL=egl python docs/results/batched_env/shares.py \
    /tmp/vector_before.py 4 16 64 > docs/results/batched_env/shares.txt 2>&1
# The physics ahead of the Python (physics_ahead.patch on 51bed62's envs/vector.py, applied in the
# checkout) against 51bed62 (the whole-step threads, main's since) and 46df783 (the physics-only
# pool); output in variants.txt:
#   git show 51bed62:envs/vector.py > /tmp/vector_51bed62.py; git show 46df783:envs/vector.py > /tmp/vector_46df783.py
#   patch envs/vector.py docs/results/batched_env/physics_ahead.patch   (on 51bed62's file; revert after)
/work/tools/quiet.sh env PYTHONPATH=tests/checkout MUJOCO_GL=egl python docs/results/batched_env/variants.py \
    physics-pool=/tmp/vector_46df783.py whole-step=/tmp/vector_51bed62.py 4 16 64 > docs/results/batched_env/variants.txt 2>&1
# An explicit lock around each sub-env's Python (python_lock.patch on d8e4a4a's envs/vector.py, in
# /tmp/vector_lock.py) against this checkout (d8e4a4a), output in variants_lock.txt:
/work/tools/quiet.sh env PYTHONPATH=tests/checkout MUJOCO_GL=egl python docs/results/batched_env/variants.py \
    python-lock=/tmp/vector_lock.py 16 64 > docs/results/batched_env/variants_lock.txt 2>&1
# Before/after a change of envs/vector.py, side by side in one process (CPU and wall per env-step,
# N = 16, physics loop and 2-thread pool), output in before_after.txt:
#   git show <rev before>:envs/vector.py > /tmp/vector_before.py
PYTHONPATH=tests/checkout MUJOCO_GL=egl nice -n 10 python docs/results/batched_env/before_after.py \
    /tmp/vector_before.py 1 16 64 > docs/results/batched_env/before_after.txt 2>&1
# The physics on this thread (physics_threads=1) against the 2-thread pool, side by side:
PYTHONPATH=tests/checkout MUJOCO_GL=egl nice -n 10 python docs/results/batched_env/threads.py 16 64 \
    > docs/results/batched_env/threads.txt 2>&1
