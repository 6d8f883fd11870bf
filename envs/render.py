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
from PIL import Image, ImageDraw

from lmkf_gym.models import gl_backend

_EYE = np.eye(3).reshape(-1)

#: default height of overlay markers: above the tree canopies (top at 5.2 m), so a top-down
#: camera always sees them
OVERLAY_Z = 5.5


def open_renderer(model, height: int, width: int, max_geom: int = 10000) -> mujoco.Renderer:
    """A ``mujoco.Renderer`` on the backend of :mod:`models.gl_backend`; raises
    :class:`~models.gl_backend.RenderingUnavailable` (naming the packages to install) when no
    OpenGL backend works, instead of MuJoCo's FatalError or an aborted interpreter."""
    gl_backend.require()
    try:
        return mujoco.Renderer(model, height, width, max_geom=max_geom)
    except (ImportError, RuntimeError, mujoco.FatalError) as exc:
        raise gl_backend.unavailable(exc) from exc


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


#: the rim drawn around the estimate's markers, so they read on the car, a canopy or the ground
RIM_RGBA = (1.0, 1.0, 1.0, 1.0)


def add_disc(scene, xy, radius, rgba, z=OVERLAY_Z, rim=0.0, rim_rgba=RIM_RGBA) -> None:
    """A flat disc (seen from above: a dot of one colour); ``rim`` > 0 (metres) draws a ring of
    ``rim_rgba`` around it (a wider disc just below)."""
    if rim > 0:
        _flat_disc(scene, xy, radius + rim, rim_rgba, z - 0.02)
    _flat_disc(scene, xy, radius, rgba, z)


def _flat_disc(scene, xy, radius, rgba, z) -> None:
    g = _next_geom(scene)
    if g is None:
        return
    mujoco.mjv_initGeom(g, mujoco.mjtGeom.mjGEOM_ELLIPSOID, np.array([radius, radius, 0.01]),
                        np.array([xy[0], xy[1], z], dtype=float), _EYE, np.asarray(rgba, dtype=np.float32))


def add_segment(scene, a, b, width=0.15, rgba=(1.0, 1.0, 1.0, 1.0), z=OVERLAY_Z) -> None:
    """A capsule from (a_x, a_y) to (b_x, b_y) at height z."""
    g = _next_geom(scene)
    if g is None:
        return
    mujoco.mjv_initGeom(g, mujoco.mjtGeom.mjGEOM_CAPSULE, np.zeros(3), np.zeros(3), _EYE,
                        np.asarray(rgba, dtype=np.float32))
    mujoco.mjv_connector(g, mujoco.mjtGeom.mjGEOM_CAPSULE, width,
                         np.array([a[0], a[1], z], dtype=float), np.array([b[0], b[1], z], dtype=float))


def add_pose(scene, pose, length=1.5, rgba=(0.1, 0.3, 1.0, 1.0), z=OVERLAY_Z + 0.1, radius=0.35) -> None:
    """A pose [x, y, theta]: a sphere at the position and a segment along the heading."""
    x, y, th = (float(v) for v in pose[:3])
    add_sphere(scene, (x, y), radius, rgba, z)
    add_segment(scene, (x, y), (x + length * math.cos(th), y + length * math.sin(th)), 0.35 * radius, rgba, z)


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


def add_box(scene, xy, yaw, half_length, half_width, rgba, z=OVERLAY_Z, half_height=0.05) -> None:
    """A flat box centred at ``xy``, its length along ``yaw``."""
    g = _next_geom(scene)
    if g is None:
        return
    c, s = math.cos(yaw), math.sin(yaw)
    mat = np.array([c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0])
    mujoco.mjv_initGeom(g, mujoco.mjtGeom.mjGEOM_BOX, np.array([half_length, half_width, half_height]),
                        np.array([xy[0], xy[1], z], dtype=float), mat, np.asarray(rgba, dtype=np.float32))


def marker_scale(env) -> float:
    """Metres per 100 pixels of the env's current view: markers are sized with it, so the car
    and the waypoints stay visible in a follow view and in a whole-map view alike."""
    height = float(getattr(env, "view_height_m", 60.0))
    return 100.0 * height / max(int(getattr(env, "render_height", 480)), 1)


CAR_RGBA = (1.0, 0.55, 0.0, 1.0)
ROUTE_RGBA = (1.0, 1.0, 1.0, 0.7)
LOOKAHEAD_RGBA = (0.0, 0.9, 0.9, 1.0)
GOAL_RGBA = (0.1, 0.9, 0.1, 0.6)


def draw_car(scene, pose, scale: float) -> None:
    """The true car, drawn at least ~20 x 10 pixels: a box along its heading and a nose point.
    The reference point ``pose`` is the front axle; the box covers the car behind it."""
    x, y, th = (float(v) for v in pose[:3])
    half_len = max(0.7, 0.1 * scale)
    half_wid = 0.5 * half_len
    c, s = math.cos(th), math.sin(th)
    add_box(scene, (x - half_len * c, y - half_len * s), th, half_len, half_wid, CAR_RGBA, OVERLAY_Z + 0.3)
    add_sphere(scene, (x, y), 0.6 * half_wid, (0.2, 0.1, 0.0, 1.0), OVERLAY_Z + 0.45)


def draw_navigation(scene, env) -> None:
    """The route (white), the lookahead points of the observation (cyan), the goal with its
    radius (green) and the true car (orange) of a navigation env (a render callback)."""
    scale = marker_scale(env)
    width = max(0.08, 0.012 * scale)
    route = getattr(env, "route", None)
    if route is not None:
        wp = route.waypoints
        step = max(1, len(wp) // 400)
        pts = wp[::step] if (len(wp) - 1) % step == 0 else np.vstack([wp[::step], wp[-1:]])
        for a, b in zip(pts[:-1], pts[1:]):
            add_segment(scene, a, b, width, ROUTE_RGBA, OVERLAY_Z - 0.2)
        r_goal = float(getattr(env, "goal_radius_m", 2.0))
        add_ellipse(scene, route.goal, np.eye(2) * (r_goal / 2.0) ** 2, rgba=GOAL_RGBA, z=OVERLAY_Z - 0.15)
        add_sphere(scene, route.goal, max(0.4, 0.03 * scale), (0.0, 0.6, 0.0, 1.0), OVERLAY_Z)
    guide = getattr(env, "guide", None)
    if guide is not None and guide.last_points is not None:
        for p in guide.last_points:   # above a SLAM estimate's markers (which end below OVERLAY_Z + 1.5)
            add_disc(scene, p, max(0.25, 0.03 * scale), LOOKAHEAD_RGBA, OVERLAY_Z + 1.5)
    legend = getattr(env, "legend", None)
    if legend is not None:
        legend.update({"car (true)": CAR_RGBA, "route": ROUTE_RGBA, "goal": GOAL_RGBA[:3] + (1.0,),
                       "lookahead points": LOOKAHEAD_RGBA})


def draw_legend(frame: np.ndarray, entries: dict) -> np.ndarray:
    """A small legend (colour swatch and label per entry) in the frame's top-left corner."""
    if not entries:
        return frame

    img = Image.fromarray(frame)
    d = ImageDraw.Draw(img)
    line = 13
    width = 8 + 7 * max(len(k) for k in entries) + 16
    d.rectangle([2, 2, 2 + width, 6 + line * len(entries)], fill=(255, 255, 255))
    for i, (label, rgba) in enumerate(entries.items()):
        y = 5 + i * line
        colour = tuple(int(255 * float(v)) for v in rgba[:3])
        d.rectangle([6, y + 1, 15, y + 10], fill=colour, outline=(0, 0, 0))
        d.text((20, y), label, fill=(0, 0, 0))
    return np.asarray(img)
