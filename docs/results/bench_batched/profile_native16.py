"""cProfile of the native batched env at N = 16 (CarSlamNav, lmkf, level 1), one follower per
sub-env, 150 vector steps: where its wall time goes (run: PYTHONPATH=tests/checkout python
docs/results/bench_batched/profile_native16.py > docs/results/bench_batched/profile_native16.txt)."""

import cProfile
import pstats

from lmkf_gym.experiments.bench.batched_env import make_vector
from lmkf_gym.experiments.bench.rates import follow_vector

venv = make_vector(16, "native")
follow_vector(venv, 16, 16)
profile = cProfile.Profile()
profile.enable()
follow_vector(venv, 16, 16 * 150)
profile.disable()
venv.close()
pstats.Stats(profile).sort_stats("tottime").print_stats(25)
