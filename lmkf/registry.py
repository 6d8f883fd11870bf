"""Registry of the estimators: ``make_estimator(name, **config)``."""

from __future__ import annotations

import importlib
import importlib.util

# name -> (module, class). Imported lazily so that importing lmkf stays cheap.
_REGISTRY: dict[str, tuple[str, str]] = {
    "lmkf": ("lmkf.lmkf_filter", "LMKF"),
    "lmkf_corr": ("lmkf.lmkf_corr", "LMKFCorrelated"),
    "lmkf_nosteer": ("lmkf.lmkf_filter", "LMKFNoSteer"),   # the paper's setting: G ignored
    "ekf": ("lmkf.ekf", "EKF"),
    "ekf_compass": ("lmkf.ekf", "EKFCompass"),
    "unfs": ("lmkf.unfs", "UnscentedFastSLAM"),
    "ckf": ("lmkf.cubature", "CKF"),
    "ickf": ("lmkf.cubature", "ICKF"),
}

#: estimators that need an optional extra: name -> (module, class, importable module, extra)
_OPTIONAL: dict[str, tuple[str, str, str, str]] = {
    "isam2": ("lmkf.isam2", "ISAM2SLAM", "gtsam", "gtsam"),   # the smoothing reference
}
for _name, (_module, _cls, _needs, _extra) in _OPTIONAL.items():
    if importlib.util.find_spec(_needs) is not None:
        _REGISTRY[_name] = (_module, _cls)

ESTIMATORS: tuple[str, ...] = tuple(_REGISTRY)


def estimator_class(name: str):
    """The class registered under ``name``; unknown name -> ValueError listing the names."""
    if name in _OPTIONAL and name not in _REGISTRY:
        raise ValueError(f"estimator {name!r} needs the optional extra {_OPTIONAL[name][3]!r}: "
                         f"pip install 'lmkf-gym[{_OPTIONAL[name][3]}]'")
    if name not in _REGISTRY:
        raise ValueError(f"unknown estimator {name!r}; valid choices: {', '.join(ESTIMATORS)}")
    module, cls = _REGISTRY[name]
    return getattr(importlib.import_module(module), cls)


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
