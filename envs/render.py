"""Drawing extra markers into a MuJoCo scene before it is rendered (overlays).

Used by :meth:`envs.CarSensorsEnv.render` for the overlay set with
:meth:`~envs.CarSensorsEnv.set_overlay` and available to render callbacks
(:meth:`~envs.CarSensorsEnv.add_render_callback`), e.g. to draw a SLAM estimate: the estimated
pose, its covariance ellipse, the estimated map. Each function appends one ``mjvGeom`` to
``scene.geoms`` (decorative only: it has no physics) and silently does nothing when the scene is
full (``scene.maxgeom``).
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

_EYE = np.eye(3).reshape(-1)

#: default height of overlay markers: above the tree canopies (top at 5.2 m), so a top-down
#: camera always sees them
OVERLAY_Z = 5.5


def _next_geom(scene):
    if scene.ngeom >= scene.maxgeom:
        return None
    g = scene.geoms[scene.ngeom]
    scene.ngeom += 1
    return g


def add_sphere(scene, xy, radius=0.3, rgba=(0.1, 0.3, 1.0, 1.0), z=OVERLAY_Z) -> None:
    """A sphere at (x, y, z)."""
    g = _next_geom(scene)
    if g is None:
        return
    mujoco.mjv_initGeom(g, mujoco.mjtGeom.mjGEOM_SPHERE, np.array([radius, 0.0, 0.0]),
                        np.array([xy[0], xy[1], z], dtype=float), _EYE, np.asarray(rgba, dtype=np.float32))


def add_ellipse(scene, xy, cov, nsigma=2.0, rgba=(0.1, 0.3, 1.0, 0.35), z=OVERLAY_Z - 0.1, min_axis=0.05) -> None:
    """A flat ellipsoid: the ``nsigma`` contour of the 2x2 covariance ``cov`` centred at ``xy``."""
    cov = np.asarray(cov, dtype=float)
    if not np.all(np.isfinite(cov)):
        return
    w, v = np.linalg.eigh(0.5 * (cov + cov.T))
    a = nsigma * np.sqrt(np.maximum(w, 0.0))
    g = _next_geom(scene)
    if g is None:
        return
    c, s = v[0, 1], v[1, 1]  # direction of the larger axis (eigh sorts ascending)
    ang = math.atan2(s, c)
    ca, sa = math.cos(ang), math.sin(ang)
    mat = np.array([ca, -sa, 0.0, sa, ca, 0.0, 0.0, 0.0, 1.0])
    size = np.array([max(a[1], min_axis), max(a[0], min_axis), 0.01])
    mujoco.mjv_initGeom(g, mujoco.mjtGeom.mjGEOM_ELLIPSOID, size,
                        np.array([xy[0], xy[1], z], dtype=float), mat, np.asarray(rgba, dtype=np.float32))


def add_segment(scene, a, b, width=0.15, rgba=(1.0, 1.0, 1.0, 1.0), z=OVERLAY_Z) -> None:
    """A capsule from (a_x, a_y) to (b_x, b_y) at height z."""
    g = _next_geom(scene)
    if g is None:
        return
    mujoco.mjv_initGeom(g, mujoco.mjtGeom.mjGEOM_CAPSULE, np.zeros(3), np.zeros(3), _EYE,
                        np.asarray(rgba, dtype=np.float32))
    mujoco.mjv_connector(g, mujoco.mjtGeom.mjGEOM_CAPSULE, width,
                         np.array([a[0], a[1], z], dtype=float), np.array([b[0], b[1], z], dtype=float))


def add_pose(scene, pose, length=1.5, rgba=(0.1, 0.3, 1.0, 1.0), z=OVERLAY_Z + 0.1) -> None:
    """A pose [x, y, theta]: a sphere at the position and a segment along the heading."""
    x, y, th = (float(v) for v in pose[:3])
    add_sphere(scene, (x, y), 0.35, rgba, z)
    add_segment(scene, (x, y), (x + length * math.cos(th), y + length * math.sin(th)), 0.12, rgba, z)


class Overlay:
    """Markers drawn every frame: poses, points, covariance ellipses and polylines.

    Attributes are plain lists of ``(data, rgba)``; :meth:`draw` appends them to a scene.
    """

    def __init__(self):
        self.clear()

    def clear(self) -> None:
        self.poses, self.points, self.ellipses, self.paths = [], [], [], []

    def draw(self, scene) -> None:
        for pose, rgba in self.poses:
            add_pose(scene, pose, rgba=rgba)
        for pts, rgba, radius in self.points:
            for p in pts:
                add_sphere(scene, p, radius, rgba)
        for centre, cov, rgba in self.ellipses:
            add_ellipse(scene, centre, cov, rgba=rgba)
        for pts, rgba in self.paths:
            for a, b in zip(pts[:-1], pts[1:]):
                add_segment(scene, a, b, 0.1, rgba)
