"""ekf_compass recorded before and after the feeding-loop change of 2026-12-25 (issue 23 sec. 5).

Before, on a step without detections the compass reading of step k was fused only at the start
of the next predict, so the estimate recorded at step k lacked it. The old order is reproduced
here by a feeding loop that never calls ``Estimator.compass`` (then ``EKFCompass.predict`` fuses
it, as before). Replays of the committed study logs with Table 1 noise, seeds 0..N-1, paired.

    PYTHONPATH=tests/checkout python docs/results/ekf_compass_order/compare.py [N]
"""

import sys

import numpy as np

import lmkf_gym.lmkf as lmkf
from lmkf_gym.lmkf import feeding
from lmkf_gym.lmkf.log import SensorLog
from lmkf_gym.lmkf.noise import NoiseConfig
from lmkf_gym.envs.sensor_noise import with_noise

LOGS = {"closed_loop 1 m/s": "docs/results/logs/mujoco-closed_loop-v1-D1-586e5bb5757a2e72.npz",
        "open_loop 1 m/s": "docs/results/logs/mujoco-open_loop-v1-D1-186d834f287ee05c.npz",
        "closed_loop 3 m/s": "docs/results/logs/mujoco-closed_loop-v3-D1-cdd69104ab9069e2.npz",
        "open_loop 3 m/s": "docs/results/logs/mujoco-open_loop-v3-D1-03dfb37bda57ee01.npz"}
N = int(sys.argv[1]) if len(sys.argv) > 1 else 10


class OldOrder(feeding.Feeder):
    """The feeding loop without the compass call (the order before 2026-12-25)."""

    def __init__(self, estimator):
        super().__init__(estimator)
        self._compass = None


def run(log, seed, old):
    saved = feeding.Feeder
    if old:
        lmkf.replay.__globals__["Feeder"] = OldOrder
    try:
        return lmkf.replay(with_noise(log, NoiseConfig(), seed), "ekf_compass", seed=seed)
    finally:
        lmkf.replay.__globals__["Feeder"] = saved


print(f"ekf_compass, Table 1 noise, seeds 0..{N - 1}: RMSE of the recorded position (m), old order -> new")
for name, path in LOGS.items():
    log = SensorLog.load(path)
    old, new, gap = [], [], []
    for s in range(N):
        a, b = run(log, s, True), run(log, s, False)
        old.append(a.metrics["rmse_position_m"])
        new.append(b.metrics["rmse_position_m"])
        gap.append(float(np.max(np.abs(a.position_error - b.position_error))))
    old, new = np.array(old), np.array(new)
    print(f"  {name:<18} mean {old.mean():.4f} -> {new.mean():.4f} ({100 * (new.mean() / old.mean() - 1):+.1f} %), "
          f"largest per-run change {np.max(np.abs(new - old)):.4f}, largest per-step error change {max(gap):.3f} m")
