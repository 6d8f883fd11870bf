"""MJCF of the car-like robot, generated from its parameters.

The car (Bailey's vehicle, the paper's eq. 1, Table 1) is a chassis on a free joint with

* rear-wheel drive: one ``<velocity>`` actuator on a fixed tendon that averages the two rear
  wheel hinges (an open differential); its gear is the wheel radius, so ``ctrl`` is the rear-axle
  speed in m/s and the actuator force is the total drive force at the rear contacts in N
  (limited to ``drive_force_n``);
* Ackermann front steering: a stiff ``<position>`` servo on each front steering hinge; the angle
  of each wheel is computed from the bicycle angle G by :func:`ackermann_angles`;
* sphere collision wheels (visual cylinders without contacts), see ../shared/NOTES.md;
* native sensors: ``magnetometer`` on the ``compass`` site (the world field is set by
  ``<option magnetic="0.25 0 0">``: 0.25 gauss along world +x, horizontal. With zero
  inclination the heading psi = atan2(-b_y, b_x) errs only to second order in the chassis
  roll and pitch; with a realistic vertical component (e.g. -0.4) the ~0.4 deg body roll in a
  tight turn would leak into the heading by ~0.7 deg, a bias no compass model here carries),
  ``jointpos`` on both steering hinges, ``jointvel`` on both rear (driven) wheels,
  ``framepos``/``framequat`` of the ``reference`` site and of the ``rear_axle`` site, and a
  ``touch`` sensor over the chassis (``bumper`` site) that reads a force only when the chassis
  hits a tree (the chassis collides with trees only).

Frames: the chassis body origin is the rear-axle centre, x forward, y left, z up. The
reference point of the robot, whose pose is "the robot pose" for ground truth and every
estimator, is the centre of the FRONT axle (site ``reference``, at wheel-centre height): the
point that moves along theta + G in eq. (1). The landmark/lidar sensor (site ``ranging``) sits
at the reference point, so the sensor lever arm is (0, 0).

Contact groups (contype/conaffinity bits): bit 1 = ground and wheels, bit 2 = chassis and
trees. So wheels touch the ground, the chassis touches only trees, trees touch only the chassis.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: geom group of the trees (drawn only when ``MjvOption.geomgroup[3] = 1``; ray casts select it)
TREE_GROUP = 3

#: MuJoCo timestep of the car model (s); implicitfast is stable at this step (NOTES.md)
TIMESTEP_S = 0.01


@dataclass(frozen=True)
class CarParams:
    """Geometry and drive of the car (SI units, radians).

    Attributes
    ----------
    wheelbase_m : D, distance between the axles (paper Table 1: 1 m).
    track_m : distance between the left and right wheels (default 0.6 D, at least 0.5 m).
    wheel_radius_m : radius of the wheels.
    max_steer_rad : |G| limit (30 deg, Bailey's MAXG).
    steer_rate_rad_s : limit of dG/dt (20 deg/s, Bailey's RATEG); applied by the env.
    chassis_mass_kg : mass of the chassis box.
    drive_kv : gain of the rear velocity actuator (N per m/s at the rear axle).
    drive_force_n : limit of the drive force at the rear contacts (N): about 3 m/s^2 of
        acceleration, no wheel spin and no wheelie.
    steer_kp : stiffness of the steering servos (N m / rad).
    """

    wheelbase_m: float = 1.0
    track_m: float | None = None
    wheel_radius_m: float = 0.2
    max_steer_rad: float = math.radians(30.0)
    steer_rate_rad_s: float = math.radians(20.0)
    chassis_mass_kg: float = 40.0
    drive_kv: float = 2000.0
    drive_force_n: float = 150.0
    steer_kp: float = 400.0

    def __post_init__(self):
        for name in ("wheelbase_m", "wheel_radius_m", "max_steer_rad", "steer_rate_rad_s",
                     "chassis_mass_kg", "drive_kv", "drive_force_n", "steer_kp"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"CarParams.{name} must be a finite number > 0, got {value!r}")
        if self.max_steer_rad >= math.radians(60.0):
            raise ValueError(f"CarParams.max_steer_rad must be < 60 deg, got {self.max_steer_rad!r}")
        track = self.track_m if self.track_m is not None else max(0.5, 0.6 * self.wheelbase_m)
        if not (math.isfinite(track) and track > 0):
            raise ValueError(f"CarParams.track_m must be a finite number > 0, got {self.track_m!r}")
        object.__setattr__(self, "track_m", float(track))
        # The inner wheel angle of Ackermann steering must stay below 90 deg.
        if self.track_m / 2 * math.tan(self.max_steer_rad) >= self.wheelbase_m:
            raise ValueError("CarParams: track_m / 2 * tan(max_steer_rad) must be < wheelbase_m")

    @property
    def chassis_half_length_m(self) -> float:
        """Half length of the chassis box, centred between the axles: it covers both axles plus
        the wheels (the box that touches trees)."""
        return self.wheelbase_m / 2 + 0.6 * self.wheel_radius_m

    @property
    def chassis_half_width_m(self) -> float:
        """Half width of the chassis box (inside the wheels)."""
        return self.track_m / 2 - 0.25 * self.wheel_radius_m

    def chassis_footprint(self) -> tuple[float, float, float]:
        """(back_m, front_m, half_width_m) of the chassis box from the reference point (the
        front-axle centre), along and across the heading: the box spans x in [-back, front],
        y in [-half_width, half_width] of the vehicle frame at the reference point."""
        h, d = self.chassis_half_length_m, self.wheelbase_m / 2
        return d + h, h - d, self.chassis_half_width_m


def ackermann_angles(G, wheelbase_m: float, track_m: float):
    """Left and right front-wheel angles for the bicycle steering angle G (Ackermann geometry).

    The rear-axle centre turns on radius R = D / tan(G); each front wheel points
    perpendicular to the line from its hub to the turn centre::

        tan(delta_left)  = D tan G / (D - (W/2) tan G)
        tan(delta_right) = D tan G / (D + (W/2) tan G)

    Works for scalars and arrays (a Python float takes a math fast path, for the control
    loop); G = 0 gives (0, 0).
    """
    D, h = wheelbase_m, track_m / 2.0
    if type(G) is float:
        t = math.tan(G)
        return math.atan2(D * t, D - h * t), math.atan2(D * t, D + h * t)
    t = np.tan(G)
    return np.arctan2(D * t, D - h * t), np.arctan2(D * t, D + h * t)


def bicycle_angle(delta_left, delta_right, wheelbase_m: float, track_m: float):
    """Inverse of :func:`ackermann_angles`: G from the two measured wheel angles (their mean).

    From each wheel: tan G = D tan(delta_l) / (D + (W/2) tan(delta_l)) and
    tan G = D tan(delta_r) / (D - (W/2) tan(delta_r)); the two estimates are averaged.
    """
    D, h = wheelbase_m, track_m / 2.0
    if type(delta_left) is float and type(delta_right) is float:
        tl, tr = math.tan(delta_left), math.tan(delta_right)
        return 0.5 * (math.atan2(D * tl, D + h * tl) + math.atan2(D * tr, D - h * tr))
    tl, tr = np.tan(delta_left), np.tan(delta_right)
    g_l = np.arctan2(D * tl, D + h * tl)
    g_r = np.arctan2(D * tr, D - h * tr)
    return 0.5 * (g_l + g_r)


def _f(x: float) -> str:
    return f"{x:.6g}"


def mjcf_float(x: float) -> float:
    """``x`` at the precision the car's MJCF writes its numbers with (6 significant digits)."""
    return float(_f(x))


def car_body_xml(p: CarParams, pos=(0.0, 0.0, None), yaw: float = 0.0) -> str:
    """The ``<body name="chassis">`` element (with wheels and sites) as an MJCF string.

    ``pos`` is the rear-axle centre in the world (z defaults to the wheel radius); ``yaw`` the
    heading. Sites: ``reference`` (front-axle centre), ``rear_axle``, ``compass``, ``ranging``,
    ``bumper``.
    """
    D, W, r = p.wheelbase_m, p.track_m, p.wheel_radius_m
    z = r if pos[2] is None else pos[2]
    half_len, half_wid = p.chassis_half_length_m, p.chassis_half_width_m
    half_hgt = 0.12
    cz = 0.05 + half_hgt                 # chassis centre above the axle line
    qw, qz = math.cos(yaw / 2), math.sin(yaw / 2)
    wheel_mass = 1.0
    wheel_vis = (f'<geom type="cylinder" size="{_f(r)} {_f(0.04)}" euler="1.5708 0 0" '
                 'contype="0" conaffinity="0" mass="0" group="1" rgba="0.1 0.1 0.1 1"/>')
    wheel_col = (f'<geom type="sphere" size="{_f(r)}" contype="1" conaffinity="1" group="4" '
                 f'mass="{wheel_mass}" condim="3" friction="1.2 0.005 0.0001" rgba="0.2 0.2 0.2 0.3"/>')

    def rear(name, y):
        return (f'<body name="{name}_wheel" pos="0 {_f(y)} 0">'
                f'<joint name="{name}_spin" type="hinge" axis="0 1 0" damping="0.0" armature="0.01"/>'
                f'{wheel_col}{wheel_vis}</body>')

    def front(name, y):
        return (f'<body name="{name}_knuckle" pos="{_f(D)} {_f(y)} 0">'
                f'<joint name="{name}_steer" type="hinge" axis="0 0 1" range="-1.4 1.4" '
                f'damping="2" armature="0.05"/>'
                f'<geom type="sphere" size="0.03" contype="0" conaffinity="0" mass="0.2" group="4"/>'
                f'<body name="{name}_wheel">'
                f'<joint name="{name}_spin" type="hinge" axis="0 1 0" damping="0.0" armature="0.01"/>'
                f'{wheel_col}{wheel_vis}</body></body>')

    return f"""
    <body name="chassis" pos="{_f(pos[0])} {_f(pos[1])} {_f(z)}" quat="{_f(qw)} 0 0 {_f(qz)}">
      <freejoint name="root"/>
      <geom name="chassis" type="box" pos="{_f(D / 2)} 0 {_f(cz)}"
            size="{_f(half_len)} {_f(half_wid)} {_f(half_hgt)}" mass="{_f(p.chassis_mass_kg)}"
            contype="2" conaffinity="2" group="0" rgba="0.85 0.25 0.15 1"/>
      <site name="bumper" type="box" pos="{_f(D / 2)} 0 {_f(cz)}"
            size="{_f(half_len + 0.01)} {_f(half_wid + 0.01)} {_f(half_hgt + 0.01)}" group="5"
            rgba="1 1 0 0.2"/>
      <site name="reference" pos="{_f(D)} 0 0" size="0.05" group="5" rgba="0 0 1 1"/>
      <site name="ranging" pos="{_f(D)} 0 0" size="0.04" group="5" rgba="0 1 0 1"/>
      <site name="rear_axle" pos="0 0 0" size="0.05" group="5" rgba="0 0 1 1"/>
      <site name="compass" pos="{_f(D / 2)} 0 {_f(cz + half_hgt)}" size="0.05" group="5"/>
      {rear("rl", W / 2)}
      {rear("rr", -W / 2)}
      {front("fl", W / 2)}
      {front("fr", -W / 2)}
    </body>"""


def car_actuators_xml(p: CarParams) -> str:
    """Tendon, actuators and sensors of the car (MJCF fragments, to put in a ``<mujoco>``)."""
    r = p.wheel_radius_m
    return f"""
  <tendon>
    <fixed name="rear_drive">
      <joint joint="rl_spin" coef="0.5"/>
      <joint joint="rr_spin" coef="0.5"/>
    </fixed>
  </tendon>
  <actuator>
    <velocity name="drive" tendon="rear_drive" gear="{_f(r)}" kv="{_f(p.drive_kv)}"
              ctrlrange="-20 20" forcerange="{_f(-p.drive_force_n)} {_f(p.drive_force_n)}"/>
    <position name="steer_left" joint="fl_steer" kp="{_f(p.steer_kp)}" kv="10" ctrlrange="-1.4 1.4"/>
    <position name="steer_right" joint="fr_steer" kp="{_f(p.steer_kp)}" kv="10" ctrlrange="-1.4 1.4"/>
  </actuator>
  <sensor>
    <magnetometer name="compass" site="compass"/>
    <jointpos name="steer_left" joint="fl_steer"/>
    <jointpos name="steer_right" joint="fr_steer"/>
    <jointvel name="wheel_rl" joint="rl_spin"/>
    <jointvel name="wheel_rr" joint="rr_spin"/>
    <jointpos name="encoder_rl" joint="rl_spin"/>
    <jointpos name="encoder_rr" joint="rr_spin"/>
    <framepos name="reference_pos" objtype="site" objname="reference"/>
    <framequat name="reference_quat" objtype="site" objname="reference"/>
    <framepos name="rear_axle_pos" objtype="site" objname="rear_axle"/>
    <touch name="bumper" site="bumper"/>
  </sensor>"""


def car_xml(params: CarParams | None = None) -> str:
    """A stand-alone MJCF of the car on a flat ground plane (no trees), for tests and viewing."""
    p = params or CarParams()
    return f"""<mujoco model="lmkf_car">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{TIMESTEP_S}" integrator="implicitfast" magnetic="0.25 0 0"/>
  <worldbody>
    <geom name="ground" type="plane" size="200 200 0.1" contype="1" conaffinity="1"
          friction="1.2 0.005 0.0001" rgba="0.55 0.6 0.5 1"/>
    {car_body_xml(p)}
  </worldbody>
  {car_actuators_xml(p)}
</mujoco>"""
