"""The ``"image"`` rasterizer (uavugv_env.envs.image): the compiled batch against a readable
numpy reference, pixel for pixel."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from uavugv_env.envs import _image_kernels
from uavugv_env.envs.image import (
    FLOOR_VALUE,
    OBSTACLE_VALUE,
    PARALLEL_MIN_WORLDS,
    UGV_VALUE,
    _grid_axes,
    _packed_obstacles,
    render_camera_image,
    render_camera_images,
)
from uavugv_env.sim.camera import PinholeCamera
from uavugv_env.sim.config import CameraConfig, CircleObstacle, PolygonObstacle
from uavugv_env.sim.geometry import camera_rotation

CAM = PinholeCamera()
CAM_OFFSET = PinholeCamera(
    CameraConfig(width_px=200, height_px=150, focal_px=130.0, cu_px=80.0, cv_px=90.0)
)
MATH = settings(max_examples=60, deadline=None)


# --- the reference ------------------------------------------------------------------


def reference_image(camera, cam_pos, rot_c, ugv_points, radius, obstacles, shape):
    """The module docstring's picture, written out in numpy over every pixel.

    It is the pre-batch ``render_camera_image`` with its three matrix products
    (``s @ R[2, :2]``, ``[s, 1] @ R^T``, ``(p - x_c) @ R``) spelled out in the docstring's
    order: BLAS may fuse multiply-adds there, and then the last bit of a ground point
    depends on the CPU.
    """
    h, w = shape
    u = (np.arange(w) + 0.5) * camera.width / w
    v = (np.arange(h) + 0.5) * camera.height / h
    uu, vv = np.meshgrid(u, v)
    s = camera.pixels_to_features(np.stack([uu.ravel(), vv.ravel()], axis=1))
    r = np.asarray(rot_c, dtype=float)
    c = np.asarray(cam_pos, dtype=float)
    s1, s2 = s[:, 0], s[:, 1]
    down = r[2, 0] * s1 + r[2, 1] * s2 + r[2, 2]
    hits = down < 0
    ground = np.full((s.shape[0], 2), np.nan)
    z = -c[2] / down[hits]
    ground[hits, 0] = c[0] + z * (s1[hits] * r[0, 0] + s2[hits] * r[0, 1] + r[0, 2])
    ground[hits, 1] = c[1] + z * (s1[hits] * r[1, 0] + s2[hits] * r[1, 1] + r[1, 2])
    img = np.where(hits, FLOOR_VALUE, 0).astype(np.uint8)
    for ob in obstacles:
        inside = np.zeros(s.shape[0], dtype=bool)
        inside[hits] = ob.signed_distance(ground[hits]) <= 0.0
        img[inside] = OBSTACLE_VALUE
    img = img.reshape(h, w)
    ground = ground.reshape(h, w, 2)
    pts = np.asarray(ugv_points, dtype=float).reshape(-1, 2)
    d = np.concatenate([pts, np.zeros((pts.shape[0], 1))], axis=1) - c
    xc = np.stack([d[:, 0] * r[0, k] + d[:, 1] * r[1, k] + d[:, 2] * r[2, k] for k in range(3)], 1)
    zc = xc[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        pix = camera.features_to_pixels(np.where(zc[:, None] > 0, xc[:, :2] / zc[:, None], np.nan))
        gx = pix[:, 0] * w / camera.width - 0.5
        gy = pix[:, 1] * h / camera.height - 0.5
        reach = 2.0 * camera.f * radius / zc * max(w / camera.width, h / camera.height) + 2.0
    for k in np.flatnonzero((zc > 0) & np.isfinite(gx) & np.isfinite(gy)):
        x0, x1 = max(int(gx[k] - reach[k]), 0), min(int(gx[k] + reach[k]) + 2, w)
        y0, y1 = max(int(gy[k] - reach[k]), 0), min(int(gy[k] + reach[k]) + 2, h)
        if x0 >= x1 or y0 >= y1:
            continue
        patch = ground[y0:y1, x0:x1]
        d2 = (patch[..., 0] - pts[k, 0]) ** 2 + (patch[..., 1] - pts[k, 1]) ** 2
        img[y0:y1, x0:x1][d2 <= radius**2] = UGV_VALUE
    return img.reshape(h, w, 1)


def matmul_image(camera, cam_pos, r, ugv_points, radius, obstacles, shape):
    """The pre-batch ``render_camera_image`` as it was (with its BLAS matrix products)."""
    h, w = shape
    u = (np.arange(w) + 0.5) * camera.width / w
    v = (np.arange(h) + 0.5) * camera.height / h
    uu, vv = np.meshgrid(u, v)
    s = camera.pixels_to_features(np.stack([uu.ravel(), vv.ravel()], axis=1))
    hits = s @ r[2, :2] + r[2, 2] < 0
    ground = np.full((s.shape[0], 2), np.nan)
    ground[hits] = camera.back_project(s[hits], cam_pos, r)
    img = np.where(hits, FLOOR_VALUE, 0).astype(np.uint8)
    for ob in obstacles:
        inside = np.zeros(s.shape[0], dtype=bool)
        inside[hits] = ob.signed_distance(ground[hits]) <= 0.0
        img[inside] = OBSTACLE_VALUE
    img = img.reshape(h, w)
    ground = ground.reshape(h, w, 2)
    pts = np.asarray(ugv_points, dtype=float).reshape(-1, 2)
    sc, z = camera.project(pts, cam_pos, r)
    pix = camera.features_to_pixels(sc)
    gx = pix[:, 0] * w / camera.width - 0.5
    gy = pix[:, 1] * h / camera.height - 0.5
    with np.errstate(divide="ignore", invalid="ignore"):
        reach = 2.0 * camera.f * radius / z * max(w / camera.width, h / camera.height) + 2.0
    for k in np.flatnonzero((z > 0) & np.isfinite(gx) & np.isfinite(gy)):
        x0, x1 = max(int(gx[k] - reach[k]), 0), min(int(gx[k] + reach[k]) + 2, w)
        y0, y1 = max(int(gy[k] - reach[k]), 0), min(int(gy[k] + reach[k]) + 2, h)
        if x0 >= x1 or y0 >= y1:
            continue
        patch = ground[y0:y1, x0:x1]
        d2 = (patch[..., 0] - pts[k, 0]) ** 2 + (patch[..., 1] - pts[k, 1]) ** 2
        img[y0:y1, x0:x1][d2 <= radius**2] = UGV_VALUE
    return img.reshape(h, w, 1)


# --- strategies ---------------------------------------------------------------------

unit = st.floats(0.0, 1.0, allow_nan=False)


@st.composite
def obstacle(draw, centre):
    cx, cy = centre[0] + draw(st.floats(-6, 6)), centre[1] + draw(st.floats(-6, 6))
    size = draw(st.floats(0.05, 4.0))
    if draw(st.booleans()):
        return CircleObstacle(center=(cx, cy), radius=size)
    n = draw(st.integers(3, 9))
    angles = np.sort(np.array([draw(unit) for _ in range(n)]) * 2 * math.pi)
    angles = np.unique(np.round(angles, 3))
    if angles.size < 3:
        angles = np.array([0.0, 2.0, 4.0])
    stretch = draw(st.floats(0.2, 1.0))
    verts = [(cx + size * math.cos(a), cy + stretch * size * math.sin(a)) for a in angles]
    try:
        return PolygonObstacle(vertices=tuple(verts))
    except ValueError:  # nearly collinear draws
        return CircleObstacle(center=(cx, cy), radius=size)


@st.composite
def world(draw, tilt_max=1.4):
    """(cam_pos, R_c, points (N, 2), obstacles): tilted cameras (some past the horizon),
    UGVs in and out of the view, circles and polygons."""
    cam = np.array([draw(st.floats(-30, 30)), draw(st.floats(-30, 30)), draw(st.floats(0.3, 25))])
    tilt = st.floats(-tilt_max, tilt_max, allow_nan=False)
    rot = camera_rotation(draw(tilt), draw(tilt), draw(st.floats(-math.pi, math.pi)))
    n = draw(st.integers(0, 6))
    spread = draw(st.floats(0.5, 2.0)) * cam[2]
    pts = np.array(
        [
            [cam[0] + draw(st.floats(-spread, spread)), cam[1] + draw(st.floats(-spread, spread))]
            for _ in range(n)
        ]
    ).reshape(n, 2)
    obs = tuple(draw(obstacle(cam)) for _ in range(draw(st.integers(0, 3))))
    return cam, rot, pts, obs


@st.composite
def batches(draw):
    b = draw(st.integers(1, 4))
    worlds = [draw(world()) for _ in range(b)]
    n = max(wd[2].shape[0] for wd in worlds)
    # Pad every world to N points (the padding is far away; the reference sees it too).
    pts = np.stack(
        [np.concatenate([wd[2], np.full((n - wd[2].shape[0], 2), 1e4)]) for wd in worlds]
    )
    return worlds, pts


shapes = st.tuples(st.integers(5, 90), st.integers(5, 90))


# --- equivalence --------------------------------------------------------------------


@MATH
@given(batches(), shapes, st.floats(0.05, 1.5), st.sampled_from([CAM, CAM_OFFSET]))
def test_batch_equals_the_reference_pixel_for_pixel(data, shape, radius, camera):
    worlds, pts = data
    pos = np.stack([wd[0] for wd in worlds])
    rot = np.stack([wd[1] for wd in worlds])
    got = render_camera_images(camera, pos, rot, pts, radius, [wd[3] for wd in worlds], shape)
    assert got.shape == (len(worlds), *shape, 1) and got.dtype == np.uint8
    for b, (c, r, _, obs) in enumerate(worlds):
        want = reference_image(camera, c, r, pts[b], radius, obs, shape)
        np.testing.assert_array_equal(got[b], want, err_msg=f"world {b}")
        np.testing.assert_array_equal(
            render_camera_image(camera, c, r, pts[b], radius, list(obs), shape), want
        )


@settings(max_examples=40, deadline=None)
@given(world(tilt_max=0.6), st.floats(0.03, 0.2))
def test_pictures_show_something_and_match(wd, relative_radius):
    """Near-level cameras: a disc on the optical axis is drawn (the equality is not
    vacuous) and the picture equals the reference."""
    c, r, pts, obs = wd
    radius = relative_radius * c[2]
    on_axis = c[:2] + (-c[2] / r[2, 2]) * r[:2, 2]
    pts = np.concatenate([pts, on_axis[None]])
    got = render_camera_image(CAM, c, r, pts, radius, obs, (84, 84))
    np.testing.assert_array_equal(got, reference_image(CAM, c, r, pts, radius, obs, (84, 84)))
    assert (got == UGV_VALUE).any()


def test_tilted_camera_sees_obstacles_and_horizon():
    """A strongly pitched camera: sky (0), floor, a polygon and a circle reaching behind the
    camera, a disc cut by the picture's edge; equal to the reference."""
    c = np.array([0.0, 0.0, 2.0])
    r = camera_rotation(0.0, 1.2, 0.3)
    obs = (
        CircleObstacle(center=(3.0, 1.0), radius=1.0),
        CircleObstacle(center=(0.0, 0.0), radius=6.0),  # around the UAV, partly behind
        PolygonObstacle(vertices=((6.0, -3.0), (12.0, -3.0), (12.0, 4.0), (6.0, 5.0))),
    )
    pts = np.array([[2.0, -0.5], [5.0, 2.0], [-3.0, 0.0]])
    got = render_camera_image(CAM, c, r, pts, 0.4, obs, (84, 84))
    np.testing.assert_array_equal(got, reference_image(CAM, c, r, pts, 0.4, obs, (84, 84)))
    assert {0, FLOOR_VALUE, OBSTACLE_VALUE, UGV_VALUE} <= set(np.unique(got))


def test_camera_at_or_below_the_ground_matches_the_reference():
    """No obstacle window when the focus is not above the ground: every pixel is tested."""
    obs = (
        CircleObstacle(center=(0.5, 0.0), radius=2.0),
        PolygonObstacle(vertices=((-1.0, -1.0), (0.0, -1.0), (0.0, 1.0))),
    )
    pts = np.array([[0.2, 0.1]])
    for height in (0.0, -1.5):
        c = np.array([0.0, 0.0, height])
        for r in (camera_rotation(0.0, 0.0, 0.0), camera_rotation(0.4, -0.3, 1.0)):
            got = render_camera_image(CAM, c, r, pts, 0.3, obs, (40, 50))
            np.testing.assert_array_equal(got, reference_image(CAM, c, r, pts, 0.3, obs, (40, 50)))


def test_known_picture_level_camera():
    """Straight down from 4 m, yaw 0: a disc under the camera sits at the picture's centre,
    an obstacle at world +x lies to the picture's right, every ray meets the floor."""
    c = np.array([0.0, 0.0, 4.0])
    r = camera_rotation(0.0, 0.0, 0.0)
    obs = (CircleObstacle(center=(1.5, 0.0), radius=0.3),)
    img = render_camera_image(CAM, c, r, np.array([[0.0, 0.0]]), 0.15, obs, (84, 84))[..., 0]
    assert not (img == 0).any()
    ys, xs = np.nonzero(img == UGV_VALUE)
    assert abs(xs.mean() - 41.5) < 0.5 and abs(ys.mean() - 41.5) < 0.5
    ys, xs = np.nonzero(img == OBSTACLE_VALUE)
    assert xs.min() > 50 and abs(ys.mean() - 41.5) < 0.5


def test_matmul_version_differs_only_at_rounding_boundaries():
    """Against the pre-batch function with its BLAS products, on seeded random worlds: a
    pixel may differ only where its ground point is within 1e-9 m of a shape's boundary or
    its ray within 1e-12 of the horizon (the last bit of a fused multiply-add)."""
    rng = np.random.default_rng(7)
    differing = 0
    for _ in range(40):
        c = np.array([*rng.uniform(-5, 5, 2), rng.uniform(0.5, 10)])
        r = camera_rotation(*rng.uniform(-0.8, 0.8, 2), rng.uniform(-3, 3))
        pts = c[:2] + rng.uniform(-1, 1, (6, 2)) * c[2]
        obs = (
            CircleObstacle(center=tuple(c[:2] + rng.uniform(-3, 3, 2)), radius=1.0),
            PolygonObstacle(vertices=tuple(map(tuple, c[:2] + [[0, 0], [2, 0], [1, 2]]))),
        )
        new = render_camera_image(CAM, c, r, pts, 0.3, obs, (84, 84))[..., 0]
        old = matmul_image(CAM, c, r, pts, 0.3, obs, (84, 84))[..., 0]
        for i, j in zip(*np.nonzero(new != old), strict=True):
            differing += 1
            s = CAM.pixels_to_features(np.array([[(j + 0.5) * 320 / 84, (i + 0.5) * 240 / 84]]))
            down = s[0] @ r[2, :2] + r[2, 2]
            g = CAM.back_project(s, c, r)
            near = [abs(ob.signed_distance(g)[0]) < 1e-9 for ob in obs]
            near += list(np.abs(np.hypot(*(g - pts).T) - 0.3) < 1e-9)
            assert abs(down) < 1e-12 or any(near), (i, j, new[i, j], old[i, j])
    assert differing <= 3


def outline(ob):
    """The outline the obstacle windows are built from (the kernel's, restated)."""
    if isinstance(ob, CircleObstacle):
        a = 2 * np.pi * np.arange(8) / 8
        rad = ob.radius / math.cos(math.pi / 8) * (1 + 1e-6)
        return np.column_stack([ob.center[0] + rad * np.cos(a), ob.center[1] + rad * np.sin(a)])
    return np.asarray(ob.vertices)


@MATH
@given(world(), shapes)
def test_obstacle_windows_hold_their_pixels_and_no_more(wd, shape):
    """Each obstacle's window holds every pixel the reference paints for it; a shape wholly
    behind the camera has an empty window; a shape wholly in front (at depth >= c_z / bound,
    where no clipping happens) has at most the box of its projected outline plus one pixel."""
    c, r, _, obs = wd
    assume(obs)
    su, sv, cam = _grid_axes(CAM, shape)
    win = _image_kernels.obstacle_windows(
        su, sv, cam, c[None], r[None], _packed_obstacles([obs], 1), *shape
    )
    h, w = shape
    bound = abs(r[2, 0]) * np.abs(su).max() + abs(r[2, 1]) * np.abs(sv).max() + abs(r[2, 2])
    for s, ob in enumerate(obs):
        i0, i1, j0, j1 = win[s]
        held = np.zeros(shape, dtype=bool)
        held[max(i0, 0) : i1 + 1, max(j0, 0) : j1 + 1] = True
        mask = reference_image(CAM, c, r, np.zeros((0, 2)), 0.1, (ob,), shape)[..., 0]
        assert not ((mask == OBSTACLE_VALUE) & ~held).any(), (s, win[s])
        ring = outline(ob)
        xc = (np.column_stack([ring, np.zeros(len(ring))]) - c) @ r
        if (xc[:, 2] < 0).all():
            assert i0 > i1 or j0 > j1
        elif (xc[:, 2] >= c[2] / bound).all():
            gx = (CAM.f * xc[:, 0] / xc[:, 2] + CAM.cu) * w / CAM.width - 0.5
            gy = (CAM.f * xc[:, 1] / xc[:, 2] + CAM.cv) * h / CAM.height - 0.5
            if i0 <= i1 and j0 <= j1:
                assert j0 >= min(np.floor(gx.min()) - 1, w) and j1 <= max(np.ceil(gx.max()) + 1, -1)
                assert i0 >= min(np.floor(gy.min()) - 1, h) and i1 <= max(np.ceil(gy.max()) + 1, -1)


def test_window_of_a_shape_behind_the_camera_is_empty():
    """A square wholly behind a camera pitched toward +x: its points' mirror images
    (x/z, y/z with z < 0) fall in the picture, but its window is empty; a square ahead gets
    a window that holds its pixels."""
    c = np.array([0.0, 0.0, 1.0])
    r = camera_rotation(0.0, -1.2, 0.0)
    behind = PolygonObstacle(vertices=((-8.0, -1.0), (-7.0, -1.0), (-7.0, 1.0), (-8.0, 1.0)))
    ahead = PolygonObstacle(vertices=((3.0, -1.0), (4.0, -1.0), (4.0, 1.0), (3.0, 1.0)))
    xc = (np.column_stack([outline(behind), np.zeros(4)]) - c) @ r
    mirror = CAM.features_to_pixels(xc[:, :2] / xc[:, 2:])
    assert (xc[:, 2] < 0).all() and CAM.pixels_in_image(mirror).all()
    su, sv, cam = _grid_axes(CAM, (84, 84))
    packed = _packed_obstacles([(behind, ahead)], 1)
    win = _image_kernels.obstacle_windows(su, sv, cam, c[None], r[None], packed, 84, 84)
    assert win[0, 0] > win[0, 1] or win[0, 2] > win[0, 3]
    mask = reference_image(CAM, c, r, np.zeros((0, 2)), 0.1, (ahead,), (84, 84))[..., 0]
    ys, xs = np.nonzero(mask == OBSTACLE_VALUE)
    assert len(xs) > 20
    assert win[1, 0] <= ys.min() and ys.max() <= win[1, 1]
    assert win[1, 2] <= xs.min() and xs.max() <= win[1, 3]


def test_a_disc_centred_behind_the_camera_is_not_drawn():
    """Pitched 1.2 rad from 0.5 m: a 2 m disc centred 1 m ahead of the camera is drawn
    whole; centred 1 m behind it (depth < 0) it is not drawn at all, though part of it lies
    in the view (module docstring), in the compiled picture as in the reference."""
    c = np.array([0.0, 0.0, 0.5])
    r = camera_rotation(0.0, -1.2, 0.0)
    feats = CAM.pixels_to_features(
        np.stack(
            np.meshgrid((np.arange(84) + 0.5) * 320 / 84, (np.arange(84) + 0.5) * 240 / 84), -1
        )
    ).reshape(-1, 2)
    hits = feats @ r[2, :2] + r[2, 2] < 0
    ground = CAM.back_project(feats[hits], c, r)
    for x, drawn in ((1.0, True), (-1.0, False)):
        pts = np.array([[x, 0.0]])
        got = render_camera_image(CAM, c, r, pts, 2.0, (), (84, 84))
        np.testing.assert_array_equal(got, reference_image(CAM, c, r, pts, 2.0, (), (84, 84)))
        whole = np.zeros(84 * 84, dtype=bool)
        whole[hits] = np.hypot(*(ground - pts[0]).T) <= 2.0
        assert whole.sum() > 1000
        assert (got[..., 0].ravel() == UGV_VALUE).sum() == (whole.sum() if drawn else 0)


# --- the batch ----------------------------------------------------------------------


def test_worlds_are_independent_and_out_is_filled_in_place():
    """A batch large enough for the parallel kernel: world i equals its batch of one (the
    serial kernel) and the reference; ``out`` is filled in place."""
    rng = np.random.default_rng(3)
    b = PARALLEL_MIN_WORLDS + 3
    pos = np.column_stack([rng.uniform(-2, 2, (b, 2)), rng.uniform(2, 6, b)])
    rot = np.stack(
        [camera_rotation(*rng.uniform(-0.3, 0.3, 2), rng.uniform(-3, 3)) for _ in range(b)]
    )
    pts = pos[:, None, :2] + rng.uniform(-1.5, 1.5, (b, 4, 2))
    obs = [
        (CircleObstacle(center=tuple(pos[i, :2] + 1.0), radius=0.5),) if i % 2 else ()
        for i in range(b)
    ]
    out = np.full((b, 60, 70, 1), 7, dtype=np.uint8)
    got = render_camera_images(CAM, pos, rot, pts, 0.2, obs, (60, 70), out=out)
    assert got is out and not (out == 7).any()
    for i in range(b):
        np.testing.assert_array_equal(
            out[i],
            render_camera_images(
                CAM, pos[i : i + 1], rot[i : i + 1], pts[i : i + 1], 0.2, obs[i : i + 1], (60, 70)
            )[0],
        )
        want = reference_image(CAM, pos[i], rot[i], pts[i], 0.2, obs[i], (60, 70))
        np.testing.assert_array_equal(out[i], want)
    assert (out == UGV_VALUE).any() and (out == OBSTACLE_VALUE).any()
    again = render_camera_images(CAM, pos, rot, pts, 0.2, [tuple(o) for o in obs], (60, 70))
    np.testing.assert_array_equal(again, out)  # repacked obstacles, same pictures


def test_no_ugvs_and_empty_batch():
    c = np.array([[0.0, 0.0, 3.0]])
    r = camera_rotation()[None]
    img = render_camera_images(CAM, c, r, np.zeros((1, 0, 2)), 0.2, [()], (36, 36))
    assert (img == FLOOR_VALUE).all()
    empty = render_camera_images(
        CAM, np.zeros((0, 3)), np.zeros((0, 3, 3)), np.zeros((0, 2, 2)), 0.2, [], (36, 36)
    )
    assert empty.shape == (0, 36, 36, 1)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        (dict(positions=np.zeros((2, 2))), r"positions has shape \(2, 2\)"),
        (dict(positions=np.array([[0, 0, 3.0], [0, np.nan, 3.0]])), r"positions\[1, 1\]=nan"),
        (dict(rotations=np.ones((2, 3, 3))), r"rotations\[0\] is not orthonormal"),
        (dict(rotations=np.zeros((3, 3))), "rotations has shape"),
        (dict(points=np.zeros((1, 3, 2))), r"points has shape \(1, 3, 2\); expected \(B=2"),
        (dict(points=np.full((2, 1, 2), np.inf)), r"points\[0, 0, 0\]=inf is not finite"),
        (dict(radius=-0.1), "radius=-0.1 must be finite and >= 0"),
        (dict(obstacles=[()]), "obstacles has 1 entries; expected one sequence per world"),
        (dict(obstacles=[(), ("rock",)]), r"obstacles\[1\] holds 'rock'"),
        (dict(obstacles=[(), 3]), r"obstacles\[1\]=3 must be a sequence"),
        (dict(shape=(0, 5)), r"shape=\(0, 5\) must be positive"),
        (dict(shape=(4.5, 5)), "must be a pair"),
        (dict(out=np.zeros((2, 36, 36, 1))), "out must be a C-contiguous writable uint8"),
        (dict(out=np.zeros((2, 36, 36), dtype=np.uint8)), "out must be"),
    ],
)
def test_bad_input_raises(kwargs, match):
    args = dict(
        positions=np.array([[0, 0, 3.0], [1, 0, 3.0]]),
        rotations=np.stack([camera_rotation()] * 2),
        points=np.zeros((2, 1, 2)),
        radius=0.2,
        obstacles=[(), ()],
        shape=(36, 36),
    )
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        render_camera_images(CAM, **args)
