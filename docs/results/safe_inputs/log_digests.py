"""Record two physics logs and compare their digests with the committed exports' (perception_rows.csv.gz)."""
from lmkf_gym.experiments.sweeps import log_cache as logs
for sc, v, want in (("open_loop", 3.0, "03dfb37bda57ee01"), ("closed_loop", 1.0, "586e5bb5757a2e72")):
    d = logs.log_digest(logs.record(logs.LogKey("mujoco", sc, v)))
    print(sc, v, d, "committed", want, "SAME" if d == want else "DIFFERENT")
