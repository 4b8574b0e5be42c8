"""The simulator: UAV + ground world + sensors (uavugv_env.sim.simulator; design.md §2, §4)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from uavugv_env.sim.config import (
    CameraConfig,
    CircleObstacle,
    SimConfig,
    UAVConfig,
    WorldConfig,
)
from uavugv_env.sim.simulator import SensorFrame, Simulator

N = 4
POSES = np.array([[-0.8, -0.5, 0.3], [0.7, -0.4, 2.0], [0.2, 0.6, -1.2], [-0.3, 0.1, 3.0]])


def noisy_config() -> SimConfig:
    """Every noise source on: pixel noise, misses, clutter, UAV drift, sensors."""
    return SimConfig(
        num_ugvs=N,
        camera=CameraConfig(detection_prob=0.8, clutter_rate=1.5),
        uav=UAVConfig(drift_tilt_std_rad=0.03),
        world=WorldConfig(arena_half_size_m=4.0, obstacles=(CircleObstacle((1.5, 1.5), 0.3),)),
    )


def run(seed: int, steps: int = 300, config: SimConfig | None = None) -> list[SensorFrame]:
    sim = Simulator(config or noisy_config())
    sim.reset(np.random.default_rng(seed), [0.1, -0.2, 4.0], 0.2, POSES)
    cmd_rng = np.random.default_rng(1234)  # the command sequence: same for every run
    frames = []
    for _ in range(steps):
        sim.step(cmd_rng.normal(0, 0.3, 3), cmd_rng.normal(0, 0.2), cmd_rng.normal(0, 0.3, (N, 2)))
        frames.append(sim.sense())
    return frames


def flatten(frame: SensorFrame) -> dict[str, np.ndarray]:
    d = frame.detections
    return {
        "pixels": d.pixels,
        "features": d.features,
        "source": d.source,
        "sonar": np.array([frame.sonar.range_m, float(frame.sonar.valid)]),
        "imu_att": frame.imu.attitude_rpy,
        "imu_gyro": frame.imu.gyro_radps,
        "wheel": frame.wheel_increments,
        "odo_inc": frame.odometry_increments,
        "odo": frame.odometry_poses,
    }


def test_same_seed_same_commands_give_bit_identical_streams():
    a, b = run(7), run(7)
    assert len(a) == len(b) == 300
    n_det = 0
    n_clutter = 0
    for fa, fb in zip(a, b, strict=True):
        xa, xb = flatten(fa), flatten(fb)
        for key in xa:
            assert xa[key].shape == xb[key].shape, key
            np.testing.assert_array_equal(xa[key], xb[key], err_msg=key)
        n_det += len(fa.detections)
        n_clutter += int(np.sum(fa.detections.source == -1))
    # the run exercised the random detector
    assert n_clutter > 100 and n_det - n_clutter > 100


def test_different_seeds_give_different_streams():
    a, b = run(7, steps=30), run(8, steps=30)
    for key in ("sonar", "imu_att", "imu_gyro", "wheel", "odo", "pixels"):
        same = all(
            flatten(fa)[key].shape == flatten(fb)[key].shape
            and np.array_equal(flatten(fa)[key], flatten(fb)[key])
            for fa, fb in zip(a, b, strict=True)
        )
        assert not same, key


def test_ground_truth_is_seed_independent_without_drift():
    """Noise enters the sensors only: with no UAV drift the true motion is the same."""
    cfg = dataclasses.replace(noisy_config(), uav=UAVConfig())
    sims = []
    for seed in (1, 2):
        sim = Simulator(cfg)
        sim.reset(np.random.default_rng(seed), [0.0, 0.0, 4.0], 0.0, POSES)
        for _ in range(50):
            sim.step([0.1, 0.0, 0.0], 0.1, np.full((N, 2), 0.1))
            sim.sense()
        sims.append(sim)
    np.testing.assert_array_equal(sims[0].ground.poses, sims[1].ground.poses)
    np.testing.assert_array_equal(sims[0].uav.position, sims[1].uav.position)


def _snapshot(sim: Simulator):
    return (
        sim.uav.position,
        sim.uav.rotation,
        sim.uav.attitude,
        sim.ground.poses,
        sim.ground.wheel_angles.copy(),
        sim.ground.velocities,
        sim.time_s,
        sim.steps,
        sim.rng.bit_generator.state,
    )


@pytest.mark.parametrize(
    "uav_v, yaw_rate, ugv_u",
    [
        ([np.nan, 0.0, 0.0], 0.0, np.zeros((N, 2))),
        ([0.0, 0.0, np.inf], 0.0, np.zeros((N, 2))),
        ([0.0, 0.0], 0.0, np.zeros((N, 2))),
        (np.zeros((1, 3)), 0.0, np.zeros((N, 2))),
        ([0.0, 0.0, 0.0], float("nan"), np.zeros((N, 2))),
        ([0.0, 0.0, 0.0], float("inf"), np.zeros((N, 2))),
        ([0.0, 0.0, 0.0], 0.0, np.zeros((N + 1, 2))),
        ([0.0, 0.0, 0.0], 0.0, np.zeros((N, 3))),
        ([0.1, 0.0, 0.0], 0.0, np.array([[0.1, 0.0]] * (N - 1) + [[np.nan, 0.0]])),
    ],
)
def test_step_validates_and_a_failed_step_changes_nothing(uav_v, yaw_rate, ugv_u):
    sim = Simulator(noisy_config())
    sim.reset(np.random.default_rng(0), [0.0, 0.0, 4.0], 0.0, POSES)
    for _ in range(5):
        sim.step([0.2, 0.1, 0.0], 0.1, np.full((N, 2), 0.2))
        sim.sense()
    before = _snapshot(sim)
    with pytest.raises(ValueError):
        sim.step(uav_v, yaw_rate, ugv_u)
    after = _snapshot(sim)
    for x, y in zip(before[:6], after[:6], strict=True):
        np.testing.assert_array_equal(x, y)
    assert before[6:] == after[6:]


def test_reset_validates():
    sim = Simulator(noisy_config())
    with pytest.raises(ValueError):
        sim.reset(0, [0.0, 0.0, 4.0], 0.0, POSES)  # not a Generator
    with pytest.raises(ValueError):
        sim.reset(np.random.default_rng(0), [0.0, 0.0, 0.1], 0.0, POSES)  # below the floor
    with pytest.raises(ValueError):
        sim.reset(np.random.default_rng(0), [0.0, 0.0, 4.0], 0.0, POSES[:2])
    with pytest.raises(ValueError):
        sim.reset(np.random.default_rng(0), [0.0, 0.0, 4.0], 0.0, POSES * np.nan)


def test_step_advances_time_and_uav():
    sim = Simulator(SimConfig(num_ugvs=N))
    sim.reset(np.random.default_rng(0), [0.0, 0.0, 4.0], 0.0, POSES)
    for _ in range(30):
        sim.step([0.5, 0.0, 0.1], 0.0, np.zeros((N, 2)))
    assert sim.steps == 30
    assert sim.time_s == pytest.approx(1.0, abs=1e-12)
    assert sim.ground.time_s == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_allclose(sim.uav.position, [0.5, 0.0, 4.1], atol=1e-12)
    np.testing.assert_allclose(sim.ground.poses, POSES, atol=1e-12)  # zero commands


@settings(max_examples=30, deadline=None)
@given(
    h=st.floats(0.5, 15.0),
    yaw=st.floats(-math.pi, math.pi),
    th=st.floats(-math.pi, math.pi),
    x=st.floats(-3.0, 3.0),
    y=st.floats(-3.0, 3.0),
)
def test_true_features_of_ugv_straight_below_level_uav(h, yaw, th, x, y):
    sim = Simulator(SimConfig(num_ugvs=1))
    b = sim.config.ugv.offset_b_m
    axle = [x - b * math.cos(th), y - b * math.sin(th), th]  # its point B under the UAV
    sim.reset(np.random.default_rng(0), [x, y, h], yaw, [axle])
    s, z, vis = sim.true_features()
    np.testing.assert_allclose(s, [[0.0, 0.0]], atol=1e-9)
    assert z[0] == pytest.approx(h, rel=1e-12)
    assert vis[0]


def test_true_features_off_centre_known_answer():
    """Yaw 0: image-right is +x_W, image-down is -y_W, so a point 1 m east and 0.5 m north
    of the UAV at 2 m height has s = (0.5, -0.25)."""
    sim = Simulator(SimConfig(num_ugvs=1))
    b = sim.config.ugv.offset_b_m
    sim.reset(np.random.default_rng(0), [0.0, 0.0, 2.0], 0.0, [[1.0 - b, 0.5, 0.0]])
    s, z, vis = sim.true_features()
    np.testing.assert_allclose(s, [[0.5, -0.25]], atol=1e-12)
    assert z[0] == pytest.approx(2.0) and vis[0]


def test_noise_free_sensing_matches_truth():
    cfg = SimConfig(num_ugvs=N, camera=CameraConfig(pixel_noise_var_px2=0.0))
    cfg = dataclasses.replace(
        cfg,
        sensors=dataclasses.replace(
            cfg.sensors,
            sonar_noise_std_m=0.0,
            sonar_quantum_m=0.0,
            imu_attitude_noise_var_deg2=0.0,
            gyro_noise_std_radps=0.0,
            encoder_noise_std_rad=0.0,
        ),
    )
    sim = Simulator(cfg)
    sim.reset(np.random.default_rng(0), [0.0, 0.0, 3.0], 0.5, POSES)
    for _ in range(20):
        sim.step([0.1, -0.1, 0.05], 0.2, np.full((N, 2), 0.1))
        frame = sim.sense()
    assert frame.sonar.range_m == pytest.approx(sim.uav.position[2], abs=1e-12)
    np.testing.assert_allclose(frame.imu.attitude_rpy, sim.uav.attitude, atol=1e-12)
    np.testing.assert_allclose(frame.imu.gyro_radps, [0.0, 0.0, -0.2], atol=1e-9)
    s, _, vis = sim.true_features()
    assert vis.all() and len(frame.detections) == N
    order = np.argsort(frame.detections.source)
    np.testing.assert_array_equal(frame.detections.source[order], np.arange(N))
    np.testing.assert_allclose(frame.detections.features[order], s, atol=1e-12)
    np.testing.assert_allclose(frame.odometry_poses[:, :2], sim.ground.poses[:, :2], atol=2e-3)
