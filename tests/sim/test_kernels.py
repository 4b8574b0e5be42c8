"""The numba kernels (uavugv_env.sim.kernels) against the numpy functions they replace.

The oracles are the project's readable numpy code: ``PinholeCamera.project``/``in_view``,
``_batch_reference`` (level_features, detect, tagged_features, odometry_step), ``sim.batch``'s
canonical_order,
the env's task errors (``sim.camera.image_moments``) and metrics' formulas with ``reward_terms``
and ``separation.min_pair_distances``, and ``modes.relative_ground_positions``. (Also the
core's numpy obstacle reading, whose compiled twin is in the fused kernel.)
"""

from types import SimpleNamespace

import numpy as np
import pytest
from _batch_reference import detect, level_features, tagged_features
from _batch_reference import odometry_step as np_odometry
from hypothesis import given, settings
from hypothesis import strategies as st

from uavugv_env.control.separation import min_pair_distances as np_min_pair
from uavugv_env.envs.config import make_env_config
from uavugv_env.envs.core import Core
from uavugv_env.envs.modes import relative_ground_positions as np_relative
from uavugv_env.envs.reward import REWARD_TERMS, reward_terms
from uavugv_env.sim import PinholeCamera
from uavugv_env.sim import kernels as K
from uavugv_env.sim.batch import (
    BatchNoise,
    camera_rotations,
    canonical_order,
    draw_noise_batched,
    draw_noise_per_world,
    gather_rows,
)
from uavugv_env.sim.camera import image_moments
from uavugv_env.sim.config import CameraConfig

seed = st.integers(0, 2**32 - 1)
sizes = st.tuples(st.integers(1, 6), st.integers(1, 9))  # (B, N)
TOL = dict(rtol=1e-12, atol=1e-12)
CAM = CameraConfig(detection_prob=0.8, clutter_rate=1.5)


@pytest.fixture(params=["serial", "parallel"])
def variant(request, monkeypatch):
    """Run a test through the serial kernels, then through the prange ones."""
    monkeypatch.setattr(K, "PARALLEL_MIN_WORLDS", 1 if request.param == "parallel" else 10**9)
    return request.param


def _frame(rng, b, n, tilt=0.0):
    pts = rng.uniform(-3, 3, (b, n, 2))
    cam = np.concatenate([rng.uniform(-1, 1, (b, 2)), rng.uniform(0.5, 6, (b, 1))], axis=1)
    roll, pitch = rng.uniform(-tilt, tilt, (2, b))
    yaw = rng.uniform(-np.pi, np.pi, b)
    return pts, cam, roll, pitch, yaw


def _project(cam_cfg, pts, cam, rot):
    c = PinholeCamera(cam_cfg)
    return K.project_ground(pts, cam, rot, c.f, (c.cu, c.cv), c.width, c.height)


# --- projection -----------------------------------------------------------------------
@settings(max_examples=40, deadline=None)
@given(seed, sizes, st.sampled_from([0.0, 0.3, 1.4]))
def test_project_ground_matches_the_pinhole_camera(s, size, tilt):
    b, n = size
    rng = np.random.default_rng(s)
    pts, cam, roll, pitch, yaw = _frame(rng, b, n, tilt)
    rot = camera_rotations(roll, pitch, yaw)
    feats, depth, pix, vis, canon, vis_c = _project(CAM, pts, cam, rot)
    c = PinholeCamera(CAM)
    for w in range(b):
        s_ref, z_ref = c.project(pts[w], cam[w], rot[w])
        np.testing.assert_allclose(depth[w], z_ref, **TOL)
        np.testing.assert_allclose(feats[w], s_ref, **TOL)  # NaN where z <= 0, as numpy
        np.testing.assert_array_equal(vis[w], c.in_view(pts[w], cam[w], rot[w]))
    np.testing.assert_array_equal(canon, canonical_order(pix))
    np.testing.assert_array_equal(vis_c, gather_rows(vis, canon))
    np.testing.assert_array_equal(pix, feats * c.f + np.array([c.cu, c.cv]))


@settings(max_examples=25, deadline=None)
@given(seed, sizes)
def test_project_ground_level_camera_is_level_features_exactly(s, size):
    b, n = size
    rng = np.random.default_rng(s)
    pts, cam, _, _, yaw = _frame(rng, b, n)
    rot = camera_rotations(np.zeros(b), np.zeros(b), yaw)
    feats, depth, *_ = _project(CAM, pts, cam, rot)
    np.testing.assert_array_equal(feats, level_features(pts, cam, np.cos(yaw), np.sin(yaw)))
    np.testing.assert_array_equal(depth, np.broadcast_to(cam[:, 2:], (b, n)))


def test_canonical_order_ties_and_nans_follow_lexsort(variant):
    # Equal u (ties broken by v, then index) and points behind the camera (NaN pixels).
    pts = np.array([[[1.0, 0.0], [1.0, 0.5], [1.0, 0.5], [-40.0, 0.0], [-40.0, 1.0]]])
    cam = np.array([[0.0, 0.0, 1.0]])
    rot = camera_rotations(np.zeros(1), np.array([1.5]), np.zeros(1))  # strong pitch
    feats, depth, pix, vis, canon, _ = _project(CAM, pts, cam, rot)
    assert np.isnan(pix).any() and (depth <= 0).any()
    np.testing.assert_array_equal(canon, canonical_order(pix))
    assert not vis[np.isnan(pix[..., 0])].any()


# --- detector --------------------------------------------------------------------------
def _noise(per_world, rng_seed, b, n, vis_c, cam_cfg, permute=True):
    if per_world:
        gens = [np.random.default_rng(rng_seed + i) for i in range(b)]
        return draw_noise_per_world(gens, n, vis_c, cam_cfg)
    stream = BatchNoise(b, [rng_seed])
    return draw_noise_batched(stream, np.arange(b), n, vis_c, cam_cfg, permute)


@settings(max_examples=40, deadline=None)
@given(seed, sizes, st.booleans(), st.sampled_from([0.0, 1.5]))
def test_detect_anonymous_matches_detect(s, size, per_world, clutter):
    b, n = size
    cam_cfg = CameraConfig(detection_prob=0.8, clutter_rate=clutter)
    c = PinholeCamera(cam_cfg)
    rng = np.random.default_rng(s)
    pts, cam, _, _, yaw = _frame(rng, b, n)
    rot = camera_rotations(np.zeros(b), np.zeros(b), yaw)
    _, _, pix, vis, canon, vis_c = _project(cam_cfg, pts, cam, rot)
    noise = _noise(per_world, s, b, n, vis_c, cam_cfg)
    ref = detect(pix, canon, noise, cam_cfg)
    got = K.detect_anonymous(
        pix,
        canon,
        noise.keys,
        noise.pixel,
        noise.clutter,
        cam_cfg.pixel_noise_std_px,
        c.f,
        (c.cu, c.cv),
        c.width,
        c.height,
    )
    np.testing.assert_allclose(got[0], ref.pixels, **TOL)
    np.testing.assert_allclose(got[1], ref.features, **TOL)
    np.testing.assert_array_equal(got[2], ref.source)
    np.testing.assert_array_equal(got[3], ref.count)
    np.testing.assert_array_equal(got[4], ref.valid)


def test_detect_anonymous_rejects_noise_without_order():
    b, n = 2, 3
    vis_c = np.ones((b, n), bool)
    noise = draw_noise_batched(BatchNoise(b, [0]), np.arange(b), n, vis_c, CAM, permute=False)
    with pytest.raises(ValueError, match="keys has width 0"):
        K.detect_anonymous(
            np.zeros((b, n, 2)),
            np.zeros((b, n), np.int64),
            noise.keys,
            noise.pixel,
            noise.clutter,
            1.0,
            300.0,
            (160.0, 120.0),
            320,
            240,
        )


@settings(max_examples=30, deadline=None)
@given(seed, sizes, st.booleans())
def test_detect_tagged_matches_tagged_features(s, size, per_world):
    b, n = size
    c = PinholeCamera(CAM)
    rng = np.random.default_rng(s)
    pts, cam, _, _, yaw = _frame(rng, b, n)
    rot = camera_rotations(np.zeros(b), np.zeros(b), yaw)
    _, _, pix, vis, canon, vis_c = _project(CAM, pts, cam, rot)
    noise = _noise(per_world, s, b, n, vis_c, CAM, permute=False)
    ref_f, ref_v = tagged_features(pix, vis, canon, noise, CAM)
    got_f, got_v = K.detect_tagged(
        pix, vis, canon, noise.hit, noise.pixel, CAM.pixel_noise_std_px, CAM.detection_prob,
        c.f, (c.cu, c.cv),
    )  # fmt: skip
    np.testing.assert_allclose(got_f, ref_f, **TOL)
    np.testing.assert_array_equal(got_v, ref_v)


# --- task errors, metrics, reward -------------------------------------------------------
def _core_view(cfg):
    cam = cfg.sim.camera
    return SimpleNamespace(
        config=cfg, f=cam.focal_px, half_size=np.array([cam.width_px / 2, cam.height_px / 2])
    )


@settings(max_examples=40, deadline=None)
@given(seed, sizes)
def test_task_errors_match_the_single_env(s, size):
    b, m = size
    cfg = make_env_config(num_ugvs=3)
    view = _core_view(cfg)
    rng = np.random.default_rng(s)
    feats = rng.uniform(-0.7, 0.7, (b, m, 2))
    valid = rng.random((b, m)) < 0.6
    got = K.task_errors(feats, valid, cfg.sigma_d, cfg.gamma_d, view.f, view.half_size)
    for w in range(b):
        ref = _task_reference(cfg, view, feats[w][valid[w]])
        np.testing.assert_allclose(got[w], ref, **TOL)


def _task_reference(cfg, view, s):
    """The task errors of the env docstring for one world's valid features (K, 2)."""
    if s.shape[0] == 0:
        return np.zeros(3)
    sigma, gamma, _ = image_moments(s[None])
    e_sigma = (np.asarray(cfg.sigma_d) - sigma[0]) * view.f / view.half_size
    return np.array([e_sigma[0], e_sigma[1], (cfg.gamma_d - gamma[0]) / cfg.gamma_d])


def _metrics_reference(cfg, s, vis, p, sep, collisions, action_sq):
    """The env metrics formulas world by world, then reward_terms."""
    f = cfg.sim.camera.focal_px
    rows = []
    for w in range(s.shape[0]):
        sigma = s[w].mean(axis=0)
        gamma = 0.5 * float(np.mean(np.sum((s[w] - sigma) ** 2, axis=1)))
        d2 = np.sum((p[w] - p[w].mean(axis=0)) ** 2, axis=1)
        e_phi = 0.5 * cfg.formation_radius_m**2 - 0.5 * d2
        rows.append(
            {
                "centroid_error_px": float(np.linalg.norm(np.asarray(cfg.sigma_d) - sigma) * f),
                "variance_error_px2": float(abs(cfg.gamma_d - gamma) * f**2),
                "formation_error_m2": float(np.sqrt(np.mean(e_phi**2))),
                "ugvs_in_fov": int(vis[w].sum()),
                "collisions": int(collisions[w]),
                "min_ugv_distance_m": np_min_pair(sep[w]),
            }
        )
    return rows


@settings(max_examples=40, deadline=None)
@given(seed, sizes)
def test_evaluate_frame_matches_metrics_and_reward_terms(s, size):
    b, n = size
    cfg = make_env_config(num_ugvs=n)
    rng = np.random.default_rng(s)
    feats = rng.uniform(-0.8, 0.8, (b, n, 2))
    vis = rng.random((b, n)) < 0.7
    pts = rng.uniform(-3, 3, (b, n, 2))
    poses = np.concatenate([pts + rng.normal(0, 0.1, (b, n, 2)), rng.normal(size=(b, n, 1))], 2)
    if n >= 2:
        poses[::2, 1, :2] = poses[::2, 0, :2]  # a coincident pair in some worlds
    collisions = rng.integers(0, 3, b)
    action_sq = rng.random(b)
    got = K.evaluate_frame(
        feats, vis, pts, poses[..., :2], collisions, action_sq, K.reward_params(cfg)
    )
    ref = _metrics_reference(cfg, feats, vis, pts, poses[..., :2], collisions, action_sq)
    names = ("centroid_error_px", "variance_error_px2", "formation_error_m2")
    for i, name in enumerate(names):
        np.testing.assert_allclose(got[i], [r[name] for r in ref], **TOL)
    np.testing.assert_array_equal(got[3], [r["ugvs_in_fov"] for r in ref])
    np.testing.assert_array_equal(got[4], [r["min_ugv_distance_m"] for r in ref])
    metrics = {k: np.array([r[k] for r in ref]) for k in ref[0]}
    terms = reward_terms(cfg, metrics, action_sq)
    ref_terms = np.stack([terms[k] for k in REWARD_TERMS], axis=1)
    np.testing.assert_allclose(got[5], ref_terms, **TOL)
    np.testing.assert_allclose(got[6], ref_terms.sum(axis=1), **TOL)


# --- obstacles, relative positions, odometry --------------------------------------------
def test_core_obstacle_sensing_tie_goes_to_the_first_slot():
    # Two circles at the same distance on either side: the first slot wins.
    pts = np.array([[[0.0, 0.0], [2.0, 0.0]]])
    circles = np.array([[[1.0, 0.0, 0.5], [-1.0, 0.0, 0.5], [5.0, 5.0, 0.5]]])
    kind = np.array([[1, 1, 0]], np.int8)
    core = SimpleNamespace(
        config=SimpleNamespace(obstacle_sensing_m=1.0),
        world=SimpleNamespace(ground=SimpleNamespace(point_positions=pts)),
        _circles=circles,
        _slot_kind=kind,
        batch_size=1,
        obstacles=[()],
    )
    got = Core._obstacle_sensing(core, slice(None))
    np.testing.assert_array_equal(got[0, 0], [0.5, 0.0, 0.5])
    np.testing.assert_array_equal(got[0, 1], [-0.5, 0.0, 0.5])  # only the first in range


@settings(max_examples=30, deadline=None)
@given(seed, sizes, st.sampled_from([0.0, 0.4, 1.5]))
def test_relative_ground_positions_match_core(s, size, tilt):
    b, n = size
    rng = np.random.default_rng(s)
    feats = rng.uniform(-1.5, 1.5, (b, n, 2))
    vis = rng.random((b, n)) < 0.7
    height = rng.uniform(0.5, 5, b)
    roll, pitch = rng.uniform(-tilt, tilt, (2, b))
    rot = camera_rotations(roll, pitch, rng.uniform(-np.pi, np.pi, b))
    got = K.relative_ground_positions(feats, vis, height, rot)
    np.testing.assert_allclose(got, np_relative(feats, vis, height, rot), **TOL)


@settings(max_examples=30, deadline=None)
@given(seed, sizes)
def test_odometry_step_matches_batch(s, size):
    b, n = size
    cfg = make_env_config(num_ugvs=n).sim
    rng = np.random.default_rng(s)
    poses = np.concatenate([rng.uniform(-2, 2, (b, n, 2)), rng.uniform(-3.14, 3.14, (b, n, 1))], 2)
    wheel = rng.normal(0, 0.5, (b, n, 2))
    ref_poses = poses.copy()
    ref_inc = np_odometry(ref_poses, wheel, cfg.ugv)
    got_inc = K.odometry_step(poses, wheel, cfg.ugv.wheel_radius_m, cfg.ugv.wheel_base_m)
    np.testing.assert_allclose(got_inc, ref_inc, **TOL)
    np.testing.assert_allclose(poses, ref_poses, **TOL)
    assert np.all((poses[..., 2] >= -np.pi) & (poses[..., 2] < np.pi))


@settings(max_examples=30, deadline=None)
@given(seed, sizes, st.booleans())
def test_encoder_odometry_matches_the_vector_env(s, size, float32):
    b, n = size
    cfg = make_env_config(num_ugvs=n).sim
    std = cfg.sensors.encoder_noise_std_rad
    rng = np.random.default_rng(s)
    angles = rng.normal(0, 3, (b, n, 2))
    last = angles - rng.normal(0, 0.3, (b, n, 2))
    noise = rng.standard_normal((b, n, 2), dtype=np.float32 if float32 else np.float64)
    poses = np.concatenate([rng.uniform(-2, 2, (b, n, 2)), rng.uniform(-3.14, 3.14, (b, n, 1))], 2)
    # The vector env's _sense.
    ref_poses, ref_last = poses.copy(), last.copy()
    wheel = angles - ref_last
    wheel += noise * std
    ref_last[:] = angles
    ref_inc = np_odometry(ref_poses, wheel, cfg.ugv)
    inc, got_wheel = K.encoder_odometry(
        angles, last, noise, std, poses, cfg.ugv.wheel_radius_m, cfg.ugv.wheel_base_m
    )
    np.testing.assert_array_equal(got_wheel, wheel)
    np.testing.assert_array_equal(last, ref_last)
    np.testing.assert_allclose(inc, ref_inc, **TOL)
    np.testing.assert_allclose(poses, ref_poses, **TOL)


# --- the parallel variants ---------------------------------------------------------------
def test_parallel_and_serial_variants_agree(monkeypatch):
    """Every kernel's prange variant gives the serial one's outputs bit for bit."""
    b, n = 7, 5
    cfg = make_env_config(num_ugvs=n)
    c = PinholeCamera(CAM)
    rng = np.random.default_rng(3)
    pts, cam, roll, pitch, yaw = _frame(rng, b, n, 0.3)
    rot = camera_rotations(roll, pitch, yaw)
    poses = np.concatenate([pts, rng.normal(size=(b, n, 1))], 2)
    wheel = rng.normal(0, 0.3, (b, n, 2))

    def run():
        proj = _project(CAM, pts, cam, rot)
        feats, _, pix, vis, canon, vis_c = proj
        noise = _noise(False, 5, b, n, vis_c, CAM)
        det = K.detect_anonymous(
            pix, canon, noise.keys, noise.pixel, noise.clutter, CAM.pixel_noise_std_px, c.f,
            (c.cu, c.cv), c.width, c.height,
        )  # fmt: skip
        tag = K.detect_tagged(
            pix, vis, canon, noise.hit, noise.pixel, CAM.pixel_noise_std_px,
            CAM.detection_prob, c.f, (c.cu, c.cv),
        )  # fmt: skip
        task = K.task_errors(det[1], det[4], cfg.sigma_d, cfg.gamma_d, c.f, (160.0, 120.0))
        ev = K.evaluate_frame(
            feats, vis, pts, poses[..., :2], np.zeros(b, np.int64), np.ones(b),
            K.reward_params(cfg),
        )  # fmt: skip
        rel = K.relative_ground_positions(tag[0], tag[1], cam[:, 2], rot)
        p = poses.copy()
        odo = K.odometry_step(p, wheel, 0.03, 0.2)
        last = wheel.copy()
        enc = K.encoder_odometry(wheel * 2, last, wheel, 0.01, p, 0.03, 0.2)
        return [*proj, *det, *tag, task, *ev, rel, odo, p, last, *enc]

    monkeypatch.setattr(K, "PARALLEL_MIN_WORLDS", 10**9)
    serial = run()
    monkeypatch.setattr(K, "PARALLEL_MIN_WORLDS", 1)
    parallel = run()
    for a, p in zip(serial, parallel, strict=True):
        np.testing.assert_array_equal(a, p)


@given(seed, st.integers(1, 5), st.integers(1, 6))
def test_scale_actions_are_the_products_of_actions_and_scales(s, b, n):
    """``scale_actions``: the UAV's and the UGVs' commands are ``actions * scale``'s
    entries, bit for bit, the UGVs' as (x, y) pairs."""
    rng = np.random.default_rng(s)
    a = rng.uniform(-1, 1, (b, 3 + 2 * n))
    a[0, 0] = -0.0  # a signed zero keeps its sign
    scale = rng.uniform(0.1, 5.0, 3 + 2 * n)
    uav, ugv = np.full((b, 3), np.nan), np.full((b, n, 2), np.nan)
    K.scale_actions(a, scale, uav, ugv)
    want = a * scale
    np.testing.assert_array_equal(uav, want[:, :3])
    np.testing.assert_array_equal(ugv, want[:, 3:].reshape(b, n, 2))
    assert np.signbit(uav[0, 0])


def test_scale_actions_refuses_mismatched_shapes():
    a = np.zeros((2, 7))
    with pytest.raises(ValueError, match="shapes"):
        K.scale_actions(a, np.ones(7), np.empty((2, 3)), np.empty((2, 3, 2)))  # N = 3: 9
    with pytest.raises(ValueError, match="shapes"):
        K.scale_actions(a, np.ones(7), np.empty((1, 3)), np.empty((2, 2, 2)))  # B = 1 out
