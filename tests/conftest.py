"""Test-wide set-up: headless rendering, and ``lmkf_gym`` read from this checkout.

MUJOCO_GL must be set before mujoco is imported (models.gl_backend does it). ``tests/checkout`` goes first on ``sys.path``
and on the ``PYTHONPATH`` of subprocesses, so that the tests exercise the code beside them even
where the environment's editable install points at another checkout.
"""

import os
import sys

CHECKOUT_PATH = os.path.join(os.path.dirname(os.path.abspath(__file__)), "checkout")
sys.path.insert(0, CHECKOUT_PATH)
os.environ["PYTHONPATH"] = os.pathsep.join(p for p in (CHECKOUT_PATH, os.environ.get("PYTHONPATH")) if p)

# before any test module imports mujoco: MUJOCO_GL as the package chooses it (EGL, else OSMesa)
# unless it is set; subprocesses inherit it
import lmkf_gym.models.gl_backend  # noqa: E402,F401
