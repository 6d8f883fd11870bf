"""agents.policy_files: policies stored as data only; pickled and crafted files are refused and run nothing."""

import base64
import json
import os
import pathlib
import pickle
import shutil
import zipfile

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
torch = pytest.importorskip("torch")

from lmkf_gym.agents import policy_files  # noqa: E402
from lmkf_gym.agents.ppo_policy import PPOPolicy  # noqa: E402

REPO = pathlib.Path(__file__).resolve().parents[2]
POLICIES = REPO / "agents" / "policies"
EXPECTED = pathlib.Path(__file__).parent / "data" / "policy_actions.npz"


class Payload:
    """Unpickling this creates ``path``: what a crafted file would do instead (os.system, ...)."""

    def __init__(self, path):
        self.path = str(path)

    def __reduce__(self):
        return exec, (f"open({self.path!r}, 'w').close()",)


#: how many policies were pickles before the conversion (recorded in EXPECTED); every policy
#: committed since was written by `lmkf-gym train` in the data-only format (the loader reads no
#: pickle, so no other kind can be added)
CONVERTED = 18


def _policy_dirs():
    return sorted(str(p.parent.relative_to(POLICIES)) for p in POLICIES.rglob(policy_files.SPEC_FILE))


def test_the_committed_policies_act_as_the_pickled_originals_did():
    """The old loader's actions (PPO.load + pickled VecNormalize, recorded before the conversion by
    docs/results/policy_format/expected_actions.py) on 32 observations per policy, 4 of them far
    enough out to be clipped at 10 sigma."""
    with np.load(EXPECTED, allow_pickle=False) as z:
        data = {k: z[k] for k in z.files}
    names = sorted({k.split("|")[0] for k in data})
    # every converted policy still committed and checked, none left out of the recording
    assert len(names) == CONVERTED and set(names) <= set(_policy_dirs())
    assert not list(POLICIES.rglob("*.pkl")) and not list(POLICIES.rglob("*.zip"))
    for name in names:
        policy = PPOPolicy.load(str(POLICIES / name))
        obs = {k.split("|")[2]: v for k, v in data.items() if k.startswith(f"{name}|obs|")}
        actions = np.array([policy.act({k: v[i] for k, v in obs.items()}) for i in range(len(data[f"{name}|actions"]))])
        np.testing.assert_allclose(actions, data[f"{name}|actions"], rtol=0, atol=1e-6, err_msg=name)
        assert np.ptp(actions) > 0.5, name  # actions that differ: the check can tell weights apart


def _copy_policy(tmp_path, name="lmkf_d1_seed0"):
    dest = tmp_path / "policy"
    shutil.copytree(POLICIES / name, dest)
    return dest


def _rehash(directory):
    """What an attacker does after replacing a file: make policy.json's hashes match again."""
    spec = json.loads((directory / policy_files.SPEC_FILE).read_text())
    spec["sha256"] = {n: policy_files._sha256(str(directory / n)) for n in spec["sha256"]}
    (directory / policy_files.SPEC_FILE).write_text(json.dumps(spec))


def test_a_crafted_vecnormalize_pkl_and_policy_zip_are_refused_and_run_nothing(tmp_path, capsys):
    from lmkf_gym.experiments.cli import main

    marker = tmp_path / "pwned"
    bad = tmp_path / "shared"
    bad.mkdir()
    (bad / "vecnormalize.pkl").write_bytes(pickle.dumps(Payload(marker)))
    serialized = base64.b64encode(pickle.dumps(Payload(marker))).decode()
    with zipfile.ZipFile(bad / "policy.zip", "w") as z:  # SB3's data entry: cloudpickled values
        z.writestr("data", json.dumps({"policy_class": {":type:": "<class 'type'>", ":serialized:": serialized}}))
    with pytest.raises(SystemExit) as exc:
        main(["evaluate", "--policy", str(bad), "--episodes", "1"])
    err = capsys.readouterr().err
    assert exc.value.code == 2 and len(err.strip().splitlines()) == 1
    assert "--trust-pickle" in err and "runs any code" in err
    for call in (lambda: PPOPolicy.load(str(bad)), lambda: policy_files.load_pickled(str(bad)),
                 lambda: PPOPolicy.load(str(bad / "policy.zip"))):
        with pytest.raises(policy_files.PolicyFormatError, match="trust"):
            call()
    assert not marker.exists()
    # the payloads are live: trusting the files runs them
    with pytest.raises(Exception):
        policy_files.load_pickled(str(bad), trust_pickle=True)
    assert marker.exists()


def test_crafted_weights_and_arrays_in_the_data_format_are_refused_and_run_nothing(tmp_path):
    marker = tmp_path / "pwned"
    d = _copy_policy(tmp_path)
    torch.save({"log_std": Payload(marker)}, d / policy_files.WEIGHTS_FILE)
    _rehash(d)
    with pytest.raises(policy_files.PolicyFormatError, match="weights.pt: not a plain tensor file"):
        PPOPolicy.load(str(d))
    assert not marker.exists()
    torch.load(d / policy_files.WEIGHTS_FILE, weights_only=False)  # the payload is live
    assert marker.exists()

    marker.unlink()
    d2 = tmp_path / "p2"
    shutil.copytree(POLICIES / "lmkf_d1_seed0", d2)
    with np.load(d2 / policy_files.ARRAYS_FILE) as z:
        arrays = {k: z[k] for k in z.files}
    arrays["mean.goal"] = np.array([Payload(marker), 0.0], dtype=object)
    np.savez(d2 / policy_files.ARRAYS_FILE, **arrays)
    _rehash(d2)
    with pytest.raises(policy_files.PolicyFormatError, match="arrays.npz: not a numeric .npz"):
        PPOPolicy.load(str(d2))
    assert not marker.exists()


def test_a_changed_or_missing_file_is_named(tmp_path):
    d = _copy_policy(tmp_path)
    w = torch.load(d / policy_files.WEIGHTS_FILE, weights_only=True)
    w["action_net.bias"] += 1.0
    torch.save(w, d / policy_files.WEIGHTS_FILE)
    with pytest.raises(policy_files.PolicyFormatError, match="weights.pt does not match the SHA-256"):
        PPOPolicy.load(str(d))
    _rehash(d)
    PPOPolicy.load(str(d))  # consistent again: loads (the hash is a consistency check, not a signature)
    w["mlp_extractor.policy_net.0.weight"] = w["mlp_extractor.policy_net.0.weight"][:, :5]
    torch.save(w, d / policy_files.WEIGHTS_FILE)
    _rehash(d)
    with pytest.raises(policy_files.PolicyFormatError, match="does not fit the network"):
        PPOPolicy.load(str(d))
    (d / policy_files.ARRAYS_FILE).unlink()
    with pytest.raises(policy_files.PolicyFormatError, match="arrays.npz is missing"):
        policy_files.check(str(d))
    spec = json.loads((d / policy_files.SPEC_FILE).read_text())
    spec["activation_fn"] = "os.system"
    (d / policy_files.SPEC_FILE).write_text(json.dumps(spec))
    with pytest.raises(policy_files.PolicyFormatError, match="activation_fn 'os.system'; valid: Tanh"):
        policy_files.check(str(d))


def test_missing_normalisation_statistics_are_refused_naming_the_file(tmp_path, capsys):
    """Issue 26: `evaluate --policy DIR/policy.zip` once ran without normalisation (100 %
    collisions, exit 0); now the statistics file it looked for is named and nothing runs."""
    from lmkf_gym.experiments.cli import main

    d = tmp_path / "old"
    d.mkdir()
    (d / "policy.zip").write_bytes(b"never opened")
    with pytest.raises(SystemExit) as exc:
        main(["evaluate", "--policy", str(d / "policy.zip"), "--trust-pickle", "--episodes", "1"])
    err = capsys.readouterr().err
    assert exc.value.code == 2 and f"{d / 'policy_vecnormalize.pkl'}" in err and "statistics" in err
    new = _copy_policy(tmp_path)
    with np.load(new / policy_files.ARRAYS_FILE) as z:
        arrays = {k: z[k] for k in z.files if not k.startswith("var.")}
    np.savez(new / policy_files.ARRAYS_FILE, **arrays)
    _rehash(new)
    with pytest.raises(policy_files.PolicyFormatError, match="arrays.npz: no array 'var.goal'"):
        PPOPolicy.load(str(new))


def test_a_pickled_policy_converts_and_acts_the_same(tmp_path, capsys):
    """What SB3 writes (PPO.save, VecNormalize.save), loaded with trust and converted by
    `lmkf-gym convert-policy`: the same actions; the conversion asks for --trust-pickle."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    from lmkf_gym.experiments.cli import main
    from lmkf_gym.envs.policy_nav import PolicyNavEnv

    venv = VecNormalize(DummyVecEnv([lambda: PolicyNavEnv("truth", 0, "train")]), norm_obs=True, norm_reward=False)
    obs = venv.reset()
    for _ in range(20):
        obs, *_ = venv.step(np.array([[0.5, 0.2]]))
    model = PPO("MultiInputPolicy", venv, n_steps=64, device="cpu", seed=1,
                policy_kwargs=dict(net_arch=dict(pi=[16], vf=[16]), activation_fn=torch.nn.ReLU))
    old = tmp_path / "old"
    old.mkdir()
    model.save(old / "policy.zip")
    venv.save(str(old / "vecnormalize.pkl"))
    venv.close()
    with pytest.raises(SystemExit):
        main(["convert-policy", str(old), "--out", str(tmp_path / "new")])
    assert "--trust-pickle" in capsys.readouterr().err and not (tmp_path / "new").exists()
    assert main(["convert-policy", str(old), "--out", str(tmp_path / "new"), "--trust-pickle"]) == 0
    trusted = PPOPolicy.load(str(old), trust_pickle=True)
    converted = PPOPolicy.load(str(tmp_path / "new"))
    assert converted.policy.activation_fn is torch.nn.ReLU
    one = {k: v[0] for k, v in obs.items()}
    rng = np.random.default_rng(0)
    for _ in range(5):
        o = {k: v + rng.normal(size=v.shape) for k, v in one.items()}
        np.testing.assert_array_equal(converted.act(o), trusted.act(o))


def test_training_refuses_pickled_starts_and_checkpoints_before_any_work(tmp_path):
    from lmkf_gym.experiments.navigation.train import checkpoint_steps, train

    old = tmp_path / "bc"
    old.mkdir()
    (old / "policy.zip").write_bytes(b"never opened")
    (old / "vecnormalize.pkl").write_bytes(b"never opened")
    with pytest.raises(policy_files.PolicyFormatError, match="convert-policy"):
        train("lmkf", timesteps=64, n_envs=1, out=str(tmp_path / "run"), vec="dummy", init_policy=str(old))
    assert not (tmp_path / "run").exists()
    ck = tmp_path / "old_run" / "checkpoints"
    ck.mkdir(parents=True)
    (ck / "ckpt_64.zip").write_bytes(b"never opened")
    with pytest.raises(ValueError, match="pickled ckpt_<t>.zip"):
        checkpoint_steps(str(ck))


def test_a_file_inside_a_policy_directory_names_the_directory():
    with pytest.raises(policy_files.PolicyFormatError, match="give the directory"):
        PPOPolicy.load(str(POLICIES / "lmkf_d1_seed0" / "policy.json"))


def test_oversized_and_inflating_files_are_refused_before_loading(tmp_path, monkeypatch):
    """A zip bomb in arrays.npz (tiny on disk, large inflated) and an oversized weights file are
    refused from their sizes; the cap is lowered here so the test stays small."""
    monkeypatch.setattr(policy_files, "MAX_FILE_BYTES", 1 << 20)
    d = _copy_policy(tmp_path)
    with np.load(d / policy_files.ARRAYS_FILE) as z:
        arrays = {k: z[k] for k in z.files}
    arrays["padding"] = np.zeros(200_000)  # 1.6 MB inflated, a few KB compressed
    np.savez_compressed(d / policy_files.ARRAYS_FILE, **arrays)
    _rehash(d)
    assert (d / policy_files.ARRAYS_FILE).stat().st_size < 100_000
    with pytest.raises(policy_files.PolicyFormatError, match=r"arrays.npz: 2 MiB \(inflated\)"):
        policy_files.check(str(d))
    monkeypatch.setattr(policy_files, "MAX_FILE_BYTES", 100_000)
    d2 = tmp_path / "p2"
    shutil.copytree(POLICIES / "lmkf_d1_seed0", d2)
    with pytest.raises(policy_files.PolicyFormatError, match="weights.pt: 0 MiB"):
        policy_files.check(str(d2))


def test_a_policy_for_another_observation_is_refused_naming_the_key(tmp_path):
    from gymnasium import spaces

    from lmkf_gym.envs.policy_nav import PolicyNavEnv

    env = PolicyNavEnv("lmkf", 0, "test")
    space = env.observation_space
    env.close()
    policy_files.check_observation_space(str(POLICIES / "lmkf_d1_seed0"), space)  # the env it was trained on
    other = spaces.Dict({**space.spaces, "landmarks": spaces.Box(-np.inf, np.inf, (18,))})
    with pytest.raises(policy_files.PolicyFormatError, match=r"observes landmarks \(16,\); this env gives landmarks \(18,\)"):
        policy_files.check_observation_space(str(POLICIES / "lmkf_d1_seed0"), other)
    d = _copy_policy(tmp_path)
    spec = json.loads((d / policy_files.SPEC_FILE).read_text())
    spec["observation_space"]["landmarks"]["dtype"] = "object"
    (d / policy_files.SPEC_FILE).write_text(json.dumps(spec))
    with pytest.raises(policy_files.PolicyFormatError, match="dtype 'object'; valid: float32, float64"):
        policy_files.check(str(d))
