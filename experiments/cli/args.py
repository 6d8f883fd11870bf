"""Argument types shared by the commands (argparse errors: exit status 2, no traceback)."""

from __future__ import annotations

import argparse
import math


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


def number(kind=float, low=None, low_open=False):
    """An argparse ``type`` for a finite ``int`` or ``float`` ``>= low`` (``> low`` if ``low_open``).

    Bad text, inf/nan or a value out of range raise :class:`argparse.ArgumentTypeError`, which
    argparse reports as ``argument --NAME: must be > 0, got '-1'`` with exit status 2.
    """
    def parse(text):
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {'an integer' if kind is int else 'a number'}, "
                                             f"got {text!r}") from None
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
        if low is not None and (value <= low if low_open else value < low):
            raise argparse.ArgumentTypeError(f"must be {'>' if low_open else '>='} {low}, got {text!r}")
        return value
    parse.__name__ = kind.__name__
    return parse


#: finite float > 0
positive_float = number(float, 0.0, low_open=True)
#: finite float >= 0
nonnegative_float = number(float, 0.0)
#: int >= 1
positive_int = number(int, 1)
#: int >= 0
nonnegative_int = number(int, 0)
