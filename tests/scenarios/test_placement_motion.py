"""Scenario helpers: random placement and smooth random velocities (uavugv_env.scenarios)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from uavugv_env.scenarios import SmoothRandomVelocities, sample_poses_in_polygon
from uavugv_env.sim.config import CircleObstacle, PolygonObstacle

SEEDS = st.integers(0, 2**32 - 1)
FOOTPRINT = ((-2.3, -1.75), (2.3, -1.75), (2.3, 1.75), (-2.3, 1.75))
HEXAGON = tuple((2.0 * math.cos(a), 2.0 * math.sin(a)) for a in np.linspace(0, 2 * math.pi, 7)[:-1])
OBSTACLES = (
    CircleObstacle((0.8, 0.5), 0.35),
    PolygonObstacle(((-1.2, -1.0), (-0.6, -1.0), (-0.6, -0.4), (-1.2, -0.4))),
)


@settings(max_examples=60, deadline=None)
@given(seed=SEEDS, n=st.integers(1, 8), polygon=st.sampled_from([FOOTPRINT, HEXAGON]))
def test_placement_is_inside_non_overlapping_and_clear(seed, n, polygon):
    r, clearance = 0.15, 0.05
    poses = sample_poses_in_polygon(
        np.random.default_rng(seed),
        n,
        polygon,
        r,
        margin_m=r,
        obstacles=OBSTACLES,
        clearance_m=clearance,
    )
    assert poses.shape == (n, 3)
    assert np.all(np.isfinite(poses))
    xy = poses[:, :2]
    # whole discs inside the polygon
    assert np.all(PolygonObstacle(polygon).signed_distance(xy) <= -r + 1e-12)
    # no overlaps, with the clearance
    if n > 1:
        d = np.linalg.norm(xy[:, None] - xy[None], axis=2)[np.triu_indices(n, 1)]
        assert d.min() >= 2 * r + clearance - 1e-12
    for ob in OBSTACLES:
        assert ob.signed_distance(xy).min() >= r + clearance - 1e-12
    assert np.all((poses[:, 2] >= -math.pi) & (poses[:, 2] <= math.pi))


@settings(max_examples=20, deadline=None)
@given(seed=SEEDS)
def test_placement_is_deterministic_per_seed(seed):
    a = sample_poses_in_polygon(np.random.default_rng(seed), 5, FOOTPRINT, 0.15)
    b = sample_poses_in_polygon(np.random.default_rng(seed), 5, FOOTPRINT, 0.15)
    np.testing.assert_array_equal(a, b)
    c = sample_poses_in_polygon(np.random.default_rng(seed + 1), 5, FOOTPRINT, 0.15)
    assert not np.array_equal(a, c)


def test_placement_is_spread_over_the_polygon():
    rng = np.random.default_rng(0)
    pts = np.vstack([sample_poses_in_polygon(rng, 1, FOOTPRINT, 0.1)[:, :2] for _ in range(2000)])
    # uniform over the rectangle: mean ~ 0, std ~ width / sqrt(12)
    np.testing.assert_allclose(pts.mean(axis=0), [0.0, 0.0], atol=0.1)
    np.testing.assert_allclose(
        pts.std(axis=0), [4.6 / math.sqrt(12), 3.5 / math.sqrt(12)], rtol=0.06
    )


def test_placement_raises_when_impossible():
    tiny = ((0.0, 0.0), (0.5, 0.0), (0.5, 0.5), (0.0, 0.5))
    with pytest.raises(ValueError, match="could not place"):
        sample_poses_in_polygon(np.random.default_rng(0), 10, tiny, 0.15, max_tries=2000)
    # polygon entirely covered by an obstacle
    with pytest.raises(ValueError):
        sample_poses_in_polygon(
            np.random.default_rng(0),
            1,
            tiny,
            0.05,
            obstacles=(CircleObstacle((0.25, 0.25), 2.0),),
            max_tries=500,
        )
    # margin larger than the polygon's inradius
    with pytest.raises(ValueError):
        sample_poses_in_polygon(
            np.random.default_rng(0), 1, tiny, 0.05, margin_m=0.3, max_tries=500
        )


# --- smooth random velocities -------------------------------------------------------
@settings(max_examples=30, deadline=None)
@given(
    seed=SEEDS, max_speed=st.floats(0.05, 2.0), std=st.floats(0.0, 3.0), k_home=st.floats(0.0, 2.0)
)
def test_velocities_respect_max_speed(seed, max_speed, std, k_home):
    rng = np.random.default_rng(seed)
    m = SmoothRandomVelocities(
        16, speed_std_mps=std, max_speed_mps=max_speed, k_home=k_home, home=(1.0, -1.0)
    )
    m.reset(rng)
    pos = rng.uniform(-5, 5, (16, 2))
    for _ in range(30):
        u = m(pos, 1 / 30, rng)
        assert u.shape == (16, 2)
        assert np.all(np.linalg.norm(u, axis=1) <= max_speed * (1 + 1e-12))
        pos = pos + u / 30


def test_velocities_cap_keeps_direction():
    m = SmoothRandomVelocities(1, speed_std_mps=0.0, max_speed_mps=0.5, k_home=1.0)
    m.reset(np.random.default_rng(0))
    u = m(np.array([[3.0, 4.0]]), 0.1, np.random.default_rng(0))  # pull (-3, -4), capped
    np.testing.assert_allclose(u, [[-0.3, -0.4]], atol=1e-12)
    u = m(np.array([[0.1, -0.2]]), 0.1, np.random.default_rng(0))  # under the cap: exact
    np.testing.assert_allclose(u, [[-0.1, 0.2]], atol=1e-12)


@settings(max_examples=20, deadline=None)
@given(seed=SEEDS)
def test_velocities_are_deterministic_per_seed(seed):
    def stream(s):
        rng = np.random.default_rng(s)
        m = SmoothRandomVelocities(4, k_home=0.2)
        m.reset(rng)
        pos = np.zeros((4, 2))
        out = []
        for _ in range(50):
            u = m(pos, 1 / 30, rng)
            pos = pos + u / 30
            out.append(u)
        return np.array(out)

    a, b = stream(seed), stream(seed)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, stream(seed + 1))


def test_stationary_std_and_autocorrelation():
    std, tau, dt = 0.25, 2.0, 1 / 30
    n = 2000
    m = SmoothRandomVelocities(n, speed_std_mps=std, time_constant_s=tau, max_speed_mps=1e6)
    rng = np.random.default_rng(0)
    m.reset(rng)
    lag = int(round(tau / dt))  # 60 frames
    steps = 4 * lag
    us = np.empty((steps + 1, n, 2))
    pos = np.zeros((n, 2))
    us[0] = m.state
    for k in range(steps):
        us[k + 1] = m(pos, dt, rng)
    # stationary from the start (reset draws from the stationary law)
    for k in (0, lag, steps):
        np.testing.assert_allclose(us[k].std(axis=0), [std, std], rtol=0.05)
    flat = us.reshape(steps + 1, -1)
    rho = [
        float(np.mean(flat[k] * flat[k + lag]) / std**2)
        for k in range(0, steps - lag + 1, lag // 2)
    ]
    assert np.mean(rho) == pytest.approx(math.exp(-1.0), abs=0.03)
    # and it decays: at lag 2τ about e^-2
    rho2 = float(np.mean(flat[0] * flat[2 * lag]) / std**2)
    assert rho2 == pytest.approx(math.exp(-2.0), abs=0.05)


def test_home_pull_brings_team_back():
    m = SmoothRandomVelocities(
        50, speed_std_mps=0.1, k_home=0.5, max_speed_mps=1.0, home=(2.0, 2.0)
    )
    rng = np.random.default_rng(1)
    m.reset(rng)
    pos = rng.uniform(-5, 5, (50, 2)) + 2.0
    d0 = np.linalg.norm(pos - 2.0, axis=1).mean()
    for _ in range(600):
        pos = pos + m(pos, 1 / 30, rng) / 30
    assert np.linalg.norm(pos - 2.0, axis=1).mean() < 0.3 * d0


@pytest.mark.parametrize(
    "kwargs",
    [
        {"speed_std_mps": -0.1},
        {"speed_std_mps": float("nan")},
        {"time_constant_s": 0.0},
        {"time_constant_s": -1.0},
        {"time_constant_s": float("inf")},
        {"max_speed_mps": 0.0},
        {"max_speed_mps": float("nan")},
        {"k_home": -0.5},
        {"k_home": float("inf")},
    ],
)
def test_velocities_validate_arguments(kwargs):
    with pytest.raises(ValueError):
        SmoothRandomVelocities(3, **kwargs)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(1, 6))
def test_sum_of_sines_stays_within_its_excursion_bound(seed, n):
    """The simulated displacement from the mean position never exceeds
    ``max_excursion_m`` (the bound once used the x-axis frequencies for both axes)."""
    from uavugv_env.scenarios.random_motion import SumOfSinesVelocities

    motion = SumOfSinesVelocities(n, np.random.default_rng(seed))
    t = np.arange(0.0, 120.0, 0.01)
    # exact displacement from the mean: Σ (A/ω) sin(ω t + φ) per axis
    disp = np.sum(
        (motion.amplitude / motion.omega)[None]
        * np.sin(motion.omega[None] * t[:, None, None, None] + motion.phase[None]),
        axis=2,
    )  # (T, N, 2)
    assert np.all(np.linalg.norm(disp, axis=2) <= motion.max_excursion_m + 1e-12)
