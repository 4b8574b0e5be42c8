"""Quadrotor UAV (uavugv_env.sim.quadrotor; design.md §1, paper Sect. VII).

Rigid body + rotor lag + drag + OU gusts, with thrust/attitude inner loops on the
quantized sonar and the noisy IMU; the same interface as the kinematic model. The rise
time bands below were measured with the default config (module docstring): a 0.5 m/s
step has a 10–90 % rise time of 0.40–0.43 s in x/y and 0.53–0.63 s in z over seeds 0–5.
"""

from __future__ import annotations

import dataclasses
import math
import re

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from uavugv_env.sim import (
    QuadrotorConfig,
    QuadrotorUAV,
    SensorConfig,
    SimConfig,
    Simulator,
    UAVConfig,
    UAVModel,
)
from uavugv_env.sim.config import GRAVITY_MPS2
from uavugv_env.sim.geometry import CAMERA_FROM_LEVEL, camera_rotation, exp_so3
from uavugv_env.sim.quadrotor import BatchQuadrotorUAV, quadrotor_allocation, quadrotor_mixer

DT = 1.0 / 30.0  # one camera frame
NO_GUSTS = dict(gust_std_xy_mps=0.0, gust_std_z_mps=0.0)
QUIET_SENSORS = SensorConfig(
    sonar_quantum_m=0.0,
    sonar_noise_std_m=0.0,
    imu_attitude_noise_var_deg2=0.0,
    gyro_noise_std_radps=0.0,
)
QUIET = dict(NO_GUSTS, velocity_noise_std_mps=0.0, accel_noise_std_mps2=0.0)


def make(
    seed: int = 0,
    height: float = 5.0,
    yaw: float = 0.0,
    sensors: SensorConfig | None = None,
    uav: dict | None = None,
    **quad,
) -> tuple[QuadrotorUAV, np.random.Generator]:
    cfg = UAVConfig(model="quadrotor", quadrotor=QuadrotorConfig(**quad), **(uav or {}))
    q = QuadrotorUAV(cfg, sensors)
    rng = np.random.default_rng(seed)
    q.reset(np.array([0.0, 0.0, height]), yaw, rng)
    return q, rng


def fly(q, rng, command, seconds: float, yaw_rate: float = 0.0):
    """Run ``seconds`` of frames; ``command(t)`` gives the velocity at the frame start.

    Returns (frame-end times, positions, mean velocities, attitudes)."""
    n = int(round(seconds / DT))
    t = np.arange(1, n + 1) * DT
    pos, vel, att = np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3))
    for k in range(n):
        q.step(command(k * DT), yaw_rate, DT, rng)
        pos[k], vel[k], att[k] = q.position, q.velocity, q.attitude
    return t, pos, vel, att


def rise_time(t, y, final: float) -> float:
    """10–90 % rise time of ``y`` toward ``final``."""
    return float(t[np.argmax(y >= 0.9 * final)] - t[np.argmax(y >= 0.1 * final)])


def tilt(att) -> np.ndarray:
    """Angle between the body z axis and vertical for (roll, pitch) rows."""
    return np.arccos(np.cos(att[:, 0]) * np.cos(att[:, 1]))


# --- interface ------------------------------------------------------------------------
def test_satisfies_the_uav_model_protocol_and_starts_level_at_rest():
    q, _ = make(yaw=0.7)
    assert isinstance(q, UAVModel)
    assert q.config.model == "quadrotor"
    np.testing.assert_allclose(q.rotation, camera_rotation(0.0, 0.0, 0.7), atol=1e-12)
    np.testing.assert_allclose(q.attitude, [0.0, 0.0, 0.7], atol=1e-12)
    np.testing.assert_array_equal(q.velocity, 0.0)
    np.testing.assert_array_equal(q.omega_c, 0.0)
    np.testing.assert_allclose(q.rotor_thrusts_n.sum(), q.config.quadrotor.hover_thrust_n)
    assert q.height_m == 5.0 and q.at_altitude_limit is False
    for name in ("position", "rotation", "omega_c", "velocity", "attitude"):
        a = getattr(q, name)
        a[...] = 99.0  # returned arrays are copies
        assert not np.any(getattr(q, name) == 99.0)


def test_reset_is_validated_before_anything_changes():
    q, _ = make(uav=dict(min_height_m=1.0, max_height_m=10.0))
    before = q.get_state()
    for pos, yaw in (([0, 0, 0.5], 0.0), ([0, 0, 11.0], 0.0), ([0, 0], 0.0), ([0, 0, 2], np.nan)):
        with pytest.raises(ValueError):
            q.check_reset(pos, yaw)
        with pytest.raises(ValueError):
            q.reset(pos, yaw, np.random.default_rng(0))
    after = q.get_state()
    for k in before:
        np.testing.assert_array_equal(after[k], before[k])
    with pytest.raises(ValueError, match="dt="):
        q.step([0, 0, 0], 0.0, 0.0, np.random.default_rng(0))


# --- closed-loop behaviour --------------------------------------------------------------
@pytest.mark.parametrize("seed", [0, 1])
def test_hover_is_stable_without_gusts(seed):
    q, rng = make(seed, **NO_GUSTS)  # the paper's sonar and IMU noise stay on
    _, pos, vel, att = fly(q, rng, lambda t: np.zeros(3), 30.0)
    assert np.max(np.hypot(pos[:, 0], pos[:, 1])) < 0.06  # measured ≈ 0.025 m
    assert np.max(np.abs(pos[:, 2] - 5.0)) < 0.03  # ≈ 0.007 m (2.56 cm sonar quantum)
    assert np.degrees(tilt(att).max()) < 1.0  # ≈ 0.37°
    assert np.max(np.abs(att[:, 2])) < math.radians(1.0)
    assert np.max(np.abs(vel)) < 0.05


@pytest.mark.parametrize(
    ("axis", "band"),
    [(0, (0.30, 0.60)), (1, (0.30, 0.60)), (2, (0.40, 0.75))],
    ids=["x", "y", "z"],
)
@pytest.mark.parametrize("seed", [0, 1])
def test_velocity_step_rise_time_and_no_steady_state_error(axis, band, seed):
    q, rng = make(seed, **NO_GUSTS)
    cmd = np.zeros(3)
    cmd[axis] = 0.5
    t, _, vel, _ = fly(q, rng, lambda _t: cmd, 8.0)
    tr = rise_time(t, vel[:, axis], 0.5)
    assert band[0] <= tr <= band[1], tr
    assert vel[:, axis].max() < 0.5 * 1.10  # overshoot < 10 % (measured 3–5 %)
    late = t > t[-1] - 3.0
    err = vel[late] - cmd
    assert np.all(np.abs(err.mean(axis=0)) < 0.01), err.mean(axis=0)  # measured < 0.005
    assert np.all(np.abs(err).max(axis=0) < 0.05)


def test_yaw_rate_is_tracked_and_omega_c_is_the_camera_frame_rate():
    q, rng = make(**NO_GUSTS)
    _, _, _, att = fly(q, rng, lambda t: np.zeros(3), 4.0, yaw_rate=0.5)
    yaw_rate = np.diff(np.unwrap(att[:, 2])) / DT
    assert abs(yaw_rate[-30:].mean() - 0.5) < 0.01
    # The camera z axis points down: a CCW yaw is a negative turn about camera z.
    assert q.omega_c[2] == pytest.approx(-0.5, abs=0.03)


def test_omega_c_is_the_frame_average_of_the_body_rate_in_the_camera_frame():
    q, rng = make(sensors=QUIET_SENSORS, **QUIET)
    worst, peak = 0.0, 0.0
    for k in range(90):
        w0 = q.body_rate_radps
        rot_c0 = q.rotation
        q.step([0.6 * math.sin(k / 8.0), 0.4 * math.cos(k / 11.0), 0.0], 0.3, DT, rng)
        # Exact by definition: R_c(t + dt) = R_c(t) exp(S(ω_c dt)).
        np.testing.assert_allclose(q.rotation, rot_c0 @ exp_so3(q.omega_c * DT), atol=1e-12)
        # And it is the camera-frame body rate D ω averaged over the frame (trapezoid).
        w_avg_c = CAMERA_FROM_LEVEL @ (0.5 * (w0 + q.body_rate_radps))
        worst = max(worst, float(np.abs(q.omega_c - w_avg_c).max()))
        peak = max(peak, float(np.abs(w_avg_c[:2]).max()))
    assert peak > 0.1  # the manoeuvre really rolls and pitches
    assert worst < 0.05 * peak


def test_accelerating_forward_pitches_nose_down():
    q, rng = make(**QUIET)
    q.step([1.0, 0.0, 0.0], 0.0, DT, rng)
    q.step([1.0, 0.0, 0.0], 0.0, DT, rng)
    assert q.attitude[1] > 0.01  # body pitch about +y tilts the thrust toward +x
    assert q.body_rate_radps[1] > 0 and q.omega_c[1] < 0  # camera y = -body y


def test_tilt_thrust_and_rotor_limits_hold_under_huge_commands():
    q, rng = make(0)
    cfg = q.config.quadrotor
    worst: dict = {}
    speeds = []
    for k in range(240):
        sign = 1.0 if (k // 60) % 2 == 0 else -1.0
        q.step(sign * np.array([100.0, 100.0, 100.0]), sign * 50.0, DT, rng)
        for key, v in q.frame_extremes.items():
            worst[key] = (min if key.startswith("min") else max)(worst.get(key, v), v)
        speeds.append(math.hypot(*q.velocity[:2]))
    assert worst["max_tilt_ref_rad"] <= cfg.max_tilt_rad + 1e-12
    assert worst["max_tilt_ref_rad"] > cfg.max_tilt_rad - 1e-6  # the limit was active
    assert worst["max_tilt_rad"] < cfg.max_tilt_rad + math.radians(1.5)  # true tilt
    assert cfg.min_thrust_n <= worst["min_thrust_cmd_n"]
    assert worst["max_thrust_cmd_n"] <= cfg.max_thrust_n
    assert cfg.min_rotor_thrust_n <= worst["min_rotor_thrust_n"]
    assert worst["max_rotor_thrust_n"] <= cfg.max_rotor_thrust_n
    assert max(speeds) < q.config.max_speed_xy_mps * 1.1  # the command is saturated


def test_thrust_limit_holds_when_it_binds():
    # T_max barely above the weight: a climbing, accelerating command saturates it.
    q, rng = make(0, max_thrust_n=10.2)
    worst_max, worst_tilt = 0.0, 0.0
    for _ in range(90):
        q.step([2.0, 0.0, 1.0], 0.0, DT, rng)
        worst_max = max(worst_max, q.frame_extremes["max_thrust_cmd_n"])
        worst_tilt = max(worst_tilt, q.frame_extremes["max_tilt_ref_rad"])
        assert q.frame_extremes["max_rotor_thrust_n"] <= q.config.quadrotor.max_rotor_thrust_n
    assert 10.2 - 1e-3 < worst_max <= 10.2  # T_cmd = F · R̂ e3 with |F| = T_max
    # Vertical priority: the horizontal part is cut to sqrt(T_max² - F_z²), below the tilt
    # limit (F_z ≥ m g here).
    assert worst_tilt < math.acos(GRAVITY_MPS2 / 10.2) + 0.02 < 0.35


def test_small_tilt_limit_is_respected():
    q, rng = make(0, max_tilt_rad=0.1)
    tilts = []
    for k in range(150):
        q.step([2.0 if k < 75 else -2.0, 0.0, 0.0], 0.0, DT, rng)
        assert q.frame_extremes["max_tilt_ref_rad"] <= 0.1 + 1e-12
        tilts.append(q.frame_extremes["max_tilt_rad"])
    assert 0.09 < max(tilts) < 0.1 + math.radians(1.0)


def gust_errors(seed: int, sigma: float, seconds: float = 60.0, **quad):
    """Winds and velocity errors (after 5 s) flying 0.5 m/s in x through gusts of std σ."""
    q, rng = make(seed, gust_std_xy_mps=sigma, gust_std_z_mps=0.3 * sigma, **quad)
    cmd = np.array([0.5, 0.0, 0.0])
    winds, errs = [], []
    for _ in range(int(seconds / DT)):
        q.step(cmd, 0.0, DT, rng)
        winds.append(q.wind_mps)
        errs.append(q.velocity - cmd)
    return np.array(winds)[150:], np.array(errs)[150:]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_gusts_are_rejected(seed):
    sigma = 1.5
    winds, errs = gust_errors(seed, sigma)
    assert winds[:, :2].std() > 0.6 * sigma  # the gusts are there
    assert np.all(errs[:, :2].std(axis=0) < 0.08 * sigma)  # measured 0.035–0.039 σ
    assert np.all(np.abs(errs.mean(axis=0)) < 0.01)  # zero mean (measured ≤ 0.001)
    assert np.abs(errs).max() < 0.5


def test_accelerometer_drag_feedforward_beats_the_zero_wind_model():
    """The accelerometer's body x/y readings are the drag, gusts included: feeding them
    forward cancels a gust before the velocity integrator has to (module docstring)."""
    _, accel = gust_errors(0, 1.0, seconds=30.0)
    _, model = gust_errors(0, 1.0, seconds=30.0, drag_feedforward="model")
    ratio = accel[:, :2].std(axis=0) / model[:, :2].std(axis=0)
    assert np.all(ratio < 0.6), ratio  # measured ≈ 0.3


def test_drag_feedforward_options_are_validated():
    with pytest.raises(ValueError, match="drag_feedforward"):
        QuadrotorConfig(drag_feedforward="wind")
    with pytest.raises(ValueError, match="drag_filter_time_constant_s"):
        QuadrotorConfig(drag_filter_time_constant_s=0.0)


def test_constant_wind_leaves_no_steady_state_error():
    q, rng = make(0, mean_wind_mps=(3.0, -2.0, 0.0), **NO_GUSTS)
    t, pos, vel, att = fly(q, rng, lambda _t: np.array([0.5, 0.0, 0.0]), 15.0)
    late = t > 10.0
    np.testing.assert_allclose(vel[late].mean(axis=0), [0.5, 0.0, 0.0], atol=0.01)
    # It leans into the wind (+x wind pushes +x: lean back, pitch < 0; -y wind: roll < 0).
    assert att[late, 1].mean() < -0.02 and att[late, 0].mean() < -0.01


# --- altitude envelope ----------------------------------------------------------------
def test_floor_stops_descent_and_is_reported():
    q, rng = make(0, height=1.2)
    heights, flags = [], []
    for _ in range(150):
        q.step([0.0, 0.0, -1.0], 0.0, DT, rng)
        heights.append(q.height_m)
        flags.append(q.at_altitude_limit)
    assert min(heights) >= q.config.min_height_m
    assert heights[-1] == pytest.approx(q.config.min_height_m, abs=0.03)
    assert not flags[0] and all(flags[-60:])
    for _ in range(30):
        q.step([0.0, 0.0, 0.5], 0.0, DT, rng)
    assert not q.at_altitude_limit and q.height_m > q.config.min_height_m + 0.1


def test_ceiling_stops_climb_and_is_reported():
    q, rng = make(0, height=2.5, uav=dict(max_height_m=3.0))
    heights = []
    for _ in range(150):
        q.step([0.0, 0.0, 1.0], 0.0, DT, rng)
        heights.append(q.height_m)
    assert max(heights) <= 3.0
    assert heights[-1] == pytest.approx(3.0, abs=0.03)
    assert q.at_altitude_limit


# --- mixer ----------------------------------------------------------------------------
wrench = st.tuples(
    st.floats(0.0, 25.0), st.floats(-2.0, 2.0), st.floats(-2.0, 2.0), st.floats(-0.5, 0.5)
)


@settings(max_examples=200, deadline=None)
@given(w=wrench)
def test_mixer_is_exact_when_feasible_and_always_within_limits(w):
    cfg = QuadrotorConfig()
    args = (cfg.arm_length_m, cfg.rotor_drag_ratio_m, cfg.min_rotor_thrust_n)
    f = np.array(quadrotor_mixer(w[0], w[1:], *args, cfg.max_rotor_thrust_n))
    assert np.all(f >= cfg.min_rotor_thrust_n) and np.all(f <= cfg.max_rotor_thrust_n)
    alloc = quadrotor_allocation(cfg.arm_length_m, cfg.rotor_drag_ratio_m)
    exact = np.linalg.solve(alloc, np.array(w))
    if np.all(exact >= cfg.min_rotor_thrust_n) and np.all(exact <= cfg.max_rotor_thrust_n):
        np.testing.assert_allclose(alloc @ f, w, atol=1e-9)


def test_mixer_gives_roll_pitch_priority_over_yaw_and_thrust():
    cfg = QuadrotorConfig()
    alloc = quadrotor_allocation(cfg.arm_length_m, cfg.rotor_drag_ratio_m)
    args = (cfg.arm_length_m, cfg.rotor_drag_ratio_m, 0.0, cfg.max_rotor_thrust_n)
    f = np.array(quadrotor_mixer(9.81, (0.2, -0.1, 5.0), *args))  # absurd yaw torque
    np.testing.assert_allclose((alloc @ f)[1:3], [0.2, -0.1], atol=1e-12)
    assert 0.0 < (alloc @ f)[3] < 5.0
    f = np.array(quadrotor_mixer(19.9, (0.3, 0.0, 0.0), *args))  # near full thrust
    np.testing.assert_allclose((alloc @ f)[1], 0.3, atol=1e-12)
    assert (alloc @ f)[0] < 19.9


# --- simulator and determinism ----------------------------------------------------------
UGV_POSES = np.array([[1.0, 0.5, 0.0], [-0.8, 1.0, 1.0], [0.2, -1.2, 2.0], [-1.0, -0.5, 3.0]])


def run_sim(seed: int, frames: int = 60, **uav):
    sim = Simulator(SimConfig(uav=UAVConfig(model="quadrotor", **uav)))
    sim.reset(np.random.default_rng(seed), [0.0, 0.0, 5.0], 0.3, UGV_POSES)
    frames_out = []
    for k in range(frames):
        rot_c0 = sim.uav.rotation
        sim.step([0.4 * math.sin(k / 10.0), 0.2, 0.1], 0.2, np.full((4, 2), 0.1))
        frame = sim.sense()
        np.testing.assert_allclose(
            sim.uav.rotation, rot_c0 @ exp_so3(sim.uav.omega_c * sim.dt), atol=1e-12
        )
        frames_out.append(frame)
    return sim, frames_out


def test_simulator_runs_the_quadrotor_end_to_end():
    sim, frames = run_sim(0)
    assert isinstance(sim.world.uav, BatchQuadrotorUAV)
    assert sim.uav.sensors is sim.config.sensors
    frame = frames[-1]
    assert len(frame.detections.pixels) == 4  # all four UGVs in view
    # Sonar and IMU read the quadrotor's state (noise: 1 cm + 2.56 cm quantum; 2.2°).
    rng_free = sim.uav.height_m / -sim.uav.rotation[2, 2]
    assert frame.sonar.valid and abs(frame.sonar.range_m - rng_free) < 0.06
    assert np.all(np.abs(frame.imu.attitude_rpy[:2] - sim.uav.attitude[:2]) < math.radians(10))
    np.testing.assert_allclose(frame.imu.gyro_radps, sim.uav.omega_c, atol=0.03)
    assert sim.uav.position[2] > 5.0 + 0.05  # it climbed at 0.1 m/s for 2 s
    # The true features agree with a projection through the quadrotor's pose.
    s, z, vis = sim.true_features()
    assert np.all(vis) and np.all(z > 0)


def test_same_seed_is_bit_identical_and_seeds_differ():
    a, fa = run_sim(5, frames=40)
    b, fb = run_sim(5, frames=40)
    c, _ = run_sim(6, frames=40)
    sa, sb, sc = a.uav.get_state(), b.uav.get_state(), c.uav.get_state()
    for k in sa:
        np.testing.assert_array_equal(sa[k], sb[k])
    for x, y in zip(fa, fb, strict=True):
        np.testing.assert_array_equal(x.detections.pixels, y.detections.pixels)
        assert x.sonar == y.sonar
    assert not np.array_equal(sa["position"], sc["position"])


def test_step_subdivides_any_dt():
    q1, r1 = make(3, **NO_GUSTS)
    q2, r2 = make(3, inner_rate_multiple=20, **NO_GUSTS)
    for _ in range(30):
        q1.step([0.5, 0.0, 0.0], 0.0, 0.05, r1)  # 200 Hz inner
        q2.step([0.5, 0.0, 0.0], 0.0, 0.05, r2)  # 400 Hz inner
    assert q1.velocity[0] == pytest.approx(0.5, abs=0.03)
    assert q2.velocity[0] == pytest.approx(0.5, abs=0.03)


# --- configuration ----------------------------------------------------------------------
NOT_NUMBERS = [math.nan, math.inf, True, "1.0", None]


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("mass_kg", 0.0),
        ("mass_kg", -1.0),
        ("arm_length_m", 0.0),
        ("rotor_time_constant_s", 0.0),
        ("max_tilt_rad", 0.0),
        ("max_tilt_rad", 1.5),
        ("max_thrust_n", 9.0),  # below the weight of 1 kg
        ("max_thrust_n", 25.0),  # above 4 × max_rotor_thrust_n
        ("min_thrust_n", 10.0),  # above the weight
        ("min_rotor_thrust_n", -0.1),
        ("drag_quadratic_ns2pm2", -0.1),
        ("gust_std_xy_mps", -1.0),
        ("gust_time_constant_s", 0.0),
        ("inner_rate_multiple", 0),
        ("inner_rate_multiple", 10.0),
        ("velocity_kp_ps", 0.0),
        ("velocity_ki_ps2", -1.0),
        ("attitude_kp_ps2", 0.0),
        ("reference_time_constant_s", 0.0),
        ("accel_noise_std_mps2", -0.1),
        *[("mass_kg", v) for v in NOT_NUMBERS],
        *[("attitude_kd_ps", v) for v in NOT_NUMBERS],
    ],
)
def test_quadrotor_config_errors_name_the_field(field, value):
    with pytest.raises(ValueError, match=re.escape(f"{field}={value!r}")):
        QuadrotorConfig(**{field: value})


@pytest.mark.parametrize(
    ("field", "value", "named"),
    [
        ("inertia_kgm2", (0.01, 0.0, 0.01), "inertia_kgm2[1]=0.0"),
        ("inertia_kgm2", (0.01, 0.01), "inertia_kgm2=(0.01, 0.01)"),
        ("inertia_kgm2", "abc", "inertia_kgm2='abc'"),
        ("drag_linear_nspm", (0.1, -0.1, 0.1), "drag_linear_nspm[1]=-0.1"),
        ("mean_wind_mps", (0.0, math.nan, 0.0), "mean_wind_mps[1]=nan"),
        ("mean_wind_mps", 3.0, "mean_wind_mps=3.0"),
        ("min_rotor_thrust_n", 5.0, "min_rotor_thrust_n=5.0"),
    ],
)
def test_quadrotor_config_vector_and_cross_field_errors(field, value, named):
    with pytest.raises(ValueError, match=re.escape(named)):
        QuadrotorConfig(**{field: value})


def test_uav_config_accepts_the_quadrotor_and_checks_its_type():
    cfg = UAVConfig(model="quadrotor", quadrotor=QuadrotorConfig(mass_kg=0.5, max_thrust_n=8.0))
    assert cfg.quadrotor.hover_thrust_n == pytest.approx(0.5 * GRAVITY_MPS2)
    assert UAVConfig().quadrotor == QuadrotorConfig()
    assert QuadrotorConfig(inertia_kgm2=[0.01, 0.01, 0.02]).inertia_kgm2 == (0.01, 0.01, 0.02)
    with pytest.raises(ValueError, match=re.escape("quadrotor={}")):
        UAVConfig(quadrotor={})
    with pytest.raises(ValueError, match=re.escape("model='quadcopter'")):
        UAVConfig(model="quadcopter")
    with pytest.raises(TypeError):
        QuadrotorConfig(mass=1.0)
    with pytest.raises(dataclasses.FrozenInstanceError):
        QuadrotorConfig().mass_kg = 2.0  # type: ignore[misc]
