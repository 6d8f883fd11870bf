"""Argument types shared by the commands (argparse errors: exit status 2, no traceback)."""

from __future__ import annotations

import argparse
import math
import os
import tempfile

from lmkf_gym.lmkf.registry import check_names, slam_estimators


def estimator_list(text: str) -> list[str]:
    """``--estimators a,b,c``: registered names (:func:`lmkf.registry.check_names`)."""
    try:
        return list(check_names(text, field="--estimators"))
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc).removeprefix("--estimators: ")) from None


def default_estimators() -> list[str]:
    """What ``--estimators`` means when it is not given: every estimator that builds a map."""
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


# -- perception options (compare, sweep) -------------------------------------------------------
#: values of ``--landmarks``
LANDMARK_SOURCES = ("oracle", "lidar")


def probability_below_one(text: str) -> float:
    """An argparse ``type``: a finite float in [0, 1) (``--p-miss``: 1 would detect nothing)."""
    value = nonnegative_float(text)
    if not value < 1.0:
        raise argparse.ArgumentTypeError(f"must be in [0, 1), got {text!r}")
    return value


def add_perception_arguments(p: argparse.ArgumentParser, *, per_cell: bool = False) -> None:
    """``--landmarks``, ``--unknown-association``, ``--clutter`` and ``--p-miss``.

    ``per_cell`` (the sweeps): the options default to None / False, meaning "as the preset's
    cell says"; given, they override every cell (:func:`experiments.sweeps.presets.with_perception`).
    Check the combination with :func:`perception_options`.
    """
    keep = " (default: each cell's own)" if per_cell else ""
    p.add_argument("--landmarks", choices=LANDMARK_SOURCES, default=None if per_cell else "oracle",
                   help="landmark detections: the oracle (ray at each centre, true ids) or trunks "
                        "extracted from the noisy lidar scan (ids unknown)" + keep)
    p.add_argument("--unknown-association", action="store_true",
                   help="filters associate by gated nearest neighbour (always so with --landmarks lidar)")
    p.add_argument("--clutter", type=nonnegative_float, default=None if per_cell else 0.0, metavar="N",
                   help="oracle only: mean number of false detections per epoch (Poisson)" + keep)
    p.add_argument("--p-miss", type=probability_below_one, default=None if per_cell else 0.0, metavar="P",
                   help="oracle only: probability that a visible landmark is not reported, in [0, 1)" + keep)


def check_oracle_only(landmarks, clutter=None, p_miss=None, where: str = "--landmarks lidar") -> None:
    """ValueError if a nonzero ``--clutter`` or ``--p-miss`` meets lidar detections: both act on
    the oracle's detections; with the lidar, misses and false detections come from the world."""
    given = [f"{name} {value:g}" for name, value in (("--clutter", clutter), ("--p-miss", p_miss)) if value]
    if landmarks == "lidar" and given:
        raise ValueError(f"{' and '.join(given)}: --clutter and --p-miss act on the oracle's detections; "
                         f"with {where} misses and false detections come from the world (a scenario JSON "
                         "with clutter, e.g. from models.random_scenario(seed, clutter_per_100m=10))")


def perception_options(args) -> dict:
    """The perception options of parsed ``args`` as keywords (``landmarks``,
    ``unknown_association``, ``clutter_per_epoch``, ``p_miss``), checked together
    (:func:`check_oracle_only`); ``--landmarks lidar`` implies unknown association, as in the
    SLAM wrapper (the extractor reports no ids)."""
    landmarks = getattr(args, "landmarks", None)
    opts = dict(landmarks=landmarks,
                unknown_association=bool(getattr(args, "unknown_association", False)) or landmarks == "lidar",
                clutter_per_epoch=getattr(args, "clutter", None), p_miss=getattr(args, "p_miss", None))
    check_oracle_only(landmarks, opts["clutter_per_epoch"], opts["p_miss"])
    return opts


def scenario_arg(text: str) -> str:
    """An argparse ``type`` for ``--scenario``: a stored scenario name (``models.SCENARIO_NAMES``)
    or the path of a scenario ``.json`` file, loaded now (:func:`models.scenarios.load_scenario`),
    so a missing or malformed file is an argparse error naming it."""
    # deferred: loads mujoco, kept out of the command's parser
    from lmkf_gym.models.scenarios import SCENARIO_NAMES, load_scenario
    if text in SCENARIO_NAMES:
        return text
    if text.endswith(".json"):
        try:
            load_scenario(text)
        except (OSError, ValueError) as exc:
            raise argparse.ArgumentTypeError(f"{text}: {exc}")
        return text
    raise argparse.ArgumentTypeError(f"unknown scenario {text!r}; valid: {', '.join(SCENARIO_NAMES)} or a .json path")


#: how to install the ``rl`` extra with torch's CPU build (every "needs the rl extra" message says it)
RL_INSTALL_HINT = ("make rl (torch's CPU build from PyTorch's index, a 190 MB download, about 1 GB installed, "
                   "then stable-baselines3; by hand: pip install torch --index-url https://download.pytorch.org/whl/cpu "
                   "&& pip install -e '.[rl]'; a plain pip install -e '.[rl]' pulls torch's CUDA build, several GB)")


# -- output paths (checked when the arguments are parsed, before any work) ----------------------
def _nearest_existing(path: str) -> str:
    """``path`` itself if it exists, else its nearest existing ancestor."""
    current = os.path.abspath(path)
    while not os.path.lexists(current):
        parent = os.path.dirname(current)
        if parent == current:
            break
        current = parent
    return current


def _check_can_create_in(text: str, where: str) -> None:
    """ArgumentTypeError unless a file can be created in the directory ``where`` (tried with a
    temporary file: permission bits say nothing for root, nor for a read-only mount)."""
    if not os.path.isdir(where):
        inside = "" if where == os.path.abspath(text) else f" (inside the file {where!r})"
        raise argparse.ArgumentTypeError(f"{text!r} is a file, not a directory{inside}")
    try:
        fd, probe = tempfile.mkstemp(prefix=".lmkf-gym-write-check-", dir=where)
    except OSError as exc:
        raise argparse.ArgumentTypeError(f"{text!r} is not writable ({where}: {exc.strerror or exc})") from None
    os.close(fd)
    os.remove(probe)


def output_dir(text: str) -> str:
    """An argparse ``type`` for a directory the command writes into: an existing directory or one
    that can be created; a path that is a file, or a place where nothing can be written, is
    refused (``argument --out: 'x.png' is a file, not a directory``)."""
    if not text:
        raise argparse.ArgumentTypeError("expected a directory path, got ''")
    _check_can_create_in(text, _nearest_existing(text))
    return text


def output_file(text: str) -> str:
    """An argparse ``type`` for a file the command writes (replacing it if it exists): refused when
    it is a directory or when its directory cannot be written into. ``-`` (stdout) passes."""
    if text == "-":
        return text
    if not text:
        raise argparse.ArgumentTypeError("expected a file path, got ''")
    if os.path.isdir(text):
        raise argparse.ArgumentTypeError(f"{text!r} is a directory; give a file path")
    if os.path.exists(text):
        if not os.access(text, os.W_OK):
            raise argparse.ArgumentTypeError(f"{text!r} is not writable")
        return text
    _check_can_create_in(text, _nearest_existing(os.path.dirname(os.path.abspath(text))))
    return text
