"""Kinematic UAV (uavugv_env.sim.uav; design.md §2, eq. 1).

ẋ_c = v_c, Ṙ_c = R_c S(ω_c), R_c = Rz(ψ) Ry(θ) Rx(φ) · diag(1, -1, -1); limits on the
horizontal speed (scaled, direction kept), the vertical speed and the yaw rate (clipped),
and an altitude envelope.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from uavugv_env.sim.config import UAVConfig
from uavugv_env.sim.geometry import CAMERA_FROM_LEVEL, camera_rotation, exp_so3, rot_z, unskew
from uavugv_env.sim.uav import KinematicUAV, UAVModel, saturate_uav_velocity

FAST = settings(max_examples=100, deadline=None)

speeds = st.floats(-20.0, 20.0, allow_nan=False, allow_infinity=False)
vel3 = st.tuples(speeds, speeds, speeds).map(np.array)
yaws = st.floats(-math.pi, math.pi, allow_nan=False)


def make_uav(height: float = 5.0, yaw: float = 0.0, **kw) -> KinematicUAV:
    uav = KinematicUAV(UAVConfig(**kw))
    uav.reset(np.array([1.0, -2.0, height]), yaw, np.random.default_rng(0))
    return uav


# --- velocity limits ----------------------------------------------------------------
@FAST
@given(v=vel3)
def test_saturation_scales_horizontal_keeps_direction_and_clips_vertical(v):
    cfg = UAVConfig()
    out = saturate_uav_velocity(v, cfg)
    sxy_in, sxy_out = math.hypot(v[0], v[1]), math.hypot(out[0], out[1])
    assert sxy_out <= cfg.max_speed_xy_mps * (1 + 1e-12)
    if sxy_in <= cfg.max_speed_xy_mps:
        np.testing.assert_array_equal(out[:2], v[:2])
    else:
        assert sxy_out == pytest.approx(cfg.max_speed_xy_mps, rel=1e-12)
        # same direction: parallel (zero cross product) and same sense
        assert abs(out[0] * v[1] - out[1] * v[0]) <= 1e-9 * sxy_in
        assert out[0] * v[0] + out[1] * v[1] > 0
    assert out[2] == min(max(v[2], -cfg.max_speed_z_mps), cfg.max_speed_z_mps)
    # the input is not mutated
    assert out is not v


def test_saturation_known_answer():
    cfg = UAVConfig(max_speed_xy_mps=2.0, max_speed_z_mps=1.0)
    np.testing.assert_allclose(saturate_uav_velocity([3.0, 4.0, -7.0], cfg), [1.2, 1.6, -1.0])
    np.testing.assert_allclose(saturate_uav_velocity([0.3, -0.4, 0.5], cfg), [0.3, -0.4, 0.5])


@FAST
@given(
    v=vel3,
    yaw_rate=st.floats(-10.0, 10.0, allow_nan=False),
    yaw0=yaws,
    dt=st.sampled_from([0.01, 1 / 30, 0.1]),
)
def test_step_integrates_position_exactly_and_clips_yaw_rate(v, yaw_rate, yaw0, dt):
    uav = make_uav(height=10.0, yaw=yaw0)  # far from the altitude limits
    cfg = uav.config
    p0, att0 = uav.position, uav.attitude
    rng = np.random.default_rng(1)
    state_before = rng.bit_generator.state
    uav.step(v, yaw_rate, dt, rng)
    v_sat = saturate_uav_velocity(v, cfg)
    np.testing.assert_allclose(uav.velocity, v_sat, rtol=0, atol=1e-12)
    np.testing.assert_allclose(uav.position, p0 + v_sat * dt, rtol=0, atol=1e-12)
    assert not uav.at_altitude_limit
    r = min(max(yaw_rate, -cfg.max_yaw_rate_radps), cfg.max_yaw_rate_radps)
    assert uav.attitude[2] - att0[2] == pytest.approx(r * dt, abs=1e-12)
    np.testing.assert_array_equal(uav.attitude[:2], [0.0, 0.0])
    np.testing.assert_allclose(uav.rotation, camera_rotation(0.0, 0.0, yaw0 + r * dt), atol=1e-12)
    # drift disabled: the generator is not consumed
    assert rng.bit_generator.state == state_before


def test_position_over_many_steps_is_integral_of_velocity():
    uav = make_uav(height=5.0)
    rng = np.random.default_rng(0)
    p0 = uav.position
    dt = 1 / 30
    acc = np.zeros(3)
    gen = np.random.default_rng(5)
    for _ in range(300):
        uav.step(gen.uniform(-3, 3, 3), gen.uniform(-2, 2), dt, rng)
        acc += uav.velocity * dt
    np.testing.assert_allclose(uav.position, p0 + acc, atol=1e-10)


# --- altitude envelope --------------------------------------------------------------
def test_floor_holds_and_is_flagged():
    uav = make_uav(height=0.6, min_height_m=0.5, max_height_m=20.0)
    rng = np.random.default_rng(0)
    uav.step([0.0, 0.0, -1.0], 0.0, 0.2, rng)  # would reach 0.4 m
    assert uav.position[2] == 0.5
    assert uav.at_altitude_limit
    assert uav.velocity[2] == pytest.approx(-0.5, abs=1e-12)  # (0.5 - 0.6) / 0.2
    for _ in range(10):
        uav.step([0.3, 0.0, -1.0], 0.0, 0.1, rng)
        assert uav.position[2] == 0.5
        assert uav.velocity[2] == 0.0
        assert uav.at_altitude_limit
    # horizontal motion is not affected by the floor
    assert uav.position[0] == pytest.approx(1.0 + 0.3 * 1.0, abs=1e-12)
    uav.step([0.0, 0.0, 0.5], 0.0, 0.1, rng)
    assert not uav.at_altitude_limit
    assert uav.position[2] == pytest.approx(0.55, abs=1e-12)


def test_ceiling_holds_and_is_flagged():
    uav = make_uav(height=19.95, min_height_m=0.5, max_height_m=20.0)
    rng = np.random.default_rng(0)
    uav.step([0.0, 0.0, 5.0], 0.0, 0.1, rng)  # clipped to 1 m/s, would reach 20.05
    assert uav.position[2] == 20.0
    assert uav.at_altitude_limit
    assert uav.velocity[2] == pytest.approx(0.5, abs=1e-9)
    uav.step([0.0, 0.0, 1.0], 0.0, 0.1, rng)
    assert uav.position[2] == 20.0 and uav.at_altitude_limit and uav.velocity[2] == 0.0
    uav.step([0.0, 0.0, -1.0], 0.0, 0.1, rng)
    assert not uav.at_altitude_limit
    assert uav.position[2] == pytest.approx(19.9, abs=1e-12)


@FAST
@given(seed=st.integers(0, 2**32 - 1))
def test_height_never_leaves_envelope_and_flag_matches(seed):
    cfg = UAVConfig(min_height_m=1.0, max_height_m=3.0)
    uav = KinematicUAV(cfg)
    rng = np.random.default_rng(seed)
    uav.reset([0.0, 0.0, rng.uniform(1.0, 3.0)], 0.0, rng)
    for _ in range(100):
        z0 = uav.position[2]
        cmd = rng.uniform(-3, 3, 3)
        dt = rng.choice([0.05, 0.2, 1.0])
        uav.step(cmd, 0.0, dt, rng)
        z = uav.position[2]
        assert cfg.min_height_m <= z <= cfg.max_height_m
        z_free = z0 + saturate_uav_velocity(cmd, cfg)[2] * dt
        crossing = z_free <= cfg.min_height_m or z_free >= cfg.max_height_m
        assert uav.at_altitude_limit == crossing
        if not crossing:
            assert z == pytest.approx(z_free, abs=1e-12)
        # ẋ = v holds for the applied (cut) velocity too
        assert z - z0 == pytest.approx(uav.velocity[2] * dt, abs=1e-12)


# --- body rate ----------------------------------------------------------------------
def _body_rate_by_derivation(yaw: float, yaw_rate: float, h: float = 1e-6) -> np.ndarray:
    """ω_c from Ṙ_c = R_c S(ω_c), R_c(t) = Rz(ψ + r t) diag(1, -1, -1), central differences."""

    def r_c(t):
        return rot_z(yaw + yaw_rate * t) @ np.diag([1.0, -1.0, -1.0])

    r_dot = (r_c(h) - r_c(-h)) / (2 * h)
    return unskew(r_c(0.0).T @ r_dot)


@pytest.mark.parametrize("yaw", [0.0, 0.7, -2.5])
def test_derived_body_rate_of_a_pure_yaw_is_minus_r_about_camera_z(yaw):
    # The optical axis points down (-z_W), so a CCW yaw about +z_W is a CW turn about z_C.
    w = _body_rate_by_derivation(yaw, 0.4)
    np.testing.assert_allclose(w, [0.0, 0.0, -0.4], atol=1e-8)


@FAST
@given(yaw0=yaws, r=st.floats(-0.99, 0.99, allow_nan=False), dt=st.sampled_from([0.01, 1 / 30]))
def test_omega_without_drift_matches_derivation(yaw0, r, dt):
    uav = make_uav(yaw=yaw0)
    rot0 = uav.rotation
    uav.step(np.zeros(3), r, dt, np.random.default_rng(0))
    np.testing.assert_allclose(uav.omega_c, _body_rate_by_derivation(yaw0, r), atol=1e-7)
    np.testing.assert_allclose(uav.omega_c, [0.0, 0.0, -r], atol=1e-9)
    np.testing.assert_allclose(uav.rotation, rot0 @ exp_so3(uav.omega_c * dt), atol=1e-12)


def test_yaw_rate_command_is_clipped_in_omega():
    uav = make_uav(max_yaw_rate_radps=0.5)
    uav.step(np.zeros(3), 3.0, 0.05, np.random.default_rng(0))
    np.testing.assert_allclose(uav.omega_c, [0.0, 0.0, -0.5], atol=1e-9)
    uav.step(np.zeros(3), -3.0, 0.05, np.random.default_rng(0))
    np.testing.assert_allclose(uav.omega_c, [0.0, 0.0, 0.5], atol=1e-9)


def test_drift_statistics_and_rotation_consistency():
    std, tau, dt = 0.05, 0.1, 0.02
    uav = KinematicUAV(UAVConfig(drift_tilt_std_rad=std, drift_time_constant_s=tau))
    rng = np.random.default_rng(42)
    uav.reset([0.0, 0.0, 5.0], 0.3, rng)
    steps = 40_000
    tilt = np.empty((steps, 2))
    worst = 0.0
    for i in range(steps):
        r0 = uav.rotation
        uav.step(np.zeros(3), 0.2, dt, rng)
        r1 = uav.rotation
        tilt[i] = uav.attitude[:2]
        if i % 10 == 0:  # R_c(t+dt) = R_c(t) exp(S(ω_c dt))
            worst = max(worst, float(np.abs(r1 - r0 @ exp_so3(uav.omega_c * dt)).max()))
            np.testing.assert_allclose(r1 @ r1.T, np.eye(3), atol=1e-12)
    assert worst < 1e-10
    # stationary standard deviation of roll and pitch (≈ steps·dt/(2τ) = 4000 independent
    # samples per angle: the std is known to ~1.5 %)
    np.testing.assert_allclose(tilt.std(axis=0), [std, std], rtol=0.07)
    assert np.all(np.abs(tilt.mean(axis=0)) < 0.1 * std)
    # OU: lag-1 autocorrelation exp(-dt/τ)
    x = tilt[:, 0] - tilt[:, 0].mean()
    rho1 = float(x[1:] @ x[:-1] / (x @ x))
    assert rho1 == pytest.approx(math.exp(-dt / tau), abs=0.02)


def test_drift_omega_is_consistent_with_attitude_change():
    uav = KinematicUAV(UAVConfig(drift_tilt_std_rad=0.1, drift_time_constant_s=0.5))
    rng = np.random.default_rng(3)
    uav.reset([0.0, 0.0, 5.0], 0.0, rng)
    dt = 0.01
    for _ in range(50):
        att0 = uav.attitude
        uav.step(np.zeros(3), 0.5, dt, rng)
        att1 = uav.attitude
        # independent construction of the rotation change from the attitude angles
        rel = camera_rotation(*att0).T @ camera_rotation(*att1)
        np.testing.assert_allclose(exp_so3(uav.omega_c * dt), rel, atol=1e-12)
        np.testing.assert_allclose(uav.rotation, camera_rotation(*att1), atol=1e-12)
    # with tilt drift, ω_c is no longer a pure camera-z rate
    assert np.linalg.norm(uav.omega_c[:2]) > 0


def test_reset_draws_tilt_from_stationary_distribution():
    std = 0.08
    uav = KinematicUAV(UAVConfig(drift_tilt_std_rad=std))
    rng = np.random.default_rng(7)
    tilts = []
    for _ in range(4000):
        uav.reset([0.0, 0.0, 2.0], 0.0, rng)
        tilts.append(uav.attitude[:2])
        assert uav.at_altitude_limit is False
        np.testing.assert_array_equal(uav.velocity, 0.0)
        np.testing.assert_array_equal(uav.omega_c, 0.0)
    np.testing.assert_allclose(np.std(tilts, axis=0), [std, std], rtol=0.05)


# --- reset validation and interface -------------------------------------------------
@pytest.mark.parametrize(
    "position, yaw",
    [
        ([0.0, 0.0, 0.49], 0.0),  # below the floor
        ([0.0, 0.0, 20.01], 0.0),  # above the ceiling
        ([np.nan, 0.0, 5.0], 0.0),
        ([0.0, np.inf, 5.0], 0.0),
        ([0.0, 0.0, np.nan], 0.0),
        ([0.0, 5.0], 0.0),  # wrong shape
        ([[0.0, 0.0, 5.0]], 0.0),
        ([0.0, 0.0, 5.0], float("nan")),
    ],
)
def test_reset_rejects_bad_input(position, yaw):
    uav = make_uav(height=3.0)
    before = uav.get_state()
    with pytest.raises(ValueError):
        uav.reset(position, yaw, np.random.default_rng(0))
    after = uav.get_state()
    for k in ("position", "attitude", "omega_c", "velocity"):
        np.testing.assert_array_equal(after[k], before[k])


def test_reset_at_envelope_bounds_is_allowed():
    uav = KinematicUAV(UAVConfig(min_height_m=0.5, max_height_m=20.0))
    for z in (0.5, 20.0):
        uav.reset([0.0, 0.0, z], 0.0, np.random.default_rng(0))
        assert uav.height_m == z


def test_state_accessors_return_copies():
    uav = make_uav()
    p = uav.position
    p[:] = 99.0
    r = uav.rotation
    r[:] = 0.0
    assert uav.position[0] == 1.0
    np.testing.assert_allclose(uav.rotation, CAMERA_FROM_LEVEL, atol=1e-15)


def test_satisfies_uav_model_protocol():
    uav = KinematicUAV()
    assert isinstance(uav, UAVModel)
    assert not isinstance(object(), UAVModel)
    assert uav.position.shape == (3,)
    assert uav.rotation.shape == (3, 3)
    assert uav.omega_c.shape == (3,)
    assert uav.velocity.shape == (3,)
    assert uav.attitude.shape == (3,)
