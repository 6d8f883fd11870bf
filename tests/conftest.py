"""Test-wide set-up: headless rendering, and ``lmkf_gym`` read from this checkout.

MUJOCO_GL must be set before mujoco is imported. ``tests/checkout`` goes first on ``sys.path``
and on the ``PYTHONPATH`` of subprocesses, so that the tests exercise the code beside them even
where the environment's editable install points at another checkout.
"""

import os
import sys

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])

CHECKOUT_PATH = os.path.join(os.path.dirname(os.path.abspath(__file__)), "checkout")
sys.path.insert(0, CHECKOUT_PATH)
os.environ["PYTHONPATH"] = os.pathsep.join(p for p in (CHECKOUT_PATH, os.environ.get("PYTHONPATH")) if p)
