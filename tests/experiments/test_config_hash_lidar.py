"""The lidar fields of NoiseConfig leave the hashes of stored (oracle) configurations unchanged."""

from lmkf_gym.experiments.sweeps.tasks import config_hash, config_record
from lmkf_gym.lmkf.noise import NoiseConfig


class _Key:
    scenario, speed_mps, wheelbase_m, source = "closed_loop", 2.0, 1.0, "sim"


def test_default_lidar_fields_do_not_change_the_hash_but_other_values_do():
    rec = config_record(_Key, "digest", 100, NoiseConfig())
    old = dict(rec, noise={k: v for k, v in rec["noise"].items() if not k.startswith("lidar_")})
    assert config_hash(rec) == config_hash(old)
    other = config_record(_Key, "digest", 100, NoiseConfig(lidar_p_dropout=0.1))
    assert config_hash(other) != config_hash(rec)
