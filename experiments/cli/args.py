"""Argument types shared by the commands (argparse errors: exit status 2, no traceback)."""

from __future__ import annotations

import argparse


def estimator_list(text: str) -> list[str]:
    """``--estimators a,b,c``: registered names (:func:`lmkf.registry.check_names`)."""
    from lmkf.registry import check_names
    try:
        return list(check_names(text, field="--estimators"))
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def default_estimators() -> list[str]:
    """What ``--estimators`` means when it is not given: every estimator that builds a map."""
    from lmkf.registry import slam_estimators
    return list(slam_estimators())
