"""UGV–UGV collision avoidance (control/separation.py) and the ring spread (formation.py):
the grid search against brute force, the task's Jacobian, the term, O(N), the UAV
compensation (ė = -K e, in the manner of Prop. 2), and the spread of the ring."""

from __future__ import annotations

import numpy as np
import pytest
from _control_sim import State, fd_error_rate, observe, random_state
from hypothesis import assume, example, given, settings
from hypothesis import strategies as st

from uavugv_env.control import (
    TaskPriorityController,
    close_pairs,
    formation_error,
    formation_jacobian,
    formation_velocity,
    min_pair_distances,
    ring_spread_velocity,
    separation_error,
    separation_jacobian_dense,
    separation_velocity,
)
from uavugv_env.sim.geometry import camera_rotation

seeds = st.integers(0, 2**32 - 1)


def _brute_pairs(p, ds):
    n = p.shape[0]
    i, j = np.triu_indices(n, 1)
    d = np.linalg.norm(p[i] - p[j], axis=1)
    near = d < ds
    return np.stack([i[near], j[near]], axis=1), d[near]


def _crowd(rng, n, ds):
    """Robots in a square sized so that about a third of them have a close neighbour."""
    side = ds * np.sqrt(n) * rng.uniform(0.5, 2.0)
    return rng.uniform(-side, side, (n, 2)) + rng.uniform(-50, 50, 2)


@settings(max_examples=40, deadline=None)
@given(seed=seeds, n=st.integers(1, 80), ds=st.floats(0.05, 3.0))
def test_close_pairs_match_brute_force(seed, n, ds):
    """The grid finds exactly the pairs closer than d_s, each once, i < j."""
    rng = np.random.default_rng(seed)
    p = _crowd(rng, n, ds)
    pairs, dist, candidates = close_pairs(p, ds)
    ref, ref_d = _brute_pairs(p, ds)
    np.testing.assert_array_equal(pairs, ref)
    np.testing.assert_allclose(dist, ref_d, rtol=1e-12)
    assert candidates <= n * (n - 1) // 2


def test_close_pairs_known_answer():
    """Three robots on a line 0.4 m apart, d_s = 0.5: pairs (0,1) and (1,2), not (0,2)."""
    p = np.array([[0.0, 0.0], [0.4, 0.0], [0.8, 0.0]])
    pairs, dist, _ = close_pairs(p, 0.5)
    np.testing.assert_array_equal(pairs, [[0, 1], [1, 2]])
    np.testing.assert_allclose(dist, [0.4, 0.4])
    v, active = separation_velocity(p, 0.5, 2.0, 10.0)
    # ṽ_k = (K/2) Σ_j (d_s - d_kj) n_kj: the ends pushed out by 0.1 m/s, the middle balanced
    np.testing.assert_allclose(v, [[-0.1, 0.0], [0.0, 0.0], [0.1, 0.0]], atol=1e-15)
    assert active.all()


@settings(max_examples=40, deadline=None)
@given(seed=seeds, n=st.integers(2, 30), ds=st.floats(0.2, 2.0))
def test_separation_jacobian_finite_differences(seed, n, ds):
    """ė_ij = (J_s v)_ij: central differences of e_ij = d_s - d_ij along random motions."""
    rng = np.random.default_rng(seed)
    p = _crowd(rng, n, ds)
    pairs, e = separation_error(p, ds)
    assume(pairs.shape[0] > 0)
    dist = ds - e
    assume(dist.min() > 1e-3 * ds and dist.max() < ds * (1 - 1e-3))
    jac = separation_jacobian_dense(p, ds)
    assert jac.shape == (pairs.shape[0], 2 * n)
    v = rng.normal(size=(n, 2))
    h = 1e-6 * ds

    def err(q):
        diff = q[pairs[:, 0]] - q[pairs[:, 1]]
        return ds - np.linalg.norm(diff, axis=1)

    fd = (err(p + h * v) - err(p - h * v)) / (2 * h)
    np.testing.assert_allclose(jac @ v.ravel(), fd, rtol=1e-5, atol=1e-7)
    # each row: -n_ijᵀ at i, +n_ijᵀ at j, squared norm 2
    np.testing.assert_allclose(np.sum(jac * jac, axis=1), 2.0)


@settings(max_examples=40, deadline=None)
@given(seed=seeds, n=st.integers(2, 40), ds=st.floats(0.2, 2.0), gain=st.floats(0.1, 5.0))
def test_separation_term_is_half_jacobian_transpose(seed, n, ds, gain):
    """ṽ_s = -½ J_sᵀ K_s e_s (uncapped); Σ ṽ_s = 0; only close robots move."""
    rng = np.random.default_rng(seed)
    p = _crowd(rng, n, ds)
    _, e = separation_error(p, ds)
    v, active = separation_velocity(p, ds, gain, 1e6)
    jac = separation_jacobian_dense(p, ds)
    ref = (-0.5 * jac.T @ (gain * e)).reshape(n, 2)
    np.testing.assert_allclose(v, ref, atol=1e-12)
    np.testing.assert_allclose(v.sum(axis=0), 0.0, atol=1e-10)
    assert np.all(v[~active] == 0.0)
    # capped: every speed within the cap, direction kept
    cap = 0.05
    vc, _ = separation_velocity(p, ds, gain, cap)
    speed = np.linalg.norm(vc, axis=1)
    assert np.all(speed <= cap * (1 + 1e-12))
    big = np.linalg.norm(v, axis=1) > cap
    np.testing.assert_allclose(vc[big] * (np.linalg.norm(v[big], axis=1) / cap)[:, None], v[big])


def test_disjoint_pairs_decay_exponentially():
    """Disjoint close pairs: ṽ_s = -J_s† K_s e_s exactly, so ė_ij = -K_s e_ij."""
    p = np.array([[0.0, 0.0], [0.3, 0.1], [5.0, 5.0], [5.2, 4.9], [9.0, 0.0]])
    ds, gain = 0.6, 1.5
    _, e = separation_error(p, ds)
    v, _ = separation_velocity(p, ds, gain, 1e6)
    jac = separation_jacobian_dense(p, ds)
    np.testing.assert_allclose(jac @ v.ravel(), -gain * e, rtol=1e-12)
    np.testing.assert_allclose(jac @ np.linalg.pinv(jac) @ (gain * e), gain * e, rtol=1e-10)


def test_coincident_points_are_pushed_apart():
    """Two robots at the same point get opposite, finite pushes along ±x."""
    p = np.array([[1.0, 1.0], [1.0, 1.0], [4.0, 4.0]])
    v, active = separation_velocity(p, 0.5, 2.0, 1.0)
    assert np.all(np.isfinite(v))
    np.testing.assert_allclose(v[0], [0.5, 0.0])
    np.testing.assert_allclose(v[1], [-0.5, 0.0])
    assert active.tolist() == [True, True, False]


def test_pair_evaluations_grow_linearly():
    """O(N): for robots spread on a lattice (spacing 0.8 d_s, jittered) the pair distances
    evaluated grow like N (constant per robot, at most 8 N), not like N²."""
    ds = 0.6
    per_robot = []
    rng = np.random.default_rng(0)
    for side in (10, 20, 40, 80):
        g = np.arange(side) * 0.8 * ds
        p = np.stack(np.meshgrid(g, g), axis=-1).reshape(-1, 2)
        p = p + rng.uniform(-0.1, 0.1, p.shape) * ds
        n = p.shape[0]
        _, _, candidates = close_pairs(p, ds)
        per_robot.append(candidates / n)
        assert candidates <= 8 * n
    # about constant per robot from N = 100 to N = 6400 (the small lattices have more
    # robots on the border, with fewer neighbours); N(N-1)/2 would grow 64 times
    assert max(per_robot) / min(per_robot) < 1.35


def test_min_pair_distances_known_answer():
    """Batched and single: the smallest centre distance; inf for a single robot."""
    p = np.array([[[0.0, 0.0], [3.0, 4.0], [0.0, 1.0]], [[0.0, 0.0], [0.3, 0.4], [9.0, 9.0]]])
    np.testing.assert_allclose(min_pair_distances(p), [1.0, 0.5])
    assert min_pair_distances(p[1]) == pytest.approx(0.5)
    assert min_pair_distances(np.zeros((1, 2))) == np.inf
    with pytest.raises(ValueError, match="points has shape"):
        min_pair_distances(np.zeros((3, 3)))


def test_separation_validation():
    with pytest.raises(ValueError, match="safety_distance_m"):
        close_pairs(np.zeros((2, 2)), 0.0)
    with pytest.raises(ValueError, match="positions"):
        separation_velocity(np.array([[np.nan, 0.0], [0.0, 0.0]]), 0.5, 1.0, 1.0)
    with pytest.raises(ValueError, match="gain"):
        separation_velocity(np.zeros((2, 2)), 0.5, -1.0, 1.0)
    with pytest.raises(ValueError, match="separation_distance_m"):
        TaskPriorityController(separation_distance_m=-1.0)
    with pytest.raises(ValueError, match="ring_spread_gain"):
        TaskPriorityController(ring_spread_gain=0.0)
    ctrl = TaskPriorityController(separation_distance_m=0.5)
    s = np.array([[0.1, 0.0], [-0.1, 0.05], [0.0, -0.1]])
    with pytest.raises(ValueError, match="positions is required"):
        ctrl.command(s, np.full(3, 5.0), camera_rotation(), np.zeros(3))


# --- composed with the primary task: the UAV compensation (Prop. 2's argument) -----------


def _close_scene(rng, n):
    """A generic start with UGVs 0-1 and 2-3 closer than the safety distance 0.6 m."""
    state = random_state(rng, n, tilt=0.3)
    p = state.p.copy()
    p[1] = p[0] + 0.3 * np.array([np.cos(a := rng.uniform(0, 6.3)), np.sin(a)])
    p[3] = p[2] + rng.uniform(0.1, 0.5) * np.array([np.cos(b := rng.uniform(0, 6.3)), np.sin(b)])
    return State(state.x_c, state.rot_c, p)


@pytest.mark.parametrize("scheme", [1, 2])
@settings(max_examples=15, deadline=None)
@given(seed=seeds, n=st.integers(4, 25), formation=st.booleans())
@example(seed=0, n=4, formation=True)
def test_compensation_keeps_primary_rate_with_separation(scheme, seed, n, formation):
    """With collision avoidance (and the formation, its ring spread and navigation) acting,
    ė = -K e (finite differences of the true errors); without ṽ_c it would not hold."""
    rng = np.random.default_rng(seed)
    state = _close_scene(rng, n)
    ctrl = TaskPriorityController(
        scheme=scheme,
        k_sigma=(1.5, 0.8),
        k_gamma=1.2,
        sigma_d=(0.05, -0.05),
        gamma_d=0.04,
        formation_radius_m=1.0 if formation else None,
        ring_spread_gain=0.7 if formation else None,
        separation_distance_m=0.6,
        k_separation=3.0,
        separation_max_speed_mps=0.5,
    )
    w = rng.normal(size=3) * 0.2
    e_dot, e, out = fd_error_rate(
        ctrl, state, w, positions=state.p, nav_velocity=rng.uniform(-1, 1, 2)
    )
    assume(not out.damped)  # J G = I only undamped (controller docstring, Robustness)
    assert out.separating[:4].all()
    assert np.abs(out.separation[:4]).max() > 0.0
    np.testing.assert_allclose(e_dot, -ctrl.gains * e, rtol=1e-5, atol=1e-8)
    task = out.task
    uncompensated = task.error_rate(out.v_c - out.compensation, out.v_g, w)
    assert np.max(np.abs(uncompensated + ctrl.gains * e)) > 1e-6


@settings(max_examples=20, deadline=None)
@given(seed=seeds, n=st.integers(4, 25))
def test_separation_at_hover_leaves_centroid(seed, n):
    """Prop. 2 for the separation term: at hover (level camera, equal depths) Σ ṽ_s = 0
    moves no centroid feature, J_σ^g ṽ_s = 0; only the variance needs the UAV's ṽ_c."""
    rng = np.random.default_rng(seed)
    base = _close_scene(rng, n)
    state = State(base.x_c, camera_rotation(0.0, 0.0, rng.uniform(-3, 3)), base.p)
    # uncapped (a capped robot breaks the pairwise balance Σ ṽ_s = 0)
    ctrl = TaskPriorityController(
        scheme=2, gamma_d=0.04, separation_distance_m=0.6, separation_max_speed_mps=1e3
    )
    s, z = observe(state)
    out = ctrl.command(s, z, state.rot_c, np.zeros(3), positions=state.p)
    j_g = out.task.J_g_stack  # (3, N, 2)
    effect = np.einsum("rki,ki->r", j_g, out.separation)
    scale = np.abs(j_g).max() * np.abs(out.separation).max() * n
    assert np.abs(effect[:2]).max() <= 1e-12 * scale
    assert np.abs(out.separation).max() > 0.0


# --- the ring spread ---------------------------------------------------------------------


@settings(max_examples=30, deadline=None)
@given(seed=seeds, n=st.integers(3, 20))
def test_ring_spread_in_formation_null_space(seed, n):
    """J_φ ṽ_ρ = 0 (the formation error is untouched) and Σ ṽ_ρ = 0 (the centroid too)."""
    rng = np.random.default_rng(seed)
    radius = rng.uniform(0.5, 3.0)
    ang = rng.uniform(0, 2 * np.pi, n)
    rad = radius * rng.uniform(0.4, 1.6, n)
    p = np.stack([rad * np.cos(ang), rad * np.sin(ang)], axis=1) + rng.uniform(-5, 5, 2)
    d = p - p.mean(axis=0)
    u = d / np.linalg.norm(d, axis=1)[:, None]
    assume(np.linalg.norm(d, axis=1).min() > 0.15 * radius)
    assume(np.linalg.eigvalsh(n * np.eye(2) - u.T @ u)[0] / n > 2e-3)  # undamped
    v = ring_spread_velocity(p, 0.8, 0.15 * radius)
    scale = np.abs(v).max() * radius + 1e-300
    np.testing.assert_allclose(formation_jacobian(p) @ v.ravel(), 0.0, atol=1e-10 * scale)
    np.testing.assert_allclose(v.sum(axis=0), 0.0, atol=1e-12 * scale)


@pytest.mark.parametrize("n", [3, 4, 5, 8, 12])
def test_ring_spreads_evenly(n):
    """Bunched starts (all on a third of the circle, pairs at the same angle) end as a ring:
    every |p_k - p̄| = R and every angular gap 2π/N, within 2 %; the formation alone stays
    bunched."""
    rng = np.random.default_rng(n)
    radius, k_phi, k_rho, dt = 1.0, 1.0, 1.0, 0.01
    ang = np.repeat(rng.uniform(0, 2 * np.pi / 3, (n + 1) // 2), 2)[:n] + 1e-3 * np.arange(n)
    p0 = np.stack([np.cos(ang), np.sin(ang)], axis=1) * rng.uniform(0.6, 1.4, (n, 1))

    def gaps(p):
        d = p - p.mean(axis=0)
        th = np.sort(np.arctan2(d[:, 1], d[:, 0]))
        return np.diff(np.concatenate([th, th[:1] + 2 * np.pi]))

    p, q = p0.copy(), p0.copy()
    eps = 0.15 * radius
    for _ in range(3000):
        v, _ = formation_velocity(p, radius, k_phi)
        p = p + dt * (v + ring_spread_velocity(p, k_rho, eps))
        q = q + dt * formation_velocity(q, radius, k_phi)[0]
    np.testing.assert_allclose(np.linalg.norm(p - p.mean(axis=0), axis=1), radius, rtol=0.02)
    np.testing.assert_allclose(gaps(p), 2 * np.pi / n, rtol=0.02)
    assert np.abs(formation_error(q, radius)).max() < 1e-3  # the formation alone converges
    if n >= 4:  # (for N = 3 the only ring is the equilateral triangle)
        assert gaps(q).min() < 0.5 * 2 * np.pi / n  # ... to a bunched ring
