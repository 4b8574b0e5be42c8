"""Frame Y, back-projection, the UAV state filter and the pose EKF (uavugv_env.localization)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from uavugv_env.localization import ekf
from uavugv_env.localization.geometry import (
    UAVStateFilter,
    back_project_yaw_frame,
    from_yaw_frame,
    heading_to_yaw_frame,
    project_yaw_frame,
    to_yaw_frame,
)
from uavugv_env.sim.camera import PinholeCamera
from uavugv_env.sim.geometry import camera_rotation, rot2d

FAST = settings(max_examples=60, deadline=None)
tilts = st.floats(-0.3, 0.3, allow_nan=False)
CAM = PinholeCamera()


@FAST
@given(
    roll=tilts,
    pitch=tilts,
    yaw=st.floats(-3.1, 3.1),
    h=st.floats(1.0, 10.0),
    cx=st.floats(-5, 5),
    cy=st.floats(-5, 5),
    seed=st.integers(0, 2**31),
)
def test_back_projection_into_y_matches_the_camera(roll, pitch, yaw, h, cx, cy, seed):
    """p^Y = Rz(ψ)^T (p - x_c[:2]) of the camera's world back-projection, for any yaw."""
    rng = np.random.default_rng(seed)
    s = rng.uniform(-0.5, 0.5, (5, 2))
    rot = camera_rotation(roll, pitch, yaw)
    cam_pos = np.array([cx, cy, h])
    world = CAM.back_project(s, cam_pos, rot)
    expected = to_yaw_frame(world, cam_pos, yaw)
    got = back_project_yaw_frame(s, h, roll, pitch)
    np.testing.assert_allclose(got, expected, atol=1e-9)
    # The inverse: projecting the Y points gives the features back, in front of the camera.
    s_back, z = project_yaw_frame(got, h, roll, pitch)
    np.testing.assert_allclose(s_back, s, atol=1e-9)
    assert np.all(z > 0)


def test_yaw_frame_round_trip_and_headings():
    p = np.array([[1.0, 2.0], [-3.0, 0.5]])
    cam = np.array([0.4, -0.2, 3.0])
    y = to_yaw_frame(p, cam, 0.7)
    np.testing.assert_allclose(from_yaw_frame(y, cam, 0.7), p)
    # A point straight ahead along the UAV's yaw is on Y's +x axis.
    ahead = cam[:2] + 2.0 * np.array([math.cos(0.7), math.sin(0.7)])
    np.testing.assert_allclose(to_yaw_frame(ahead, cam, 0.7), [2.0, 0.0], atol=1e-12)
    assert heading_to_yaw_frame(0.7 + 0.1, 0.7) == pytest.approx(0.1)
    assert heading_to_yaw_frame(3.0, -3.0) == pytest.approx(6.0 - 2 * math.pi)


def test_back_projection_of_upward_rays_is_nan():
    p = back_project_yaw_frame([[0.0, 0.0]], 3.0, 0.0, math.pi)  # camera looking up
    assert np.all(np.isnan(p))


def test_uav_filter_integrates_the_gyro_and_averages_the_imu():
    dt, rate = 1.0 / 30.0, 0.3  # yaw rate (rad/s); ω_c = (0, 0, -ψ̇) for a level camera
    rng = np.random.default_rng(0)
    sigma = math.radians(math.sqrt(5.0))
    f = UAVStateFilter(0.05, 0.2)
    yaw_err, tilt_err, dpsi = [], [], []
    for i in range(900):
        yaw = (rate * i * dt + math.pi) % (2 * math.pi) - math.pi
        att = np.array([0.0, 0.0, yaw]) + rng.standard_normal(3) * sigma
        dpsi.append(f.update(att, [0.0, 0.0, -rate], 4.0, True, 0.0, dt))
        if i > 100:
            yaw_err.append((f.yaw - yaw + math.pi) % (2 * math.pi) - math.pi)
            tilt_err.append(f.roll)
    # The frame rotation comes from the gyro (the tilt estimate only enters at 2nd order).
    np.testing.assert_allclose(dpsi[1:], rate * dt, rtol=1e-3)
    assert dpsi[0] == 0.0
    predicted = sigma * math.sqrt(0.05 / 1.95)
    assert np.std(yaw_err) == pytest.approx(predicted, rel=0.3)
    assert np.std(tilt_err) == pytest.approx(predicted, rel=0.3)
    assert abs(np.mean(yaw_err)) < 3 * predicted
    assert f.height_m == pytest.approx(4.0, abs=1e-3)  # range · cos(roll) cos(pitch)


def test_uav_filter_height_follows_the_vertical_velocity_without_sonar():
    f = UAVStateFilter(1.0, 0.2)
    f.update([0, 0, 0], [0, 0, 0], 4.0, True, 0.0, 0.1)
    for _ in range(10):
        f.update([0, 0, 0], [0, 0, 0], 99.0, False, 0.5, 0.1)
    assert f.height_m == pytest.approx(4.5)


# --- pose EKF -------------------------------------------------------------------------
def test_predict_composes_odometry_and_the_frame_motion():
    """A robot pose known in W stays consistent in Y while the UAV moves and turns."""
    psi0, dpsi, v = 0.4, 0.05, np.array([0.3, -0.2])
    c0 = np.array([1.0, 2.0])
    pose_w = np.array([2.0, 1.5, 1.0])  # axle (x, y, θ) in W
    odo = np.array([0.02, 0.001, 0.03])  # robot-frame increment
    dt = 1.0 / 30.0
    # Ground truth in W, then into Y at both times.
    dp = rot2d(pose_w[2]) @ odo[:2]
    pose_w1 = np.array([*(pose_w[:2] + dp), pose_w[2] + odo[2]])
    c1 = c0 + v * dt
    y0 = np.array([*to_yaw_frame(pose_w[:2], c0, psi0), pose_w[2] - psi0])
    y1 = np.array([*to_yaw_frame(pose_w1[:2], c1, psi0 + dpsi), pose_w1[2] - psi0 - dpsi])
    shift = rot2d(-psi0) @ v * dt
    mean, _ = ekf.predict(y0[None], np.eye(3)[None] * 1e-4, odo[None], shift, dpsi, 0, 0, 0)
    np.testing.assert_allclose(mean[0], y1, atol=1e-12)


def test_predict_jacobian_matches_finite_differences():
    x = np.array([0.5, -0.3, 0.8])
    odo = np.array([0.05, 0.01, 0.2])
    shift, dpsi = np.array([0.01, -0.02]), 0.1
    _, cov = ekf.predict(x[None], np.eye(3)[None], odo[None], shift, dpsi, 0.0, 0.0, 0.0)
    jac = np.empty((3, 3))
    for j in range(3):
        e = np.zeros(3)
        e[j] = 1e-6
        fp, _ = ekf.predict((x + e)[None], np.eye(3)[None], odo[None], shift, dpsi, 0, 0, 0)
        fm, _ = ekf.predict((x - e)[None], np.eye(3)[None], odo[None], shift, dpsi, 0, 0, 0)
        jac[:, j] = (fp[0] - fm[0]) / 2e-6
    np.testing.assert_allclose(cov[0], jac @ jac.T, atol=1e-6)


def test_seed_puts_b_on_the_detection_and_update_shrinks_the_covariance():
    pts = np.array([[1.0, 2.0], [-0.5, 0.3]])
    heads = np.array([0.3, -2.0])
    mean, cov = ekf.seed(pts, np.array([0.01, 0.02]), heads, 0.2, 0.1)
    np.testing.assert_allclose(ekf.point_b(mean, 0.1), pts)
    assert np.all(np.linalg.eigvalsh(cov) > 0)
    # B's covariance is the isotropic detection variance, whatever the heading variance.
    cb = ekf.point_b_covariance(mean, cov, 0.1)
    np.testing.assert_allclose(cb[:, 0, 0], [0.01, 0.02])
    np.testing.assert_allclose(cb[:, 0, 1], 0.0, atol=1e-15)
    new_mean, new_cov = ekf.update(mean, cov, 0.1, pts + 0.01, np.array([0.01, 0.02]))
    assert np.all(np.trace(new_cov, axis1=1, axis2=2) < np.trace(cov, axis1=1, axis2=2))
    assert np.all(np.linalg.eigvalsh(new_cov) > 0)
    d2, log_g = ekf.innovation_stats(mean, cov, 0.1, pts, np.array([0.01, 0.01]))
    assert d2.shape == (2, 2) and d2[0, 0] == pytest.approx(0.0, abs=1e-12)
    assert log_g[0, 0] > log_g[0, 1]
