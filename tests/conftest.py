"""Test-wide set-up: headless rendering. MUJOCO_GL must be set before mujoco is imported."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])
