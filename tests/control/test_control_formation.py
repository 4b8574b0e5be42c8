"""The formation term: O(N) Woodbury pseudoinverse against dense references, damping."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from uavugv_env.control import (
    formation_error,
    formation_jacobian,
    formation_pinv,
    formation_pinv_dense,
    formation_velocity,
    formation_velocity_dense,
)
from uavugv_env.control.formation import DEFAULT_DAMPING_REL

seeds = st.integers(0, 2**32 - 1)


def _generic(rng, n, radius=1.0):
    """Positions with every UGV away from the centroid and not collinear."""
    ang = rng.uniform(0, 2 * np.pi, n)
    rad = radius * rng.uniform(0.2, 2.0, n)
    return rng.uniform(-10, 10, 2) + np.stack([rad * np.cos(ang), rad * np.sin(ang)], axis=1)


def _is_generic(p, eps):
    d = p - p.mean(axis=0)
    q = np.sum(d * d, axis=1)
    if q.min() < eps**2:
        return False
    u = d / np.sqrt(q)[:, None]
    return np.linalg.eigvalsh(len(p) * np.eye(2) - u.T @ u)[0] / len(p) > 2e-3


def test_error_and_jacobian_known_answer():
    """Square of half-side 1 about (5, 5), R = 2: e = (4 - 2)/2 = 1 each; J_φ row structure."""
    p = np.array([[6.0, 6.0], [4.0, 6.0], [4.0, 4.0], [6.0, 4.0]])
    np.testing.assert_allclose(formation_error(p, 2.0), [1.0, 1.0, 1.0, 1.0])
    jac = formation_jacobian(p)
    d = p - p.mean(axis=0)
    n = 4
    for k in range(n):
        for j in range(n):
            expect = -d[k] * ((k == j) - 1.0 / n)
            np.testing.assert_allclose(jac[k, 2 * j : 2 * j + 2], expect)


@settings(max_examples=40, deadline=None)
@given(seed=seeds, n=st.integers(3, 12))
def test_woodbury_matches_dense_pinv(seed, n):
    """O(N) J_φ† b equals np.linalg.pinv(J_φ) b away from singularity (no damping)."""
    rng = np.random.default_rng(seed)
    p = _generic(rng, n)
    assume(_is_generic(p, 0.05))
    b = rng.normal(size=n)
    np.testing.assert_allclose(
        formation_pinv(p, b, 0.05), formation_pinv_dense(p, b), rtol=1e-8, atol=1e-10
    )
    np.testing.assert_allclose(
        formation_velocity(p, 1.3, 0.7, 0.05)[0],
        formation_velocity_dense(p, 1.3, 0.7),
        rtol=1e-8,
        atol=1e-10,
    )


@settings(max_examples=40, deadline=None)
@given(seed=seeds, n=st.integers(3, 30), radius=st.floats(0.2, 5.0))
def test_formation_rate_and_centroid(seed, n, radius):
    """J_φ ṽ = -K_φ e_φ; Σ ṽ_k = 0; only relative positions matter (translation invariance);
    rotation equivariance."""
    rng = np.random.default_rng(seed)
    p = _generic(rng, n, radius)
    assume(_is_generic(p, DEFAULT_DAMPING_REL * radius))  # the default ε: undamped
    v, e = formation_velocity(p, radius, 0.9)
    np.testing.assert_allclose(
        formation_jacobian(p) @ v.ravel(), -0.9 * e, rtol=1e-8, atol=1e-10 * radius**2
    )
    np.testing.assert_allclose(v.sum(axis=0), 0.0, atol=1e-10 * max(1.0, np.abs(v).max() * n))
    shift = rng.uniform(-1e3, 1e3, 2)
    np.testing.assert_allclose(
        formation_velocity(p + shift, radius, 0.9)[0], v, rtol=1e-6, atol=1e-8
    )
    th = rng.uniform(-np.pi, np.pi)
    rot = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    np.testing.assert_allclose(
        formation_velocity(p @ rot.T, radius, 0.9)[0], v @ rot.T, rtol=1e-8, atol=1e-10
    )


def test_inside_moves_outward():
    """A UGV inside the circle moves away from the centroid, one outside moves in."""
    p = np.array([[0.5, 0.0], [-3.0, 0.0], [0.0, 2.0], [0.0, -2.0]])
    v, e = formation_velocity(p, 2.0, 1.0)
    d = p - p.mean(axis=0)
    radial = np.sum(v * d, axis=1)
    assert np.all(np.sign(radial) == np.sign(e))


@pytest.mark.parametrize(
    "p",
    [
        np.array([[0.0, 0.0], [1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]]),  # on centroid
        np.zeros((5, 2)),  # all equal
        np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [3.0, 0.0]]),  # collinear
        np.array([[1.0, 1.0], [2.0, 3.0]]),  # N = 2 (always rank 1)
        np.array([[3.0, -2.0]]),  # N = 1
        np.array([[0.0, 0.0], [1e-9, 0.0], [0.0, 1e-9]]),  # collapsed
    ],
    ids=["on-centroid", "all-equal", "collinear", "two", "one", "collapsed"],
)
def test_degenerate_configurations_are_finite_and_bounded(p):
    """At singular configurations the damped term is finite and bounded by ~K R²/ε."""
    radius, gain, eps = 1.0, 1.0, 0.05
    v, e = formation_velocity(p, radius, gain, eps)
    assert np.all(np.isfinite(v))
    d = p - p.mean(axis=0)
    bound = 4.0 * gain * np.abs(e).max() * max(np.abs(d).max(), eps) / eps**2 * len(p)
    assert np.max(np.linalg.norm(v, axis=1)) <= bound
    if np.all(np.abs(d) < 1e-6) or len(p) == 1:
        np.testing.assert_allclose(v, 0.0, atol=1e-6)


def test_two_robots_still_converge():
    """N = 2 is singular (identical errors) but the damped term still drives both to R."""
    p = np.array([[0.0, 0.0], [0.4, 0.3]])
    for _ in range(2000):
        v, e = formation_velocity(p, 1.0, 1.0)
        p = p + 5e-3 * v
    np.testing.assert_allclose(np.linalg.norm(p - p.mean(axis=0), axis=1), 1.0, atol=1e-3)


def test_damping_is_continuous_near_centroid():
    """Moving one UGV onto the centroid changes the term continuously (no jump)."""
    base = np.array([[1.0, 0.0], [-1.0, 0.1], [0.1, 1.0], [0.0, -1.2]])
    out = []
    for t in np.linspace(0, 1, 201):
        p = base.copy()
        centroid_others = base[1:].mean(axis=0)
        p[0] = centroid_others + (1 - t) * (base[0] - centroid_others) + t * 0.0
        out.append(formation_velocity(p, 1.0, 1.0, 0.05)[0])
    out = np.array(out)
    jumps = np.max(np.abs(np.diff(out, axis=0)))
    assert np.all(np.isfinite(out))
    assert jumps < 0.5 * np.max(np.abs(out))


@pytest.mark.parametrize(
    "bad",
    [
        dict(positions=np.zeros((0, 2))),
        dict(positions=np.array([[np.nan, 0.0]])),
        dict(positions=np.zeros((3, 3))),
        dict(radius_m=0.0),
        dict(radius_m=np.inf),
        dict(gain=-1.0),
        dict(damping_m=0.0),
    ],
)
def test_formation_validation(bad):
    kw = dict(positions=np.eye(2), radius_m=1.0, gain=1.0, damping_m=None) | bad
    name = next(iter(bad))
    with pytest.raises(ValueError, match=name):
        formation_velocity(**kw)
