"""Pinhole camera, image Jacobians and detector (uavugv_env.sim.camera; design.md §2)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats

from uavugv_env.sim.camera import Detections, PinholeCamera, image_jacobians
from uavugv_env.sim.config import CameraConfig
from uavugv_env.sim.geometry import camera_rotation, exp_so3, rot_z

CAM = PinholeCamera()
F, W, H = 272.94, 320, 240
CU, CV = 160.0, 120.0
MATH = settings(max_examples=60, deadline=None)

# --- strategies ---------------------------------------------------------------------

tilts = st.floats(-0.3, 0.3, allow_nan=False)
yaws = st.floats(-math.pi, math.pi, allow_nan=False)
heights = st.floats(1.0, 20.0, allow_nan=False)
coords = st.floats(-50.0, 50.0, allow_nan=False)


@st.composite
def poses(draw):
    """(cam_pos (3,), R_c (3, 3)) with |roll|, |pitch| <= 0.3 rad, height 1-20 m."""
    cam = np.array([draw(coords), draw(coords), draw(heights)])
    rot = camera_rotation(draw(tilts), draw(tilts), draw(yaws))
    return cam, rot


def pixels_strategy(n_min=1, n_max=6, margin=1.0):
    pix = st.tuples(st.floats(margin, W - margin), st.floats(margin, H - margin))
    return st.lists(pix, min_size=n_min, max_size=n_max).map(lambda p: np.array(p, dtype=float))


def ground_points_at_pixels(pixels, cam, rot):
    """Independent ray-plane intersection: the ground points imaged at ``pixels``."""
    s = np.column_stack([(pixels[:, 0] - CU) / F, (pixels[:, 1] - CV) / F, np.ones(len(pixels))])
    rays = s @ rot.T  # R_c ŝ in W
    t = -cam[2] / rays[:, 2]
    assert np.all(t > 0)
    return cam[None, :2] + t[:, None] * rays[:, :2], t


@st.composite
def scenes(draw, n_min=1, n_max=6):
    """A pose and ground points in view, with their true depths."""
    cam, rot = draw(poses())
    pix = draw(pixels_strategy(n_min, n_max))
    pts, depth = ground_points_at_pixels(pix, cam, rot)
    return cam, rot, pts, pix, depth


def vectors(n, bound):
    return st.lists(st.floats(-bound, bound, allow_nan=False), min_size=n, max_size=n).map(
        lambda v: np.array(v, dtype=float)
    )


# --- known answers ------------------------------------------------------------------


def test_default_intrinsics():
    assert CAM.f == F and CAM.width == W and CAM.height == H
    assert (CAM.cu, CAM.cv) == (CU, CV)


@pytest.mark.parametrize("yaw", [0.0, 0.7, -2.5, math.pi])
@pytest.mark.parametrize("h", [1.0, 4.5, 17.0])
def test_point_below_level_camera_hits_principal_point(yaw, h):
    cam = np.array([3.0, -2.0, h])
    rot = camera_rotation(0.0, 0.0, yaw)
    s, z = CAM.project([[3.0, -2.0]], cam, rot)
    np.testing.assert_allclose(s, [[0.0, 0.0]], atol=1e-14)
    np.testing.assert_allclose(z, [h], rtol=1e-14)
    np.testing.assert_allclose(CAM.project_pixels([[3.0, -2.0]], cam, rot), [[CU, CV]], atol=1e-12)


@pytest.mark.parametrize("yaw", [0.0, 0.4, -1.9])
@pytest.mark.parametrize("h", [2.0, 10.0])
def test_footprint_edges_and_corners_of_level_camera(yaw, h):
    """Offsets (±a, ±b) rotated by yaw map to the image border; a = h W/2f, b = h H/2f."""
    a, b = h * (W / 2) / F, h * (H / 2) / F
    cam = np.array([1.0, 2.0, h])
    rot = camera_rotation(0.0, 0.0, yaw)
    offsets = np.array(
        [[a, 0], [-a, 0], [0, b], [0, -b], [a, b], [-a, b], [a, -b], [-a, -b]], dtype=float
    )
    expected = np.array(
        [[W, CV], [0, CV], [CU, 0], [CU, H], [W, 0], [0, 0], [W, H], [0, H]], dtype=float
    )
    pts = cam[:2] + offsets @ rot_z(yaw)[:2, :2].T
    np.testing.assert_allclose(CAM.project_pixels(pts, cam, rot), expected, atol=1e-9)
    # footprint: corners in image order TL, TR, BR, BL; world +y is image-up at yaw 0
    corners = np.array([[-a, b], [a, b], [a, -b], [-a, -b]])
    fp = CAM.footprint(cam, rot)
    assert fp.shape == (4, 2)
    np.testing.assert_allclose(fp, cam[:2] + corners @ rot_z(yaw)[:2, :2].T, atol=1e-12)


@MATH
@given(poses())
def test_footprint_corners_project_to_image_corners(pose):
    cam, rot = pose
    fp = CAM.footprint(cam, rot)
    pix = CAM.project_pixels(fp, cam, rot)
    np.testing.assert_allclose(pix, [[0, 0], [W, 0], [W, H], [0, H]], atol=1e-8)


def test_footprint_raises_past_horizon():
    rot = camera_rotation(0.0, 1.2, 0.0)  # optical axis 1.2 rad from vertical
    with pytest.raises(ValueError, match="footprint"):
        CAM.footprint(np.array([0.0, 0.0, 5.0]), rot)


def test_image_axes_directions_level_camera():
    cam = np.array([0.0, 0.0, 5.0])
    rot = camera_rotation()
    (u_x, v_x), (u_y, v_y) = CAM.project_pixels([[1.0, 0.0], [0.0, 1.0]], cam, rot)
    assert u_x > CU and abs(v_x - CV) < 1e-12  # +x world -> image right
    assert v_y < CV and abs(u_y - CU) < 1e-12  # +y world -> image up (camera y = -world y)
    # yaw = +90°: camera x axis is world +y, so +y is image-right and +x is image-down
    rot90 = camera_rotation(0.0, 0.0, math.pi / 2)
    (u_x, v_x), (u_y, v_y) = CAM.project_pixels([[1.0, 0.0], [0.0, 1.0]], cam, rot90)
    assert u_y > CU and abs(v_y - CV) < 1e-9
    assert v_x > CV and abs(u_x - CU) < 1e-9


def test_known_pixel_value():
    # 1 m east of nadir at 4 m: s1 = 1/4, u = f/4 + cu
    pix = CAM.project_pixels([[1.0, 0.5]], np.array([0.0, 0.0, 4.0]), camera_rotation())
    np.testing.assert_allclose(pix, [[F / 4 + CU, -F / 8 + CV]], rtol=1e-14)


def test_in_view_inside_outside_and_behind():
    h = 5.0
    cam = np.array([0.0, 0.0, h])
    rot = camera_rotation(0.0, 0.0, 0.3)
    a, b = h * (W / 2) / F, h * (H / 2) / F
    local = np.array(
        [
            [0, 0],
            [0.9 * a, 0.9 * b],
            [-0.9 * a, 0.5 * b],
            [1.1 * a, 0],
            [0, -1.1 * b],
            [5 * a, 5 * b],
        ]
    )
    pts = local @ rot_z(0.3)[:2, :2].T
    np.testing.assert_array_equal(
        CAM.in_view(pts, cam, rot), [True, True, True, False, False, False]
    )
    # points above the camera are behind it (negative depth), even on the optical axis line
    behind = np.array([[0.0, 0.0, 2 * h], [0.1, 0.1, h + 1.0]])
    _, z = CAM.project(behind, cam, rot)
    assert np.all(z < 0)
    np.testing.assert_array_equal(CAM.in_view(behind, cam, rot), [False, False])
    assert np.all(np.isnan(CAM.project(behind, cam, rot)[0]))


def test_principal_point_offset_is_used():
    cam_model = PinholeCamera(CameraConfig(cu_px=100.0, cv_px=50.0))
    pix = cam_model.project_pixels([[0.0, 0.0]], np.array([0.0, 0.0, 3.0]), camera_rotation())
    np.testing.assert_allclose(pix, [[100.0, 50.0]], atol=1e-12)


# --- projection, back-projection, depths --------------------------------------------


@MATH
@given(scenes())
def test_project_matches_independent_model(scene):
    cam, rot, pts, pix, depth = scene
    s, z = CAM.project(pts, cam, rot)
    np.testing.assert_allclose(z, depth, rtol=1e-10)
    np.testing.assert_allclose(CAM.features_to_pixels(s), pix, atol=1e-8)
    assert np.all(CAM.in_view(pts, cam, rot))
    xc = CAM.to_camera_frame(pts, cam, rot)
    np.testing.assert_allclose(xc, (np.column_stack([pts, np.zeros(len(pts))]) - cam) @ rot)


@MATH
@given(scenes())
def test_back_project_inverts_project(scene):
    cam, rot, pts, pix, _ = scene
    s, _ = CAM.project(pts, cam, rot)
    np.testing.assert_allclose(CAM.back_project(s, cam, rot), pts, atol=1e-9, rtol=1e-10)
    feats = CAM.pixels_to_features(pix)
    s2, _ = CAM.project(CAM.back_project(feats, cam, rot), cam, rot)
    np.testing.assert_allclose(s2, feats, atol=1e-12)


@MATH
@given(scenes())
def test_ground_depths_equal_true_depths(scene):
    cam, rot, pts, _, depth = scene
    s, z = CAM.project(pts, cam, rot)
    np.testing.assert_allclose(CAM.ground_depths(s, cam[2], rot), z, rtol=1e-10)
    np.testing.assert_allclose(z, depth, rtol=1e-10)


def test_ground_depths_inf_for_rays_not_pointing_down():
    rot = camera_rotation(0.0, 1.2, 0.0)
    # pitch tilts the optical axis in the camera x-z plane: rays along -x and +x
    # of the image then point down and above the horizon
    feats = np.array([[0.0, 0.0], [-3.0, 0.0], [3.0, 0.0]])
    rays = np.column_stack([feats, np.ones(3)]) @ rot.T
    d = CAM.ground_depths(feats, 5.0, rot)
    for ray, depth in zip(rays, d, strict=True):
        if ray[2] < 0:
            assert np.isfinite(depth) and depth > 0
            assert abs(depth * ray[2] + 5.0) < 1e-12
        else:
            assert depth == np.inf
    assert np.isinf(d).any() and np.isfinite(d).any()


@MATH
@given(pixels_strategy(1, 10, margin=-50.0))
def test_pixels_features_inverse(pix):
    s = CAM.pixels_to_features(pix)
    np.testing.assert_allclose(CAM.features_to_pixels(s), pix, atol=1e-12)
    np.testing.assert_allclose(s, (pix - [CU, CV]) / F, rtol=1e-15)


def test_pixels_in_image_is_closed_rectangle():
    pix = np.array([[0, 0], [W, H], [-1e-9, 5], [5, H + 1e-9], [np.nan, 3], [160, 120]])
    np.testing.assert_array_equal(CAM.pixels_in_image(pix), [True, True, False, False, False, True])


def test_bad_point_shape_raises():
    with pytest.raises(ValueError, match="shape"):
        CAM.project(np.zeros((3, 4)), np.array([0, 0, 1.0]), camera_rotation())


# --- Jacobians vs finite differences -------------------------------------------------

STEP = 1e-5


def _features(pts, cam, rot):
    return CAM.project(pts, cam, rot)[0]


def _fd(func):
    return (func(STEP) - func(-STEP)) / (2 * STEP)


def _close(fd, an):
    scale = max(1.0, float(np.abs(an).max()))
    np.testing.assert_allclose(fd, an, rtol=1e-6, atol=1e-6 * scale)


@settings(max_examples=80, deadline=None)
@given(scenes(1, 5), vectors(3, 3.0), vectors(3, 1.0), st.data())
def test_jacobians_match_finite_differences(scene, v_c, omega, data):
    cam, rot, pts, _, _ = scene
    n = len(pts)
    v_g = data.draw(vectors(2 * n, 2.0)).reshape(n, 2)
    j_c, j_g, j_w = CAM.jacobians(pts, cam, rot)
    assert j_c.shape == (n, 2, 3) and j_g.shape == (n, 2, 2) and j_w.shape == (n, 2, 3)

    fd_c = _fd(lambda h: _features(pts, cam + h * v_c, rot))
    fd_w = _fd(lambda h: _features(pts, cam, rot @ exp_so3(h * omega)))
    fd_g = _fd(lambda h: _features(pts + h * v_g, cam, rot))
    fd_all = _fd(lambda h: _features(pts + h * v_g, cam + h * v_c, rot @ exp_so3(h * omega)))

    an_c = j_c @ v_c
    an_w = j_w @ omega
    an_g = np.einsum("nij,nj->ni", j_g, v_g)
    _close(fd_c, an_c)
    _close(fd_w, an_w)
    _close(fd_g, an_g)
    _close(fd_all, an_c + an_w + an_g)


@MATH
@given(scenes(1, 6))
def test_image_jacobians_from_features_equal_point_jacobians(scene):
    cam, rot, pts, _, _ = scene
    s, z = CAM.project(pts, cam, rot)
    for a, b in zip(image_jacobians(s, z, rot), CAM.jacobians(pts, cam, rot), strict=True):
        np.testing.assert_array_equal(a, b)
    # and from sensor-side depths (height + attitude) they agree to rounding
    z2 = CAM.ground_depths(s, cam[2], rot)
    for a, b in zip(image_jacobians(s, z2, rot), CAM.jacobians(pts, cam, rot), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-12)


def test_jacobian_known_values_at_hover():
    """Level camera, yaw 0: R_c^T = diag(1,-1,-1), so J^c = -(1/z)[[1,0,s1],[0,-1,s2]]."""
    h = 4.0
    pts = np.array([[1.0, 2.0]])
    j_c, j_g, j_w = CAM.jacobians(pts, np.array([0.0, 0.0, h]), camera_rotation())
    s1, s2 = 0.25, -0.5
    np.testing.assert_allclose(j_c[0], -np.array([[1, 0, s1], [0, -1, s2]]) / h, atol=1e-15)
    np.testing.assert_allclose(j_g[0], np.array([[1, 0], [0, -1]]) / h, atol=1e-15)
    np.testing.assert_allclose(
        j_w[0], [[s1 * s2, -(1 + s1**2), s2], [1 + s2**2, -s1 * s2, -s1]], atol=1e-15
    )


def test_jacobians_vectorized_rows_equal_single_point():
    rng = np.random.default_rng(3)
    cam = np.array([0.5, -1.0, 6.0])
    rot = camera_rotation(0.1, -0.2, 2.0)
    pix = rng.uniform([10, 10], [W - 10, H - 10], size=(7, 2))
    pts, _ = ground_points_at_pixels(pix, cam, rot)
    full = CAM.jacobians(pts, cam, rot)
    for k in range(7):
        one = CAM.jacobians(pts[k : k + 1], cam, rot)
        for a, b in zip(full, one, strict=True):
            np.testing.assert_allclose(a[k : k + 1], b, rtol=1e-15, atol=1e-15)


# --- detector -----------------------------------------------------------------------

POSE = (np.array([0.0, 0.0, 6.0]), camera_rotation(0.05, -0.04, 0.8))


def _points_at(pix):
    pts, _ = ground_points_at_pixels(np.asarray(pix, dtype=float), *POSE)
    return pts


# five well-separated UGVs inside the image, one far outside, one behind (above) the camera
VISIBLE_PIX = [[40, 40], [280, 50], [160, 120], [60, 200], [270, 210]]
VISIBLE = _points_at(VISIBLE_PIX)
OUTSIDE = np.array([[60.0, 60.0]])


def _run(cfg, points, frames, seed=0):
    cam = PinholeCamera(cfg)
    rng = np.random.default_rng(seed)
    return cam, [cam.detect(points, *POSE, rng) for _ in range(frames)]


def test_detection_fields_consistent():
    cam, dets = _run(CameraConfig(detection_prob=0.7, clutter_rate=2.0), VISIBLE, 50)
    for d in dets:
        assert isinstance(d, Detections)
        m = len(d)
        assert d.pixels.shape == (m, 2) and d.features.shape == (m, 2) and d.source.shape == (m,)
        np.testing.assert_allclose(d.features, cam.pixels_to_features(d.pixels), atol=1e-15)
        assert np.all((d.source >= -1) & (d.source < len(VISIBLE)))
        real = d.source[d.source >= 0]
        assert len(np.unique(real)) == len(real)  # at most one detection per UGV


def test_pixel_noise_variance():
    var = 10.0
    frames = 2000
    cam, dets = _run(CameraConfig(pixel_noise_var_px2=var), VISIBLE, frames, seed=1)
    true = cam.project_pixels(VISIBLE, *POSE)
    res = []
    for d in dets:
        assert len(d) == len(VISIBLE)  # p_D = 1, no clutter: every UGV, once
        np.testing.assert_array_equal(np.sort(d.source), np.arange(len(VISIBLE)))
        res.append(d.pixels - true[d.source])
    res = np.concatenate(res)  # (frames * 5, 2)
    n = res.size
    # known zero mean: sum of squares / var ~ chi2(n)
    ss = float(np.sum(res**2)) / var
    lo, hi = stats.chi2.ppf([1e-6, 1 - 1e-6], n)
    assert lo < ss < hi, (ss / n, var)
    # per axis also within ±5 %, mean ≈ 0, axes uncorrelated
    for axis in range(2):
        assert abs(np.var(res[:, axis]) / var - 1) < 0.05
        assert abs(res[:, axis].mean()) < 5 * math.sqrt(var / len(res))
    assert abs(np.corrcoef(res.T)[0, 1]) < 5 / math.sqrt(len(res))


def test_zero_pixel_noise_gives_exact_pixels():
    cam, dets = _run(CameraConfig(pixel_noise_var_px2=0.0), VISIBLE, 5)
    true = cam.project_pixels(VISIBLE, *POSE)
    for d in dets:
        np.testing.assert_allclose(d.pixels, true[d.source], atol=1e-12)


def test_detection_probability():
    p = 0.7
    frames = 2000
    _, dets = _run(CameraConfig(detection_prob=p), VISIBLE, frames, seed=2)
    counts = np.zeros(len(VISIBLE))
    for d in dets:
        assert np.all(d.source >= 0)
        counts[d.source] += 1
    trials = frames * len(VISIBLE)
    se = math.sqrt(p * (1 - p) / trials)
    assert abs(counts.sum() / trials - p) < 4 * se
    se1 = math.sqrt(p * (1 - p) / frames)
    assert np.all(np.abs(counts / frames - p) < 4.5 * se1), counts / frames


@pytest.mark.parametrize("p", [0.0, 1.0])
def test_detection_probability_extremes(p):
    _, dets = _run(CameraConfig(detection_prob=p), VISIBLE, 30)
    assert all(len(d) == (len(VISIBLE) if p == 1.0 else 0) for d in dets)


def test_clutter_is_poisson_and_uniform():
    lam = 3.0
    frames = 4000
    no_points = np.zeros((0, 2))
    _, dets = _run(CameraConfig(clutter_rate=lam), no_points, frames, seed=3)
    counts = np.array([len(d) for d in dets])
    assert all(np.all(d.source == -1) for d in dets)
    assert abs(counts.mean() - lam) < 4 * math.sqrt(lam / frames)
    # Var of the sample variance of a Poisson: (mu4 - sigma^4)/n = (lam + 2 lam^2)/n
    assert abs(counts.var(ddof=1) - lam) < 4 * math.sqrt((lam + 2 * lam**2) / frames)
    # the count distribution matches Poisson(lam) (chi-square over 0..8, 9+)
    k = np.arange(9)
    expected = np.append(stats.poisson.pmf(k, lam), stats.poisson.sf(8, lam)) * frames
    observed = np.append(np.bincount(counts, minlength=9)[:9], np.sum(counts > 8))
    assert stats.chisquare(observed, expected).pvalue > 1e-5
    pix = np.concatenate([d.pixels for d in dets])
    assert np.all((pix >= 0) & (pix <= [W, H]))
    m = len(pix)
    np.testing.assert_allclose(pix.mean(axis=0), [W / 2, H / 2], atol=4.5 * W / math.sqrt(12 * m))
    assert stats.kstest(pix[:, 0] / W, "uniform").pvalue > 1e-5
    assert stats.kstest(pix[:, 1] / H, "uniform").pvalue > 1e-5


def test_no_clutter_when_rate_zero():
    _, dets = _run(CameraConfig(clutter_rate=0.0, detection_prob=0.5), VISIBLE, 200)
    assert all(np.all(d.source >= 0) for d in dets)


def test_points_out_of_view_are_never_detected():
    cam_pos, rot = POSE
    outside_pts = _points_at([[-30, 100], [350, 100], [160, -40], [160, 260]])
    behind = np.array([[0.0, 0.0, 12.0]])  # above the camera
    far = np.array([[500.0, 500.0, 0.0]])
    pts = np.concatenate(
        [
            np.column_stack([VISIBLE, np.zeros(5)]),
            np.column_stack([outside_pts, np.zeros(4)]),
            behind,
            far,
        ]
    )
    cam = PinholeCamera(CameraConfig(clutter_rate=1.0, pixel_noise_var_px2=25.0))
    assert cam.in_view(pts, cam_pos, rot).tolist() == [True] * 5 + [False] * 6
    rng = np.random.default_rng(4)
    seen = set()
    for _ in range(500):
        d = cam.detect(pts, cam_pos, rot, rng)
        seen.update(d.source.tolist())
        assert np.all(d.source < 5)
        assert np.all(np.isfinite(d.pixels))
    assert seen == {-1, 0, 1, 2, 3, 4}


def test_source_points_to_the_right_ugv():
    var = 10.0
    cam, dets = _run(CameraConfig(pixel_noise_var_px2=var, detection_prob=0.8), VISIBLE, 1000, 5)
    true = cam.project_pixels(VISIBLE, *POSE)
    sigma = math.sqrt(var)
    for d in dets:
        real = d.source >= 0
        dist = np.linalg.norm(d.pixels[real] - true[d.source[real]], axis=1)
        assert np.all(dist < 7 * sigma)
        # and it is the nearest true pixel (UGVs are far apart compared with sigma)
        nearest = np.argmin(
            np.linalg.norm(d.pixels[real][:, None, :] - true[None, :, :], axis=2), axis=1
        )
        np.testing.assert_array_equal(nearest, d.source[real])


def test_order_carries_no_identity():
    frames = 3000
    n = len(VISIBLE)
    _, dets = _run(CameraConfig(), VISIBLE, frames, seed=6)
    first = np.array([d.source[0] for d in dets])
    counts = np.bincount(first, minlength=n)
    assert stats.chisquare(counts).pvalue > 1e-5, counts
    # each position is uniform too, and the identity order is rare (1/n!)
    last = np.bincount([d.source[-1] for d in dets], minlength=n)
    assert stats.chisquare(last).pvalue > 1e-5, last
    sorted_frac = np.mean([np.all(np.diff(d.source) > 0) for d in dets])
    assert sorted_frac < 0.05
    # clutter is mixed in too: with clutter, it is not always at the end
    _, dets = _run(CameraConfig(clutter_rate=2.0), VISIBLE, 500, seed=7)
    first_is_clutter = np.mean([d.source[0] == -1 for d in dets if len(d)])
    assert 0.05 < first_is_clutter < 0.6


def test_detect_is_deterministic_per_seed():
    cfg = CameraConfig(detection_prob=0.7, clutter_rate=2.0)
    pts = np.concatenate([VISIBLE, OUTSIDE])
    a = _run(cfg, pts, 20, seed=11)[1]
    b = _run(cfg, pts, 20, seed=11)[1]
    c = _run(cfg, pts, 20, seed=12)[1]
    for da, db in zip(a, b, strict=True):
        assert np.array_equal(da.pixels, db.pixels)
        assert np.array_equal(da.features, db.features)
        assert np.array_equal(da.source, db.source)
    differ = any(
        da.pixels.shape != dc.pixels.shape or not np.array_equal(da.pixels, dc.pixels)
        for da, dc in zip(a, c, strict=True)
    )
    assert differ


def test_detect_does_not_mutate_inputs():
    pts = VISIBLE.copy()
    cam_pos, rot = POSE[0].copy(), POSE[1].copy()
    PinholeCamera(CameraConfig(clutter_rate=1.0)).detect(
        pts, cam_pos, rot, np.random.default_rng(0)
    )
    np.testing.assert_array_equal(pts, VISIBLE)
    np.testing.assert_array_equal(cam_pos, POSE[0])
    np.testing.assert_array_equal(rot, POSE[1])
