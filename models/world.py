"""The world MJCF built from a scenario: ground plane, one cylinder ("tree") per landmark in
geom group :data:`~models.car.TREE_GROUP` (3), and the car (see :mod:`models.car`).

Trees are static world geoms named ``tree_<id>`` (the trunk: a cylinder of the landmark's
radius, 4 m high; a decorative canopy sphere in group 2, without contacts, sits on top so the
tree shows in a top-down view) in landmark order ( :func:`tree_geom_ids` maps
landmark id -> geom id). They collide with the car's chassis only (contact bit 2), never with the wheels
or the ground, so the chassis ``touch`` sensor flags a crash. The car's geoms are in groups 0, 1
and 4, never in the tree group, so a ray cast restricted to group 3 sees only trees.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from lmkf_gym.models.car import TIMESTEP_S, TREE_GROUP, CarParams, car_actuators_xml, car_body_xml, mjcf_float
from lmkf_gym.models.clutter import BOX, BUSH, CLUTTER_RGBA, CLUTTER_SHAPES

TREE_HEIGHT_M = 4.0
#: radius of the decorative canopy (group 2, no contacts, above the ray height)
CANOPY_RADIUS_M = 1.2
#: height of the trunk centre of an unused tree of a pool: far below the ground, where no ray
#: (cast horizontally at the sensor height) and no chassis reaches and the camera cannot see
HIDDEN_TREE_Z = -100.0


def rear_axle_from_reference(pose, wheelbase_m: float):
    """Rear-axle centre (x, y) of a car whose reference point (front axle) has ``pose``."""
    x, y, th = (float(v) for v in pose)
    return x - wheelbase_m * math.cos(th), y - wheelbase_m * math.sin(th)


#: the world's fixed settings; everything that depends on the scenario is set through
#: ``mujoco.MjSpec`` (:func:`world_spec`), never written into this text
_WORLD_MJCF = """<mujoco>
  <compiler angle="radian" autolimits="true"/>
  <option integrator="implicitfast" magnetic="0.25 0 0"/>
  <visual>
    <quality offsamples="0"/>
    <map znear="0.01"/>
    <headlight ambient="0.5 0.5 0.5" diffuse="0.5 0.5 0.5"/>
  </visual>
  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.62 0.66 0.55" rgb2="0.56 0.6 0.5"
             width="256" height="256"/>
    <material name="grid" texture="grid"/>
  </asset>
  <worldbody>%s</worldbody>%s
</mujoco>"""
TRUNK_RGBA = (0.35, 0.25, 0.12, 1.0)
CANOPY_RGBA = (0.2, 0.5, 0.15, 0.9)
GROUND_FRICTION = (1.2, 0.005, 0.0001)


def _dec(x: float, digits: int) -> float:
    """``x`` rounded to ``digits`` decimals as a decimal string would be (the precision the
    world's MJCF text had; kept so the compiled models are unchanged)."""
    return float(f"{x:.{digits}f}")


def world_spec(scenario, params: CarParams | None = None, *, render_width: int = 640,
               render_height: int = 480, timestep_s: float = TIMESTEP_S, tree_slots: int | None = None,
               extent_m: float | None = None, clutter_slots: int | None = None) -> mujoco.MjSpec:
    """The scenario's world with the car at the scenario's start pose, as a ``mujoco.MjSpec``.

    Nothing from the scenario is written into MJCF text: its name, trees, clutter and start pose
    are set through the spec's attributes (a name cannot add elements, a number cannot be a
    string). The car's body and actuators are :mod:`models.car`'s MJCF (numbers of the validated
    :class:`~models.car.CarParams` only).

    ``tree_slots`` (>= the scenario's landmarks) makes a pool of that many tree geoms, the
    unused ones hidden (:data:`HIDDEN_TREE_Z`), so that :func:`set_trees` can put another
    world's forest in the same model; ``extent_m`` then makes the ground a square of that half
    side around the origin, for any world of that pool. A pool's model has MuJoCo's collision
    mid-phase off (its bounding-volume hierarchy of the world body is static; measured: without
    this the chassis drove through a moved tree). ``clutter_slots`` (with ``tree_slots``) makes
    two pools of that many hidden clutter geoms, boxes and bushes (:func:`add_clutter_pool`),
    instead of the scenario's own clutter, for :func:`set_clutter`.
    """
    p = params or CarParams()
    n = scenario.n_landmarks
    slots = n if tree_slots is None else int(tree_slots)
    if slots < n:
        raise ValueError(f"tree_slots ({slots}) must be >= the scenario's {n} landmarks")
    xmin, ymin, xmax, ymax = scenario.bounds(margin=30.0)
    if extent_m is not None:  # a square around the origin (random worlds start there)
        xmin, ymin, xmax, ymax = -extent_m, -extent_m, extent_m, extent_m
    lm = np.vstack([np.asarray(scenario.landmarks, dtype=float).reshape(-1, 2),
                    np.zeros((slots - n, 2))])
    rad = np.r_[np.asarray(scenario.landmark_radii, dtype=float), np.full(slots - n, 0.2)]
    z_trunk = np.r_[np.full(n, TREE_HEIGHT_M / 2), np.full(slots - n, HIDDEN_TREE_Z)]
    cx, cy = 0.5 * (xmin + xmax), 0.5 * (ymin + ymax)
    hx, hy = 0.5 * (xmax - xmin), 0.5 * (ymax - ymin)
    extent = max(hx, hy)

    spec = mujoco.MjSpec.from_string(_WORLD_MJCF % (car_body_xml(p), car_actuators_xml(p)))
    spec.modelname = f"lmkf_world_{scenario.name}"
    spec.option.timestep = float(timestep_s)
    if tree_slots is not None:
        # the mid-phase BVH of the world body is built at compile time: trees moved later would
        # be outside it and the chassis would drive through them, so a pool does without it
        spec.option.disableflags |= mujoco.mjtDisableBit.mjDSBL_MIDPHASE
    spec.stat.center = [_dec(cx, 3), _dec(cy, 3), 0.0]
    spec.stat.extent = _dec(extent, 3)
    spec.visual.global_.offwidth = int(render_width)
    spec.visual.global_.offheight = int(render_height)
    spec.visual.map.zfar = _dec(4 * extent + 100, 1)
    spec.material("grid").texrepeat = [_dec(hx / 5, 1), _dec(hy / 5, 1)]

    world = spec.worldbody
    world.add_geom(name="ground", type=mujoco.mjtGeom.mjGEOM_PLANE, pos=[_dec(cx, 3), _dec(cy, 3), 0.0],
                   size=[_dec(hx, 3), _dec(hy, 3), 0.1], contype=1, conaffinity=1,
                   friction=list(GROUND_FRICTION), material="grid")
    for i, ((x, y), r, z) in enumerate(zip(lm, rad, z_trunk)):
        x, y = _dec(x, 6), _dec(y, 6)
        world.add_geom(name=f"tree_{i}", type=mujoco.mjtGeom.mjGEOM_CYLINDER, pos=[x, y, _dec(z, 6)],
                       size=[_dec(r, 6), TREE_HEIGHT_M / 2, 0.0], group=TREE_GROUP, contype=2,
                       conaffinity=2, rgba=list(TRUNK_RGBA))
        world.add_geom(name=f"canopy_{i}", type=mujoco.mjtGeom.mjGEOM_SPHERE,
                       pos=[x, y, _dec(z + TREE_HEIGHT_M / 2, 6)], size=[CANOPY_RADIUS_M, 0.0, 0.0],
                       group=2, contype=0, conaffinity=0, rgba=list(CANOPY_RGBA))
    if clutter_slots is None:
        add_clutter(world, getattr(scenario, "clutter", np.zeros((0, 6))), TREE_GROUP)
    else:
        add_clutter_pool(world, int(clutter_slots), TREE_GROUP)

    rx, ry = rear_axle_from_reference(scenario.start_pose, p.wheelbase_m)
    yaw = float(scenario.start_pose[2])
    chassis = spec.body("chassis")
    chassis.pos = [mjcf_float(rx), mjcf_float(ry), chassis.pos[2]]
    chassis.quat = [mjcf_float(math.cos(yaw / 2)), 0.0, 0.0, mjcf_float(math.sin(yaw / 2))]
    return spec


def world_xml(scenario, params: CarParams | None = None, **kw) -> str:
    """MJCF text of :func:`world_spec`, for viewing and sharing (MuJoCo's own writer: names and
    values escaped). The writer keeps 6 significant digits, so the text compiles to the same
    world within 5e-5 m (closed_loop: tree positions) and 2e-7 in the clutter's quaternions;
    :func:`build_model` compiles the spec itself, exactly."""
    return world_spec(scenario, params, **kw).to_xml()


def add_clutter(body, clutter, group: int, *, names=None, z=None) -> None:
    """Add the clutter rows (:mod:`models.clutter`) to ``body`` (an ``MjsBody``) as geoms named
    ``clutter_<i>`` (or ``names``); ``z`` puts every geom's centre at that height instead of its
    kind's (a hidden pool)."""
    for i, (kind, x, y, yaw, a, b) in enumerate(np.asarray(clutter, dtype=float).reshape(-1, 6)):
        k = BOX if int(kind) == BOX else BUSH
        shape, zc, hz = CLUTTER_SHAPES[k]
        body.add_geom(name=f"clutter_{i}" if names is None else names[i],
                      type=mujoco.mjtGeom.mjGEOM_BOX if shape == "box" else mujoco.mjtGeom.mjGEOM_ELLIPSOID,
                      pos=[_dec(x, 6), _dec(y, 6), zc if z is None else float(z)],
                      size=[_dec(a, 6), _dec(b, 6), hz], rgba=list(CLUTTER_RGBA[k]),
                      quat=[_dec(math.cos(yaw / 2), 9), 0.0, 0.0, _dec(math.sin(yaw / 2), 9)],
                      group=group, contype=2, conaffinity=2)


def add_clutter_pool(body, slots: int, group: int) -> None:
    """Add two pools of ``slots`` clutter geoms each to ``body``, hidden at :data:`HIDDEN_TREE_Z`:
    boxes ``clutter_box_<i>`` and ellipsoid bushes ``clutter_bush_<i>`` (the kinds of
    :mod:`models.clutter`, with its colours and contacts); :func:`set_clutter` places them."""
    # compiled turned (yaw 1 rad): MuJoCo marks a geom compiled in its body's orientation as such
    # (geom_sameframe) and then ignores a geom_quat written later
    rows = np.array([[kind, 0.0, 0.0, 1.0, 0.5, 0.5] for kind in (BOX, BUSH) for _ in range(slots)])
    names = [f"clutter_{label}_{i}" for label in ("box", "bush") for i in range(slots)]
    add_clutter(body, rows.reshape(-1, 6), group, names=names, z=HIDDEN_TREE_Z)


def clutter_geom_ids(model: mujoco.MjModel, slots: int) -> tuple[np.ndarray, np.ndarray]:
    """Geom ids of a model's clutter pools: (``clutter_box_<i>``, ``clutter_bush_<i>``)."""
    return _geom_ids(model, "clutter_box_", slots), _geom_ids(model, "clutter_bush_", slots)


def set_clutter(model: mujoco.MjModel, box_ids, bush_ids, clutter) -> None:
    """Put a world's clutter rows (:mod:`models.clutter`) into a model's clutter pools without
    recompiling it: the boxes into ``box_ids``, the bushes into ``bush_ids``, in row order; the rest
    hidden at :data:`HIDDEN_TREE_Z`. Writes ``geom_pos``, ``geom_quat`` (the yaw), ``geom_size``
    and what MuJoCo's compiler derives from them for the broad phases: ``geom_rbound`` (a box's
    half-diagonal |size|, an ellipsoid's largest semi-axis) and the local box ``geom_aabb``
    (the half sizes). Call ``mj_forward`` afterwards so ``geom_xpos`` and ``geom_xmat`` follow."""
    c = np.asarray(clutter if clutter is not None else np.zeros((0, 6)), dtype=float).reshape(-1, 6)
    for kind, ids in ((BOX, np.asarray(box_ids)), (BUSH, np.asarray(bush_ids))):
        shape, z, hz = CLUTTER_SHAPES[kind]
        rows = c[c[:, 0] == kind]
        n = rows.shape[0]
        if n > ids.shape[0]:
            raise ValueError(f"the world has {n} clutter objects of kind {kind} but the model's pool "
                             f"holds {ids.shape[0]}")
        live, hidden = ids[:n], ids[n:]
        size = np.c_[rows[:, 4], rows[:, 5], np.full(n, hz)]
        model.geom_pos[live] = np.c_[rows[:, 1], rows[:, 2], np.full(n, z)]
        model.geom_quat[live] = np.c_[np.cos(rows[:, 3] / 2), np.zeros(n), np.zeros(n), np.sin(rows[:, 3] / 2)]
        model.geom_size[live] = size
        model.geom_rbound[live] = np.linalg.norm(size, axis=1) if shape == "box" else size.max(axis=1)
        model.geom_aabb[live, 3:6] = size
        model.geom_pos[hidden] = (0.0, 0.0, HIDDEN_TREE_Z)


def build_model(scenario, params: CarParams | None = None, **kw) -> mujoco.MjModel:
    """Compile :func:`world_spec` into an ``MjModel``."""
    return world_spec(scenario, params, **kw).compile()


def _geom_ids(model: mujoco.MjModel, prefix: str, n: int) -> np.ndarray:
    """Geom ids of ``<prefix>0 .. <prefix>{n-1}``."""
    return np.array([mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, f"{prefix}{i}") for i in range(n)],
                    dtype=np.int32)


def tree_geom_ids(model: mujoco.MjModel, n_landmarks: int) -> np.ndarray:
    """Geom ids of ``tree_0 .. tree_{n-1}`` (landmark id -> geom id)."""
    return _geom_ids(model, "tree_", n_landmarks)


def canopy_geom_ids(model: mujoco.MjModel, n: int) -> np.ndarray:
    """Geom ids of ``canopy_0 .. canopy_{n-1}``."""
    return _geom_ids(model, "canopy_", n)


def set_trees(model: mujoco.MjModel, trunk_ids, canopy_ids, landmarks, radii) -> None:
    """Put a forest into a model's tree pool without recompiling it.

    Tree i (< len(landmarks)) gets centre ``landmarks[i]`` and trunk radius ``radii[i]``; the
    rest of the pool is hidden at :data:`HIDDEN_TREE_Z`. Writes ``geom_pos``, the trunk's
    ``geom_size`` (radius, half height), its bounding-sphere radius ``geom_rbound`` =
    sqrt(r^2 + h^2) and its local box ``geom_aabb`` (the collision and ray-casting
    broad phases read both). Call ``mj_forward`` afterwards so ``geom_xpos`` follows.
    """
    trunk_ids = np.asarray(trunk_ids)
    canopy_ids = np.asarray(canopy_ids)
    lm = np.asarray(landmarks, dtype=float).reshape(-1, 2)
    r = np.asarray(radii, dtype=float).reshape(-1)
    n, slots = lm.shape[0], trunk_ids.shape[0]
    if n > slots:
        raise ValueError(f"the world has {n} trees but the model's pool holds {slots}")
    if r.shape != (n,):
        raise ValueError(f"radii has {r.shape[0]} entries for {n} trees")
    h = TREE_HEIGHT_M / 2
    live, hidden = trunk_ids[:n], trunk_ids[n:]
    model.geom_pos[live, 0:2] = lm
    model.geom_pos[live, 2] = h
    model.geom_pos[hidden] = (0.0, 0.0, HIDDEN_TREE_Z)
    model.geom_size[live, 0] = r
    model.geom_rbound[live] = np.sqrt(r * r + h * h)
    model.geom_aabb[live, 3] = r
    model.geom_aabb[live, 4] = r
    model.geom_pos[canopy_ids[:n], 0:2] = lm
    model.geom_pos[canopy_ids[:n], 2] = TREE_HEIGHT_M
    model.geom_pos[canopy_ids[n:]] = (0.0, 0.0, HIDDEN_TREE_Z)
