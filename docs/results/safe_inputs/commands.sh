#!/bin/sh
# Issue 22 secs. 2-3 (the "store" work): the checks behind the numbers in docs/reliability.md.
# OLD is a checkout of the commit before the change (git worktree add --detach OLD a5c0392).
set -e
# 1. compiled world models identical before and after the MjSpec builder (43 models: stored,
#    random with and without clutter, pools): both outputs byte-identical
PYTHONPATH=$OLD/tests/checkout python docs/results/safe_inputs/model_fingerprint.py /tmp/before.json
PYTHONPATH=tests/checkout python docs/results/safe_inputs/model_fingerprint.py /tmp/after.json
cmp /tmp/before.json /tmp/after.json && echo IDENTICAL        # measured: IDENTICAL (43 models)
# 2. physics logs recorded on the new world have the committed exports' digests
PYTHONPATH=tests/checkout python docs/results/safe_inputs/log_digests.py
#    measured: open_loop 3.0 03dfb37bda57ee01 SAME, closed_loop 1.0 586e5bb5757a2e72 SAME
# 3. the cost of the row checksums (old and new store alternated in one run)
OLD_STORE=$OLD/experiments/sweeps/store.py python docs/results/safe_inputs/bench_store.py 4000
#    measured: old add_rows 45 us/row, reads 21.5 us/row; new 98 and 42.8 (ratios 2.20, 1.99)
# 4. CPU time of building world models, old (MJCF text) vs new (MjSpec), min of 3, two rounds
python docs/results/safe_inputs/build_time.py $OLD/tests/checkout tests/checkout
#    measured: old pool 52 ms, closed_loop 4 ms, 10000 trees 225 ms; new 101 ms, 5 ms, 863 ms
#    (the largest procedural pool: 1890 trees + 2 x 630 clutter geoms). MjSpec's add_geom on the
#    world body costs more the more geoms it holds once a child body (the car) exists: 17.6 us a
#    geom at 10,000 against 12.2 us in a spec without a body (docs/results/safe_inputs/, ad hoc)
