"""The fused sensing kernel (envs/_fused.py) against the generic path of the core.

Two cores of the same config, one forced onto the generic path (``fused=False``), step
the same random worlds (circle obstacles, clutter, missed detections) with the same
actions, through partial steps and resets of some worlds; every observation bit, metric,
reward term and the derived state must agree.
"""

from __future__ import annotations

import math

import numba
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from uavugv_env.envs import core as core_mod
from uavugv_env.envs.config import make_env_config
from uavugv_env.envs.core import Core
from uavugv_env.envs.start import draw_start
from uavugv_env.sim import _generator_kernels, kernels, threads
from uavugv_env.sim.config import CircleObstacle, PolygonObstacle

STATE = (
    "rewards",
    "uav_state",
    "task",
    "est_height",
    "est_rot",
    "id_features",
    "id_visible",
    "true_visible",
    "out_of_view_steps",
    "steps",
)


def _assert_same(a: Core, b: Core, when: str) -> None:
    np.testing.assert_array_equal(a.obs.view(np.uint32), b.obs.view(np.uint32), err_msg=when)
    for k in a.metrics:
        np.testing.assert_array_equal(a.metrics[k], b.metrics[k], err_msg=f"{when}: {k}")
    for k in a.reward_terms:
        np.testing.assert_array_equal(a.reward_terms[k], b.reward_terms[k], err_msg=f"{when}: {k}")
    for k in STATE:
        np.testing.assert_array_equal(getattr(a, k), getattr(b, k), err_msg=f"{when}: {k}")
    np.testing.assert_array_equal(a.true_features, b.true_features, err_msg=when)
    np.testing.assert_array_equal(a.world.odometry_poses, b.world.odometry_poses, err_msg=when)


def _reset(core: Core, cfg, index, seeds) -> None:
    gens = [np.random.default_rng(s) for s in seeds]
    starts = [draw_start(cfg, core.camera, g) for g in gens]
    core.reset_worlds(np.asarray(index), gens, starts)


@pytest.fixture
def restore_threads():
    yield
    threads._reset()


@pytest.mark.parametrize("mode", ["known_ids", "anonymous"])
@pytest.mark.parametrize("noise", ["per_world", "batched"])
@pytest.mark.parametrize("nthreads", [1, 2])
def test_fused_equals_generic(mode, noise, nthreads, monkeypatch, restore_threads):
    # Small chunks: the batched noise is drawn a chunk at a time on both paths.
    monkeypatch.setattr(core_mod, "CHUNK_WORLDS", 3)
    # With 2 threads the fused kernel runs in parallel: 3 chunks of the 7 worlds.
    monkeypatch.setattr(core_mod, "PARALLEL_MIN_WORLDS", 2)
    monkeypatch.setattr(core_mod, "MIN_CHUNK_WORLDS", 2)
    threads.set_num_threads(min(nthreads, numba.config.NUMBA_NUM_THREADS))
    b = 7
    cfg = make_env_config(
        observation_mode=mode,
        ground_backend="kinematic",
        num_ugvs=4,
        num_random_obstacles=8,
        obstacle_radius_m=(0.3, 0.8),
        obstacle_sensing_m=5.0,
        clutter_rate=1.5,
        detection_prob=0.8,
    )
    generic, fused = Core(cfg, b, noise, fused=False), Core(cfg, b, noise, fused=True)
    assert fused.fused and not generic.fused
    for c in (generic, fused):
        c.world.seed_batch_noise(range(b))
        _reset(c, cfg, np.arange(b), range(100, 100 + b))
    _assert_same(generic, fused, "reset")
    assert generic.metrics["min_ugv_distance_m"].min() > 0
    rng = np.random.default_rng(5)
    seen_clutter = seen_obstacle = False
    for t in range(12):
        a = rng.uniform(-1, 1, (b, 3 + 2 * cfg.num_ugvs))
        index = None if t % 3 else np.sort(rng.choice(b, 4, replace=False))
        for c in (generic, fused):
            c.step(a, index)
        _assert_same(generic, fused, f"step {t}")
        if t % 4 == 3:  # reset some worlds, as an autoreset does
            idx = np.flatnonzero(rng.random(b) < 0.5)
            seeds = rng.integers(0, 2**31, idx.size)
            for c in (generic, fused):
                _reset(c, cfg, idx, seeds)
            _assert_same(generic, fused, f"reset after step {t}")
        uav, ugv = generic.split(generic.obs)
        seen_obstacle |= bool(np.any(ugv[..., generic.ugv_layout.slices["obstacle"]] != 0))
        if mode == "anonymous":
            mask = uav[:, generic.uav_layout.slices["mask"]]
            seen_clutter |= bool(np.any(mask.sum(axis=1) > cfg.num_ugvs))
    assert seen_obstacle  # the circles were in range at some point
    if mode == "anonymous":
        assert seen_clutter


def test_fused_falls_back_for_polygons():
    """A world with a polygon obstacle runs the generic path (same results)."""
    cfg = make_env_config(observation_mode="anonymous", ground_backend="kinematic")
    b = 2
    cores = [Core(cfg, b, "per_world", fused=f) for f in (False, True)]
    square = PolygonObstacle(((2.0, 2.0), (3.0, 2.0), (3.0, 3.0), (2.0, 3.0)))
    obstacles = ((CircleObstacle((1.0, 1.0), 0.3),), (square,))
    for c in cores:
        gens = [np.random.default_rng(s) for s in (1, 2)]
        starts = [
            draw_start(cfg, c.camera, g, {"obstacles": ob})
            for g, ob in zip(gens, obstacles, strict=True)
        ]
        c.reset_worlds(np.arange(b), gens, starts)
    assert cores[1]._has_polygon
    a = np.full((b, 3 + 2 * cfg.num_ugvs), 0.3)
    for c in cores:
        c.step(a)
    _assert_same(cores[0], cores[1], "polygon")


def test_fused_default_and_modes():
    cfg = make_env_config(observation_mode="anonymous", ground_backend="kinematic")
    assert Core(cfg, 2).fused and Core(cfg, 1).fused  # the single envs too
    assert not Core(cfg, 2, fused=False).fused
    est = make_env_config(observation_mode="image", ground_backend="kinematic")
    assert not Core(est, 2, fused=True).fused


def test_fused_copies_continue():
    """deepcopy and pickle of a fused core mid-run continue bit-identically."""
    import copy
    import pickle

    cfg = make_env_config(
        observation_mode="anonymous", ground_backend="kinematic", clutter_rate=1.0
    )
    b = 4
    core = Core(cfg, b, "batched", fused=True)
    core.world.seed_batch_noise(range(b))
    _reset(core, cfg, np.arange(b), range(b))
    rng = np.random.default_rng(0)
    core.step(rng.uniform(-1, 1, (b, 3 + 2 * cfg.num_ugvs)))
    copies = [copy.deepcopy(core), pickle.loads(pickle.dumps(core))]
    for t in range(3):
        a = rng.uniform(-1, 1, (b, 3 + 2 * cfg.num_ugvs))
        for c in (core, *copies):
            c.step(a)
        for c in copies:
            _assert_same(core, c, f"copy, step {t}")


def _assert_same_frame(a, b, when: str) -> None:
    """Two :class:`~uavugv_env.sim.world.Frame` objects, field by field, bit for bit."""
    import dataclasses

    for f in dataclasses.fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if dataclasses.is_dataclass(x):
            _assert_same_frame(x, y, f"{when}: {f.name}")
        else:
            np.testing.assert_array_equal(x, y, err_msg=f"{when}: {f.name}")


@pytest.mark.parametrize(
    "mode,clutter,noise_var,noise",
    [
        ("known_ids", 0.0, 5.0, "per_world"),
        ("anonymous", 2.0, 5.0, "per_world"),
        ("anonymous", 0.0, 0.0, "per_world"),
        ("known_ids", 0.0, 5.0, "batched"),
        ("anonymous", 2.0, 5.0, "batched"),
        ("anonymous", 2.0, 5.0, "per_world, Python draws"),
    ],
)
def test_one_world_fused_equals_generic_with_its_frame(
    mode, clutter, noise_var, noise, monkeypatch
):
    """B = 1 (the single envs' core, and the vector env's at B = 1): the fused pass and
    its one-world calls (``sense_one_drawn``: projection, numpy's draws and sensing;
    ``sense_one_batched``: the batch's stream and sensing) give the generic path's
    observations, metrics, state and random streams; with per-world noise the frame
    rebuilt from the draws is the generic path's frame, over random actions, episode
    ends and resets; also where numpy's draws cannot be called (the Python draws)."""
    from uavugv_env.sim.config import SensorConfig

    if noise == "per_world, Python draws":
        monkeypatch.setattr(_generator_kernels, "distributions", lambda: None)
        noise = "per_world"

    cfg = make_env_config(
        observation_mode=mode,
        ground_backend="kinematic",
        num_ugvs=3,
        num_random_obstacles=6,
        obstacle_radius_m=(0.3, 0.8),
        obstacle_sensing_m=5.0,
        clutter_rate=clutter,
        detection_prob=0.7,
        sensors=SensorConfig(imu_attitude_noise_var_deg2=noise_var),
        random_yaw=True,
        max_cycles=25,
    )
    generic, fused = Core(cfg, 1, noise, fused=False), Core(cfg, 1, noise)
    assert fused.fused
    if noise == "batched":
        for c in (generic, fused):
            c.world.seed_batch_noise([3])
    rng = np.random.default_rng(1)
    resets = 0
    for t in range(120):
        if t % 25 == 0:
            seed = int(rng.integers(2**31))
            for c in (generic, fused):
                _reset(c, cfg, [0], [seed])
            resets += 1
        else:
            a = rng.uniform(-1, 1, (1, 3 + 2 * cfg.num_ugvs))
            a[0, :3] *= 0.5
            for c in (generic, fused):
                c.step(a)
        _assert_same(generic, fused, f"step {t}")
        for x, y in zip(generic.terminal(), fused.terminal(), strict=True):
            np.testing.assert_array_equal(x, y)
        if t % 3 == 0 and noise == "per_world":  # (rebuilt when read: on some steps)
            _assert_same_frame(generic.last_frame, fused.last_frame, f"frame {t}")
    assert resets == 5
    # the generators (and the batch's stream) went through the same draws
    assert generic.world.gens[0].random() == fused.world.gens[0].random()
    if noise == "batched":
        streams = [c.world.batch_noise for c in (generic, fused)]
        assert streams[0].key == streams[1].key
        np.testing.assert_array_equal(streams[0].frames, streams[1].frames)
        assert streams[1].frames[0] == 120  # 115 steps and 5 resets: a frame each


@pytest.mark.parametrize("clutter", [0.0, 0.7, 3.0, 25.0])
def test_compiled_per_world_draws_are_the_generator_methods(clutter):
    """draw_noise_per_world (numpy's C draws called from compiled code) gives the Python
    loop's numbers and leaves each generator where the loop leaves it: 1 to 6 worlds,
    partial views, clutter (the buffers grow at 25 a frame), shared generators."""
    from uavugv_env.sim.batch import draw_noise_per_world, draw_noise_per_world_reference
    from uavugv_env.sim.config import CameraConfig

    assert _generator_kernels.distributions() is not None  # this numpy: the compiled path
    cam = CameraConfig(clutter_rate=clutter, detection_prob=0.6)
    vis_rng = np.random.default_rng(0)
    for seed in range(40):
        n, k = 1 + seed % 5, 1 + seed % 6
        vis = vis_rng.random((k, n)) < 0.7
        if seed % 4 == 3:  # worlds 0 and the last share one generator
            mine = [np.random.default_rng(seed + i) for i in range(k - 1)]
            mine.append(mine[0])
            ref_gens = [np.random.default_rng(seed + i) for i in range(k - 1)]
            ref_gens.append(ref_gens[0])
        else:
            mine = [np.random.default_rng(seed + i) for i in range(k)]
            ref_gens = [np.random.default_rng(seed + i) for i in range(k)]
        got = draw_noise_per_world(mine, n, vis, cam)
        ref = draw_noise_per_world_reference(ref_gens, n, vis, cam)
        for a, b in zip(mine, ref_gens, strict=True):
            assert a.bit_generator.state == b.bit_generator.state  # the same draws, no more
        for name in ref.__dataclass_fields__:
            x, y = getattr(got, name), getattr(ref, name)
            assert x.shape == y.shape and x.dtype == y.dtype, name
            np.testing.assert_array_equal(x, y, err_msg=name)
            assert x.flags.c_contiguous, name


def test_kernel_wrap_is_wrap_angle_at_the_edges():
    from uavugv_env.sim.geometry import wrap_angle
    from uavugv_env.sim.kernels import _wrap

    rng = np.random.default_rng(0)
    pi = np.pi
    edge = [0.0, -0.0, pi, -pi, 2 * pi, -2 * pi, 3 * pi, np.nextafter(pi, 0), 1e-300]
    edge += [np.nextafter(-pi, 0), np.nextafter(-pi, -4), -1e-17, 1e-17, 7.0, -7.0, 1e6]
    # a few ulps around every multiple of π from -7π to 7π (the edges of _wrap's
    # branches: (a + π) at 0 and ±2π)
    near = [np.nextafter(k * pi, d * np.inf) if j else k * pi
            for k in range(-7, 8) for d in (-1, 1) for j in range(2)]  # fmt: skip
    near += [x + d * np.spacing(x) * i for x in near for d in (-1, 1) for i in range(1, 4)]
    values = np.concatenate([edge, near, rng.uniform(-20, 20, 2000), rng.normal(0, 1e-16, 50)])
    expect = wrap_angle(values)
    got = np.array([_wrap(float(v)) for v in values])
    np.testing.assert_array_equal(got.view(np.uint64), expect.view(np.uint64))


@given(st.floats(-1e6, 1e6, allow_nan=False))
def test_kernel_wrap_and_trig_are_the_generic_paths(x):
    """The fused kernel's wrap is wrap_angle's bits; the generic path's ufuncs are libm's."""
    from uavugv_env.sim.geometry import wrap_angle

    assert np.float64(kernels._wrap(x)).view(np.uint64) == np.float64(wrap_angle(x)).view(np.uint64)
    assert kernels.cos(x) == math.cos(x) and kernels.sin(x) == math.sin(x)
    arr = np.array([x, -x, x / 3.0])
    np.testing.assert_array_equal(kernels.cos(arr), [math.cos(v) for v in arr])


def test_fused_frame_of_a_batch_is_the_generic_frame():
    """Per-world noise, B = 3: the frame rebuilt from the fused pass's draws is the
    generic path's; a partial step leaves no frame on either path."""
    cfg = make_env_config(observation_mode="anonymous", ground_backend="kinematic",
                          clutter_rate=1.0)  # fmt: skip
    b = 3
    cores = [Core(cfg, b, fused=f) for f in (False, True)]
    for c in cores:
        _reset(c, cfg, np.arange(b), [7, 8, 9])
    rng = np.random.default_rng(3)
    for t in range(4):
        a = rng.uniform(-1, 1, (b, 3 + 2 * cfg.num_ugvs))
        for c in cores:
            c.step(a)
        _assert_same_frame(cores[0].last_frame, cores[1].last_frame, f"step {t}")
    for c in cores:
        c.step(a, np.array([1]))
        assert c.last_frame is None
