"""The kinematic ground backend (uavugv_env.sim.kinematic_ground; design.md §2, UGVs).

Unicycle ẋ = v cos θ, ẏ = v sin θ, θ̇ = ω; point B = p + b (cos θ, sin θ) driven at u by
v = cos θ u1 + sin θ u2, ω = (-sin θ u1 + cos θ u2) / b; wheel speeds (v ± ω L/2) / r.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
from _kinematic_reference import ReferenceKinematicGround
from gymnasium.utils.env_checker import check_env
from hypothesis import given, settings
from hypothesis import strategies as st
from pettingzoo.test import parallel_api_test

import uavugv_env
from uavugv_env.sim.config import (
    CircleObstacle,
    PolygonObstacle,
    SimConfig,
    UGVConfig,
    WorldConfig,
)
from uavugv_env.sim.ground import GroundWorld, PymunkGrounds
from uavugv_env.sim.kinematic_ground import (
    COLLISION_KEYS,
    BatchKinematicGround,
    KinematicGroundWorld,
)
from uavugv_env.sim.simulator import Simulator

UGV = UGVConfig()
V_MAX = UGV.max_point_speed_mps
angles = st.floats(-math.pi, math.pi, allow_nan=False)
OBSTACLES = (
    CircleObstacle((1.0, 1.0), 0.4),
    PolygonObstacle(((-1.5, -1.5), (-0.7, -1.5), (-0.7, -0.7), (-1.5, -0.9))),
    CircleObstacle((-1.2, 1.3), 0.3),
    PolygonObstacle(((0.8, -1.6), (1.6, -0.8), (0.8, -0.4))),
)


def config(n: int = 1, arena: float = 100.0, obstacles=(), rate: float = 240.0) -> SimConfig:
    return SimConfig(
        num_ugvs=n,
        world=WorldConfig(
            arena_half_size_m=arena,
            obstacles=obstacles,
            physics_rate_hz=rate,
            ground_backend="kinematic",
        ),
    )


def world(n: int = 1, arena: float = 100.0, obstacles=(), rate: float = 240.0):
    return KinematicGroundWorld(config(n, arena, obstacles, rate))


def wrap(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def heading(th):
    return np.stack([np.cos(th), np.sin(th)], axis=-1)


# --- agreement with pymunk ---------------------------------------------------------
def smooth_commands(rng, n: int, steps: int, dt: float, th0):
    """Smooth random point velocities: speed in [0.18, 0.72]·V_MAX ramped up over 0.5 s,
    direction starting within 86° of the heading and turning at most ~1 rad/s."""
    fs, ps = rng.uniform(0.1, 0.5, (2, n)), rng.uniform(0, 2 * np.pi, (2, n))
    turn = rng.uniform(-1, 1, n)
    phi0 = th0 + rng.uniform(-1.5, 1.5, n)
    out = []
    for i in range(steps):
        t = i * dt
        sp = (0.5 + 0.3 * np.sin(2 * np.pi * fs[0] * t + ps[0])) * 0.9 * V_MAX * min(1, t / 0.5)
        phi = phi0 + turn * (np.sin(2 * np.pi * fs[1] * t + ps[1]) - np.sin(ps[1])) / (
            2 * np.pi * fs[1]
        )
        out.append(sp[:, None] * heading(phi))
    return out


def max_difference(seed: int, rate: float, seconds: float = 4.0):
    n = 4
    kin = world(n, rate=rate)
    pym = GroundWorld(config(n, rate=rate))
    rng = np.random.default_rng(seed)
    th0 = rng.uniform(-np.pi, np.pi, n)
    poses = np.column_stack([np.arange(n) * 5.0, np.zeros(n), th0])
    kin.reset(poses)
    pym.reset(poses)
    dt = kin.config.control_dt_s
    e_pt = e_xy = e_th = 0.0
    for u in smooth_commands(rng, n, round(seconds / dt), dt, th0):
        kin.step(u)
        pym.step(u)
        assert kin.step_collisions == pym.step_collisions == dict.fromkeys(COLLISION_KEYS, 0)
        e_pt = max(e_pt, float(np.abs(kin.point_positions - pym.point_positions).max()))
        e_xy = max(e_xy, float(np.abs(kin.poses[:, :2] - pym.poses[:, :2]).max()))
        e_th = max(e_th, float(np.abs(wrap(kin.poses[:, 2] - pym.poses[:, 2])).max()))
    return e_pt, e_xy, e_th


@settings(max_examples=6, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_agrees_with_pymunk_on_contact_free_motion(seed):
    """4 s of smooth random commands (within the unsaturated speed, no contacts).

    Tolerance: pymunk moves each body with the velocity solved in the *previous* substep
    and reaches it through a finite traction force, so its point B runs about one
    substep behind the exact solution: |u| dt_phys = 0.56 m/s / 240 Hz = 2.3 mm, and the
    heading by ω dt_phys (≲ 0.01 rad at these commands' turn rates). Points and axles
    within 3 mm, headings within 0.015 rad; measured: ≤ 1.9 mm and ≤ 0.010 rad.
    """
    e_pt, e_xy, e_th = max_difference(seed, 240.0)
    assert e_pt <= 3e-3
    assert e_xy <= 3e-3
    assert e_th <= 0.015


def test_agreement_improves_with_the_physics_rate():
    """The difference is pymunk's one-substep lag: at 4× the rate it is ≤ 1/2 (≈ 1/4)."""
    coarse = max_difference(3, 240.0, seconds=3.0)
    fine = max_difference(3, 960.0, seconds=3.0)
    assert fine[0] <= 0.5 * coarse[0] and fine[2] <= 0.5 * coarse[2]
    assert fine[0] <= 1e-3


# --- batched == single -------------------------------------------------------------
def test_batch_equals_single_world_adapters():
    b, n = 5, 3
    cfg = config(n, arena=2.0, obstacles=OBSTACLES[:2])
    rng = np.random.default_rng(4)
    poses = np.concatenate(
        [rng.uniform(-1.8, 1.8, (b, n, 2)), rng.uniform(-3, 3, (b, n, 1))], axis=2
    )
    obstacles = [
        OBSTACLES[:2] + tuple(CircleObstacle(tuple(rng.uniform(-2, 2, 2)), 0.3) for _ in range(k))
        for k in range(b)
    ]
    batch = BatchKinematicGround(cfg, b)
    batch.reset(np.arange(b), poses, obstacles)
    singles = [KinematicGroundWorld(cfg) for _ in range(b)]
    for w, p, ob in zip(singles, poses, obstacles, strict=True):
        w.reset(p, ob)
    for _ in range(120):
        u = rng.normal(size=(b, n, 2)) * 0.8
        batch.step(u)
        for i, w in enumerate(singles):
            w.step(u[i])
    for i, w in enumerate(singles):
        np.testing.assert_array_equal(batch.poses[i], w.poses)
        np.testing.assert_array_equal(batch.point_positions[i], w.point_positions)
        np.testing.assert_array_equal(batch.wheel_angles[i], w.wheel_angles)
        np.testing.assert_array_equal(batch.velocities[i], w.velocities)
    # a partial reset leaves the other worlds alone
    keep = batch.poses.copy()
    batch.reset(np.array([2]), poses[2:3], obstacles[2:3])
    np.testing.assert_array_equal(batch.poses[[0, 1, 3, 4]], keep[[0, 1, 3, 4]])
    np.testing.assert_allclose(batch.poses[2], poses[2], atol=1e-15)
    assert not batch.wheel_angles[2].any() and not batch.step_collisions[2].any()


def test_outputs_are_read_only_and_never_rewritten():
    g = BatchKinematicGround(config(2), 3)
    g.reset(np.ones(3, dtype=bool), np.zeros((3, 2, 3)) + [[0, 0, 0], [2, 0, 0]], [()] * 3)
    held = g.poses
    before = held.copy()
    with pytest.raises(ValueError):
        held[0, 0, 0] = 1.0
    g.step(np.full((3, 2, 2), 0.3))
    np.testing.assert_array_equal(held, before)
    assert g.poses.shape == (3, 2, 3) and g.point_positions.shape == (3, 2, 2)
    assert g.velocities.shape == (3, 2, 3) and g.point_velocities.shape == (3, 2, 2)
    assert g.wheel_angles.shape == g.last_wheel_speeds.shape == (3, 2, 2)
    assert g.step_collisions.shape == (3, 3) and g.step_collisions.dtype == np.int64
    # copies and unpickled grounds publish read-only arrays too
    import copy
    import pickle

    g.poses, g.point_positions  # noqa: B018 (cached)
    for c in (copy.deepcopy(g), pickle.loads(pickle.dumps(g))):
        for a in (c.poses, c.point_positions, c.wheel_angles, c.step_collisions):
            with pytest.raises(ValueError):
                a.flat[0] = 1.0


# --- kinematics ----------------------------------------------------------------------
@settings(max_examples=60, deadline=None)
@given(th0=angles, phi=angles, frac=st.floats(0.0, 0.999), steps=st.integers(1, 40))
def test_point_tracks_constant_command_exactly(th0, phi, frac, steps):
    """Unsaturated: B moves at exactly u, whatever the heading (known answer).

    Speeds stay below V_MAX: at exactly V_MAX, rounding in ``V_MAX · (cos, sin)`` can put
    |u| an ulp above ``max_point_speed_mps``, where the saturated (midpoint) law applies
    and the known answer is off by ~1e-5 m (hypothesis found frac = 1.0)."""
    w = world(1)
    w.reset([[0.3, -0.2, th0]])
    pb = w.point_positions
    u = frac * V_MAX * heading(np.array([phi]))
    for _ in range(steps):
        w.step(u)
        np.testing.assert_allclose(w.point_velocities, u, atol=1e-12)
    dt = w.config.control_dt_s
    np.testing.assert_allclose(w.point_positions, pb + u * steps * dt, atol=1e-12)
    assert abs(math.hypot(*np.cos(w.poses[0, 2:]), *np.sin(w.poses[0, 2:])) - 1) < 1e-12


@settings(max_examples=60, deadline=None)
@given(psi0=st.floats(-3.0, 3.0), speed=st.floats(0.05, 0.999), steps=st.integers(1, 30))
def test_heading_follows_the_tractrix(psi0, speed, steps):
    """Known answer: tan(ψ/2) = tan(ψ0/2) exp(-|u| t / b), ψ the angle from θ to u.

    Speeds stay below V_MAX: at exactly V_MAX, rounding in ``V_MAX · (cos, sin)`` can put
    |u| an ulp above ``max_point_speed_mps``, where the midpoint integrator applies."""
    w = world(1)
    w.reset([[0.0, 0.0, 0.0]])
    u = speed * V_MAX * heading(np.array([psi0]))
    for _ in range(steps):
        w.step(u)
    t = steps * w.config.control_dt_s
    psi = 2 * math.atan(math.tan(psi0 / 2) * math.exp(-speed * V_MAX * t / UGV.offset_b_m))
    assert w.poses[0, 2] == pytest.approx(psi0 - psi, abs=1e-9)


def test_zero_command_stands_still_and_reversal_is_straight():
    w = world(2)
    w.reset([[0.0, 0.0, 0.4], [3.0, 0.0, 0.0]])
    w.step([[0.0, 0.0], [-0.3, 0.0]])  # exactly behind: the unstable equilibrium
    np.testing.assert_allclose(w.poses[0], [0.0, 0.0, 0.4], atol=1e-15)
    assert w.poses[1, 2] == pytest.approx(0.0, abs=1e-15)
    assert w.poses[1, 0] == pytest.approx(3.0 - 0.3 / 30.0, abs=1e-12)


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_wheel_speeds_respect_limit_under_huge_commands(seed):
    rng = np.random.default_rng(seed)
    n = 4
    w = world(n)
    w.reset(np.column_stack([np.arange(n) * 20.0 - 30.0, np.zeros(n), rng.uniform(-3, 3, n)]))
    wmax = UGV.max_wheel_speed_radps
    dt = w.config.control_dt_s
    for _ in range(40):
        u = rng.normal(size=(n, 2)) * 10.0 ** rng.uniform(-1, 3)
        before = w.poses
        w.step(u)
        assert np.all(np.isfinite(w.poses))
        assert np.all(np.abs(w.last_wheel_speeds) <= wmax * (1 + 1e-9))
        speed = np.linalg.norm(w.poses[:, :2] - before[:, :2], axis=1) / dt
        assert np.all(speed <= UGV.max_speed_mps * (1 + 1e-9))  # the motion itself, too
        vel = w.velocities
        peak = np.abs(vel[:, 2]) * 0.5 * UGV.wheel_base_m + np.linalg.norm(vel[:, :2], axis=1)
        assert np.all(peak / UGV.wheel_radius_m <= wmax * (1 + 1e-9))
    u = rng.normal(size=(n, 2)) * 100.0
    for _ in range(40):  # a constant huge command ends at the limit
        w.step(u)
    assert float(np.abs(w.last_wheel_speeds).max()) == pytest.approx(wmax, rel=1e-6)


def test_saturated_command_converges_to_full_speed_along_u():
    w = world(1)
    w.reset([[0.0, 0.0, 2.5]])
    for _ in range(60):
        w.step([[5.0, 0.0]])
    assert w.poses[0, 2] == pytest.approx(0.0, abs=1e-6)
    np.testing.assert_allclose(w.velocities[0], [UGV.max_speed_mps, 0.0, 0.0], atol=1e-6)
    np.testing.assert_allclose(w.last_wheel_speeds, [[25.0, 25.0]], rtol=1e-6)


# --- contacts -----------------------------------------------------------------------
def test_no_interpenetration_over_long_crowded_runs():
    """8 robots driven hard at each other, the obstacles and the walls, 2 × 20 s."""
    a, n = 3.0, 8
    r = UGV.radius_m
    tol = 1e-4
    targets = np.array([(1.0, 1.0), (-1.1, -1.15), (-1.2, 1.3), (1.07, -0.93)])
    iu = np.triu_indices(n, 1)
    totals = dict.fromkeys(COLLISION_KEYS, 0)
    xy = [
        (-2.5, -2.5),
        (0, -2.5),
        (2.5, -2.5),
        (-2.5, 0),
        (0, 0),
        (2.5, 0.2),
        (-2.5, 2.5),
        (2.5, 2.5),
    ]
    for seed in (0, 1):
        w = world(n, arena=a, obstacles=OBSTACLES)
        w.reset(np.array([[x, y, 0.0] for x, y in xy]))
        rng = np.random.default_rng(seed)
        tgt = None
        for k in range(600):
            if k % 30 == 0:  # an obstacle, another robot, or a point beyond the walls
                pts = w.point_positions
                kind = rng.integers(0, 3, n)[:, None]
                out = 5.0 * heading(rng.uniform(-np.pi, np.pi, n))
                tgt = np.where(
                    kind == 0,
                    targets[rng.integers(0, len(targets), n)],
                    np.where(kind == 1, pts[rng.permutation(n)], out),
                )
            before = w.poses
            d = tgt - w.point_positions
            w.step(5.0 * d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-9))
            p = w.poses[:, :2]
            assert np.all(np.isfinite(w.poses))
            dist = np.linalg.norm(p[:, None] - p[None], axis=2)[iu]
            assert dist.min() >= 2 * r - tol, f"UGVs overlap at frame {k}"
            for ob in OBSTACLES:
                assert ob.signed_distance(p).min() >= r - tol, f"UGV inside {ob} at frame {k}"
            assert np.abs(p).max() <= a - r + 1e-12, f"UGV outside the arena at frame {k}"
            jump = np.linalg.norm(p - before[:, :2], axis=1).max()
            assert jump <= 0.2, f"a UGV moved {jump} m in one frame"  # no teleporting
            for key, v in w.step_collisions.items():
                totals[key] += v
    assert totals["ugv_ugv"] > 0 and totals["ugv_obstacle"] > 0 and totals["ugv_wall"] > 0


def test_batched_crowd_stays_apart():
    """Many worlds of 6 robots squeezed towards their centres: no overlaps anywhere."""
    b, n = 64, 6
    g = BatchKinematicGround(config(n, arena=1.5), b)
    rng = np.random.default_rng(2)
    ang = np.linspace(0, 2 * np.pi, n, endpoint=False)
    centres = rng.uniform(-0.5, 0.5, (b, 1, 2))
    xy = centres + 0.8 * heading(ang)[None]
    poses = np.concatenate([xy, rng.uniform(-3, 3, (b, n, 1))], axis=2)
    square = PolygonObstacle(((-0.1, -0.1), (0.1, -0.1), (0.1, 0.1), (-0.1, 0.1)))
    g.reset(np.arange(b), poses, [(square,)] * b)
    r = UGV.radius_m
    for _ in range(90):
        g.step(-(g.point_positions - centres) * 3.0)
        p = g.poses[..., :2]
        d = np.linalg.norm(p[:, :, None] - p[:, None], axis=3) + np.eye(n) * 9
        assert d.min() >= 2 * r - 1e-4
        assert square.signed_distance(p.reshape(-1, 2)).min() >= r - 1e-4
        assert np.abs(p).max() <= 1.5 - r + 1e-12


def test_worlds_with_fewer_polygons_than_slots_stay_finite():
    """Empty polygon slots (a world with fewer polygons than another) are far away and
    harmless: overlapping robots next to them are separated, nothing becomes NaN."""
    b, n = 3, 3
    g = BatchKinematicGround(config(n, arena=2.0), b)
    poses = np.zeros((b, n, 3))
    poses[:, :, 0] = [-0.1, 0.0, 0.1]  # all overlapping
    g.reset(np.arange(b), poses, [(), OBSTACLES[1:2], OBSTACLES[1:2] + OBSTACLES[3:4]])
    for _ in range(5):
        g.step(np.zeros((b, n, 2)))
        assert np.isfinite(g.poses).all() and np.isfinite(g.velocities).all()
    p = g.poses[..., :2]
    d = np.linalg.norm(p[:, :, None] - p[:, None], axis=3) + np.eye(n) * 9
    assert d.min() >= 2 * UGV.radius_m - 1e-9
    assert g.step_collisions[0].tolist() == [0, 0, 0]  # the pushes began in the first step


def test_capped_commands_leave_the_callers_array_alone():
    g = BatchKinematicGround(config(2, arena=5.0), 3)
    g.reset(np.arange(3), np.zeros((3, 2, 3)) + [[[-1, 0, 0], [1, 0, 0]]], [()] * 3)
    u = np.full((3, 2, 2), 1e3)
    u[1] = 0.1
    before = u.copy()
    g.step(u)
    np.testing.assert_array_equal(u, before)
    assert np.all(g.last_wheel_speeds <= UGV.max_wheel_speed_radps + 1e-9)


@pytest.mark.parametrize("n", [2, 3, 4, 6])
def test_pair_pushes_sum_in_pair_order(n):
    """The numpy reference's Jacobi push of each robot is the sum of its pair terms in pair order, exactly
    the product with the signed pair-incidence matrix."""
    g = ReferenceKinematicGround(config(n), 1)
    rng = np.random.default_rng(n)
    m = n * (n - 1) // 2
    gap = -rng.uniform(0, 0.05, (50, m))
    direc = np.exp(1j * rng.uniform(-np.pi, np.pi, (50, m)))
    walls = np.ones((50, n, 4))
    over, delta = g._pushes([(gap, direc, None)], walls, np.zeros((50, n), dtype=complex))
    iu, ju = np.triu_indices(n, 1)
    incidence = np.zeros((m, n), dtype=complex)
    incidence[np.arange(m), ju] = 1.0
    incidence[np.arange(m), iu] = -1.0
    np.testing.assert_array_equal(delta, (0.5 * -gap * direc) @ incidence)
    assert over.all()


def test_collision_counters():
    # head-on: exactly one ugv_ugv contact begins, and it persists
    w = world(2, arena=5.0)
    w.reset([[-1.0, 0.0, 0.0], [1.0, 0.0, math.pi]])
    per_step = []
    for _ in range(90):
        w.step(np.array([[0.5, 0.0], [-0.5, 0.0]]))
        per_step.append(w.step_collisions)
    total = {k: sum(c[k] for c in per_step) for k in COLLISION_KEYS}
    assert total == {"ugv_ugv": 1, "ugv_obstacle": 0, "ugv_wall": 0}
    np.testing.assert_allclose(w.poses[:, 0], [-UGV.radius_m, UGV.radius_m], atol=1e-9)
    np.testing.assert_allclose(w.velocities[:, :2], 0.0, atol=1e-9)  # blocked: no velocity
    # they part and meet again: a second begin
    for _ in range(30):
        w.step(np.array([[-0.5, 0.0], [0.5, 0.0]]))
    for _ in range(40):
        w.step(np.array([[0.5, 0.0], [-0.5, 0.0]]))
        total["ugv_ugv"] += w.step_collisions["ugv_ugv"]
    assert total["ugv_ugv"] == 2
    # into a wall (one), a circle and a polygon
    w = world(1, arena=2.0)
    w.reset([[1.0, 0.0, 0.0]])
    t = [w.step([[0.5, 0.0]]) or w.step_collisions["ugv_wall"] for _ in range(90)]
    assert sum(t) == 1
    assert w.poses[0, 0] == pytest.approx(2.0 - UGV.radius_m, abs=1e-12)
    for ob in (
        CircleObstacle((1.0, 0.0), 0.3),
        PolygonObstacle(((0.8, -0.5), (1.5, -0.5), (1.5, 0.5), (0.8, 0.5))),
    ):
        w = world(1, arena=5.0, obstacles=(ob,))
        w.reset([[-0.5, 0.0, 0.0]])
        t = [w.step([[0.5, 0.0]]) or w.step_collisions["ugv_obstacle"] for _ in range(90)]
        assert sum(t) == 1
        assert ob.signed_distance(w.poses[:, :2])[0] == pytest.approx(UGV.radius_m, abs=1e-9)
    # apart: never a count
    w = world(3, arena=10.0, obstacles=(CircleObstacle((0.0, 5.0), 0.5),))
    w.reset([[-5.0, 0.0, 0.0], [0.0, 0.0, 0.0], [5.0, 0.0, 0.0]])
    for _ in range(60):
        w.step(np.full((3, 2), [0.0, -0.3]))
        assert w.step_collisions == dict.fromkeys(COLLISION_KEYS, 0)


def test_overlapping_start_counts_in_the_first_step_and_is_resolved():
    w = world(2, arena=5.0)
    w.reset([[0.0, 0.0, 0.0], [0.1, 0.0, 0.0]])
    w.step(np.zeros((2, 2)))
    assert w.step_collisions["ugv_ugv"] == 1
    p = w.poses
    assert np.linalg.norm(p[0, :2] - p[1, :2]) == pytest.approx(2 * UGV.radius_m, abs=1e-9)
    np.testing.assert_array_equal(p[:, 2], [0.0, 0.0])  # pushes never turn a robot


def test_blocked_robot_encoders_stand_still():
    a = 2.0
    w = world(1, arena=a)
    w.reset([[1.0, 0.0, 0.0]])
    free = 0.5 / UGV.wheel_radius_m * w.config.control_dt_s
    inc = []
    for _ in range(90):
        before = w.wheel_angles
        w.step([[0.5, 0.0]])
        inc.append(w.wheel_angles - before)
    inc = np.array(inc)[:, 0, :]
    np.testing.assert_allclose(inc[5], [free, free], rtol=1e-9)
    assert np.abs(inc[-30:]).max() < 1e-9


def test_determinism_bit_identical():
    def run():
        w = BatchKinematicGround(config(6, arena=2.0), 4)
        rng = np.random.default_rng(11)
        poses = np.concatenate(
            [rng.uniform(-1.8, 1.8, (4, 6, 2)), rng.uniform(-3, 3, (4, 6, 1))], axis=2
        )
        w.reset(np.arange(4), poses, [OBSTACLES[:2]] * 4)
        counts = 0
        for _ in range(200):
            w.step(rng.normal(size=(4, 6, 2)) * 2.0)
            counts += w.step_collisions.sum()
        return w.poses, w.wheel_angles, w.velocities, counts

    a, b = run(), run()
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)


# --- validation ---------------------------------------------------------------------
def test_bad_inputs_raise():
    g = BatchKinematicGround(config(2), 3)
    ok = np.zeros((3, 2, 3)) + [[0, 0, 0], [1, 0, 0]]
    with pytest.raises(ValueError, match="poses"):
        g.reset(np.arange(3), np.zeros((3, 3, 3)), [()] * 3)
    with pytest.raises(ValueError, match="poses"):
        bad = ok.copy()
        bad[1, 0, 2] = np.nan
        g.reset(np.arange(3), bad, [()] * 3)
    with pytest.raises(ValueError, match="obstacles"):
        g.reset(np.arange(3), ok, [()] * 2)
    with pytest.raises(ValueError, match="obstacles"):
        g.reset(np.arange(3), ok, [(), ("circle",), ()])
    with pytest.raises(ValueError, match="index"):
        g.reset(np.array([0, 0, 1]), ok, [()] * 3)
    with pytest.raises(ValueError, match="index"):
        g.reset(np.array([0, 1, 3]), ok, [()] * 3)
    with pytest.raises(ValueError, match="index"):
        g.reset(np.ones(2, dtype=bool), ok[:2], [()] * 2)
    g.reset(np.arange(3), ok, [()] * 3)
    with pytest.raises(ValueError, match="u has shape"):
        g.step(np.zeros((3, 2, 3)))
    u = np.zeros((3, 2, 2))
    u[2, 1, 0] = np.inf
    with pytest.raises(ValueError, match=r"u\[2, 1, 0\]"):
        g.step(u)
    w = world(2)
    with pytest.raises(ValueError, match="point_velocity_cmd"):
        w.step(np.zeros((3, 2)))
    with pytest.raises(ValueError, match="point_velocity_cmd"):
        w.step([[np.nan, 0.0], [0.0, 0.0]])
    with pytest.raises(ValueError, match="poses"):
        w.reset(np.zeros((2, 2)))
    with pytest.raises(ValueError, match="ground_backend='box2d'"):
        WorldConfig(ground_backend="box2d")


# --- simulator and environments -----------------------------------------------------
def test_simulator_uses_the_configured_backend():
    sim = Simulator(config(3, arena=4.0, obstacles=OBSTACLES[:1]))
    assert isinstance(sim.world.ground, BatchKinematicGround)
    sim.reset(np.random.default_rng(0), [0, 0, 4.0], 0.0, [[0, 0, 0], [0.5, 0, 1], [-0.5, 0, 2]])
    sim.step([0, 0, 0], 0.0, np.full((3, 2), 0.2))
    frame = sim.sense()
    assert frame.wheel_increments.shape == (3, 2) and np.all(np.isfinite(frame.odometry_poses))
    assert isinstance(Simulator(SimConfig()).world.ground, PymunkGrounds)


def _rollout(env, seed: int, steps: int = 60):
    obs, _ = env.reset(seed=seed)
    env.action_space.seed(seed)
    out = [obs]
    for _ in range(steps):
        obs, reward, term, trunc, info = env.step(env.action_space.sample())
        out.append(np.append(obs, reward))
        if term or trunc:
            obs, _ = env.reset()
    return np.concatenate(out)


def test_gym_env_with_kinematic_backend():
    env = gym.make("UavUgv-v0", ground_backend="kinematic", num_random_obstacles=2)
    check_env(env.unwrapped)
    a = _rollout(env, 3)
    b = _rollout(gym.make("UavUgv-v0", ground_backend="kinematic", num_random_obstacles=2), 3)
    np.testing.assert_array_equal(a, b)
    env.close()


def test_parallel_api_with_kinematic_backend():
    parallel_api_test(uavugv_env.parallel_env(ground_backend="kinematic"), num_cycles=100)


def test_a_step_of_some_worlds_leaves_the_others_exactly_as_they_were():
    """The batch protocol: ``step(u, index)`` advances only ``index``; a world stepped
    alone in a batch of three equals a batch of one given the same commands."""
    cfg = config(4)
    batch, one = BatchKinematicGround(cfg, 3), BatchKinematicGround(cfg, 1)
    rng = np.random.default_rng(0)
    poses = np.stack([np.c_[rng.uniform(-1, 1, (4, 2)), rng.uniform(-3, 3, 4)] for _ in range(3)])
    batch.reset(np.arange(3), poses, [(), (), ()])
    one.reset(np.array([0]), poses[1:2], [()])
    before = [a.copy() for a in (batch.poses, batch.wheel_angles, batch.velocities)]
    for _ in range(40):
        u = rng.uniform(-1.0, 1.0, (3, 4, 2))
        batch.step(u, np.array([1]))
        one.step(u[1:2])
    for a, b0 in zip((batch.poses, batch.wheel_angles, batch.velocities), before, strict=True):
        np.testing.assert_array_equal(a[[0, 2]], b0[[0, 2]])
    np.testing.assert_array_equal(batch.poses[1], one.poses[0])
    np.testing.assert_array_equal(batch.wheel_angles[1], one.wheel_angles[0])


def test_published_points_are_the_numpy_points_bits():
    """The kernel's points B (published by a step of every world) are numpy's
    complex ``P + b z`` of the published state, bit for bit, also with contacts."""
    from uavugv_env.sim.config import SimConfig, WorldConfig
    from uavugv_env.sim.kinematic_ground import BatchKinematicGround

    cfg = SimConfig(
        num_ugvs=5, world=WorldConfig(ground_backend="kinematic", arena_half_size_m=1.2)
    )
    g = BatchKinematicGround(cfg, 3)
    rng = np.random.default_rng(7)
    poses = rng.uniform(-0.9, 0.9, (3, 5, 3))
    poses[..., 2] *= 4.0
    poses[0, :, 2] = [0.0, np.pi / 2, -np.pi, np.pi, -0.0]  # exact axes (signed zeros)
    g.reset(np.arange(3), poses, [(), (), ()])
    for _ in range(25):
        g.step(rng.uniform(-0.8, 0.8, (3, 5, 2)))
        assert g.point_positions.tobytes() == g._make_points().tobytes()
    g.step(np.zeros((3, 5, 2)), index=np.array([1]))  # a partial step: numpy's points
    assert g.point_positions.tobytes() == g._make_points().tobytes()


def test_a_partial_reset_keeps_the_other_worlds_poses_and_points():
    """After a step, resetting some worlds recomputes only their rows of the published
    poses and points: the result is the full recomputation's, bit for bit."""
    g = BatchKinematicGround(config(3), 5)
    rng = np.random.default_rng(3)
    start = np.zeros((5, 3, 3))
    start[..., 0] = [0.0, 1.0, 2.0]
    g.reset(np.arange(5), start, [()] * 5)
    g.step(rng.uniform(-0.5, 0.5, (5, 3, 2)))
    before = g.poses.copy(), g.point_positions.copy()
    new = start[[1, 3]] + [0.1, -0.2, 2.5]
    g.reset(np.array([1, 3]), new, [()] * 2)
    keep = [0, 2, 4]
    np.testing.assert_array_equal(g.poses[keep], before[0][keep])
    np.testing.assert_array_equal(g.point_positions[keep], before[1][keep])
    np.testing.assert_array_equal(g.poses, g._make_poses())
    np.testing.assert_array_equal(g.point_positions, g._make_points())
    np.testing.assert_allclose(g.poses[[1, 3]], new, rtol=0, atol=1e-12)
