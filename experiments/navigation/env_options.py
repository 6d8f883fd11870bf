"""The env options that ``lmkf-gym train`` and ``lmkf-gym evaluate`` share: the landmark source
and overrides of the level's procedural worlds (docs/envs.md, docs/perception.md)."""

from __future__ import annotations

import json


def add_env_arguments(parser) -> None:
    """``--landmarks oracle|lidar`` and ``--world-kwargs JSON``."""
    parser.add_argument("--landmarks", choices=("oracle", "lidar"), default=None,
                        help="landmark detections: the oracle (default) or trunks extracted from the lidar "
                             "scan (unknown ids)")
    parser.add_argument("--world-kwargs", default=None, metavar="JSON",
                        help='overrides of the level\'s worlds, e.g. \'{"clutter_per_100m": 10}\' (docs/envs.md)')


def env_kwargs_from_args(args) -> dict:
    """The env keywords of :func:`add_env_arguments`' options ({} when neither is given).

    Raises ValueError naming ``--world-kwargs`` when it is not a JSON object; the env checks the
    keys and values (ValueError naming the key and the valid ones)."""
    kw = {}
    if args.landmarks is not None:
        kw["landmark_source"] = args.landmarks
    if args.world_kwargs is not None:
        try:
            world = json.loads(args.world_kwargs)
        except json.JSONDecodeError as exc:
            raise ValueError(f"--world-kwargs must be a JSON object, e.g. '{{\"clutter_per_100m\": 10}}': {exc}") \
                from None
        except RecursionError:  # json's decoder recurses once per nesting level
            raise ValueError("--world-kwargs is nested too deeply to be a world's settings (a JSON object of "
                             "names and numbers, e.g. '{\"clutter_per_100m\": 10}')") from None
        if not isinstance(world, dict):
            raise ValueError(f"--world-kwargs must be a JSON object, got {args.world_kwargs!r}")
        kw["world_kwargs"] = world
    return kw
