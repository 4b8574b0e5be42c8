"""The identity-reconstructing filter on the real simulator (uavugv_env.localization.filter).

Each run drives a :class:`~uavugv_env.sim.Simulator` with N UGVs in smooth random motion
(pulled towards the point below the UAV) at the paper's noise, and feeds every sensor
frame to the filter (:func:`uavugv_env.localization.experiment.run_random_motion`).
Identities are judged one-to-one with a 0.3 m gate (see ``matched_identity``).
"""

from __future__ import annotations

import numpy as np
import pytest

from uavugv_env.localization import LocalizerParams, RelativeLocalizer
from uavugv_env.localization.experiment import RandomMotionScenario, run_random_motion, summarize
from uavugv_env.localization.metrics import identity_correct
from uavugv_env.sim.config import SimConfig


def window(run, t0: float, t1: float) -> np.ndarray:
    return (run.times_s >= t0) & (run.times_s < t1)


def accuracy(run, t0: float, t1: float) -> float:
    c = identity_correct(run.est_xy, run.truth_xy, "assignment", gate_m=0.3)
    return float(c[window(run, t0, t1)].mean())


def errors(run, t0: float, t1: float) -> np.ndarray:
    """Position errors (m) of the UGVs in view over [t0, t1)."""
    w = window(run, t0, t1)
    e = np.linalg.norm(run.est_xy - run.truth_xy, axis=2)[w]
    return e[run.truth_in_view[w]]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_converges_and_locks_identities_under_random_motion(seed):
    run = run_random_motion(RandomMotionScenario(num_ugvs=4, duration_s=15.0), seed)
    assert accuracy(run, 10.0, 15.0) == 1.0
    e = errors(run, 10.0, 15.0)
    assert np.median(e) < 0.04 and np.sqrt(np.mean(e**2)) < 0.06
    # The heading (not observable from one detection) is recovered from the motion.
    herr = np.angle(np.exp(1j * (run.est_heading - run.truth_heading)))[window(run, 10.0, 15.0)]
    assert np.median(np.abs(herr)) < 0.1
    # Confidence is high once locked, and nobody is left unassigned.
    assert np.all(run.assigned[window(run, 10.0, 15.0)])
    assert np.median(run.confidence[window(run, 10.0, 15.0)]) > 0.9


def test_a_moving_and_turning_uav():
    """The frame Y moves and turns with the UAV; the estimates must follow it."""
    scn = RandomMotionScenario(
        num_ugvs=4,
        duration_s=15.0,
        height_m=3.5,
        uav_path="circle",
        uav_path_radius_m=0.4,
        uav_path_period_s=15.0,
        uav_yaw_rate_radps=0.2,
    )
    run = run_random_motion(scn, 0)
    assert accuracy(run, 8.0, 15.0) == 1.0
    assert np.median(errors(run, 8.0, 15.0)) < 0.04


def test_noisy_uav_velocity():
    """The UAV velocity the filter is given carries 5 cm/s of noise (and the filter is
    told so through ``uav_velocity_noise_std_mps``)."""
    scn = RandomMotionScenario(
        num_ugvs=4,
        duration_s=15.0,
        uav_path="circle",
        uav_path_radius_m=0.6,
        uav_path_period_s=10.0,
        uav_velocity_noise_std_mps=0.05,
    )
    params = LocalizerParams.from_sim_config(scn.sim_config(), uav_velocity_noise_std_mps=0.05)
    run = run_random_motion(scn, 1, params=params)
    assert accuracy(run, 8.0, 15.0) == 1.0
    assert np.median(errors(run, 8.0, 15.0)) < 0.04


@pytest.mark.parametrize("seed", [0, 1])
def test_stays_correct_under_misses_and_clutter(seed):
    scn = RandomMotionScenario(num_ugvs=4, duration_s=20.0, detection_prob=0.8, clutter_rate=2.0)
    run = run_random_motion(scn, seed)
    assert run.n_detections.max() > 4  # clutter was there
    # Not 1.0: robots in contact push each other (odometry cannot see it) and two
    # identities may swap for a second or so (seed 1, near t = 12 s); see the docs.
    assert accuracy(run, 10.0, 20.0) >= 0.95
    assert np.median(errors(run, 10.0, 20.0)) < 0.05


@pytest.mark.parametrize("seed", [0, 2, 3])
def test_relocks_after_a_forced_swap(seed):
    """At 8 s the filter's identities 0 and 1 are swapped (their whole hypothesis banks),
    a wrong lock with full confidence; the wrong pair's odometry then disagrees with the
    motion it follows, and the right hypotheses, re-seeded, win within a few seconds."""
    swap_frame = 240

    def swap(i, sim, loc):
        if i == swap_frame:
            loc.permute_identities([1, 0, 2, 3])

    run = run_random_motion(RandomMotionScenario(num_ugvs=4, duration_s=20.0), seed, perturb=swap)
    assert accuracy(run, 6.0, 8.0) == 1.0  # locked before the swap
    c = identity_correct(run.est_xy, run.truth_xy, "assignment", gate_m=0.3)
    assert not c[swap_frame, :2].any()  # the swap really is a wrong lock
    assert c[swap_frame, 2:].all()
    assert accuracy(run, 15.0, 20.0) == 1.0  # re-locked within 7 s, and it lasts


def test_robots_leaving_and_reentering_the_view():
    """After a 6 s lock the UAV flies 3 m away and back (12 s): every robot leaves the
    image for seconds, coasts on odometry, and is recognised when it comes back."""
    scn = RandomMotionScenario(
        num_ugvs=4,
        duration_s=25.0,
        uav_path="excursion",
        uav_path_radius_m=1.5,
        uav_path_period_s=12.0,
        uav_path_start_s=6.0,
    )
    run = run_random_motion(scn, 1)
    out_s = (~run.truth_in_view).sum(axis=0) / 30.0
    assert out_s.min() > 2.0  # every robot was out of view for a while
    assert run.truth_in_view[-60:].all()  # and is back at the end
    assert accuracy(run, 4.0, 6.0) == 1.0
    assert accuracy(run, 21.0, 25.0) == 1.0
    assert np.median(errors(run, 21.0, 25.0)) < 0.05


def test_single_ugv_among_clutter_and_more_detections_than_robots():
    scn = RandomMotionScenario(num_ugvs=1, duration_s=10.0, clutter_rate=5.0)
    run = run_random_motion(scn, 0)
    assert run.n_detections.max() >= 5
    assert accuracy(run, 4.0, 10.0) == 1.0
    assert np.median(errors(run, 4.0, 10.0)) < 0.05


def test_zero_detections_predict_only_and_stay_finite():
    """Blind frames: prediction only. Before any detection the output is a finite
    placeholder; after a lock, 1 s without detections keeps the odometry-driven estimate."""
    blind = range(300, 330)
    real = None

    def blindfold(i, sim, loc):
        nonlocal real
        if real is None:
            real = loc.update

            def update(features, *args):
                k = blindfold.frame
                return real(np.empty((0, 2)) if (k < 10 or k in blind) else features, *args)

            loc.update = update
        blindfold.frame = i

    blindfold.frame = 0
    run = run_random_motion(RandomMotionScenario(num_ugvs=3, duration_s=12.0), 0, perturb=blindfold)
    assert np.all(np.isfinite(run.est_xy)) and np.all(np.isfinite(run.est_heading))
    assert not run.assigned[:10].any() and np.all(run.confidence[:10] == 0.0)
    e = np.linalg.norm(run.est_xy - run.truth_xy, axis=2)
    assert e[blind.stop - 1].max() < 0.1  # 1 s of dead reckoning
    assert accuracy(run, 8.0, 10.0) == 1.0 and accuracy(run, 10.5, 12.0) == 1.0


def test_deterministic_per_seed_and_seeds_differ():
    scn = RandomMotionScenario(num_ugvs=3, duration_s=4.0, detection_prob=0.9, clutter_rate=1.0)
    a, b, c = (run_random_motion(scn, s) for s in (7, 7, 8))
    for name in ("est_xy", "est_heading", "confidence", "assigned"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert not np.array_equal(a.est_xy, c.est_xy)
    # The filter's own randomness matters too: same world, different filter generator.
    cfg = SimConfig(num_ugvs=2)
    feats = np.array([[0.1, 0.05], [-0.2, 0.1]])
    outs = []
    for s in (1, 1, 2):
        loc = RelativeLocalizer.from_sim_config(cfg, np.random.default_rng(s))
        loc.update(feats, 4.0, True, np.zeros(3), np.zeros(3), np.zeros((2, 3)), np.zeros(3))
        outs.append(loc.mean[loc.alive].copy())
    np.testing.assert_array_equal(outs[0], outs[1])
    assert not np.array_equal(outs[0], outs[2])


def test_estimate_fields_and_input_validation():
    cfg = SimConfig(num_ugvs=2)
    loc = RelativeLocalizer.from_sim_config(cfg, np.random.default_rng(0))
    args = (4.0, True, np.zeros(3), np.zeros(3), np.zeros((2, 3)), np.zeros(3))
    est = loc.update([[0.1, 0.05], [-0.2, 0.1], [0.3, -0.2]], *args)
    assert est.position_m.shape == (2, 2) and est.heading_rad.shape == (2,)
    assert est.covariance.shape == (2, 3, 3) and est.pose.shape == (2, 3)
    assert np.all((est.confidence >= 0) & (est.confidence <= 1))
    assert np.all(np.linalg.eigvalsh(est.covariance) > 0)
    assert set(est.detection_index.tolist()) <= {-1, 0, 1, 2}
    assert est.uav_height_m == pytest.approx(4.0)
    with pytest.raises(ValueError, match="odometry_increments"):
        loc.update(
            np.zeros((0, 2)), 4.0, True, np.zeros(3), np.zeros(3), np.zeros((3, 3)), np.zeros(3)
        )
    with pytest.raises(ValueError, match="features"):
        loc.update([[np.nan, 0.0]], *args)
    with pytest.raises(ValueError, match="uav_velocity_mps"):
        loc.update(np.zeros((0, 2)), *args[:-1], np.zeros(2))
    with pytest.raises(ValueError, match="perm"):
        loc.permute_identities([0, 0])
    with pytest.raises(ValueError, match="num_ugvs"):
        RelativeLocalizer(0, np.random.default_rng(0))
    with pytest.raises(ValueError, match="rng"):
        loc.reset(rng=0)  # type: ignore[arg-type]


def test_summary_reports_the_benchmark_metrics():
    run = run_random_motion(RandomMotionScenario(num_ugvs=2, duration_s=6.0), 0, tagged=True)
    s = summarize(run)
    assert s["time_to_lock_s"] < 6.0 and s["accuracy_after_lock"] == 1.0
    assert 0.0 < s["rmse_m"] < 0.06 and 0.0 <= s["ospa_m"] <= 0.5
    assert s["realtime_factor"] > 1.0
    assert 0.0 < s["tagged_rmse_m"] < 0.06
