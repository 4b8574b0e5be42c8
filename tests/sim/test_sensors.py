"""Sonar, IMU, wheel encoders and odometry (uavugv_env.sim.sensors; design.md §2, Sect. VII)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from uavugv_env.sim.config import SensorConfig, SimConfig, UGVConfig, WorldConfig
from uavugv_env.sim.geometry import camera_rotation, wrap_angle
from uavugv_env.sim.ground import GroundWorld
from uavugv_env.sim.sensors import IMU, Odometry, Sonar, WheelEncoders

FAST = settings(max_examples=100, deadline=None)
NOISELESS_SONAR = dataclasses.replace(SensorConfig(), sonar_noise_std_m=0.0, sonar_quantum_m=0.0)
tilts = st.floats(-0.5, 0.5, allow_nan=False)


# --- sonar --------------------------------------------------------------------------
@FAST
@given(
    h=st.floats(0.5, 20.0),
    roll=tilts,
    pitch=tilts,
    yaw=st.floats(-3.1, 3.1),
    seed=st.integers(0, 2**32 - 1),
)
def test_sonar_readings_are_on_the_quantization_grid(h, roll, pitch, yaw, seed):
    sonar = Sonar()
    q = sonar.config.sonar_quantum_m
    assert q == 0.0256
    rd = sonar.read([0.3, -1.0, h], camera_rotation(roll, pitch, yaw), np.random.default_rng(seed))
    assert rd.valid
    k = rd.range_m / q
    assert abs(k - round(k)) < 1e-9
    # within half a quantum plus 6 noise sigmas of the truth
    true = h / (math.cos(roll) * math.cos(pitch))
    assert abs(rd.range_m - true) <= q / 2 + 6 * sonar.config.sonar_noise_std_m


@FAST
@given(h=st.floats(0.5, 20.0), roll=tilts, pitch=tilts, yaw=st.floats(-3.1, 3.1))
def test_sonar_slant_range_and_height_inversion(h, roll, pitch, yaw):
    sonar = Sonar(NOISELESS_SONAR)
    rot = camera_rotation(roll, pitch, yaw)
    # tilt = angle between the optical axis R_c e3 and the downward vertical
    cos_tilt = float(np.dot(rot @ [0.0, 0.0, 1.0], [0.0, 0.0, -1.0]))
    assert cos_tilt == pytest.approx(math.cos(roll) * math.cos(pitch), abs=1e-12)
    rd = sonar.read([5.0, 2.0, h], rot, np.random.default_rng(0))
    assert rd.valid
    assert rd.range_m == pytest.approx(h / cos_tilt, rel=1e-12)
    assert sonar.true_range([5.0, 2.0, h], rot) == pytest.approx(h / cos_tilt, rel=1e-12)
    assert Sonar.height(rd.range_m, rot) == pytest.approx(h, rel=1e-12)


def test_sonar_known_answers():
    sonar = Sonar(NOISELESS_SONAR)
    rng = np.random.default_rng(0)
    level = camera_rotation(0.0, 0.0, 1.0)
    assert sonar.read([0, 0, 4.0], level, rng).range_m == pytest.approx(4.0, abs=1e-12)
    rolled = camera_rotation(math.radians(60.0), 0.0, 0.0)  # cos 60° = 1/2
    assert sonar.read([0, 0, 4.0], rolled, rng).range_m == pytest.approx(8.0, abs=1e-12)
    # quantization of a noise-free reading: 1.0 m -> round(39.0625) * 0.0256 = 0.9984 m
    quant = Sonar(dataclasses.replace(SensorConfig(), sonar_noise_std_m=0.0))
    assert quant.read([0, 0, 1.0], level, rng).range_m == pytest.approx(39 * 0.0256, abs=1e-12)


def test_sonar_noise_std():
    cfg = dataclasses.replace(SensorConfig(), sonar_quantum_m=0.0, sonar_noise_std_m=0.05)
    sonar = Sonar(cfg)
    rng = np.random.default_rng(3)
    rot = camera_rotation()
    r = np.array([sonar.read([0, 0, 3.0], rot, rng).range_m for _ in range(5000)])
    assert r.mean() == pytest.approx(3.0, abs=4 * 0.05 / math.sqrt(5000))
    assert r.std() == pytest.approx(0.05, rel=0.05)


@pytest.mark.parametrize(
    "h, rot, expected",
    [
        (40.0, camera_rotation(), 30.0),  # beyond max range
        (0.1, camera_rotation(), 0.2),  # below min range
        (25.0, camera_rotation(0.6, 0.0, 0.0), 30.0),  # 25 / cos 0.6 = 30.3 m
        (5.0, np.eye(3), 30.0),  # optical axis pointing up: no echo
        (5.0, camera_rotation(math.pi / 2, 0.0, 0.0), 30.0),  # horizontal axis
    ],
)
def test_sonar_out_of_range_is_clipped_and_invalid(h, rot, expected):
    """Clipped to the limit, or with quantization to the grid point nearest inside it."""
    for cfg in (SensorConfig(), NOISELESS_SONAR):
        rd = Sonar(cfg).read([0.0, 0.0, h], rot, np.random.default_rng(1))
        q = cfg.sonar_quantum_m
        if q > 0:
            grid = (
                math.floor(expected / q + 1e-9) if expected > 1 else math.ceil(expected / q - 1e-9)
            )
            expected_q = grid * q
        else:
            expected_q = expected
        assert not rd.valid
        assert rd.range_m == pytest.approx(expected_q, abs=1e-12)
        assert abs(rd.range_m - expected) < max(q, 1e-12)
        assert math.isfinite(rd.range_m)


def test_valid_sonar_reading_near_a_limit_is_on_the_grid():
    h = 29.999
    cfg = dataclasses.replace(SensorConfig(), sonar_noise_std_m=0.0)
    q = cfg.sonar_quantum_m
    rd = Sonar(cfg).read([0.0, 0.0, h], camera_rotation(), np.random.default_rng(0))
    assert rd.valid  # 0.2 <= h <= 30: the true range is inside the sonar's range
    k = rd.range_m / q
    assert abs(k - round(k)) < 1e-9
    assert cfg.sonar_min_range_m <= rd.range_m <= cfg.sonar_max_range_m


# --- IMU ----------------------------------------------------------------------------
def test_imu_attitude_noise_variance_is_5_deg2():
    imu = IMU()
    rng = np.random.default_rng(0)
    true = np.array([0.1, -0.2, 0.3])
    n = 20_000
    att = np.array([imu.read(true, np.zeros(3), rng).attitude_rpy for _ in range(n)])
    var_rad2 = 5.0 * (math.pi / 180.0) ** 2
    assert imu.config.imu_attitude_noise_std_rad == pytest.approx(math.sqrt(var_rad2), rel=1e-12)
    # sample variance has relative std sqrt(2/n) = 1 %
    np.testing.assert_allclose(att.var(axis=0), [var_rad2] * 3, rtol=0.05)
    np.testing.assert_allclose(att.mean(axis=0), true, atol=5 * math.sqrt(var_rad2 / n))
    # independent axes
    c = np.corrcoef(att.T)
    assert np.abs(c[np.triu_indices(3, 1)]).max() < 0.04


def test_imu_gyro_noise_std_and_yaw_wrapping():
    cfg = dataclasses.replace(SensorConfig(), gyro_noise_std_radps=0.02)
    imu = IMU(cfg)
    rng = np.random.default_rng(1)
    omega = np.array([0.3, -0.1, 0.05])
    n = 20_000
    reads = [imu.read([0.0, 0.0, math.pi - 1e-3], omega, rng) for _ in range(n)]
    gyro = np.array([r.gyro_radps for r in reads])
    np.testing.assert_allclose(gyro.std(axis=0), [0.02] * 3, rtol=0.05)
    np.testing.assert_allclose(gyro.mean(axis=0), omega, atol=5 * 0.02 / math.sqrt(n))
    yaw = np.array([r.attitude_rpy[2] for r in reads])
    assert np.all((yaw >= -math.pi) & (yaw < math.pi))
    assert np.any(yaw < 0)  # noise carried some readings across ±π
    # the error, wrapped, still has the configured spread
    err = wrap_angle(yaw - (math.pi - 1e-3))
    assert err.std() == pytest.approx(cfg.imu_attitude_noise_std_rad, rel=0.05)


def test_imu_noise_free_reading_is_exact():
    cfg = dataclasses.replace(
        SensorConfig(), imu_attitude_noise_var_deg2=0.0, gyro_noise_std_radps=0.0
    )
    rd = IMU(cfg).read([0.1, 0.2, 0.3], [1.0, 2.0, 3.0], np.random.default_rng(0))
    np.testing.assert_allclose(rd.attitude_rpy, [0.1, 0.2, 0.3], rtol=0, atol=1e-15)
    np.testing.assert_array_equal(rd.gyro_radps, [1.0, 2.0, 3.0])


# --- encoders -----------------------------------------------------------------------
def test_encoder_increments_and_noise_std():
    sigma = SensorConfig().encoder_noise_std_rad
    n = 10_000
    enc = WheelEncoders(n)
    rng = np.random.default_rng(2)
    angles = rng.uniform(-10, 10, (n, 2))
    enc.reset(angles)
    step = rng.uniform(-1, 1, (n, 2))
    inc = enc.read(angles + step, rng)
    err = inc - step
    np.testing.assert_allclose(err.std(axis=0), [sigma, sigma], rtol=0.04)
    assert np.abs(err.mean(axis=0)).max() < 5 * sigma / math.sqrt(n)
    # increments are since the previous read (not since reset)
    inc2 = enc.read(angles + step, rng)
    assert np.abs(inc2).max() < 6 * sigma


def test_noise_free_encoders_are_exact():
    cfg = dataclasses.replace(SensorConfig(), encoder_noise_std_rad=0.0)
    enc = WheelEncoders(2, cfg)
    enc.reset([[1.0, 2.0], [3.0, 4.0]])
    inc = enc.read([[1.5, 1.0], [3.0, 4.25]], np.random.default_rng(0))
    np.testing.assert_array_equal(inc, [[0.5, -1.0], [0.0, 0.25]])


# --- odometry -----------------------------------------------------------------------
def test_odometry_increments_known_answers():
    ugv = UGVConfig()
    odo = Odometry(3, ugv)
    r, L = ugv.wheel_radius_m, ugv.wheel_base_m
    phi = 0.2 * L / (2 * r)  # wheels ±phi -> dθ = 0.2 rad, ds = 0
    inc = odo.increments([[1.0, 1.0], [phi, -phi], [0.0, 0.0]])
    np.testing.assert_allclose(inc[0], [r, 0.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(inc[1], [0.0, 0.0, 0.2], atol=1e-15)
    np.testing.assert_array_equal(inc[2], 0.0)
    # a constant-curvature arc is reproduced exactly in the limit of small steps
    odo = Odometry(1, ugv)
    odo.reset([[0.0, 0.0, 0.0]])
    R, arc = 1.0, math.pi / 2  # quarter circle of radius 1 m to the left
    steps = 1000
    dth = arc / steps
    ds = R * dth
    wr, wl = (ds + 0.5 * L * dth) / r, (ds - 0.5 * L * dth) / r
    for _ in range(steps):
        odo.update([[wr, wl]])
    np.testing.assert_allclose(odo.poses[0], [1.0, 1.0, math.pi / 2], atol=1e-6)


def test_odometry_reproduces_true_poses_with_noise_free_encoders():
    n = 3
    cfg = SimConfig(num_ugvs=n, world=WorldConfig(arena_half_size_m=50.0))
    world = GroundWorld(cfg)
    world.reset([[0.0, 0.0, 0.0], [2.0, 1.0, 2.0], [-3.0, -1.0, -1.0]])
    sensors = dataclasses.replace(SensorConfig(), encoder_noise_std_rad=0.0)
    enc = WheelEncoders(n, sensors)
    enc.reset(world.wheel_angles)
    odo = Odometry(n, cfg.ugv)
    odo.reset(world.poses)
    rng = np.random.default_rng(0)
    dt = cfg.control_dt_s
    travelled = np.zeros(n)
    for k in range(300):  # 10 s of curved paths
        t = k * dt
        ang = np.array([0.5 * t, -0.8 * t + 1.0, 0.3 * np.sin(t)])
        u = 0.35 * np.stack([np.cos(ang), np.sin(ang)], axis=1)
        p0 = world.poses[:, :2]
        world.step(u)
        travelled += np.linalg.norm(world.poses[:, :2] - p0, axis=1)
        odo.update(enc.read(world.wheel_angles, rng))
    truth = world.poses
    assert np.all(travelled > 2.5)
    assert np.linalg.norm(odo.poses[:, :2] - truth[:, :2], axis=1).max() < 0.01
    # The encoders read the rotation each frame's actual motion implies, so the heading
    # is reproduced exactly (no lag) and the position to the arc-versus-chord error.
    assert np.abs(wrap_angle(odo.poses[:, 2] - truth[:, 2])).max() < 1e-9


def test_odometry_heading_drift_matches_random_walk_variance():
    """Noise-only increments: var(θ_n) = n · 2 σ² r² / L² (module docstring)."""
    ugv = UGVConfig()
    sigma = SensorConfig().encoder_noise_std_rad
    m = 4000  # independent robots
    odo = Odometry(m, ugv)
    odo.reset(np.zeros((m, 3)))
    rng = np.random.default_rng(5)
    n1 = 150
    var_pos = []
    for k in range(1, 2 * n1 + 1):
        odo.update(rng.standard_normal((m, 2)) * sigma)
        if k in (n1, 2 * n1):
            expected = k * 2 * sigma**2 * ugv.wheel_radius_m**2 / ugv.wheel_base_m**2
            # sample variance of m draws: relative std sqrt(2/m) = 2.2 %
            assert np.var(odo.poses[:, 2]) == pytest.approx(expected, rel=0.1)
            var_pos.append(float(np.mean(np.sum(odo.poses[:, :2] ** 2, axis=1))))
    # position error grows: a random walk in ds gives variance ∝ n
    assert var_pos[1] / var_pos[0] == pytest.approx(2.0, rel=0.15)
    expected_pos = n1 * 2 * (0.5 * sigma * ugv.wheel_radius_m) ** 2  # Σ var(ds), 2 wheels
    assert var_pos[0] == pytest.approx(expected_pos, rel=0.1)


def test_odometry_reset_and_update_return_value():
    odo = Odometry(2)
    odo.reset([[1.0, 2.0, 3.0], [0.0, 0.0, -1.0]])
    inc = odo.update(np.zeros((2, 2)))
    np.testing.assert_array_equal(inc, 0.0)
    np.testing.assert_allclose(odo.poses, [[1.0, 2.0, 3.0], [0.0, 0.0, -1.0]])
    # robot-frame increment is rotated into W by the heading
    odo.reset([[0.0, 0.0, math.pi / 2], [0.0, 0.0, 0.0]])
    odo.update([[10.0, 10.0], [0.0, 0.0]])
    np.testing.assert_allclose(odo.poses[0], [0.0, 0.4, math.pi / 2], atol=1e-12)
