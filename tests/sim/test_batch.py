"""The batched numpy maths (uavugv_env.sim.batch and the oracles of _batch_reference)
against the single-world classes they mirror."""

import numpy as np
import pytest
from _batch_reference import level_features, odometry_step, row_count, scatter_rows
from hypothesis import given, settings
from hypothesis import strategies as st

from uavugv_env.sim import PinholeCamera, SensorConfig, UGVConfig
from uavugv_env.sim.batch import camera_rotations, gather_rows, sonar_ranges
from uavugv_env.sim.geometry import camera_rotation
from uavugv_env.sim.sensors import Odometry, Sonar

angle = st.floats(-3.0, 3.0)
seed = st.integers(0, 2**32 - 1)


@given(angle, st.floats(-0.5, 0.5), st.floats(-0.5, 0.5))
def test_camera_rotations_match_camera_rotation(yaw, roll, pitch):
    r = camera_rotations(np.array([roll]), np.array([pitch]), np.array([yaw]))[0]
    np.testing.assert_allclose(r, camera_rotation(roll, pitch, yaw), atol=1e-15)


@given(seed)
def test_level_features_match_the_pinhole_projection(s):
    rng = np.random.default_rng(s)
    b, n = 5, 7
    pts = rng.uniform(-5, 5, (b, n, 2))
    cam = np.concatenate([rng.uniform(-2, 2, (b, 2)), rng.uniform(0.5, 10, (b, 1))], axis=1)
    yaw = rng.uniform(-np.pi, np.pi, b)
    got = level_features(pts, cam, np.cos(yaw), np.sin(yaw))
    camera = PinholeCamera()
    for i in range(b):
        want, z = camera.project(pts[i], cam[i], camera_rotation(0.0, 0.0, yaw[i]))
        np.testing.assert_allclose(got[i], want, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(z, cam[i, 2])  # a level camera sees the ground at depth h


@given(seed)
def test_odometry_step_matches_odometry(s):
    rng = np.random.default_rng(s)
    ugv = UGVConfig()
    b, n = 3, 4
    poses = rng.uniform(-1, 1, (b, n, 3))
    inc = rng.normal(0, 0.3, (b, n, 2))
    batched = poses.copy()
    got = odometry_step(batched, inc, ugv)
    for i in range(b):
        odo = Odometry(n, ugv)
        odo.reset(poses[i])
        want = odo.update(inc[i])
        np.testing.assert_allclose(got[i], want, atol=1e-15)
        np.testing.assert_allclose(batched[i], odo.poses, atol=1e-14)


@settings(max_examples=50)
@given(st.floats(0.3, 25.0), st.floats(-3.0, 3.0))
def test_sonar_ranges_match_the_sonar(h, z):
    cfg = SensorConfig()
    got, valid = sonar_ranges(np.array([h]), np.array([1.0]), np.array([z]), cfg)

    class Fixed:  # a generator whose next normal is z
        def standard_normal(self):
            return z

    want = Sonar(cfg).read(np.array([0.0, 0.0, h]), camera_rotation(0.0, 0.0, 0.0), Fixed())
    assert got[0] == want.range_m and bool(valid[0]) == want.valid


@given(seed)
def test_gather_scatter_and_row_reductions(s):
    rng = np.random.default_rng(s)
    b, n = 4, 6
    x = rng.normal(size=(b, n, 2))
    idx = np.argsort(rng.random((b, n)), axis=1)
    g = gather_rows(x, idx)
    np.testing.assert_array_equal(g, np.take_along_axis(x, idx[..., None], axis=1))
    np.testing.assert_array_equal(scatter_rows(g, idx), x)
    m = rng.random((b, n)) < 0.5
    np.testing.assert_array_equal(row_count(m), m.sum(axis=1))


def test_world_uav_arrays_are_uav_states_without_copies():
    """``World.uav_arrays`` gives uav_state's values as read-only views that follow the
    UAV's steps, also after a deepcopy (views are rebuilt, never stale)."""
    import copy

    from uavugv_env.sim import SimConfig
    from uavugv_env.sim.config import UAVConfig
    from uavugv_env.sim.world import World

    for model in ("kinematic", "quadrotor"):
        world = World(SimConfig(num_ugvs=2, uav=UAVConfig(model=model)), 2)
        gens = [np.random.default_rng(i) for i in range(2)]
        poses = np.zeros((2, 2, 3))
        poses[:, 1, 0] = 1.0
        world.reset([0, 1], gens, [[0.0, 0.0, 3.0], [1.0, 0.0, 4.0]], [0.1, -0.2], poses, [(), ()])
        for t in range(3):
            if t == 2:
                world = copy.deepcopy(world)
            world.step(np.full((2, 3), 0.2), np.zeros(2), np.zeros((2, 2, 2)))
            arrays = world.uav_arrays()
            s = world.uav_state
            for got, want in zip(arrays, (s.position, s.rotation, s.attitude, s.omega_c),
                                 strict=True):  # fmt: skip
                np.testing.assert_array_equal(got, want)
                assert not got.flags.writeable


@settings(max_examples=80, deadline=None)
@given(st.lists(st.integers(-2, 11), max_size=12), st.sampled_from([np.int64, np.int32]))
def test_as_index_accepts_distinct_worlds_only(worlds, dtype):
    """``as_index``: distinct in-range ints in any order (and masks, None) pass through
    as a new int64 array; a world outside [0, B) or a repeated world is refused, sorted
    or not (int64 arrays take the compiled check, others numpy's: the same rule)."""
    from uavugv_env.sim.batching import as_index

    arr = np.array(worlds, dtype=dtype)
    if any(w < 0 or w >= 10 for w in worlds):
        for a in (arr, np.sort(arr)):
            with pytest.raises(ValueError, match="outside"):
                as_index(a, 10)
    elif len(set(worlds)) == len(worlds):
        out = as_index(arr, 10)
        assert out.dtype == np.int64 and not np.shares_memory(out, arr)
        np.testing.assert_array_equal(out, arr)
        mask = np.zeros(10, bool)
        mask[arr] = True
        np.testing.assert_array_equal(as_index(mask, 10), np.sort(arr))
    else:
        for a in (arr, np.sort(arr)):
            with pytest.raises(ValueError, match="repeats a world"):
                as_index(a, 10)
    np.testing.assert_array_equal(as_index(None, 3), [0, 1, 2])
    with pytest.raises(ValueError, match="outside"):
        as_index(np.array([0, 10]), 10)
