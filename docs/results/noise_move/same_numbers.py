"""The noise move (envs.sensor_noise) draws the same numbers: digests of noisy logs and replay RMSEs.

Run from a checkout of each side (old API: SensorLog.with_noise, replay(log, name, noise, seed=);
new: envs.sensor_noise.with_noise, replay(log, name, seed=)) and diff the outputs:

    PYTHONPATH=$PWD/tests/checkout python docs/results/noise_move/same_numbers.py $PWD > out.txt

before_856c27a.txt (main 856c27a) and after.txt (this commit) are identical.
"""
import hashlib, sys
import numpy as np
import lmkf_gym.lmkf as lmkf
from lmkf_gym.lmkf.log import SensorLog
from lmkf_gym.lmkf.noise import NoiseConfig
try:
    from lmkf_gym.envs.sensor_noise import with_noise
except ImportError:
    def with_noise(log, noise, seed):
        return log.with_noise(noise, seed)
root = sys.argv[1]
log = SensorLog.load(f"{root}/docs/results/study_logs/mujoco-open_loop-v3-D1-9b18bbaf4f1ebd7b.npz")
configs = [NoiseConfig(), NoiseConfig(compass_bias_rad=0.05, hard_iron=(0.1, 0.05)),
           NoiseConfig(p_miss=0.2, clutter_per_epoch=1.5, observation_period_s=2.0)]
for i, nc in enumerate(configs):
    for seed in (0, 7):
        n = with_noise(log, nc, seed)
        h = hashlib.sha256()
        for a in ("speed", "steering", "heading", "obs_steps", "det_step", "det_range", "det_bearing", "det_id"):
            h.update(np.ascontiguousarray(getattr(n, a)).tobytes())
        try:   # the old API: replay draws the noise itself
            r = {e: lmkf.replay(log, e, nc, seed=seed).metrics["rmse_position_m"] for e in ("lmkf", "ekf_compass", "unfs")}
        except TypeError:
            r = {e: lmkf.replay(n, e, seed=seed).metrics["rmse_position_m"] for e in ("lmkf", "ekf_compass", "unfs")}
        print(i, seed, h.hexdigest()[:16], {k: repr(v) for k, v in r.items()})
