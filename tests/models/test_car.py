"""The MJCF car: Ackermann geometry, turn radius, compass, parameters."""

import math

import mujoco
import numpy as np
import pytest

from lmkf_gym.models.car import CarParams, ackermann_angles, bicycle_angle, car_xml


def _fit_circle(pts):
    A = np.c_[2 * pts, np.ones(len(pts))]
    c = np.linalg.lstsq(A, (pts ** 2).sum(axis=1), rcond=None)[0]
    return math.sqrt(c[2] + c[0] ** 2 + c[1] ** 2)


@pytest.mark.parametrize("wheelbase", [1.0, 2.83])
@pytest.mark.parametrize("steer_deg", [10.0, 25.0])
def test_rear_axle_turn_radius_is_wheelbase_over_tan_steering(wheelbase, steer_deg):
    p = CarParams(wheelbase_m=wheelbase)
    m = mujoco.MjModel.from_xml_string(car_xml(p))
    d = mujoco.MjData(m)
    G = math.radians(steer_deg)
    left, right = ackermann_angles(G, wheelbase, p.track_m)
    d.ctrl[:] = [0.5, left, right]   # low speed: 0.5 m/s at the rear axle
    rear = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "rear_axle")
    pts = []
    for k in range(2500):
        mujoco.mj_step(m, d)
        if k > 500 and k % 5 == 0:
            pts.append(d.site_xpos[rear, :2].copy())
    radius = _fit_circle(np.array(pts))
    expected = wheelbase / math.tan(G)
    assert abs(radius / expected - 1) < 0.02


def test_ackermann_inner_wheel_turns_more_and_inverts_to_bicycle_angle():
    G = np.radians(np.linspace(-30, 30, 13))
    left, right = ackermann_angles(G, 1.0, 0.6)
    pos = G > 0
    assert np.all(left[pos] > right[pos]) and np.all(np.abs(right[~pos & (G < 0)]) > np.abs(left[G < 0]))
    np.testing.assert_allclose(bicycle_angle(left, right, 1.0, 0.6), G, atol=1e-12)


def test_magnetometer_heading_equals_yaw_while_turning():
    p = CarParams()
    m = mujoco.MjModel.from_xml_string(car_xml(p))
    d = mujoco.MjData(m)
    left, right = ackermann_angles(math.radians(20), 1.0, p.track_m)
    d.ctrl[:] = [2.0, left, right]
    cs = m.sensor("compass").adr[0]
    q = m.sensor("reference_quat").adr[0]
    worst = 0.0
    for k in range(1500):
        mujoco.mj_step(m, d)
        if k % 10 == 0:
            b = d.sensordata[cs:cs + 3]
            w, x, y, z = d.sensordata[q:q + 4]
            yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
            err = (math.atan2(-b[1], b[0]) - yaw + math.pi) % (2 * math.pi) - math.pi
            worst = max(worst, abs(err))
    assert math.degrees(worst) < 0.05


@pytest.mark.parametrize("field,value", [("wheelbase_m", 0.0), ("wheelbase_m", -1.0),
                                         ("wheelbase_m", float("nan")), ("wheel_radius_m", 0.0)])
def test_car_params_reject_non_positive_values(field, value):
    with pytest.raises(ValueError, match=field):
        CarParams(**{field: value})


def test_car_model_uses_implicitfast_at_10ms_with_native_sensors():
    m = mujoco.MjModel.from_xml_string(car_xml())
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    assert m.opt.timestep == pytest.approx(0.01)
    types = {m.sensor(i).name: m.sensor_type[i] for i in range(m.nsensor)}
    S = mujoco.mjtSensor
    assert types["compass"] == S.mjSENS_MAGNETOMETER
    assert types["steer_left"] == types["steer_right"] == S.mjSENS_JOINTPOS
    assert types["wheel_rl"] == types["wheel_rr"] == S.mjSENS_JOINTVEL
    assert types["reference_pos"] == S.mjSENS_FRAMEPOS and types["reference_quat"] == S.mjSENS_FRAMEQUAT


def test_models_package_imports_only_mujoco_and_numpy():
    import subprocess
    import sys
    code = ("import sys, models; bad = [m for m in ('gymnasium', 'lmkf', 'envs', 'agents', 'scipy') "
            "if m in sys.modules]; print(bad); sys.exit(1 if bad else 0)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stdout + out.stderr
