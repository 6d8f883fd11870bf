"""Registry of the estimators: ``make_estimator(name, **config)``."""

from __future__ import annotations

import importlib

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

ESTIMATORS: tuple[str, ...] = tuple(_REGISTRY)


def estimator_class(name: str):
    """The class registered under ``name``; unknown name -> ValueError listing the names."""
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
