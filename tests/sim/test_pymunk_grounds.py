"""B pymunk ground worlds (uavugv_env.sim.ground.PymunkGrounds) and GroundWorld's bulk
body access (pymunk.batch): the batch against single worlds, copies mid-run, the
published arrays, validation, and the compiled kernels against their references.
"""

from __future__ import annotations

import copy
import math
import pickle

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from uavugv_env.sim import ground
from uavugv_env.sim.config import CircleObstacle, PolygonObstacle, SimConfig, WorldConfig
from uavugv_env.sim.ground import GroundWorld, PymunkGrounds
from uavugv_env.sim.kinematic_ground import COLLISION_KEYS, BatchKinematicGround

OBSTACLES = (
    CircleObstacle((1.0, 1.0), 0.4),
    PolygonObstacle(((-1.5, -1.5), (-0.7, -1.5), (-0.7, -0.7), (-1.5, -0.9))),
    CircleObstacle((-1.2, 1.3), 0.3),
)
FIELDS = (
    "poses",
    "point_positions",
    "velocities",
    "point_velocities",
    "wheel_angles",
    "last_wheel_speeds",
)


def config(n: int, arena: float = 2.0) -> SimConfig:
    return SimConfig(num_ugvs=n, world=WorldConfig(arena_half_size_m=arena, obstacles=()))


def crowd(rng, b: int, n: int, half: float = 1.6) -> np.ndarray:
    return np.concatenate(
        [rng.uniform(-half, half, (b, n, 2)), rng.uniform(-3, 3, (b, n, 1))], axis=2
    )


def single_state(w: GroundWorld) -> list[np.ndarray]:
    counts = np.array([w.step_collisions[k] for k in COLLISION_KEYS])
    return [getattr(w, f) for f in FIELDS] + [counts]


def batch_state(g: PymunkGrounds, i: int) -> list[np.ndarray]:
    return [getattr(g, f)[i] for f in FIELDS] + [g.step_collisions[i]]


def assert_same(a, b) -> None:
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)


def test_each_world_is_the_single_world_whatever_the_selection(monkeypatch):
    # snapshots every 7 steps, so the runs cross several re-anchors
    monkeypatch.setattr(ground, "ANCHOR_EVERY_STEPS", 7)
    b, n = 4, 4
    cfg = config(n, arena=1.2)
    rng = np.random.default_rng(3)
    poses = crowd(rng, b, n, half=1.0)
    obstacles = [OBSTACLES[:k] for k in range(b)]
    g = PymunkGrounds(cfg, b)
    g.reset(np.arange(b), poses, obstacles)
    singles = [GroundWorld(cfg) for _ in range(b)]
    for w, p, ob in zip(singles, poses, obstacles, strict=True):
        w.reset(p, ob)
    selections = [None, np.array([0, 2]), np.array([True, False, True, True]), np.array([3])]
    totals = np.zeros(3, dtype=np.int64)
    for t in range(40):
        u = rng.normal(size=(b, n, 2)) * 1.5
        sel = selections[t % len(selections)]
        stepped = range(b) if sel is None else np.arange(b)[sel]
        held = [batch_state(g, i) for i in range(b)]
        g.step(u, index=sel)
        for i in range(b):
            if i in stepped:
                singles[i].step(u[i])
            else:  # left exactly as it was
                assert_same(batch_state(g, i), held[i])
            assert_same(batch_state(g, i), single_state(singles[i]))
        totals += g.step_collisions.sum(axis=0)
        if t == 20:  # a partial reset in the middle
            g.reset(np.array([1]), poses[1:2], [OBSTACLES])
            singles[1].reset(poses[1], OBSTACLES)
            assert_same(batch_state(g, 1), single_state(singles[1]))
    assert totals[0] > 0 and totals[1] > 0  # the run had contacts between robots and obstacles
    assert g.obstacles == [w.obstacles for w in singles]


@pytest.mark.parametrize("how", ["deepcopy", "pickle"])
def test_copies_mid_run_continue_bit_identically(how, monkeypatch):
    monkeypatch.setattr(ground, "ANCHOR_EVERY_STEPS", 9)
    b, n = 3, 4
    rng = np.random.default_rng(8)
    g = PymunkGrounds(config(n, arena=1.2), b)
    g.reset(np.arange(b), crowd(rng, b, n, half=1.0), [OBSTACLES[:1], (), OBSTACLES[2:]])
    cmds = rng.normal(size=(60, b, n, 2)) * 1.5
    for u in cmds[:31]:  # 31 = 3 anchors of 9 + 4 replayed commands
        g.step(u)
    twin = copy.deepcopy(g) if how == "deepcopy" else pickle.loads(pickle.dumps(g))
    seen = 0
    for t, u in enumerate(cmds[31:]):
        idx = None if t % 3 else np.array([0, 2])
        g.step(u, index=idx)
        twin.step(u, index=idx)
        for i in range(b):
            assert_same(batch_state(twin, i), batch_state(g, i))
        seen += int(g.step_collisions.sum())
    assert seen > 0
    assert not twin.poses.flags.writeable and not twin.step_collisions.flags.writeable


def test_groundworld_matches_a_per_body_reference():
    """GroundWorld.step (bulk reads and writes) against the drive law applied body by body
    through pymunk's Body properties, on a crowded run with contacts (commands below the
    saturation speed, default traction: the wheel limit and the clamp never act)."""
    n = 5
    cfg = config(n, arena=1.5)
    rng = np.random.default_rng(21)
    p0 = crowd(rng, 1, n, half=1.2)[0]
    fast, ref = GroundWorld(cfg), GroundWorld(cfg)
    fast.reset(p0, OBSTACLES[:1])
    ref.reset(p0, OBSTACLES[:1])
    ugv = cfg.ugv
    dt, b = cfg.physics_dt_s, ugv.offset_b_m
    contacts = 0
    for _ in range(120):
        u = rng.normal(size=(n, 2))
        u *= 0.9 * ugv.max_point_speed_mps / np.maximum(np.hypot(u[:, 0], u[:, 1]), 1.0)[:, None]
        fast.step(u)
        contacts += sum(fast.step_collisions.values())
        for _ in range(cfg.substeps):
            for body, control, (u1, u2) in zip(ref.bodies, ref.controls, u, strict=True):
                th = body.angle + 1.5 * dt * body.angular_velocity
                c, s = math.cos(th), math.sin(th)
                v, w = c * u1 + s * u2, (c * u2 - s * u1) / b
                control.velocity = (v * c, v * s)
                control.angular_velocity = w
            ref.space.step(dt)
        got = np.array(
            [(*bd.position, bd.angle, *bd.velocity, bd.angular_velocity) for bd in fast.bodies]
        )
        want = np.array(
            [(*bd.position, bd.angle, *bd.velocity, bd.angular_velocity) for bd in ref.bodies]
        )
        np.testing.assert_array_equal(got, want)
    assert contacts > 0
    np.testing.assert_array_equal(fast.poses[:, :2], want[:, :2])


def test_outputs_are_read_only_and_never_rewritten():
    g = PymunkGrounds(config(2), 3)
    g.reset(np.ones(3, dtype=bool), np.zeros((3, 2, 3)) + [[0, 0, 0], [1, 0, 0]], [()] * 3)
    names = FIELDS + ("step_collisions",)
    held = {f: getattr(g, f) for f in names}
    kept = {f: a.copy() for f, a in held.items()}
    for a in held.values():
        assert not a.flags.writeable
    with pytest.raises(ValueError):
        held["poses"][0, 0, 0] = 1.0
    g.step(np.full((3, 2, 2), 0.3))
    g.step(np.full((3, 2, 2), -0.2), index=np.array([1]))
    g.reset(np.array([2]), np.zeros((1, 2, 3)) + [[0, 0, 0], [1, 1, 0]], [OBSTACLES[:1]])
    for f in names:
        np.testing.assert_array_equal(held[f], kept[f])
        assert not getattr(g, f).flags.writeable
    assert not np.array_equal(g.poses, kept["poses"])


def test_interface_matches_the_kinematic_batch():
    b, n = 2, 3
    p = np.zeros((b, n, 3)) + [[0, 0, 0], [0.5, 0, 1], [-0.5, 0.3, 2]]
    pm, kin = PymunkGrounds(config(n), b), BatchKinematicGround(config(n), b)
    assert pm.obstacles == kin.obstacles == [(), ()]
    for g in (pm, kin):
        g.reset(np.arange(b), p, [(), OBSTACLES[:1]])
        g.step(np.full((b, n, 2), 0.2))
    assert (pm.batch_size, pm.n) == (kin.batch_size, kin.n) == (b, n)
    assert pm.obstacles == kin.obstacles
    for f in FIELDS + ("step_collisions",):
        x, y = getattr(pm, f), getattr(kin, f)
        assert (x.shape, x.dtype) == (y.shape, y.dtype), f
    # contact-free motion: the two backends agree closely
    np.testing.assert_allclose(pm.point_positions, kin.point_positions, atol=5e-3)


def test_bad_inputs_raise_and_change_nothing():
    g = PymunkGrounds(config(2), 3)
    ok = np.zeros((3, 2, 3)) + [[0, 0, 0], [1, 0, 0]]
    g.reset(np.arange(3), ok, [()] * 3)
    kept = g.poses
    with pytest.raises(ValueError, match="config"):
        PymunkGrounds("cfg", 2)
    for bad in (0, 1.5, True):
        with pytest.raises(ValueError, match="batch_size"):
            PymunkGrounds(config(2), bad)
    with pytest.raises(ValueError, match="poses"):
        g.reset(np.arange(3), np.zeros((3, 3, 3)), [()] * 3)
    bad = ok.copy()
    bad[1, 0, 2] = np.nan
    with pytest.raises(ValueError, match="poses"):
        g.reset(np.arange(3), bad, [()] * 3)
    bad = ok.copy()
    bad[2, 1, 0] = 1.95  # disc through the wall (arena 2, radius 0.15)
    with pytest.raises(ValueError, match=r"poses\[2\]\[1\]\[0\]"):
        g.reset(np.arange(3), bad, [()] * 3)
    with pytest.raises(ValueError, match="obstacles"):
        g.reset(np.arange(3), ok, [()] * 2)
    with pytest.raises(ValueError, match=r"obstacles\[1\]\[0\]"):
        g.reset(np.arange(3), ok, [(), ("circle",), ()])
    with pytest.raises(ValueError, match="index"):
        g.reset(np.array([0, 0, 1]), ok, [()] * 3)
    with pytest.raises(ValueError, match="index"):
        g.reset(np.array([0, 1, 3]), ok, [()] * 3)
    with pytest.raises(ValueError, match="index"):
        g.reset(np.ones(2, dtype=bool), ok[:2], [()] * 2)
    with pytest.raises(ValueError, match="u has shape"):
        g.step(np.zeros((3, 2, 3)))
    u = np.zeros((3, 2, 2))
    u[2, 1, 0] = np.inf
    with pytest.raises(ValueError, match=r"u\[2, 1, 0\]"):
        g.step(u)
    with pytest.raises(ValueError, match=r"u\[2, 1, 0\]"):
        g.step(u, index=np.array([2]))
    with pytest.raises(ValueError, match="index"):
        g.step(np.zeros((3, 2, 2)), index=np.array([3]))
    assert g.poses is kept
    g.step(u, index=np.array([0, 1]))  # the unstepped world's row is not read
    assert np.isfinite(g.poses).all()


# --- compiled kernels against their references --------------------------------------
finite = st.floats(-50, 50, allow_nan=False)


def frame_outputs_reference(config: SimConfig, rows: np.ndarray, before):
    """``ground._frame_outputs`` (its docstring) in element-wise numpy: the readable
    reference of its compiled kernel ``ground._frame_kernel_py``, the same operations in
    the same order (so a world of a stack gets the bits it gets alone)."""
    b = config.ugv.offset_b_m
    st = rows[..., [1, 2, 0, 3, 4, 5]]
    st[..., 2] = (st[..., 2] + np.pi) % (2 * np.pi) - np.pi
    c, s = np.cos(st[..., 2]), np.sin(st[..., 2])
    poses = st[..., :3]
    velocities = st[..., 3:]
    points = st[..., :2] + b * np.stack([c, s], axis=-1)
    point_vel = st[..., 3:5] + b * st[..., 5:6] * np.stack([-s, c], axis=-1)
    if before is None:
        return poses, velocities, points, point_vel, None
    cfg_u = config.ugv
    half_base = 0.5 * cfg_u.wheel_base_m
    inv_r = 1.0 / cfg_u.wheel_radius_m
    limit = cfg_u.max_wheel_speed_radps * (config.physics_dt_s * config.substeps)
    dth = (poses[..., 2] - before[..., 2] + np.pi) % (2 * np.pi) - np.pi
    mid = before[..., 2] + 0.5 * dth
    dxy = poses[..., :2] - before[..., :2]
    ds = dxy[..., 0] * np.cos(mid) + dxy[..., 1] * np.sin(mid)
    travel = np.stack([ds + half_base * dth, ds - half_base * dth], axis=-1) * inv_r
    np.clip(travel, -limit, limit, out=travel)
    return poses, velocities, points, point_vel, travel


@settings(max_examples=60, deadline=None)
@given(
    rows=arrays(np.float64, (5, 6), elements=finite),
    delta=arrays(np.float64, (5, 3), elements=st.floats(-0.06, 0.06)),
)
def test_frame_kernel_gives_the_numpy_reference_bits(rows, delta):
    cfg = config(5)
    before = rows[:, [1, 2, 0]] - delta  # travel around the wheel limit, clipped or not
    for prev in (before, None):
        want = frame_outputs_reference(cfg, rows, prev)
        got = ground._frame_outputs(cfg, rows, prev)
        for x, y in zip(got, want, strict=True):
            if y is None:
                assert x is None
            else:
                np.testing.assert_array_equal(x, y)
    # the stacked form: each world of a stack gets its own bits
    stack = ground._frame_outputs(cfg, np.stack([rows, rows[::-1]]), np.stack([before] * 2))
    want = frame_outputs_reference(cfg, rows, before)
    for x, y in zip(stack, want, strict=True):
        np.testing.assert_array_equal(x[0], y)


@settings(max_examples=60, deadline=None)
@given(
    state=arrays(np.float64, (7, 6), elements=finite),
    u=arrays(np.float64, (3, 2), elements=st.floats(-1, 1)),
    scale=st.sampled_from([0.05, 0.3, 20.0]),  # free, near the wheel limit, saturated
)
def test_drive_kernel_gives_the_python_reference_bits(state, u, scale):
    u = u * scale
    rows, controls = np.array([4, 0, 2]), np.array([1, 6, 3])
    args = (1.5 / 240, 0.2, 0.12, 1 / 0.05, 14.0)
    got, want = np.zeros((7, 3)), np.zeros((7, 3))
    ground._drive(state, rows, controls, u, *args, got)
    ground._drive_py(state, rows, controls, u, *args, want)  # the plain Python function
    np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(got[[0, 2, 4, 5]], state[[0, 2, 4, 5], 3:])


def test_clear_of_walls_never_hides_a_robot_the_broad_phase_marks():
    """``_clear_of_walls`` (the one-world shortcut of the step) is conservative: when it
    says a world is clear, ``_broad_phase`` marks no robot near a wall."""
    from uavugv_env.sim import ground as gmod

    cfg = SimConfig(num_ugvs=4)
    consts = gmod._ground_constants(cfg)
    inner = consts[0]
    rng = np.random.default_rng(5)
    clear = marked = 0
    for _ in range(3000):
        poses = rng.uniform(-1.0, 1.0, (4, 3)) * (inner + 0.05)
        vel = rng.standard_normal((4, 3)) * rng.choice([0.0, 0.1, 1.0, 20.0])
        if rng.random() < 0.3:  # at the margin of the test
            k = int(rng.integers(4))
            reach = consts[1] * max(np.hypot(*vel[k, :2]), consts[2])
            poses[k, int(rng.integers(2))] = (inner - reach) * rng.choice([1, -1])
        wall, _ = gmod._broad_phase(cfg, poses[None], vel[None], consts)
        if gmod._clear_of_walls(poses, vel, consts):
            clear += 1
            assert not wall.any()
        marked += bool(wall.any())
    assert clear > 300 and marked > 300  # both sides exercised
