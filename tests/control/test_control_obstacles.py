"""Distances to circle/convex-polygon obstacles and the repulsive potential field."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from uavugv_env.control import obstacle_distance, repulsive_velocity
from uavugv_env.sim.config import CircleObstacle, PolygonObstacle

SQUARE = PolygonObstacle(((0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0)))
SQUARE_CW = PolygonObstacle(((0.0, 0.0), (0.0, 1.0), (1.0, 1.0), (1.0, 0.0)))


@pytest.mark.parametrize("poly", [SQUARE, SQUARE_CW], ids=["ccw", "cw"])
def test_polygon_known_answers(poly):
    p = np.array(
        [
            [2.0, 0.5],  # outside, right
            [2.0, 2.0],  # outside, corner region
            [0.9, 0.5],  # inside, nearest edge x = 1
            [1.0, 0.5],  # on the boundary
            [0.5, -0.25],  # outside, below
        ]
    )
    rho, n = obstacle_distance(p, poly)
    np.testing.assert_allclose(rho, [1.0, np.sqrt(2.0), -0.1, 0.0, 0.25], atol=1e-12)
    s = 1 / np.sqrt(2.0)
    np.testing.assert_allclose(n, [[1, 0], [s, s], [1, 0], [1, 0], [0, -1]], atol=1e-12)


def test_circle_known_answers():
    c = CircleObstacle((1.0, 2.0), 0.5)
    rho, n = obstacle_distance(np.array([[3.0, 2.0], [1.0, 2.2], [1.0, 2.0]]), c)
    np.testing.assert_allclose(rho, [1.5, -0.3, -0.5])
    np.testing.assert_allclose(n, [[1, 0], [0, 1], [1, 0]])  # +x at the exact centre


def _random_convex(rng):
    m = int(rng.integers(3, 9))
    ang = np.sort(rng.uniform(0, 2 * np.pi, m))
    ang = np.unique(np.round(ang, 3))
    if ang.size < 3:
        ang = np.array([0.0, 2.0, 4.0])
    r = rng.uniform(0.3, 2.0)
    v = rng.uniform(-3, 3, 2) + r * np.stack([np.cos(ang), np.sin(ang)], axis=1)
    return PolygonObstacle(tuple(map(tuple, v))), v


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_polygon_distance_against_brute_force(seed):
    """|ρ| = distance to the densely sampled boundary, ρ < 0 iff inside, and the foot point
    p - ρ n lies on the boundary."""
    rng = np.random.default_rng(seed)
    poly, v = _random_convex(rng)
    p = rng.uniform(-6, 6, (30, 2))
    rho, n = obstacle_distance(p, poly)
    t = np.linspace(0, 1, 601)[:-1]
    edges = np.roll(v, -1, axis=0) - v
    boundary = (v[:, None, :] + t[None, :, None] * edges[:, None, :]).reshape(-1, 2)
    brute = np.min(np.linalg.norm(p[:, None, :] - boundary[None], axis=2), axis=1)
    step = np.max(np.linalg.norm(edges, axis=1)) / 600
    np.testing.assert_allclose(np.abs(rho), brute, atol=step)
    rel = p[:, None, :] - v[None]  # vertices are counter-clockwise: inside = left of all
    inside = np.all(edges[None, :, 0] * rel[..., 1] - edges[None, :, 1] * rel[..., 0] > 0, axis=1)
    clear = brute > 1e-6
    assert np.all((rho[clear] < 0) == inside[clear])
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0)
    foot = p - rho[:, None] * n
    foot_gap = np.min(np.linalg.norm(foot[:, None, :] - boundary[None], axis=2), axis=1)
    assert np.all(foot_gap <= 2 * step)


def test_repulsive_field_profile():
    """Zero beyond ρ₀, along n, decreasing with distance, capped, and v_max inside."""
    c = CircleObstacle((0.0, 0.0), 1.0)
    xs = np.array([1.0 + 1e-9, 1.05, 1.2, 1.5, 1.9, 2.0, 2.5])
    p = np.stack([xs, np.zeros_like(xs)], axis=1)
    v, active = repulsive_velocity(p, [c], gain=0.1, influence_m=1.0, max_speed_mps=1.0)
    np.testing.assert_array_equal(active, [True] * 5 + [False, False])
    np.testing.assert_allclose(v[:, 1], 0.0)
    assert np.all(v[:5, 0] > 0) and np.all(v[5:] == 0)
    assert np.all(np.diff(v[:, 0]) <= 0)
    assert v[0, 0] == pytest.approx(1.0)
    rho = xs[3] - 1.0
    assert v[3, 0] == pytest.approx(0.1 * (1 / rho - 1.0) / rho**2)
    inside, act = repulsive_velocity(np.array([[0.2, 0.0], [0.0, 0.0]]), [c], 0.1, 1.0, 1.0)
    np.testing.assert_allclose(inside, [[1.0, 0.0], [1.0, 0.0]])
    assert act.all()


def test_repulsion_sums_and_caps():
    """Two obstacles add up; the total is capped at v_max; a polygon inside pushes out."""
    obs = [CircleObstacle((-1.0, 0.0), 0.5), CircleObstacle((1.0, 0.0), 0.5)]
    v, active = repulsive_velocity(np.array([[0.0, 0.0], [0.1, 0.0]]), obs, 0.5, 1.0, 3.0)
    assert active.all()
    np.testing.assert_allclose(v[0], 0.0, atol=1e-12)  # symmetric: cancels
    assert v[1, 0] < 0  # nearer the right obstacle: pushed left
    corner = [CircleObstacle((-1.0, 0.0), 0.5), CircleObstacle((0.0, -1.0), 0.5)]
    v2, _ = repulsive_velocity(np.zeros((1, 2)), corner, 100.0, 1.0, 2.0)
    assert np.linalg.norm(v2[0]) == pytest.approx(2.0)  # each capped at 2, the sum too
    np.testing.assert_allclose(v2[0], [np.sqrt(2.0), np.sqrt(2.0)])
    v3, _ = repulsive_velocity(np.array([[0.5, 0.9]]), [SQUARE], 0.1, 0.5, 1.0)
    np.testing.assert_allclose(v3, [[0.0, 1.0]])


@pytest.mark.parametrize(
    "bad, name",
    [
        (dict(gain=0.0), "gain"),
        (dict(influence_m=-1.0), "influence_m"),
        (dict(max_speed_mps=np.nan), "max_speed_mps"),
        (dict(obstacles=["circle"]), "obstacles"),
    ],
)
def test_repulsive_validation(bad, name):
    kw = (
        dict(
            positions=np.zeros((2, 2)),
            obstacles=[SQUARE],
            gain=0.1,
            influence_m=1.0,
            max_speed_mps=1.0,
        )
        | bad
    )
    with pytest.raises(ValueError, match=name):
        repulsive_velocity(**kw)
