"""Instantaneous properties of the task and the control law (signs checked against geometry)."""

from __future__ import annotations

import numpy as np
import pytest
from _control_sim import State, fd_error_rate, observe, random_state, task_error
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from uavugv_env.control import (
    TaskPriorityController,
    formation_velocity,
    primary_task,
    repulsive_velocity,
)
from uavugv_env.sim.camera import image_jacobians
from uavugv_env.sim.config import CircleObstacle, PolygonObstacle
from uavugv_env.sim.geometry import camera_rotation

seeds = st.integers(0, 2**32 - 1)


def _task(state, sigma_d=(0.0, 0.0), gamma_d=0.05, visible=None):
    s, z = observe(state)
    return primary_task(s, z, state.rot_c, sigma_d, gamma_d, visible)


@settings(max_examples=30, deadline=None)
@given(seed=seeds, n=st.integers(1, 30))
def test_jacobians_match_definition(seed, n):
    """J^c, J^g, J^ω equal the sums of design.md §2 built from the sim's per-feature J_k."""
    rng = np.random.default_rng(seed)
    state = random_state(rng, n, tilt=0.4)
    s, z = observe(state)
    task = primary_task(s, z, state.rot_c, (0.1, -0.1), 0.03)
    j_c, j_g, j_w = image_jacobians(s, z, state.rot_c)
    d = s - s.mean(axis=0)
    np.testing.assert_allclose(task.J_c[:2], j_c.mean(axis=0), atol=1e-12)
    np.testing.assert_allclose(task.J_c[2], np.einsum("ki,kij->j", d, j_c) / n, atol=1e-12)
    np.testing.assert_allclose(task.J_w[:2], j_w.mean(axis=0), atol=1e-12)
    np.testing.assert_allclose(task.J_w[2], np.einsum("ki,kij->j", d, j_w) / n, atol=1e-12)
    np.testing.assert_allclose(task.J_g[:, :2], j_g / n, atol=1e-12)
    np.testing.assert_allclose(task.J_g[:, 2], np.einsum("ki,kij->kj", d, j_g) / n, atol=1e-12)
    dense = task.dense_jacobian()
    assert dense.shape == (3, 3 + 2 * n)
    np.testing.assert_array_equal(dense[:, 3:5], task.J_g[0])
    np.testing.assert_allclose(task.error, task_error(s, (0.1, -0.1), 0.03), atol=1e-14)
    assert task.rows == (2 if n == 1 else 3)


@settings(max_examples=30, deadline=None)
@given(seed=seeds, n=st.integers(2, 20))
def test_error_rate_matches_finite_difference(seed, n):
    """ė = -J v - J^ω ω_c matches a central finite difference of the true error."""
    rng = np.random.default_rng(seed)
    state = random_state(rng, n, tilt=0.4)
    task = _task(state)
    v_c, v_g, w = rng.normal(size=3), rng.normal(size=(n, 2)), rng.normal(size=3)
    h = 1e-6
    e_p = task_error(observe(state.moved(v_c, v_g, w, h))[0], (0, 0), 0.05)
    e_m = task_error(observe(state.moved(v_c, v_g, w, -h))[0], (0, 0), 0.05)
    np.testing.assert_allclose(
        task.error_rate(v_c, v_g, w), (e_p - e_m) / (2 * h), rtol=1e-5, atol=1e-9
    )


@pytest.mark.parametrize("scheme", [1, 2])
@settings(max_examples=25, deadline=None)
@given(seed=seeds, n=st.integers(2, 40))
def test_right_inverse(scheme, seed, n):
    """J G f = f; Scheme 1 is (J^c)⁻¹ f on the UAV, Scheme 2 the pseudoinverse J† f."""
    rng = np.random.default_rng(seed)
    state = random_state(rng, n, tilt=0.4)
    ctrl = TaskPriorityController(
        scheme=scheme, k_sigma=(1.3, 0.7), k_gamma=2.0, sigma_d=(0.05, 0.1), gamma_d=0.04
    )
    w = rng.normal(size=3) * 0.2
    s, z = observe(state)
    out = ctrl.command(s, z, state.rot_c, w)
    task = out.task
    assume(task.gamma > 2e-3)  # generic spread: no damping
    assert not out.damped
    f = ctrl.gains * task.error - task.J_w @ w
    v = np.concatenate([out.v_c, out.v_g.ravel()])
    jac = task.dense_jacobian()
    np.testing.assert_allclose(jac @ v, f, rtol=1e-8, atol=1e-12)
    if scheme == 1:
        np.testing.assert_allclose(out.v_c, np.linalg.solve(task.J_c, f), rtol=1e-8)
        assert np.all(out.v_g == 0.0)
    else:
        np.testing.assert_allclose(v, np.linalg.pinv(jac) @ f, rtol=1e-7, atol=1e-12)


@settings(max_examples=20, deadline=None)
@given(seed=seeds, n=st.integers(1, 20))
def test_scheme1_ugv_commands_are_the_additional_terms(seed, n):
    """Scheme 1: each UGV command is exactly formation + repulsion + navigation."""
    rng = np.random.default_rng(seed)
    state = random_state(rng, n)
    obstacles = (CircleObstacle(tuple(state.p[0] + [0.3, 0.0]), 0.2),)
    ctrl = TaskPriorityController(
        scheme=1, gamma_d=0.05, formation_radius_m=1.2, k_formation=0.8, obstacle_gain=0.05
    )
    nav = rng.uniform(-1, 1, 2)
    s, z = observe(state)
    out = ctrl.command(
        s, z, state.rot_c, np.zeros(3), positions=state.p, obstacles=obstacles, nav_velocity=nav
    )
    form, _ = formation_velocity(state.p, 1.2, 0.8)
    rep, active = repulsive_velocity(state.p, obstacles, 0.05, 1.0, 1.0)
    assert active[0]
    np.testing.assert_array_equal(out.v_g, form + rep + nav)
    assert np.all(out.primary_g == 0.0)


@settings(max_examples=25, deadline=None)
@given(seed=seeds, n=st.integers(2, 30), yaw=st.floats(-np.pi, np.pi))
def test_prop2_formation_keeps_centroid_at_hover(seed, n, yaw):
    """Prop. 2: level camera (equal depths): J_σ^v [0; ṽ_φ] = 0, so the UAV compensation
    has no centroid part; with a tilted camera it does not vanish (the test can fail)."""
    rng = np.random.default_rng(seed)
    state = random_state(rng, n)
    ctrl = TaskPriorityController(scheme=1, gamma_d=0.05, formation_radius_m=1.0)
    scale = None
    for tilt, expect_zero in ((0.0, True), (0.3, False)):
        st_ = State(state.x_c, camera_rotation(tilt, -tilt, yaw), state.p)
        s, z = observe(st_)
        out = ctrl.command(s, z, st_.rot_c, np.zeros(3), positions=st_.p)
        j_sigma_g = out.task.J_g_stack[:2].reshape(2, -1)
        effect = j_sigma_g @ out.formation.ravel()
        if scale is None:
            scale = np.abs(out.task.J_g_stack[:2]).sum() * np.abs(out.formation).max()
        if expect_zero:
            assert np.allclose(z, z[0])
            assert np.max(np.abs(effect)) <= 1e-13 * max(scale, 1e-300)
            # the compensation then acts on the variance only (exact inverse: undamped)
            assume(not out.damped)
            j_c = out.task.J_c
            tol = 1e-13 * np.linalg.cond(j_c) * np.abs(j_c).max() * np.abs(out.compensation).max()
            np.testing.assert_allclose(j_c[:2] @ out.compensation, 0.0, atol=tol + 1e-300)
        elif scale > 1e-6 and n >= 3:
            assert np.max(np.abs(effect)) > 1e-9 * scale


@pytest.mark.parametrize("scheme", [1, 2])
@settings(max_examples=20, deadline=None)
@given(seed=seeds, n=st.integers(1, 25))
def test_navigation_changes_no_error(scheme, seed, n):
    """Adding v_I to every robot (horizontal part on the UAV) leaves ė unchanged."""
    rng = np.random.default_rng(seed)
    state = random_state(rng, n, tilt=0.3)
    w = rng.normal(size=3) * 0.2
    ctrl = TaskPriorityController(scheme=scheme, gamma_d=0.03, formation_radius_m=1.0)
    nav = rng.uniform(-2, 2, 2)
    e_dot0, e0, out0 = fd_error_rate(ctrl, state, w, positions=state.p)
    e_dot1, _, out1 = fd_error_rate(ctrl, state, w, positions=state.p, nav_velocity=nav)
    np.testing.assert_allclose(e_dot1, e_dot0, rtol=1e-5, atol=1e-9)
    np.testing.assert_allclose(out1.v_g - out0.v_g, np.broadcast_to(nav, (n, 2)), atol=1e-12)
    np.testing.assert_allclose(out1.v_c - out0.v_c, [*nav, 0.0], atol=1e-12)
    # and the analytic J annihilates it
    v_nav = np.concatenate([[*nav, 0.0], np.tile(nav, n)])
    np.testing.assert_allclose(out0.task.dense_jacobian() @ v_nav, 0.0, atol=1e-12)


def _scene(rng, n):
    state = random_state(rng, n, tilt=0.3)
    # one obstacle on a UGV, a polygon swallowing another (inside), one near a third
    p = state.p
    obstacles = (
        CircleObstacle(tuple(p[0] + [0.35, 0.1]), 0.3),
        PolygonObstacle(
            tuple(map(tuple, p[1] + np.array([[-0.2, -0.2], [0.3, -0.1], [0.1, 0.4]])))
        ),
        CircleObstacle(tuple(p[2] + [0.0, -0.9]), 0.5),
    )
    return state, obstacles


@pytest.mark.parametrize("strategy", ["add", "override", "priority"])
@pytest.mark.parametrize("scheme", [1, 2])
@settings(max_examples=15, deadline=None)
@given(seed=seeds, n=st.integers(3, 25))
def test_compensation_keeps_primary_rate(strategy, scheme, seed, n):
    """With formation, navigation and avoidance acting, ė = -K e (finite differences)."""
    rng = np.random.default_rng(seed)
    state, obstacles = _scene(rng, n)
    ctrl = TaskPriorityController(
        scheme=scheme,
        k_sigma=(1.5, 0.8),
        k_gamma=1.2,
        sigma_d=(0.05, -0.05),
        gamma_d=0.04,
        formation_radius_m=1.0,
        k_formation=1.5,
        obstacle_strategy=strategy,
        obstacle_gain=0.2,
        obstacle_influence_m=1.0,
        obstacle_max_speed_mps=1.5,
    )
    w = rng.normal(size=3) * 0.2
    e_dot, e, out = fd_error_rate(
        ctrl, state, w, positions=state.p, obstacles=obstacles, nav_velocity=rng.uniform(-1, 1, 2)
    )
    # near-coincident features (γ → 0) damp (J^c)⁻¹: then J G ≠ I by design (module
    # docstring, *Robustness*), e.g. seed=4761, n=4 (γ = 3e-4)
    assume(not out.damped)
    assert out.avoiding[:3].all()
    assert np.linalg.norm(out.compensation) > 0.0
    np.testing.assert_allclose(e_dot, -ctrl.gains * e, rtol=1e-5, atol=1e-8)
    # without compensation the task would be perturbed (the test can fail)
    task = out.task
    uncompensated = task.error_rate(out.v_c - out.compensation, out.v_g, w)
    assert np.max(np.abs(uncompensated + ctrl.gains * e)) > 1e-6


@pytest.mark.parametrize("scheme", [1, 2])
def test_obstacle_strategies_semantics(scheme):
    """add: sum of terms; override: repulsion only; priority: others ⟂ the repulsion."""
    rng = np.random.default_rng(5)
    n = 6
    state, obstacles = _scene(rng, n)
    kw = dict(scheme=scheme, gamma_d=0.04, formation_radius_m=1.0, obstacle_gain=0.2)
    nav = np.array([0.4, -0.2])
    outs = {}
    for strategy in ("add", "override", "priority"):
        ctrl = TaskPriorityController(obstacle_strategy=strategy, **kw)
        s, z = observe(state)
        outs[strategy] = ctrl.command(
            s, z, state.rot_c, np.zeros(3), positions=state.p, obstacles=obstacles, nav_velocity=nav
        )
    add, over, prio = outs["add"], outs["override"], outs["priority"]
    act = add.avoiding
    assert act[:3].all() and not act.all()
    rep = add.obstacle
    np.testing.assert_allclose(add.v_g, add.primary_g + add.formation + rep + nav, atol=1e-14)
    np.testing.assert_allclose(over.v_g[act], rep[act], atol=1e-14)
    unit = rep[act] / np.linalg.norm(rep[act], axis=1)[:, None]
    others = prio.v_g[act] - rep[act]
    np.testing.assert_allclose(np.sum(others * unit, axis=1), 0.0, atol=1e-12)
    other_add = (add.v_g - rep)[act]
    # priority keeps exactly the null-space part of the "add" terms
    np.testing.assert_allclose(
        others, other_add - unit * np.sum(other_add * unit, axis=1)[:, None], atol=1e-12
    )
    for out in (over, prio):  # non-avoiding UGVs are untouched by the strategy
        np.testing.assert_allclose(out.v_g[~act], add.v_g[~act], atol=1e-14)


@settings(max_examples=20, deadline=None)
@given(seed=seeds, n=st.integers(3, 20))
def test_lost_robots(seed, n):
    """Task on the visible set; lost UGVs get only additional terms (NaN features allowed)."""
    rng = np.random.default_rng(seed)
    state = random_state(rng, n)
    visible = rng.random(n) < 0.5
    visible[0] = visible[1] = True
    visible[2] = False
    s, z = observe(state)
    s_nan = s.copy()
    s_nan[~visible] = np.nan
    z_nan = z.copy()
    z_nan[~visible] = np.nan
    ctrl = TaskPriorityController(scheme=2, gamma_d=0.04, formation_radius_m=1.0)
    out = ctrl.command(s_nan, z_nan, state.rot_c, np.zeros(3), positions=state.p, visible=visible)
    plain = TaskPriorityController(scheme=2, gamma_d=0.04)  # same primary task, no formation
    sub = plain.command(s[visible], z[visible], state.rot_c, np.zeros(3))
    np.testing.assert_allclose(out.task.error, sub.task.error, atol=1e-15)
    np.testing.assert_allclose(out.task.J_c, sub.task.J_c, atol=1e-15)
    np.testing.assert_allclose(out.primary_g[visible], sub.primary_g, atol=1e-12)
    np.testing.assert_allclose(out.primary_c, sub.primary_c, atol=1e-12)
    assert np.all(out.primary_g[~visible] == 0.0)
    assert np.all(out.task.J_g[~visible] == 0.0)
    np.testing.assert_allclose(out.v_g[~visible], out.formation[~visible], atol=1e-15)
    e_dot, e, _ = fd_error_rate(ctrl, state, np.zeros(3), visible=visible, positions=state.p)
    if not out.damped:  # (two close visible features make J^c near-singular: damped)
        np.testing.assert_allclose(e_dot, -ctrl.gains * e, rtol=1e-5, atol=1e-8)


def test_no_visible_robot():
    """No feature in view: no primary task, the UAV follows the navigation velocity only."""
    ctrl = TaskPriorityController(scheme=2, formation_radius_m=1.0)
    n = 4
    p = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [1.0, 1.5]])
    out = ctrl.command(
        np.full((n, 2), np.nan),
        np.full(n, np.nan),
        camera_rotation(),
        np.zeros(3),
        positions=p,
        nav_velocity=[0.2, 0.1],
        visible=np.zeros(n, dtype=bool),
    )
    assert out.task is None
    np.testing.assert_array_equal(out.v_c, [0.2, 0.1, 0.0])
    form, _ = formation_velocity(p, 1.0, 1.0)
    np.testing.assert_allclose(out.v_g, form + [0.2, 0.1])


def test_single_visible_robot_drops_variance_row():
    """One visible feature: rank-2 task, UAV vertical velocity zero, centroid rate exact."""
    rng = np.random.default_rng(2)
    state = random_state(rng, 3, tilt=0.3)
    visible = np.array([False, True, False])
    ctrl = TaskPriorityController(
        scheme=2, sigma_d=(0.1, 0.05), gamma_d=0.05, formation_radius_m=1.0
    )
    e_dot, e, out = fd_error_rate(
        ctrl, state, rng.normal(size=3) * 0.1, visible=visible, positions=state.p
    )
    assert out.task.rows == 2 and out.task.gamma == 0.0
    assert out.v_c[2] == 0.0
    np.testing.assert_allclose(e_dot[:2], -ctrl.gains[:2] * e[:2], rtol=1e-5, atol=1e-9)
