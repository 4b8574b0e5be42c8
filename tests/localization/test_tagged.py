"""The known-identity (tagged) estimator, the comparison case of the paper's Fig. 4."""

from __future__ import annotations

import numpy as np

from uavugv_env.localization import KnownIdentityEstimator, tagged_detections
from uavugv_env.localization.experiment import RandomMotionScenario, run_random_motion
from uavugv_env.sim.camera import Detections
from uavugv_env.sim.config import SimConfig


def test_tagged_detections_order_by_identity_and_drop_clutter():
    det = Detections(
        pixels=np.zeros((3, 2)),
        features=np.array([[0.1, 0.2], [0.3, 0.4], [0.5, 0.6]]),
        source=np.array([2, -1, 0]),
    )
    feats, vis = tagged_detections(det, 3)
    assert vis.tolist() == [True, False, True]
    np.testing.assert_array_equal(feats, [[0.5, 0.6], [0.0, 0.0], [0.1, 0.2]])


def test_known_identity_estimator_accuracy():
    """Position from back-projection, heading from odometry + the detections' motion."""
    scn = RandomMotionScenario(num_ugvs=4, duration_s=12.0, detection_prob=0.9)
    run = run_random_motion(scn, 3, tagged=True)
    w = run.times_s >= 4.0
    vis = run.truth_in_view[w]
    e = np.linalg.norm(run.tagged_xy - run.truth_xy, axis=2)[w][vis]
    assert np.sqrt(np.mean(e**2)) < 0.05
    h = np.abs(np.angle(np.exp(1j * (run.tagged_heading - run.truth_heading))))[w][vis]
    assert np.median(h) < 0.1 and np.percentile(h, 95) < 0.3
    # A raw back-projection at 4 m is off by ~5 cm per axis (median radial error ~6 cm);
    # the filter's median is lower (the IMU's common tilt error limits it).
    assert np.median(e) < 0.045


def test_known_identity_estimator_before_any_detection_is_finite():
    est_ = KnownIdentityEstimator.from_sim_config(SimConfig(num_ugvs=2))
    out = est_.update(
        np.zeros((2, 2)),
        [False, False],
        4.0,
        True,
        np.zeros(3),
        np.zeros(3),
        np.zeros((2, 3)),
        np.zeros(3),
    )
    assert np.all(np.isfinite(out.position_m)) and not out.assigned.any()
    out = est_.update(
        np.array([[0.1, 0.0], [0.0, 0.0]]),
        [True, False],
        4.0,
        True,
        np.zeros(3),
        np.zeros(3),
        np.zeros((2, 3)),
        np.zeros(3),
    )
    assert out.assigned.tolist() == [True, False]
    np.testing.assert_allclose(out.position_m[0], [0.4, 0.0], atol=1e-9)  # 0.1 · 4 m, x_Y = x_c
