"""Registry of the estimators: one name -> class table, one name check, one builder.

Every caller (the SLAM wrapper, :func:`lmkf.replay`, the sweeps, ``compare``, ``victoria-park``,
the benchmarks) builds estimators through :func:`build` and checks names with
:func:`check_names`; what an estimator can do is read from its class attributes
(:class:`lmkf.estimator.Estimator`), never from its name. Adding an estimator means one entry
here and its module.

>>> est = build("lmkf", NoiseConfig(), wheelbase_m=2.5, initial_pose=(0, 0, 0))
"""

from __future__ import annotations

import importlib
import importlib.util
import numbers

# name -> (module, class). Imported lazily so that importing lmkf stays cheap.
_REGISTRY: dict[str, tuple[str, str]] = {
    "lmkf": ("lmkf_gym.lmkf.lmkf_filter", "LMKF"),
    "lmkf_corr": ("lmkf_gym.lmkf.lmkf_corr", "LMKFCorrelated"),
    "lmkf_nosteer": ("lmkf_gym.lmkf.lmkf_filter", "LMKFNoSteer"),   # the paper's setting: G ignored
    "ekf": ("lmkf_gym.lmkf.ekf", "EKF"),
    "ekf_compass": ("lmkf_gym.lmkf.ekf", "EKFCompass"),
    "unfs": ("lmkf_gym.lmkf.unfs", "UnscentedFastSLAM"),
    "ckf": ("lmkf_gym.lmkf.cubature", "CKF"),
    "ickf": ("lmkf_gym.lmkf.cubature", "ICKF"),
    "dead_reckoning": ("lmkf_gym.lmkf.dead_reckoning", "DeadReckoning"),  # odometry only, no map
}

#: estimators that need an optional extra: name -> (module, class, importable module, extra)
_OPTIONAL: dict[str, tuple[str, str, str, str]] = {
    "isam2": ("lmkf_gym.lmkf.isam2", "ISAM2SLAM", "gtsam", "gtsam"),   # the smoothing reference
}
for _name, (_module, _cls, _needs, _extra) in _OPTIONAL.items():
    if importlib.util.find_spec(_needs) is not None:
        _REGISTRY[_name] = (_module, _cls)

ESTIMATORS: tuple[str, ...] = tuple(_REGISTRY)


def check_names(names, *, field: str = "estimator", also: tuple[str, ...] = ()) -> tuple[str, ...]:
    """``names`` (a comma-separated string or a sequence) as a tuple of registered names, or of
    the caller's own extra choices ``also`` (e.g. the ground-truth stand-in of a policy env).

    Empty, unknown or repeated names -> ValueError naming ``field`` and the valid choices.
    """
    if isinstance(names, str):
        names = [n.strip() for n in names.split(",") if n.strip()]
    names = tuple(names)
    valid = ", ".join(ESTIMATORS + tuple(also))
    if not names:
        raise ValueError(f"{field}: no estimator given; valid choices: {valid}")
    bad = [n for n in names if n not in _REGISTRY and n not in also]
    if bad:
        raise ValueError(f"{field}: unknown estimator(s) {', '.join(map(repr, bad))}; valid choices: {valid}")
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ValueError(f"{field}: estimator(s) listed twice: {', '.join(dup)}")
    return names


def estimator_class(name: str):
    """The class registered under ``name``; unknown name -> ValueError listing the names."""
    if name in _OPTIONAL and name not in _REGISTRY:
        raise ValueError(f"estimator {name!r} needs the optional extra {_OPTIONAL[name][3]!r}: "
                         f"pip install 'lmkf-gym[{_OPTIONAL[name][3]}]'")
    if not isinstance(name, str) or name not in _REGISTRY:
        check_names([name] if isinstance(name, str) else [repr(name)])
    module, cls = _REGISTRY[name]
    return getattr(importlib.import_module(module), cls)


def slam_estimators() -> tuple[str, ...]:
    """The default set of every "all estimators" option: the registered estimators that build
    a map (``builds_map``) and are not ``opt_in`` (dead reckoning and the isam2 smoother are
    run when named)."""
    classes = {n: estimator_class(n) for n in ESTIMATORS}
    return tuple(n for n, c in classes.items() if c.builds_map and not c.opt_in)


def build(name: str, noise=None, *, wheelbase_m=None, sensor_offset_m=None, initial_pose=None,
          seed=None, model_error=None, **overrides):
    """The estimator ``name``, configured to assume ``noise`` on a car of the given geometry.

    Parameters
    ----------
    noise : a :class:`lmkf.NoiseConfig` the filter assumes (its config's
        :meth:`~lmkf.config.FilterConfig.matching`), or None for the config's defaults.
    wheelbase_m, sensor_offset_m, initial_pose : the geometry and the known initial pose.
    seed : the run's seed; the ``seed`` field of estimators that draw random numbers
        (``uses_rng``); ignored by the others (None: the config's default seed).
    model_error : a :class:`lmkf.model_error.ModelError` added as process noise (see
        :meth:`~lmkf.config.FilterConfig.matching`).
    overrides : any other field of the estimator's config (unknown -> ValueError naming the
        valid fields).
    """
    cls = estimator_class(name)
    fields = {k: v for k, v in (("wheelbase_m", wheelbase_m), ("sensor_offset_m", sensor_offset_m),
                                ("initial_pose", initial_pose)) if v is not None}
    if cls.uses_rng and seed is not None:
        fields["seed"] = _seed(seed)
    fields.update(overrides)
    if noise is not None:
        config = cls.config_class.matching(noise, model_error=model_error, **fields)
    else:
        if model_error is not None:
            raise ValueError("model_error needs the noise it adds to (noise=None given)")
        config = cls.config_class.from_kwargs(**fields)
    return cls(config)


def _seed(seed) -> int:
    if isinstance(seed, bool) or not isinstance(seed, numbers.Integral) or int(seed) < 0:
        raise ValueError(f"seed must be an integer >= 0, got {seed!r}")
    return int(seed)


def make_estimator(name: str, config=None, **kwargs):
    """Build the estimator ``name`` from a config object or flat keyword fields.

    >>> est = make_estimator("lmkf", sigma_theta_rad=0.02, use_steering=False)
    """
    cls = estimator_class(name)
    if config is not None and kwargs:
        config = config.replace(**kwargs)
    elif config is None:
        config = cls.config_class.from_kwargs(**kwargs)
    return cls(config)
