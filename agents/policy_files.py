"""A PPO policy stored as data only: files that can be opened from anyone without running code.

A policy directory holds four files, none of them a pickle of Python objects::

    policy.json     what to rebuild: the format and version, the SB3 policy class and its network
                    (``net_arch``, activation), the observation keys, shapes and dtypes, the
                    normalisation settings (keys, ``clip_obs``, ``epsilon``), the timesteps, and
                    the SHA-256 of each file below (read as JSON: strings, numbers, lists)
    weights.pt      the policy network's ``state_dict`` (``torch.save``), read with
                    ``torch.load(weights_only=True)``: tensors and plain containers only
    optimizer.pt    the Adam state, for training to continue exactly (optional; same reader)
    arrays.npz      the observation and action spaces' bounds and the observation-normalisation
                    statistics (``mean``, ``var`` per key, ``count``), read with
                    ``numpy.load(allow_pickle=False)``

The loaded policy normalises observation key k as stable-baselines3's ``VecNormalize`` did in
training (``VecNormalize._normalize_obs``),

    o_norm = clip((o - mean_k) / sqrt(var_k + epsilon), -clip_obs, clip_obs)   (as float32),

and the SB3 policy object is rebuilt from ``policy.json`` and filled with the weights, so no
code from the files is ever called. ``policy.json`` is written last: a directory without it is
incomplete (a checkpoint being written when a run was killed).

stable-baselines3's own files (``policy.zip`` from ``PPO.save``, whose ``data`` entry holds
cloudpickled objects, and ``vecnormalize.pkl``, a pickled ``VecNormalize``) run any code they
contain when loaded: :func:`load_pickled` opens them only when the caller passes
``trust_pickle=True`` (the CLI's ``--trust-pickle``), and :func:`convert_pickled` turns such a
directory into this format once. Needs the ``rl`` extra (torch, stable-baselines3) for
everything but :func:`check`.
"""

from __future__ import annotations

import hashlib
import json
import os
import pickle
import shutil
import zipfile

import numpy as np
from gymnasium import spaces

FORMAT = "lmkf-gym-ppo-policy"
VERSION = 1
SPEC_FILE, WEIGHTS_FILE, OPTIMIZER_FILE, ARRAYS_FILE = "policy.json", "weights.pt", "optimizer.pt", "arrays.npz"
#: stable-baselines3's pickled files (a directory, or a checkpoint ``ckpt_<t>.zip`` + ``ckpt_<t>_vecnormalize.pkl``)
PICKLED_MODEL, PICKLED_STATS = "policy.zip", "vecnormalize.pkl"
#: activation functions a policy may name (torch.nn class names); anything else is refused
ACTIVATIONS = ("Tanh", "ReLU", "ELU", "LeakyReLU", "GELU", "SiLU")
#: the SB3 policy classes this format rebuilds
POLICY_CLASSES = ("MultiInputActorCriticPolicy",)
#: the only optimizer setting besides the learning rate that PPO's policy passes to Adam
OPTIMIZER_KEYS = ("eps", "weight_decay", "betas", "amsgrad")
#: the dtypes an observation or action space may have
SPACE_DTYPES = ("float32", "float64")
#: the largest file, and the most bytes a zip-based file (weights.pt, arrays.npz) may inflate to:
#: a crafted file must not exhaust memory (the committed policies' largest file is 0.4 MB)
MAX_FILE_BYTES = 256 * 2 ** 20
#: the most numbers an observation key or the action may hold
MAX_SPACE_SIZE = 100_000

PICKLE_WARNING = ("stable-baselines3's policy.zip and vecnormalize.pkl are pickles: loading them runs any code "
                  "their author put in them")


class PolicyFormatError(ValueError):
    """A policy directory that cannot be loaded as data: missing, incomplete, inconsistent, or only
    in the pickled format (the message names the file and what to do)."""


def _sha256(path: str) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def pickled_files(path: str) -> tuple[str, str]:
    """(model, statistics) of a pickled policy: ``DIR/policy.zip`` and ``DIR/vecnormalize.pkl``, or a
    checkpoint ``ckpt_<t>.zip`` and ``ckpt_<t>_vecnormalize.pkl`` beside it."""
    if path.endswith(".zip"):
        return path, path[:-4] + "_vecnormalize.pkl"
    return os.path.join(path, PICKLED_MODEL), os.path.join(path, PICKLED_STATS)


def is_saved(path: str) -> bool:
    """True if ``path`` is a directory in this format (its ``policy.json`` exists)."""
    return os.path.isfile(os.path.join(path, SPEC_FILE))


def is_pickled(path: str) -> bool:
    """True if ``path`` holds stable-baselines3's pickled policy (``policy.zip`` or ``ckpt_<t>.zip``)."""
    return os.path.isfile(pickled_files(path)[0])


# -- writing ---------------------------------------------------------------------------------------
def _space_spec(space) -> tuple[dict, dict]:
    """(JSON part, arrays) of a gymnasium Box or Dict of Boxes."""
    def box(name, b):
        if not isinstance(b, spaces.Box):
            raise PolicyFormatError(f"space {name!r}: only Box spaces are stored, got {type(b).__name__}")
        return ({"shape": list(b.shape), "dtype": str(b.dtype)},
                {f"{name}.low": np.asarray(b.low), f"{name}.high": np.asarray(b.high)})

    if isinstance(space, spaces.Dict):
        spec, arrays = {}, {}
        for key, sub in space.spaces.items():
            s, a = box(f"obs.{key}", sub)
            spec[key] = s
            arrays.update(a)
        return spec, arrays
    raise PolicyFormatError(f"observation space: a Dict of Boxes is stored, got {type(space).__name__}")


def save(directory: str, model, vecnormalize=None, *, optimizer: bool = True) -> str:
    """Write ``model`` (a ``stable_baselines3.PPO`` with a ``MultiInputPolicy``) and the
    observation statistics of ``vecnormalize`` (a ``VecNormalize``, or None for raw observations)
    into ``directory`` in this format; ``policy.json`` last. Returns the directory."""
    # optional extra: torch (lmkf-gym[rl])
    import torch

    policy = model.policy
    name = type(policy).__name__
    if name not in POLICY_CLASSES:
        raise PolicyFormatError(f"policy class {name}: this format stores {', '.join(POLICY_CLASSES)}")
    activation = policy.activation_fn.__name__
    if activation not in ACTIVATIONS or getattr(policy, "use_sde", False):
        raise PolicyFormatError(f"activation {activation} / gSDE: this format stores {ACTIVATIONS} without gSDE")
    os.makedirs(directory, exist_ok=True)
    obs_spec, arrays = _space_spec(policy.observation_space)
    arrays["action.low"] = np.asarray(policy.action_space.low)
    arrays["action.high"] = np.asarray(policy.action_space.high)
    normalisation = None
    if vecnormalize is not None and vecnormalize.norm_obs:
        keys = list(vecnormalize.norm_obs_keys)
        normalisation = dict(keys=keys, clip_obs=float(vecnormalize.clip_obs), epsilon=float(vecnormalize.epsilon))
        for key in keys:
            rms = vecnormalize.obs_rms[key]
            arrays[f"mean.{key}"] = np.asarray(rms.mean, dtype=np.float64)
            arrays[f"var.{key}"] = np.asarray(rms.var, dtype=np.float64)
            arrays[f"count.{key}"] = np.asarray(float(rms.count))
    files = {WEIGHTS_FILE: os.path.join(directory, WEIGHTS_FILE), ARRAYS_FILE: os.path.join(directory, ARRAYS_FILE)}
    torch.save({k: v.detach().cpu() for k, v in policy.state_dict().items()}, files[WEIGHTS_FILE])
    if optimizer:
        files[OPTIMIZER_FILE] = os.path.join(directory, OPTIMIZER_FILE)
        torch.save(policy.optimizer.state_dict(), files[OPTIMIZER_FILE])
    elif os.path.exists(os.path.join(directory, OPTIMIZER_FILE)):
        os.remove(os.path.join(directory, OPTIMIZER_FILE))
    np.savez(files[ARRAYS_FILE], **arrays)
    opt_kwargs = {k: (list(v) if isinstance(v, tuple) else v) for k, v in (policy.optimizer_kwargs or {}).items()}
    spec = dict(format=FORMAT, version=VERSION, algo="ppo", policy_class=name,
                net_arch=policy.net_arch, activation_fn=activation,
                share_features_extractor=bool(policy.share_features_extractor),
                log_std_init=float(policy.log_std_init), optimizer_kwargs=opt_kwargs,
                observation_space=obs_spec,
                action_space=dict(shape=list(policy.action_space.shape), dtype=str(policy.action_space.dtype)),
                normalisation=normalisation, timesteps=int(getattr(model, "num_timesteps", 0)),
                sha256={name: _sha256(path) for name, path in files.items()})
    tmp = os.path.join(directory, SPEC_FILE + ".tmp")
    with open(tmp, "w") as f:
        json.dump(spec, f, indent=1)
    os.replace(tmp, os.path.join(directory, SPEC_FILE))
    return directory


# -- reading ---------------------------------------------------------------------------------------
def _refuse_pickled(path: str) -> PolicyFormatError:
    return PolicyFormatError(
        f"policy {path!r} holds only stable-baselines3's pickled files ({', '.join(map(os.path.basename, pickled_files(path)))}); "
        f"{PICKLE_WARNING}. If you trust who made them, pass --trust-pickle (or trust_pickle=True), or convert "
        f"them once: lmkf-gym convert-policy {path} --out NEW_DIR --trust-pickle")


def _missing(path: str) -> PolicyFormatError:
    if os.path.isfile(path) and is_saved(os.path.dirname(os.path.abspath(path))):
        return PolicyFormatError(f"policy {path!r} is a file of a policy directory; give the directory "
                                 f"{os.path.dirname(path) or '.'!r}")
    return PolicyFormatError(f"policy {path!r}: no {SPEC_FILE} (a directory written by `lmkf-gym train`, "
                             f"`imitate` or `select-checkpoint`, or a checkpoint directory checkpoints/ckpt_<t>)")


def _check_type(value, kind, field, path):
    if not isinstance(value, kind) or isinstance(value, bool) and kind is not bool:
        raise PolicyFormatError(f"{path}: field {field!r} must be {getattr(kind, '__name__', kind)}, got {value!r}")
    return value


def _check_size(path: str) -> None:
    """PolicyFormatError if ``path`` is larger than :data:`MAX_FILE_BYTES`, or is a zip whose
    members inflate to more (a zip bomb: weights.pt and .npz files are zips)."""
    size = os.path.getsize(path)
    inflated = 0
    if zipfile.is_zipfile(path):
        try:
            with zipfile.ZipFile(path) as z:
                inflated = sum(info.file_size for info in z.infolist())
        except (zipfile.BadZipFile, OSError, ValueError) as exc:
            raise PolicyFormatError(f"{path}: not a readable zip ({exc})") from None
    if max(size, inflated) > MAX_FILE_BYTES:
        raise PolicyFormatError(f"{path}: {max(size, inflated) / 2 ** 20:.0f} MiB (inflated); at most "
                                f"MAX_FILE_BYTES = {MAX_FILE_BYTES // 2 ** 20} MiB")


def check_observation_space(directory: str, space) -> None:
    """PolicyFormatError naming the key when the policy's stored observation keys and shapes
    differ from ``space`` (a gymnasium Dict: the env it is about to drive)."""
    stored = {k: tuple(s["shape"]) for k, s in read_spec(directory)["observation_space"].items()}
    given = {k: tuple(s.shape) for k, s in space.spaces.items()}
    if stored != given:
        diff = sorted(k for k in set(stored) | set(given) if stored.get(k) != given.get(k))
        raise PolicyFormatError(f"policy {directory!r} observes {', '.join(f'{k} {stored.get(k)}' for k in diff)}; "
                                f"this env gives {', '.join(f'{k} {given.get(k)}' for k in diff)}")


def read_spec(directory: str) -> dict:
    """``policy.json``, checked: format, version, class, activation, spaces, normalisation, and
    the SHA-256 of every file it lists (a file changed or missing is named)."""
    path = os.path.join(directory, SPEC_FILE)
    try:
        if os.path.getsize(path) > 1 << 20:
            raise PolicyFormatError(f"{path}: larger than 1 MiB; a policy description is a few KiB")
        with open(path) as f:
            spec = json.load(f)
    except FileNotFoundError:
        raise (_refuse_pickled(directory) if is_pickled(directory) else _missing(directory)) from None
    except (OSError, ValueError) as exc:
        raise PolicyFormatError(f"{path}: not readable JSON ({exc})") from None
    except RecursionError:  # json's decoder recurses once per nesting level
        raise PolicyFormatError(f"{path}: nested too deeply to be a policy description") from None
    _check_type(spec, dict, "(top level)", path)
    if spec.get("format") != FORMAT or spec.get("version") != VERSION:
        raise PolicyFormatError(f"{path}: format {spec.get('format')!r} version {spec.get('version')!r}; "
                                f"this lmkf-gym reads {FORMAT!r} version {VERSION}")
    if spec.get("policy_class") not in POLICY_CLASSES:
        raise PolicyFormatError(f"{path}: policy_class {spec.get('policy_class')!r}; valid: {', '.join(POLICY_CLASSES)}")
    if spec.get("activation_fn") not in ACTIVATIONS:
        raise PolicyFormatError(f"{path}: activation_fn {spec.get('activation_fn')!r}; valid: {', '.join(ACTIVATIONS)}")
    arch = _check_type(spec.get("net_arch"), dict, "net_arch", path)
    for part in ("pi", "vf"):
        layers = _check_type(arch.get(part), list, f"net_arch.{part}", path)
        if not all(isinstance(n, int) and not isinstance(n, bool) and 1 <= n <= 65536 for n in layers):
            raise PolicyFormatError(f"{path}: net_arch.{part} must be layer sizes 1..65536, got {layers!r}")
    opt = _check_type(spec.get("optimizer_kwargs", {}), dict, "optimizer_kwargs", path)
    if set(opt) - set(OPTIMIZER_KEYS):
        raise PolicyFormatError(f"{path}: optimizer_kwargs {sorted(set(opt) - set(OPTIMIZER_KEYS))}; "
                                f"valid: {', '.join(OPTIMIZER_KEYS)}")
    obs = _check_type(spec.get("observation_space"), dict, "observation_space", path)
    spaces_ = {f"observation_space.{key}": sub for key, sub in obs.items()}
    spaces_["action_space"] = spec.get("action_space")
    for field, sub in spaces_.items():
        _check_type(sub, dict, field, path)
        shape = _check_type(sub.get("shape"), list, f"{field}.shape", path)
        if not (all(isinstance(n, int) and not isinstance(n, bool) and n >= 1 for n in shape)
                and int(np.prod(shape)) <= MAX_SPACE_SIZE):
            raise PolicyFormatError(f"{path}: {field}.shape must be sizes >= 1 with at most {MAX_SPACE_SIZE} numbers "
                                    f"in all, got {shape!r}")
        if sub.get("dtype") not in SPACE_DTYPES:
            raise PolicyFormatError(f"{path}: {field}.dtype {sub.get('dtype')!r}; valid: {', '.join(SPACE_DTYPES)}")
    norm = spec.get("normalisation")
    if norm is not None:
        _check_type(norm, dict, "normalisation", path)
        keys = _check_type(norm.get("keys"), list, "normalisation.keys", path)
        if set(keys) - set(obs):
            raise PolicyFormatError(f"{path}: normalisation.keys {sorted(set(keys) - set(obs))} are not observation keys")
        for field in ("clip_obs", "epsilon"):
            if not isinstance(norm.get(field), (int, float)) or not np.isfinite(norm[field]) or norm[field] <= 0:
                raise PolicyFormatError(f"{path}: normalisation.{field} must be a finite number > 0, got {norm.get(field)!r}")
    hashes = _check_type(spec.get("sha256"), dict, "sha256", path)
    for name in (WEIGHTS_FILE, ARRAYS_FILE):
        if name not in hashes:
            raise PolicyFormatError(f"{path}: sha256 lists no {name}")
    for name, digest in hashes.items():
        if name not in (WEIGHTS_FILE, OPTIMIZER_FILE, ARRAYS_FILE):
            raise PolicyFormatError(f"{path}: sha256 names {name!r}; valid: {WEIGHTS_FILE}, {OPTIMIZER_FILE}, {ARRAYS_FILE}")
        file = os.path.join(directory, name)
        if not os.path.isfile(file):
            raise PolicyFormatError(f"policy {directory!r}: {name} is missing (listed in {SPEC_FILE})")
        _check_size(file)
        if _sha256(file) != digest:
            raise PolicyFormatError(f"policy {directory!r}: {name} does not match the SHA-256 in {SPEC_FILE} "
                                    "(changed or from another policy)")
    return spec


def read_arrays(directory: str, spec: dict) -> dict:
    """``arrays.npz`` (no pickles), with every array :func:`save` writes present and of the right shape."""
    path = os.path.join(directory, ARRAYS_FILE)
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except (OSError, ValueError) as exc:
        raise PolicyFormatError(f"{path}: not a numeric .npz ({exc})") from None
    need = {f"obs.{k}.{b}": tuple(s["shape"]) for k, s in spec["observation_space"].items() for b in ("low", "high")}
    need.update({f"action.{b}": tuple(spec["action_space"]["shape"]) for b in ("low", "high")})
    norm = spec.get("normalisation")
    if norm is not None:
        for key in norm["keys"]:
            shape = tuple(spec["observation_space"][key]["shape"])
            need.update({f"mean.{key}": shape, f"var.{key}": shape, f"count.{key}": ()})
    for name, shape in need.items():
        if name not in arrays:
            raise PolicyFormatError(f"{path}: no array {name!r} (the observation-normalisation statistics or the "
                                    "space bounds)")
        if arrays[name].shape != shape or arrays[name].dtype.kind not in "fiu":
            raise PolicyFormatError(f"{path}: {name!r} must be numbers of shape {shape}, got {arrays[name].dtype} "
                                    f"{arrays[name].shape}")
    if norm is not None:
        for key in norm["keys"]:
            if not (np.all(np.isfinite(arrays[f"mean.{key}"])) and np.all(np.isfinite(arrays[f"var.{key}"]))
                    and np.all(arrays[f"var.{key}"] >= 0)):
                raise PolicyFormatError(f"{path}: the statistics of {key!r} must be finite with var >= 0")
    return arrays


def check(directory: str, *, trust_pickle: bool = False) -> str:
    """Check that ``directory`` can be loaded, without torch: "data" for this format (spec, hashes
    and arrays checked), "pickle" for stable-baselines3's files when ``trust_pickle`` (their
    statistics file present). Raises :class:`PolicyFormatError` otherwise."""
    if is_saved(directory):
        read_arrays(directory, read_spec(directory))
        return "data"
    if is_pickled(directory):
        if not trust_pickle:
            raise _refuse_pickled(directory)
        stats = pickled_files(directory)[1]
        if not os.path.isfile(stats):
            raise PolicyFormatError(f"policy {directory!r}: its observation-normalisation statistics {stats!r} are "
                                    "missing; without them the policy sees unscaled observations and drives blind")
        return "pickle"
    raise _missing(directory)


def spaces_from(spec: dict, arrays: dict):
    """(observation Dict space, action Box) rebuilt from the spec and the stored bounds."""
    obs = spaces.Dict({k: spaces.Box(arrays[f"obs.{k}.low"], arrays[f"obs.{k}.high"], dtype=np.dtype(s["dtype"]))
                       for k, s in spec["observation_space"].items()})
    action = spaces.Box(arrays["action.low"], arrays["action.high"], dtype=np.dtype(spec["action_space"]["dtype"]))
    return obs, action


def policy_kwargs(spec: dict) -> dict:
    """The SB3 ``policy_kwargs`` of the stored network (``net_arch``, activation, optimizer settings)."""
    # optional extra: torch (lmkf-gym[rl])
    import torch

    opt = {k: (tuple(v) if isinstance(v, list) else v) for k, v in spec.get("optimizer_kwargs", {}).items()}
    return dict(net_arch={k: list(v) for k, v in spec["net_arch"].items()},
                activation_fn=getattr(torch.nn, spec["activation_fn"]),
                share_features_extractor=bool(spec.get("share_features_extractor", True)), optimizer_kwargs=opt)


def _torch_load(directory: str, name: str):
    # optional extra: torch (lmkf-gym[rl])
    import torch

    path = os.path.join(directory, name)
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except (pickle.UnpicklingError, RuntimeError, ValueError, EOFError, OSError) as exc:
        # torch's own message advises weights_only=False; keep only what the file holds
        lines = [ln.strip() for ln in str(exc).splitlines() if "Unsupported global" in ln or "WeightsUnpickler" in ln]
        why = lines[0].split(". ")[0] if lines else type(exc).__name__
        raise PolicyFormatError(f"{path}: not a plain tensor file: it holds more than tensors and plain containers, "
                                f"which weights_only loading refuses ({why})") from None


def _fill(module, state, what: str) -> None:
    try:
        module.load_state_dict(state)
    except (RuntimeError, TypeError, ValueError, KeyError) as exc:
        first = str(exc).strip().splitlines()[0]
        raise PolicyFormatError(f"{what}: does not fit the network of policy.json ({first})") from None


def load_weights_into(model, directory: str, *, optimizer: bool = True) -> dict:
    """Fill a ``PPO`` model built with :func:`policy_kwargs` from ``directory``'s weights (and its
    Adam state when stored and ``optimizer``); returns the spec. For ``train --init-policy`` and
    resuming from a checkpoint."""
    spec = read_spec(directory)
    _fill(model.policy, _torch_load(directory, WEIGHTS_FILE), os.path.join(directory, WEIGHTS_FILE))
    if optimizer and OPTIMIZER_FILE in spec["sha256"]:
        _fill(model.policy.optimizer, _torch_load(directory, OPTIMIZER_FILE), os.path.join(directory, OPTIMIZER_FILE))
    return spec


def obs_statistics(spec: dict, arrays: dict) -> dict:
    """{key: (mean, var, count)} of the normalised observation keys ({} for raw observations)."""
    norm = spec.get("normalisation")
    if norm is None:
        return {}
    return {k: (arrays[f"mean.{k}"], arrays[f"var.{k}"], float(arrays[f"count.{k}"])) for k in norm["keys"]}


def restore_vecnormalize(venv, directory: str, *, training: bool = True):
    """``VecNormalize(venv)`` with ``directory``'s statistics and settings (train's resume and
    ``--init-policy``); the statistics keep updating when ``training``."""
    # optional extra: stable_baselines3 (lmkf-gym[rl])
    from stable_baselines3.common.vec_env import VecNormalize

    spec = read_spec(directory)
    arrays = read_arrays(directory, spec)
    norm = spec.get("normalisation")
    if norm is None:
        raise PolicyFormatError(f"policy {directory!r} was trained on raw observations (no normalisation in {SPEC_FILE})")
    vn = VecNormalize(venv, norm_obs=True, norm_reward=False, clip_obs=float(norm["clip_obs"]),
                      epsilon=float(norm["epsilon"]), norm_obs_keys=list(norm["keys"]))
    for key, (mean, var, count) in obs_statistics(spec, arrays).items():
        vn.obs_rms[key].mean, vn.obs_rms[key].var, vn.obs_rms[key].count = mean.copy(), var.copy(), count
    vn.training = training
    return vn


def load(directory: str):
    """(SB3 policy in evaluation mode, spec, arrays) of a directory in this format."""
    # optional extra: stable_baselines3 (lmkf-gym[rl])
    from stable_baselines3.common.policies import MultiInputActorCriticPolicy

    spec = read_spec(directory)
    arrays = read_arrays(directory, spec)
    obs_space, action_space = spaces_from(spec, arrays)
    kwargs = policy_kwargs(spec)
    policy = MultiInputActorCriticPolicy(obs_space, action_space, lambda _progress: 0.0, ortho_init=False,
                                         log_std_init=float(spec.get("log_std_init", 0.0)), **kwargs)
    _fill(policy, _torch_load(directory, WEIGHTS_FILE), os.path.join(directory, WEIGHTS_FILE))
    policy.set_training_mode(False)
    return policy, spec, arrays


def load_pickled(path: str, *, trust_pickle: bool = False):
    """(PPO model, VecNormalize) from stable-baselines3's pickled files; refused unless
    ``trust_pickle`` (they run code), and refused when the statistics file is missing."""

    # optional extra: stable_baselines3 (lmkf-gym[rl])
    from stable_baselines3 import PPO

    check(path, trust_pickle=trust_pickle)
    model_path, stats_path = pickled_files(path)
    model = PPO.load(model_path, device="cpu")  # trusted by the caller: runs the file's pickles
    with open(stats_path, "rb") as f:
        vn = pickle.load(f)  # noqa: S301 - trusted by the caller (trust_pickle)
    vn.training = False
    return model, vn


def convert_pickled(src: str, dest: str, *, trust_pickle: bool = False) -> str:
    """Write the pickled policy ``src`` (trusted: ``trust_pickle``) into ``dest`` in this format,
    with its Adam state; copies ``src``'s JSON/CSV side files (config.json, curve.csv, ...)."""
    model, vn = load_pickled(src, trust_pickle=trust_pickle)
    save(dest, model, vn)
    if os.path.isdir(src):
        for name in sorted(os.listdir(src)):
            if name.endswith((".json", ".csv", ".md")) and name != SPEC_FILE:
                target = os.path.join(dest, name)
                if os.path.abspath(target) != os.path.abspath(os.path.join(src, name)):
                    shutil.copyfile(os.path.join(src, name), target)
    return dest


def copy(src: str, dest: str) -> str:
    """Copy the policy files of ``src`` (checked) into ``dest``, ``policy.json`` last."""
    spec = read_spec(src)
    os.makedirs(dest, exist_ok=True)
    for name in spec["sha256"]:
        shutil.copyfile(os.path.join(src, name), os.path.join(dest, name))
    if OPTIMIZER_FILE not in spec["sha256"] and os.path.exists(os.path.join(dest, OPTIMIZER_FILE)):
        os.remove(os.path.join(dest, OPTIMIZER_FILE))
    tmp = os.path.join(dest, SPEC_FILE + ".tmp")
    shutil.copyfile(os.path.join(src, SPEC_FILE), tmp)
    os.replace(tmp, os.path.join(dest, SPEC_FILE))
    return dest
