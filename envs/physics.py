"""The car's physics: ``MjModel``/``MjData`` of a scenario world with named accessors.

dm_control style: the rest of the code never indexes ``qpos`` or ``sensordata`` by hand; it asks
:class:`CarPhysics` for ``reference_pose()``, ``compass_field()``, ``steering_angle()``, ...
Sensor addresses are looked up by name once, in the constructor.

Noise-free sensor values (the "readings" of one control step)
--------------------------------------------------------------
* **steering** G: the bicycle angle recovered from the two steering ``jointpos`` sensors by
  inverting the Ackermann geometry (:func:`models.car.bicycle_angle`).
* **rear wheel speed** v_r = r (omega_rl + omega_rr) / 2 from the two ``jointvel`` encoders of the
  driven wheels (the raw encoder speed, the speed of the rear-axle centre when rolling).
* **speed** of the reference point (front-axle centre), as eq. (1) uses it: with the rear axle
  turning on radius R = D / tan G, the front-axle centre turns on radius D / sin G at the same
  yaw rate, so v = v_r / cos G.
* **odometry of a control interval** (what the env reports as speed and steering): the rear
  encoders' angle increments over the interval give the mean rear speed
  v_r = r (d phi_rl + d phi_rr) / (2 dt), the steering is the mean of the joint angle at the two
  ends of the interval, and v = v_r / cos G as above. Real odometry counts encoder ticks over
  the period; an instantaneous reading at t_k would lag the motion eq. (1) integrates over
  [t_k, t_k + dt] (when the car accelerates from rest, by tens of centimetres).
* **heading** from the ``magnetometer``: the world field is along +x, so in the compass frame
  b = [cos psi, -sin psi, .] and psi = atan2(-b_y, b_x) (:func:`envs.sensor_noise.heading_from_field`).
* **pose** [x, y, theta] of the reference point from ``framepos``/``framequat`` (ground truth).
"""

from __future__ import annotations

import math
import operator

import mujoco
import numpy as np

from lmkf_gym.envs.sensor_noise import heading_from_field
from lmkf_gym.models.car import TREE_GROUP, CarParams, ackermann_angles, bicycle_angle
from lmkf_gym.models.world import build_model, canopy_geom_ids, clutter_geom_ids, rear_axle_from_reference, set_clutter, \
    set_trees, tree_geom_ids


def yaw_from_quat(w: float, x: float, y: float, z: float) -> float:
    """Yaw (rotation about world z) of a unit quaternion [w, x, y, z]."""
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


class CarPhysics:
    """MuJoCo model and data of a scenario world with the car, plus named accessors.

    Parameters
    ----------
    scenario : :class:`models.Scenario`.
    params : :class:`models.CarParams` (wheelbase, steering limits, ...).
    timestep_s : MuJoCo timestep (default 0.01 s).
    render_width, render_height : size of the offscreen framebuffer.
    """

    def __init__(self, scenario, params: CarParams | None = None, *, timestep_s: float = 0.01,
                 render_width: int = 640, render_height: int = 480, tree_slots: int | None = None,
                 extent_m: float | None = None, clutter_slots: int | None = None):
        self.scenario = scenario
        self.params = params or CarParams()
        self.model = build_model(scenario, self.params, render_width=render_width,
                                 render_height=render_height, timestep_s=timestep_s,
                                 tree_slots=tree_slots, extent_m=extent_m, clutter_slots=clutter_slots)
        self.data = mujoco.MjData(self.model)
        m = self.model
        self.tree_slots = scenario.n_landmarks if tree_slots is None else int(tree_slots)
        self._pool_trunks = tree_geom_ids(m, self.tree_slots)
        self._pool_canopies = canopy_geom_ids(m, self.tree_slots)
        self.clutter_slots = clutter_slots
        if clutter_slots is not None:  # the pools are compiled hidden: this world's clutter in them
            self._pool_boxes, self._pool_bushes = clutter_geom_ids(m, int(clutter_slots))
            set_clutter(m, self._pool_boxes, self._pool_bushes, getattr(scenario, "clutter", None))
        self.tree_geoms = self._pool_trunks[:scenario.n_landmarks]
        self.tree_radii = np.asarray(scenario.landmark_radii, dtype=float)
        self.chassis_body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "chassis")
        self.ranging_site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "ranging")
        self.geomgroup = np.zeros(6, dtype=np.uint8)
        self.geomgroup[TREE_GROUP] = 1

        def adr(name):
            return int(m.sensor_adr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SENSOR, name)])

        self._i_compass = adr("compass")
        self._i_steer_l = adr("steer_left")
        self._i_steer_r = adr("steer_right")
        self._i_wheel_l = adr("wheel_rl")
        self._i_wheel_r = adr("wheel_rr")
        self._i_enc_l = adr("encoder_rl")
        self._i_enc_r = adr("encoder_rr")
        self._i_pos = adr("reference_pos")
        self._i_quat = adr("reference_quat")
        self._i_rear = adr("rear_axle_pos")
        self._i_bumper = adr("bumper")
        self._a_drive = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, "drive")
        self._a_steer_l = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, "steer_left")
        self._a_steer_r = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, "steer_right")
        self._root_qpos = int(m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "root")])
        # cached views (MjData buffers are not reallocated by mj_resetData)
        self._sd = self.data.sensordata
        self._ctrl = self.data.ctrl
        self._timestep = float(m.opt.timestep)
        self._D = float(self.params.wheelbase_m)
        self._half_track = 0.5 * float(self.params.track_m)
        self._radius = float(self.params.wheel_radius_m)
        self._track = 2.0 * self._half_track
        # the sensordata entries readings() needs, picked from one list in one call
        self._pick = operator.itemgetter(
            self._i_steer_l, self._i_steer_r, self._i_wheel_l, self._i_wheel_r, self._i_compass,
            self._i_compass + 1, self._i_pos, self._i_pos + 1, self._i_quat, self._i_quat + 1, self._i_quat + 2,
            self._i_quat + 3, self._i_enc_l, self._i_enc_r, self._i_bumper)
        self.reset(scenario.start_pose)

    # -- state ------------------------------------------------------------------------
    @property
    def timestep(self) -> float:
        return float(self.model.opt.timestep)

    @property
    def time(self) -> float:
        return float(self.data.time)

    def set_world(self, scenario) -> None:
        """Another world of the same pool: its trees moved into the model's tree geoms
        (:func:`models.world.set_trees`, no recompilation); then :meth:`reset` puts the car at
        its start pose."""
        set_trees(self.model, self._pool_trunks, self._pool_canopies, scenario.landmarks,
                  scenario.landmark_radii)
        if self.clutter_slots is not None:
            set_clutter(self.model, self._pool_boxes, self._pool_bushes, getattr(scenario, "clutter", None))
        self.scenario = scenario
        self.tree_geoms = self._pool_trunks[:scenario.n_landmarks]
        self.tree_radii = np.asarray(scenario.landmark_radii, dtype=float)
        self.reset()

    def reset(self, pose=None) -> None:
        """Reset MjData and put the car at rest with its reference point at ``pose``."""
        pose = self.scenario.start_pose if pose is None else np.asarray(pose, dtype=float)
        mujoco.mj_resetData(self.model, self.data)
        x, y = rear_axle_from_reference(pose, self.params.wheelbase_m)
        th = float(pose[2])
        q = self._root_qpos
        self.data.qpos[q:q + 7] = [x, y, self.params.wheel_radius_m, math.cos(th / 2), 0.0, 0.0,
                                   math.sin(th / 2)]
        mujoco.mj_forward(self.model, self.data)

    def set_controls(self, rear_speed_mps: float, steering_rad: float) -> None:
        """Rear-axle speed command (m/s) and bicycle steering angle G (Ackermann per wheel)."""
        ctrl = self._ctrl
        ctrl[self._a_drive] = rear_speed_mps
        ctrl[self._a_steer_l], ctrl[self._a_steer_r] = ackermann_angles(float(steering_rad), self._D,
                                                                        2.0 * self._half_track)

    def step(self, n_substeps: int) -> bool:
        """Advance ``n_substeps`` MuJoCo steps; False if MuJoCo reset the state (instability)."""
        d = self.data
        t0 = d.time
        mujoco.mj_step(self.model, d, nstep=n_substeps)
        # MuJoCo resets MjData (time -> 0) when it detects bad qpos/qvel/qacc (a warning).
        return d.time > t0 + 0.5 * n_substeps * self._timestep

    # -- named accessors (noise-free) --------------------------------------------------
    def compass_field(self) -> np.ndarray:
        """Magnetometer reading in the compass-site frame (3,)."""
        i = self._i_compass
        return self._sd[i:i + 3].copy()

    def compass_heading(self) -> float:
        """Heading psi = atan2(-b_y, b_x) from the magnetometer (rad)."""
        i = self._i_compass
        return heading_from_field(float(self._sd[i]), float(self._sd[i + 1]))

    def steering_joint_angles(self) -> tuple[float, float]:
        """Measured left and right front-wheel angles (rad)."""
        return float(self._sd[self._i_steer_l]), float(self._sd[self._i_steer_r])

    def steering_angle(self) -> float:
        """Bicycle angle G from the two steering joints (inverse Ackermann, mean of both)."""
        return bicycle_angle(float(self._sd[self._i_steer_l]), float(self._sd[self._i_steer_r]),
                             self.params.wheelbase_m, self.params.track_m)

    def rear_wheel_speed(self) -> float:
        """Raw encoder speed r (omega_rl + omega_rr) / 2 of the rear axle (m/s)."""
        return 0.5 * self.params.wheel_radius_m * (self._sd[self._i_wheel_l] + self._sd[self._i_wheel_r])

    def rear_wheel_distance(self) -> float:
        """Distance rolled by the rear axle centre, r (phi_rl + phi_rr) / 2, from the wheel
        encoder angles (m); its increment over a control period is what odometry measures."""
        return 0.5 * self._radius * (self._sd[self._i_enc_l] + self._sd[self._i_enc_r])

    def reference_speed(self) -> float:
        """Speed of the front-axle centre v = v_rear / cos G (eq. 1's v)."""
        return self.rear_wheel_speed() / math.cos(self.steering_angle())

    def reference_pose(self) -> np.ndarray:
        """Ground-truth pose [x, y, theta] of the reference point (front-axle centre)."""
        i, j = self._i_pos, self._i_quat
        sd = self._sd
        return np.array([sd[i], sd[i + 1], yaw_from_quat(sd[j], sd[j + 1], sd[j + 2], sd[j + 3])])

    def reference_position_3d(self) -> np.ndarray:
        i = self._i_pos
        return self._sd[i:i + 3].copy()

    def rear_axle_position(self) -> np.ndarray:
        i = self._i_rear
        return self._sd[i:i + 2].copy()

    def ranging_origin(self) -> np.ndarray:
        """World position of the ranging site (3,)."""
        return self.data.site_xpos[self.ranging_site].copy()

    def bumper_force(self) -> float:
        """Normal force on the chassis (N); > 0 only when the chassis touches a tree."""
        return float(self._sd[self._i_bumper])

    def collision(self) -> bool:
        """True while the chassis is in contact with a tree."""
        return self._sd[self._i_bumper] > 0.0

    def readings(self):
        """Instantaneous noise-free (speed, steering, heading, rear_speed, pose, collision,
        rear_distance), in one pass over sensordata."""
        sl, sr, wl, wr, bx, by, px, py, qw, qx, qy, qz, el, er, bump = self._pick(self._sd.tolist())
        G = bicycle_angle(sl, sr, self._D, self._track)
        radius = self._radius
        v_rear = 0.5 * radius * (wl + wr)
        pose = (px, py, yaw_from_quat(qw, qx, qy, qz))
        return (v_rear / math.cos(G), G, heading_from_field(bx, by), v_rear, pose, bump > 0.0,
                0.5 * radius * (el + er))


__all__ = ["CarPhysics", "ackermann_angles", "yaw_from_quat"]
