"""Closed-loop properties on ideal kinematics: Prop. 1 (ė = -K e), formation convergence."""

from __future__ import annotations

import numpy as np
import pytest
from _control_sim import (
    fd_error_rate,
    log_slope,
    observe,
    random_state,
    simulate,
    task_error,
)
from hypothesis import Phase, assume, example, given, settings
from hypothesis import strategies as st

from uavugv_env.control import TaskPriorityController, formation_error, formation_velocity
from uavugv_env.sim.config import CircleObstacle, PolygonObstacle

DT = 1e-2  # RK4
MAX_STEPS = 160  # step cap: 1.6 s of simulated time
#: Closed-loop examples are expensive: no shrinking, so a failure is reported fast.
NO_SHRINK = (Phase.explicit, Phase.reuse, Phase.generate)


def _controller(rng, scheme, **kw):
    state = kw.pop("state")
    s, _ = observe(state)
    gamma0 = task_error(s, (0.0, 0.0), 0.0)[2] * -1.0
    return TaskPriorityController(
        scheme=scheme,
        k_sigma=tuple(rng.uniform(0.5, 2.0, 2)),
        k_gamma=float(rng.uniform(0.5, 2.0)),
        sigma_d=tuple(rng.uniform(-0.15, 0.15, 2)),
        gamma_d=float(max(gamma0, 1e-4) * rng.uniform(0.5, 2.0)),
        **kw,
    )


def _check_decay(times, errors, gains, rows):
    """Each error component follows e_i(0) exp(-K_i t): fitted log-slope within 3 %."""
    scale = np.abs(errors[0, :rows]).max()
    for i in range(rows):
        e0 = errors[0, i]
        bound = np.abs(e0) * np.exp(-gains[i] * times)
        if abs(e0) > 1e-2 * scale and abs(e0) > 1e-5:
            assert np.all(np.sign(errors[:, i]) == np.sign(e0)), f"e[{i}] changed sign"
            slope = log_slope(times, errors[:, i])
            assert slope == pytest.approx(-gains[i], rel=0.03), f"e[{i}] log-slope"
        else:  # small start: it must stay within the exponential envelope
            assert np.all(np.abs(errors[:, i]) <= bound + 1e-3 * scale + 1e-7), f"e[{i}]"


@pytest.mark.parametrize("scheme", [1, 2])
@settings(max_examples=12, deadline=None, phases=NO_SHRINK)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 50))
def test_prop1_exponential_decay(scheme, seed, n):
    """Prop. 1: every component of e decays as exp(-K t), both schemes, N = 1…50."""
    rng = np.random.default_rng(seed)
    state = random_state(rng, n)
    ctrl = _controller(rng, scheme, state=state)
    omega = rng.uniform(-0.1, 0.1, 3)  # constant rotational drift (rad/s)
    gains = ctrl.gains
    steps = min(MAX_STEPS, int(1.5 / gains.min() / DT))
    times, errors, final = simulate(ctrl, state, omega, DT, steps)
    rows = 2 if n == 1 else 3
    _check_decay(times, errors, gains, rows)
    if n == 1:  # centroid only: the UAV moves horizontally
        s, z = observe(final)
        out = ctrl.command(s, z, final.rot_c, omega)
        assert out.task.rows == 2
        assert out.v_c[2] == 0.0


@pytest.mark.parametrize("strategy", ["add", "override", "priority"])
@settings(max_examples=4, deadline=None, phases=NO_SHRINK)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(3, 12), scheme=st.sampled_from([1, 2]))
def test_prop1_with_additional_tasks(strategy, seed, n, scheme):
    """With formation, navigation and an obstacle in the way, e still decays as exp(-K t)."""
    rng = np.random.default_rng(seed)
    state = random_state(rng, n)
    ctrl = _controller(
        rng,
        scheme,
        state=state,
        formation_radius_m=float(rng.uniform(0.8, 2.0)),
        k_formation=float(rng.uniform(0.3, 1.0)),
        obstacle_strategy=strategy,
        obstacle_influence_m=1.0,
        obstacle_gain=0.2,
    )
    centre = state.p.mean(axis=0)
    obstacles = (
        CircleObstacle(tuple(centre + rng.uniform(-1, 1, 2)), 0.4),
        PolygonObstacle(tuple(map(tuple, centre + np.array([[1, 1], [2, 1], [1.5, 2]])))),
    )
    omega = rng.uniform(-0.1, 0.1, 3)
    gains = ctrl.gains
    steps = min(MAX_STEPS, int(1.5 / gains.min() / DT))
    times, errors, _ = simulate(
        ctrl,
        state,
        omega,
        DT,
        steps,
        obstacles=obstacles,
        nav_velocity=rng.uniform(-0.3, 0.3, 2),
        with_positions=True,
    )
    _check_decay(times, errors, gains, 3)


@settings(max_examples=6, deadline=None, phases=NO_SHRINK)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(4, 30))
def test_prop1_with_lost_robots(seed, n):
    """Lost robots (fixed mask): the task on the visible set still decays as exp(-K t)."""
    rng = np.random.default_rng(seed)
    state = random_state(rng, n)
    visible = rng.random(n) < 0.7
    visible[:2] = True
    ctrl = _controller(rng, 2, state=state, formation_radius_m=1.5)
    omega = rng.uniform(-0.1, 0.1, 3)
    gains = ctrl.gains
    # the mask is fixed, so the error is measured on the same subset
    times, errors, _ = simulate(
        ctrl,
        state,
        omega,
        DT,
        min(MAX_STEPS, int(1.5 / gains.min() / DT)),
        visible=visible,
        with_positions=True,
    )
    _check_decay(times, errors, gains, 3)


def test_saturated_decay_rate_is_alpha_k():
    """While saturated, ė = -α K e (no drift): the finite-difference rate matches."""
    rng = np.random.default_rng(3)
    state = random_state(rng, 6)
    ctrl = TaskPriorityController(
        scheme=2,
        k_sigma=2.0,
        k_gamma=2.0,
        sigma_d=(0.3, -0.2),
        gamma_d=0.2,
        max_uav_speed_mps=0.2,
        max_ugv_speed_mps=0.1,
    )
    e_dot, e, out = fd_error_rate(ctrl, state, np.zeros(3))
    assert out.saturation < 0.5
    np.testing.assert_allclose(e_dot, -out.saturation * ctrl.gains * e, rtol=1e-5, atol=1e-9)


@settings(max_examples=15, deadline=None, phases=NO_SHRINK)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(3, 20))
# UGV 2 starts at 0.04 R from the centroid: damped, it left too slowly and e_φ fell
# behind exp(-K t) (fixed by the lift of control/formation.py: exact decay beyond ε)
@example(seed=72292, n=3)
@example(seed=831, n=10)  # starts at 2.1 R, K T = 3.5: the final-distance bound
def test_formation_converges(seed, n):
    """Formation: from generic starts e_φ decays as exp(-K_φ t) and all |p_k - p̄| → R."""
    rng = np.random.default_rng(seed)
    radius = float(rng.uniform(0.5, 3.0))
    k_phi = float(rng.uniform(0.5, 2.0))
    ang = np.sort(rng.uniform(0, 2 * np.pi, n)) + rng.uniform(0, 0.3, n)
    rad = radius * rng.uniform(0.3, 1.8, n)
    p = rng.uniform(-5, 5, 2) + np.stack([rad * np.cos(ang), rad * np.sin(ang)], axis=1)
    # generic: not (nearly) collinear about the centroid, ρ = λ_min(N I - Σ u uᵀ)/N > 2e-3
    # as in test_control_formation.py: there J_φ (nearly) loses rank, the exact term's
    # speed grows like 1/√ρ and 5-ms Euler steps cannot follow it (seed=411, n=3 starts
    # at ρ = 1.7e-3 and asks for 55 m/s; seed=564534452, n=3 at ρ = 4e-6). A UGV near
    # the centroid is generic (the lift of control/formation.py handles it).
    d0 = p - p.mean(axis=0)
    u0 = d0 / np.linalg.norm(d0, axis=1)[:, None]
    assume(np.linalg.eigvalsh(n * np.eye(2) - u0.T @ u0)[0] / n > 2e-3)
    dt, steps = 5e-3, 800
    e_hist = [formation_error(p, radius)]
    for _ in range(steps):
        v, _ = formation_velocity(p, radius, k_phi)
        p = p + dt * v
        e_hist.append(formation_error(p, radius))
    e_hist = np.array(e_hist)
    envelope = np.abs(e_hist[0]) * np.exp(-k_phi * dt * steps)
    # Euler's second-order term couples the components: allow 1 % of the largest envelope
    assert np.max(np.abs(e_hist[-1])) <= 1.05 * envelope.max() + 1e-9 * radius**2
    assert np.all(np.abs(e_hist[-1]) <= 1.05 * envelope + 0.01 * envelope.max())
    # |p_k - p̄| → R at the rate the decay implies: |d² - R²| = 2 |e_φ| and d + R ≥ R, so
    # |d - R| ≤ 2 |e_φ| / R (a fixed 0.05 R was tighter than the decay allows for a UGV
    # that starts at 2.1 R with K T = 3.5: seed=831, n=10)
    d = np.linalg.norm(p - p.mean(axis=0), axis=1)
    assert np.all(np.abs(d - radius) <= 2.0 * np.abs(e_hist[-1]) / radius + 1e-9 * radius)
