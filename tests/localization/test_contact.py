"""Contact-aware prediction of :class:`RelativeLocalizer` (issue 14, item 2).

Two robots in contact push each other and a blocked robot's wheels slip; their odometry
cannot see either. The reported hypothesis of an identity in contact, or one that has
lost its detections for ``lost_track_misses`` frames in view, is predicted with the extra
random walk ``contact_slip_std_mps``, so it stays on its robot.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from uavugv_env.localization import LocalizerParams, RelativeLocalizer
from uavugv_env.localization.geometry import project_yaw_frame

HEIGHT = 4.0


def _pushed_run(params: LocalizerParams, seed: int = 0):
    """Two robots at 30 Hz: for 4 s robot 0 drives straight and robot 1 turns in place
    (distinct motions: identities lock); robot 0 then drives at robot 1 and, from contact
    on (axles 0.3 m apart), pushes it back for 3 s: both slide at 0.1 m/s while robot 0's
    odometry reports 0.25 m/s (its wheels slip) and robot 1's reports standing still;
    then robot 0 backs off and robot 1 turns in place.

    Returns (times, per-frame error of each identity's estimate against its own robot's
    point B (m), per-frame distance between the robots' axles (m), contact start (s)).
    """
    loc = RelativeLocalizer(2, np.random.default_rng(seed), params)
    dt, b = loc.dt, loc.b
    pose = np.array([[-1.5, 0.0, 0.0], [0.6, 0.0, 0.0]])
    frames = int(round(15.0 / dt))
    times, err, gap = np.empty(frames), np.empty((frames, 2)), np.empty(frames)
    contact = None
    for i in range(frames):
        t = i * dt
        if t < 4.0:
            odo = np.array([[0.15 * dt, 0.0, 0.0], [0.0, 0.0, math.pi / 4 * dt]])
            true = odo
        elif contact is None or t < contact + 3.0:
            odo = np.array([[0.25 * dt, 0.0, 0.0], [0.0, 0.0, 0.0]])
            true = odo
            if contact is None and pose[1, 0] - pose[0, 0] <= 0.3:
                contact = t
            if contact is not None:
                true = np.array([[0.1 * dt, 0.0, 0.0], [-0.1 * dt, 0.0, 0.0]])
        else:
            odo = np.array([[-0.2 * dt, 0.0, 0.0], [0.0, 0.0, 0.5 * dt]])
            true = odo
        c, s = np.cos(pose[:, 2]), np.sin(pose[:, 2])
        pose[:, 0] += c * true[:, 0] - s * true[:, 1]
        pose[:, 1] += s * true[:, 0] + c * true[:, 1]
        pose[:, 2] += true[:, 2]
        pb = pose[:, :2] + b * np.stack([np.cos(pose[:, 2]), np.sin(pose[:, 2])], 1)
        feats, _ = project_yaw_frame(pb, HEIGHT, 0.0, 0.0)
        est = loc.update(feats, HEIGHT, True, np.zeros(3), np.zeros(3), odo, np.zeros(3))
        times[i] = t
        err[i] = np.linalg.norm(est.position_m - pb, axis=1)
        gap[i] = np.hypot(*(pose[1, :2] - pose[0, :2]))
    return times, err, gap, contact


def test_pushed_robots_keep_their_identities():
    times, err, gap, contact = _pushed_run(LocalizerParams())
    assert contact is not None and gap.min() < 0.3  # the robots did touch
    after = times >= 1.0
    # Each identity stays on its own robot through the push and after it.
    assert err[after].max() < 0.05
    # Without the contact slip the same push loses both tracks (the test can fail).
    times, err_off, _, _ = _pushed_run(LocalizerParams(contact_slip_std_mps=0.0))
    assert err_off[times >= contact + 3.0].min(axis=0).max() > 0.1
    assert err_off[times >= 1.0].max() > 0.3


def _filter_with_leads(xy, misses=(0, 0, 0), **kw) -> RelativeLocalizer:
    loc = RelativeLocalizer(len(xy), np.random.default_rng(0), LocalizerParams(**kw))
    m = loc.m
    leads = np.arange(len(xy)) * m
    loc.alive[leads] = True
    loc.mean[leads, :2] = xy
    loc.misses[leads] = misses
    loc._leads = leads.copy()
    return loc


def test_contact_noise_known_answer():
    # Axles 0.29 m apart: within 2 · 0.15 + 0 = 0.30 m; the third robot is far.
    loc = _filter_with_leads(
        [[0.0, 0.0], [0.29, 0.0], [2.0, 0.0]],
        contact_slip_std_mps=0.2,
        contact_heading_slip_std_radps=0.5,
    )
    np.testing.assert_array_equal(loc.in_contact(), [True, True, False])
    q_pos, q_heading = loc._contact_noise()
    dt = loc.dt
    touched = np.zeros(3 * loc.m, dtype=bool)
    touched[[0, loc.m]] = True  # only the two leads, not their other hypotheses
    np.testing.assert_allclose(q_pos, loc._q_pos + 0.04 * dt * touched, rtol=1e-12)
    np.testing.assert_allclose(q_heading, loc._q_heading + 0.25 * dt * touched, rtol=1e-12)
    # 0.31 m apart is no contact: the scalar base noise is used; with a 5-cm margin it is.
    far = _filter_with_leads([[0.0, 0.0], [0.31, 0.0], [2.0, 0.0]], contact_slip_std_mps=0.2)
    assert not far.in_contact().any()
    assert far._contact_noise() == (far._q_pos, far._q_heading)
    np.testing.assert_array_equal(far.in_contact(0.05), [True, True, False])


@pytest.mark.parametrize(
    "misses, gap, lost",
    [
        ((0, 1, 0), 0.5, False),
        ((0, 2, 0), 0.5, True),
        ((0, 5, 0), 0.5, True),
        ((0, 5, 0), 0.8, True),
        ((0, 5, 0), 1.0, False),
    ],
)
def test_a_lead_that_lost_its_detections_near_another_gets_the_contact_slip(misses, gap, lost):
    # Lost (>= lost_track_misses misses in view) and within 2 · 0.15 + 0.6 = 0.9 m of
    # another identity: the contact slip; farther away a lost lead keeps the tight model.
    loc = _filter_with_leads([[0.0, 0.0], [gap, 0.0], [3.0, 0.0]], misses=misses)
    q_pos, _ = loc._contact_noise()
    extra = np.asarray(q_pos) - loc._q_pos
    expect = np.zeros(3 * loc.m)
    if lost:
        expect[loc.m] = LocalizerParams().contact_slip_std_mps ** 2 * loc.dt
    np.testing.assert_allclose(np.broadcast_to(extra, expect.shape), expect, atol=1e-15)


def test_contact_parameters_are_validated():
    with pytest.raises(ValueError, match="contact_slip_std_mps"):
        LocalizerParams(contact_slip_std_mps=-0.1)
    with pytest.raises(ValueError, match="contact_margin_m"):
        LocalizerParams(contact_margin_m=float("nan"))
    with pytest.raises(ValueError, match="lost_track_misses"):
        LocalizerParams(lost_track_misses=0)
