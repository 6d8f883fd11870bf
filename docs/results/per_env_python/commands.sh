#!/bin/sh
# The per-env Python of one CarSlamNav step (level 1, random worlds) before and after the
# per-env work of issue 21 sec. 4. From the repository root, with the venv's python on PATH.
# BEFORE = main just before that work (46df783), extracted beside the checkout:
rm -rf /tmp/per_env_before && mkdir -p /tmp/per_env_before && git archive 46df783 | tar -x -C /tmp/per_env_before
# 1. before_after.py: both versions in one process on the same random actions, alternating step by
#    step, every observation / reward / termination / truncation / info compared bit for bit;
#    run with the machine's other jobs paused (/work/tools/quiet.sh, this machine's)
PYTHONPATH=tests/checkout MUJOCO_GL=egl /work/tools/quiet.sh python docs/results/per_env_python/before_after.py \
    /tmp/per_env_before 20 > docs/results/per_env_python/before_after.txt 2>&1
# 2. Where the per-env Python goes: py-spy (not a dependency of the project:
#    pip install --target /tmp/pyspy py-spy) samples profile_loop.py, spy_summary.py gives the
#    shares by function and by line, for this checkout (after) and for BEFORE
for side in after before; do
    root=$PWD; [ "$side" = before ] && root=/tmp/per_env_before
    PYTHONPATH=$root/tests/checkout MUJOCO_GL=egl /work/tools/quiet.sh /tmp/pyspy/bin/py-spy record -r 1000 \
        -f raw -o /tmp/per_env_spy_$side.txt -- python docs/results/per_env_python/profile_loop.py lmkf 20000
    python docs/results/per_env_python/spy_summary.py /tmp/per_env_spy_$side.txt 40 \
        > docs/results/per_env_python/profile_lmkf_$side.txt
done
# 3. Every output bit for bit against BEFORE over 18 configurations (3 estimators x levels 0-2,
#    lidar landmarks, the stored closed_loop scenario, CarNav, CarSensors with lidar), 1000 steps each
PYTHONPATH=tests/checkout MUJOCO_GL=egl python docs/results/per_env_python/equivalence.py /tmp/per_env_before 1000 \
    > docs/results/per_env_python/equivalence.txt 2>&1
