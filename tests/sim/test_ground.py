"""The pymunk ground world (uavugv_env.sim.ground; design.md §2, UGVs).

Unicycle ẋ = v cos θ, ẏ = v sin θ, θ̇ = ω; point B = p + b (cos θ, sin θ) driven at u by
v = cos θ u1 + sin θ u2, ω = (-sin θ u1 + cos θ u2) / b; wheel speeds (v ± ω L/2) / r.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from uavugv_env.sim.config import (
    CircleObstacle,
    PolygonObstacle,
    SimConfig,
    UGVConfig,
    WorldConfig,
)
from uavugv_env.sim.ground import GroundWorld, feedback_linearization, limit_wheel_speeds

UGV = UGVConfig()
V_MAX = UGV.max_point_speed_mps
angles = st.floats(-math.pi, math.pi, allow_nan=False)


def world(n: int = 1, arena: float = 100.0, obstacles=(), rate: float = 240.0) -> GroundWorld:
    cfg = SimConfig(
        num_ugvs=n,
        world=WorldConfig(arena_half_size_m=arena, obstacles=obstacles, physics_rate_hz=rate),
    )
    return GroundWorld(cfg)


def heading(th):
    return np.stack([np.cos(th), np.sin(th)], axis=-1)


# --- feedback linearization ---------------------------------------------------------
def test_feedback_linearization_known_answers():
    b = 0.1
    v, w = feedback_linearization([1.0, 0.0], 0.0, b)
    assert (float(v), float(w)) == pytest.approx((1.0, 0.0), abs=1e-15)
    v, w = feedback_linearization([0.0, 1.0], 0.0, b)
    assert (float(v), float(w)) == pytest.approx((0.0, 1.0 / b), abs=1e-15)
    v, w = feedback_linearization([0.0, 1.0], math.pi / 2, b)
    assert (float(v), float(w)) == pytest.approx((1.0, 0.0), abs=1e-15)
    v, w = feedback_linearization([1.0, 0.0], math.pi / 2, 0.25)
    assert (float(v), float(w)) == pytest.approx((0.0, -4.0), abs=1e-15)


@settings(max_examples=200, deadline=None)
@given(th=angles, ux=st.floats(-5, 5), uy=st.floats(-5, 5), b=st.floats(0.01, 1.0))
def test_feedback_linearization_inverts_the_point_kinematics(th, ux, uy, b):
    v, w = feedback_linearization([ux, uy], th, b)
    # ṗ_B = v h(θ) + b ω h⊥(θ)
    h, hp = heading(th), np.array([-math.sin(th), math.cos(th)])
    np.testing.assert_allclose(v * h + b * w * hp, [ux, uy], atol=1e-12)


def test_feedback_linearization_is_vectorized():
    rng = np.random.default_rng(0)
    u = rng.normal(size=(4, 3, 2))
    th = rng.uniform(-3, 3, size=(4, 3))
    v, w = feedback_linearization(u, th, 0.2)
    assert v.shape == w.shape == (4, 3)
    v1, w1 = feedback_linearization(u[2, 1], th[2, 1], 0.2)
    assert v[2, 1] == pytest.approx(float(v1)) and w[2, 1] == pytest.approx(float(w1))


# --- wheel limits -------------------------------------------------------------------
@settings(max_examples=300, deadline=None)
@given(v=st.floats(-100, 100), w=st.floats(-500, 500))
def test_limit_wheel_speeds_caps_and_keeps_curvature(v, w):
    L, r, wmax = UGV.wheel_base_m, UGV.wheel_radius_m, UGV.max_wheel_speed_radps
    v2, w2, wheels = limit_wheel_speeds(v, w, L, r, wmax)
    assert np.all(np.abs(wheels) <= wmax * (1 + 1e-12))
    # same curvature: (v2, w2) is a non-negative multiple of (v, w)
    assert abs(float(v2) * w - float(w2) * v) <= 1e-9 * (abs(v) + abs(w)) ** 2 + 1e-300
    assert float(v2) * v >= 0 and float(w2) * w >= 0
    scale = (
        1.0 if max(abs(v), abs(w)) == 0 else (abs(float(v2)) + abs(float(w2))) / (abs(v) + abs(w))
    )
    assert scale <= 1.0 + 1e-12
    np.testing.assert_allclose(
        wheels,
        [(float(v2) + 0.5 * L * float(w2)) / r, (float(v2) - 0.5 * L * float(w2)) / r],
        rtol=1e-12,
        atol=1e-12,
    )
    peak_in = max(abs(v + 0.5 * L * w), abs(v - 0.5 * L * w)) / r
    if peak_in <= wmax:
        assert (float(v2), float(w2)) == (v, w)  # unchanged inside the limit
    else:
        assert float(np.abs(wheels).max()) == pytest.approx(wmax, rel=1e-12)  # saturated


def test_limit_wheel_speeds_known_answer():
    # L = 0.25, r = 0.04, limit 25 rad/s: v = 2 m/s is 50 rad/s on both wheels -> halved
    v, w, wheels = limit_wheel_speeds(2.0, 0.0, 0.25, 0.04, 25.0)
    assert float(v) == pytest.approx(1.0) and float(w) == 0.0
    np.testing.assert_allclose(wheels, [25.0, 25.0])
    # pure spin ω = 16 rad/s: wheels ±50 rad/s -> ω = 8
    v, w, wheels = limit_wheel_speeds(0.0, 16.0, 0.25, 0.04, 25.0)
    assert float(w) == pytest.approx(8.0)
    np.testing.assert_allclose(wheels, [25.0, -25.0])


def test_max_point_speed_is_never_saturated():
    th = np.linspace(-np.pi, np.pi, 721)
    phi = np.linspace(-np.pi, np.pi, 721)
    tt, pp = np.meshgrid(th, phi)
    u = 0.999 * V_MAX * heading(pp)
    v, w = feedback_linearization(u, tt, UGV.offset_b_m)
    v2, w2, _ = limit_wheel_speeds(
        v, w, UGV.wheel_base_m, UGV.wheel_radius_m, UGV.max_wheel_speed_radps
    )
    np.testing.assert_array_equal(v2, v)
    np.testing.assert_array_equal(w2, w)
    # and the bound is tight: some direction at 1.01·V_MAX saturates
    v, w = feedback_linearization(1.01 * V_MAX * heading(pp), tt, UGV.offset_b_m)
    v2, _, _ = limit_wheel_speeds(
        v, w, UGV.wheel_base_m, UGV.wheel_radius_m, UGV.max_wheel_speed_radps
    )
    assert np.any(v2 != v)


# --- point tracking in the pymunk world ---------------------------------------------
@settings(max_examples=25, deadline=None)
@given(phi=angles, frac=st.floats(0.05, 0.98))
def test_point_tracks_command_when_aligned(phi, frac):
    """Heading along u: ω = 0 and B moves at u (after the traction-limited start)."""
    w = world(1)
    w.reset([[0.3, -0.2, phi]])
    u = frac * V_MAX * heading(np.array([phi]))
    dt = w.config.control_dt_s
    for _ in range(3):  # 60 N on 5 kg reaches 0.62 m/s in ~5 substeps
        w.step(u)
    pb = w.point_positions
    for _ in range(20):
        w.step(u)
        np.testing.assert_allclose(w.point_velocities, u, atol=1e-3)
    np.testing.assert_allclose((w.point_positions - pb) / (20 * dt), u, atol=1e-3)
    assert abs((w.poses[0, 2] - phi + np.pi) % (2 * np.pi) - np.pi) < 1e-6  # same angle


@settings(max_examples=40, deadline=None)
@given(th0=angles, phi=angles, frac=st.floats(0.05, 0.98))
def test_point_tracks_command_across_headings(th0, phi, frac):
    """B follows u at any heading. pymunk integrates positions before it solves
    velocities; the world linearizes at the predicted heading, so the residual error of B
    is far below the first-order bound O(|u| |ω| dt_phys) asserted here, and the reported
    point velocity is off by O(b ω² dt_phys); both vanish as the heading aligns with u."""
    w = world(1)
    w.reset([[0.0, 0.0, th0]])
    speed = frac * V_MAX
    u = speed * heading(np.array([phi]))
    dt, dtp, b = w.config.control_dt_s, w.config.physics_dt_s, UGV.offset_b_m
    for _ in range(2):
        w.step(u)
    for _ in range(40):
        pb = w.point_positions
        _, om0 = feedback_linearization(u, w.poses[:, 2], b)
        w.step(u)
        _, om1 = feedback_linearization(u, w.poses[:, 2], b)
        om = max(abs(float(om0[0])), abs(float(om1[0])))
        disp_err = np.linalg.norm((w.point_positions - pb) / dt - u)
        vel_err = np.linalg.norm(w.point_velocities - u)
        assert disp_err <= 2.0 * speed * om * dtp + 2e-4
        assert vel_err <= 1.5 * b * om**2 * dtp + 2e-4
        assert disp_err <= 0.05 * speed + 2e-4


def test_point_tracking_error_is_second_order_in_physics_step():
    """Linearizing at the predicted mid-substep heading makes the tracking error while
    turning second order: halving the physics step quarters it."""
    errs = []
    for rate in (240.0, 480.0, 960.0):
        w = world(1, rate=rate)
        w.reset([[0.0, 0.0, -2.97]])
        u = 0.34 * heading(np.array([1.59]))
        w.step(u)
        e = []
        for _ in range(20):
            pb = w.point_positions
            w.step(u)
            e.append(np.linalg.norm((w.point_positions - pb) * 30.0 - u))
        errs.append(max(e))
    assert errs[0] / errs[1] == pytest.approx(4.0, rel=0.15)
    assert errs[1] / errs[2] == pytest.approx(4.0, rel=0.15)


def test_unicycle_constraint_and_zero_dynamics():
    """The heading converges to the direction of a constant u (zero dynamics of FL)."""
    w = world(1)
    w.reset([[0.0, 0.0, 1.0]])
    u = 0.4 * heading(np.array([-0.5]))
    for _ in range(90):  # 3 s >> b/|u| = 0.25 s
        w.step(u)
    assert w.poses[0, 2] == pytest.approx(-0.5, abs=1e-3)
    vel = w.velocities[0]
    th = w.poses[0, 2]
    # no side slip in free motion once turning has stopped
    assert abs(-math.sin(th) * vel[0] + math.cos(th) * vel[1]) < 1e-4


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_wheel_speeds_respect_limit_under_huge_commands(seed):
    """Huge constant commands from rest, in free space: encoder rates stay within the limit."""
    rng = np.random.default_rng(seed)
    n = 4
    w = world(n)
    poses = np.column_stack([np.arange(n) * 20.0 - 30.0, np.zeros(n), rng.uniform(-3, 3, n)])
    w.reset(poses)
    wmax = UGV.max_wheel_speed_radps
    u = rng.normal(size=(n, 2)) * 100.0
    for _ in range(40):
        w.step(u)
        assert np.all(np.abs(w.last_wheel_speeds) <= wmax * (1 + 1e-6))
        assert sum(w.step_collisions.values()) == 0
    # the commands were large enough to saturate
    assert float(np.abs(w.last_wheel_speeds).max()) == pytest.approx(wmax, rel=1e-6)


def test_wheel_speeds_respect_limit_after_abrupt_command_change():
    w = world(1)
    w.reset([[0.0, 0.0, 0.0]])
    wmax = UGV.max_wheel_speed_radps
    for _ in range(30):  # full speed ahead (both wheels at the limit)
        w.step([[100.0, 0.0]])
    np.testing.assert_allclose(w.last_wheel_speeds, [[wmax, wmax]], rtol=1e-6)
    peak = 0.0
    for _ in range(10):  # then hard to the left: the command saturates to a left spin
        w.step([[0.0, 100.0]])
        peak = max(peak, float(np.abs(w.last_wheel_speeds).max()))
    assert peak <= wmax * 1.01


# --- contacts -----------------------------------------------------------------------
OBSTACLES = (
    CircleObstacle((1.0, 1.0), 0.4),
    PolygonObstacle(((-1.5, -1.5), (-0.7, -1.5), (-0.7, -0.7), (-1.5, -0.9))),
    CircleObstacle((-1.2, 1.3), 0.3),
    PolygonObstacle(((0.8, -1.6), (1.6, -0.8), (0.8, -0.4))),
)


def test_no_interpenetration_over_long_random_run():
    """8 robots driven hard at each other, the obstacles and the walls for 20 s."""
    a, n = 3.0, 8
    w = world(n, arena=a, obstacles=OBSTACLES)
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
    w.reset(np.array([[x, y, 0.0] for x, y in xy]))
    rng = np.random.default_rng(0)
    r = UGV.radius_m
    tol = 0.015
    targets = np.array([(1.0, 1.0), (-1.1, -1.15), (-1.2, 1.3), (1.07, -0.93)])
    iu = np.triu_indices(n, 1)
    totals = {"ugv_ugv": 0, "ugv_obstacle": 0, "ugv_wall": 0}
    tgt = None
    for k in range(600):
        if k % 30 == 0:
            pts = w.point_positions
            kind = rng.integers(0, 3, n)[:, None]
            tgt = np.where(
                kind == 0,
                targets[rng.integers(0, len(targets), n)],
                np.where(kind == 1, pts[rng.permutation(n)], rng.uniform(-4, 4, (n, 2))),
            )
        d = tgt - w.point_positions
        w.step(5.0 * d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-9))
        p = w.poses[:, :2]
        assert np.all(np.isfinite(w.poses))
        dist = np.linalg.norm(p[:, None] - p[None], axis=2)[iu]
        assert dist.min() >= 2 * r - tol, f"UGVs overlap at frame {k}"
        for ob in OBSTACLES:
            assert ob.signed_distance(p).min() >= r - tol, f"UGV inside {ob} at frame {k}"
        assert np.abs(p).max() <= a - r + tol, f"UGV outside the arena at frame {k}"
        for key, v in w.step_collisions.items():
            totals[key] += v
    assert totals["ugv_ugv"] > 0 and totals["ugv_obstacle"] > 0 and totals["ugv_wall"] > 0


def _drive(w: GroundWorld, u, steps: int) -> dict:
    totals = {"ugv_ugv": 0, "ugv_obstacle": 0, "ugv_wall": 0}
    for _ in range(steps):
        w.step(u)
        for k, v in w.step_collisions.items():
            totals[k] += v
    return totals


def test_collision_counters():
    # two robots head-on
    w = world(2, arena=5.0)
    w.reset([[-1.0, 0.0, 0.0], [1.0, 0.0, math.pi]])
    t = _drive(w, np.array([[0.5, 0.0], [-0.5, 0.0]]), 90)
    assert t["ugv_ugv"] >= 1 and t["ugv_obstacle"] == 0 and t["ugv_wall"] == 0
    # one robot into a wall
    w = world(1, arena=2.0)
    w.reset([[1.0, 0.0, 0.0]])
    t = _drive(w, np.array([[0.5, 0.0]]), 90)
    assert t["ugv_wall"] >= 1 and t["ugv_ugv"] == 0 and t["ugv_obstacle"] == 0
    # into a circle and into a polygon
    for ob in (
        CircleObstacle((1.0, 0.0), 0.3),
        PolygonObstacle(((0.8, -0.5), (1.5, -0.5), (1.5, 0.5), (0.8, 0.5))),
    ):
        w = world(1, arena=5.0, obstacles=(ob,))
        w.reset([[-0.5, 0.0, 0.0]])
        t = _drive(w, np.array([[0.5, 0.0]]), 90)
        assert t["ugv_obstacle"] >= 1 and t["ugv_wall"] == 0
        assert ob.signed_distance(w.poses[:, :2])[0] >= UGV.radius_m - 0.01
    # robots apart: no counts, every step
    w = world(3, arena=10.0, obstacles=(CircleObstacle((0.0, 5.0), 0.5),))
    w.reset([[-5.0, 0.0, 0.0], [0.0, 0.0, 0.0], [5.0, 0.0, 0.0]])
    for _ in range(60):
        w.step(np.array([[0.0, -0.3], [0.0, -0.3], [0.0, -0.3]]))
        assert w.step_collisions == {"ugv_ugv": 0, "ugv_obstacle": 0, "ugv_wall": 0}


def test_blocked_robot_encoders_stand_still():
    a = 2.0
    w = world(1, arena=a)
    w.reset([[1.0, 0.0, 0.0]])
    u = np.array([[0.5, 0.0]])
    free = None
    increments = []
    for _ in range(90):
        before = w.wheel_angles.copy()
        w.step(u)
        increments.append(w.wheel_angles - before)
        if free is None:
            free = 0.5 / UGV.wheel_radius_m * w.config.control_dt_s  # 0.417 rad
    inc = np.array(increments)[:, 0, :]
    # free driving at first: close to v/r·dt on both wheels
    np.testing.assert_allclose(inc[5], [free, free], rtol=1e-3)
    # at the wall (reached after ~1.6 s): increments collapse
    assert np.abs(inc[-30:]).max() < 0.01 * free
    assert w.poses[0, 0] == pytest.approx(a - UGV.radius_m, abs=0.01)
    assert abs(w.poses[0, 1]) < 1e-6


def test_determinism_bit_identical():
    def run():
        w = world(6, arena=2.0, obstacles=OBSTACLES[:2])
        w.reset(
            [
                [-1.5, -0.3, 0.1],
                [-0.5, 0.5, 2.0],
                [0.5, -0.5, -1.0],
                [1.5, 0.2, 3.0],
                [0.0, 1.6, 0.5],
                [0.2, -1.5, -2.5],
            ]
        )
        rng = np.random.default_rng(11)
        for _ in range(200):
            w.step(rng.normal(size=(6, 2)) * 2.0)
        return w.poses, w.wheel_angles.copy(), w.velocities

    a, b = run(), run()
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)


# --- validation ---------------------------------------------------------------------
@pytest.mark.parametrize(
    "poses",
    [
        np.zeros((3, 3)),
        np.zeros((2, 2)),
        np.zeros(6),
        [[0, 0, 0], [np.nan, 0, 0]],
        [[0, 0, np.inf], [1, 1, 0]],
    ],
)
def test_reset_rejects_bad_poses(poses):
    w = world(2)
    with pytest.raises(ValueError):
        w.reset(poses)


@pytest.mark.parametrize(
    "cmd",
    [
        np.array([[np.nan, 0.0], [0.0, 0.0]]),
        np.array([[0.0, 0.0], [0.0, np.inf]]),
        np.zeros((3, 2)),
        np.zeros(4),
        np.zeros((2, 3)),
    ],
)
def test_step_rejects_bad_commands_and_leaves_state(cmd):
    w = world(2, arena=5.0)
    w.reset([[-1.0, 0.0, 0.0], [1.0, 0.0, math.pi]])
    for _ in range(5):
        w.step(np.array([[0.3, 0.1], [-0.3, 0.0]]))
    snap = (
        w.poses,
        w.velocities,
        w.wheel_angles.copy(),
        w.last_wheel_speeds.copy(),
        w.time_s,
        dict(w.step_collisions),
    )
    with pytest.raises(ValueError):
        w.step(cmd)
    np.testing.assert_array_equal(w.poses, snap[0])
    np.testing.assert_array_equal(w.velocities, snap[1])
    np.testing.assert_array_equal(w.wheel_angles, snap[2])
    np.testing.assert_array_equal(w.last_wheel_speeds, snap[3])
    assert w.time_s == snap[4] and w.step_collisions == snap[5]


def test_reset_places_and_clears():
    w = world(2, arena=5.0)
    w.reset([[-1.0, 0.0, 0.0], [1.0, 0.0, math.pi]])
    _drive(w, np.array([[0.3, 0.1], [-0.3, 0.0]]), 10)
    poses = np.array([[0.5, -0.5, 4.0], [-2.0, 1.0, -1.0]])
    w.reset(poses)
    np.testing.assert_allclose(w.poses[:, :2], poses[:, :2], atol=1e-12)
    np.testing.assert_allclose(w.poses[:, 2], [4.0 - 2 * math.pi, -1.0], atol=1e-12)  # wrapped
    np.testing.assert_array_equal(w.wheel_angles, 0.0)
    np.testing.assert_array_equal(w.velocities, 0.0)
    assert w.time_s == 0.0
    b = UGV.offset_b_m
    np.testing.assert_allclose(
        w.point_positions, poses[:, :2] + b * heading(poses[:, 2]), atol=1e-12
    )


def test_bound_substep_calls_give_the_public_calls_bits(monkeypatch):
    """The substeps through ``_BulkSpace`` (pymunk's native calls, made from compiled
    code: ``_pymunk_kernels.substeps``) and through pymunk's public
    ``set_space_bodies`` / ``Space.step`` / ``get_space_bodies`` give the same bits,
    over a run with UGV-UGV contacts (their Python callbacks count them) away from the
    walls."""
    from uavugv_env.sim import ground as ground_mod

    if not ground_mod._FAST_BULK:
        pytest.skip("this pymunk lacks the internals _BulkSpace binds")
    poses = np.array([[0.0, 0.0, 0.0], [0.4, 0.05, math.pi], [-0.3, 0.35, 1.0]])
    fast, public = world(3, arena=6.0), world(3, arena=6.0)
    for w in (fast, public):
        w.reset(poses, ())
    calls = []
    compiled = ground_mod._substeps()
    monkeypatch.setattr(ground_mod, "_substeps", lambda: lambda *a: calls.append(1) or compiled(*a))
    rng = np.random.default_rng(3)
    contacts = 0
    for t in range(40):
        u = rng.uniform(-0.4, 0.4, (3, 2)) - 0.3 * fast.poses[:, :2]  # kept together
        public._bulk = None  # the public calls (rebound at a reset or an anchor only)
        fast.step(u)
        public.step(u)
        assert fast.poses.tobytes() == public.poses.tobytes(), t
        assert fast.velocities.tobytes() == public.velocities.tobytes(), t
        assert fast.wheel_angles.tobytes() == public.wheel_angles.tobytes(), t
        assert fast.step_collisions == public.step_collisions, t
        contacts += fast.step_collisions["ugv_ugv"]
    assert len(calls) == 40  # every step of `fast` through the compiled substeps
    assert contacts > 0
