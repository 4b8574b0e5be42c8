"""Singular/degenerate inputs, saturation, finite output, validation, purity, linalg."""

from __future__ import annotations

import numpy as np
import pytest
from _control_sim import observe, random_state
from hypothesis import example, given, settings
from hypothesis import strategies as st

from uavugv_env.control import (
    TaskPriorityController,
    damped_gram_solve,
    primary_task,
)
from uavugv_env.control.linalg import sym_eig_extremes
from uavugv_env.sim.config import CircleObstacle, PolygonObstacle
from uavugv_env.sim.geometry import camera_rotation, exp_so3

seeds = st.integers(0, 2**32 - 1)
LEVEL = camera_rotation()


def _all_outputs(out):
    return [
        out.v_c,
        out.v_g,
        out.primary_c,
        out.primary_g,
        out.formation,
        out.obstacle,
        out.compensation,
        np.array([out.saturation]),
    ]


def _assert_finite(out):
    for arr in _all_outputs(out):
        assert np.all(np.isfinite(arr))


# --- singular and degenerate configurations -------------------------------------------------
@pytest.mark.parametrize("scheme", [1, 2])
@pytest.mark.parametrize("spread", [0.0, 1e-15, 1e-9, 1e-5, 5e-2])
def test_coincident_features_gamma_to_zero(scheme, spread):
    """γ → 0 (coincident features): finite, damped, and bounded by |f|/(ε_rel s_max)."""
    rng = np.random.default_rng(0)
    n = 6
    s = np.array([0.05, -0.02]) + spread * rng.normal(size=(n, 2))
    z = np.full(n, 4.0)
    ctrl = TaskPriorityController(scheme=scheme, gamma_d=0.05, k_gamma=1.0)
    out = ctrl.command(s, z, LEVEL, np.array([0.01, -0.02, 0.03]))
    _assert_finite(out)
    assert out.damped == (spread < 1e-2)
    task = out.task
    f = ctrl.gains * task.error - task.J_w @ np.array([0.01, -0.02, 0.03])
    jac = task.dense_jacobian()
    s_max = np.linalg.svd(jac if scheme == 2 else task.J_c, compute_uv=False)[0]
    v = np.concatenate([out.v_c, out.v_g.ravel()])
    assert np.linalg.norm(v) <= 1.01 * np.linalg.norm(f) / (ctrl.damping_rel * s_max)


def test_damping_continuous_in_gamma():
    """The command changes continuously as γ crosses the damping threshold."""
    base = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])
    ctrl = TaskPriorityController(scheme=1, gamma_d=0.05)
    outs = np.array(
        [
            ctrl.command(0.01 + sc * base, np.full(4, 3.0), LEVEL, np.zeros(3)).v_c
            for sc in np.geomspace(1e-4, 1e-1, 400)
        ]
    )
    rel_jump = np.max(np.linalg.norm(np.diff(outs, axis=0), axis=1)) / np.max(
        np.linalg.norm(outs, axis=1)
    )
    assert rel_jump < 0.05


@pytest.mark.parametrize("scheme", [1, 2])
def test_degenerate_positions(scheme):
    """A UGV exactly on the centroid, or all positions equal: finite, bounded commands."""
    rng = np.random.default_rng(1)
    state = random_state(rng, 5)
    s, z = observe(state)
    ctrl = TaskPriorityController(
        scheme=scheme,
        gamma_d=0.04,
        formation_radius_m=1.0,
        max_uav_speed_mps=2.0,
        max_ugv_speed_mps=1.0,
    )
    on_centroid = np.array([[0.0, 0.0], [1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])
    for p in (on_centroid, np.zeros((5, 2)), np.full((5, 2), 3.0)):
        out = ctrl.command(s, z, state.rot_c, np.zeros(3), positions=p)
        _assert_finite(out)
        assert np.linalg.norm(out.v_c) <= 2.0 + 1e-12
        assert np.max(np.linalg.norm(out.v_g, axis=1)) <= 1.0 + 1e-12
    out = ctrl.command(s, z, state.rot_c, np.zeros(3), positions=np.zeros((5, 2)))
    np.testing.assert_allclose(out.formation, 0.0, atol=1e-12)


@pytest.mark.parametrize("scheme", [1, 2])
def test_huge_errors_are_finite_and_saturated(scheme):
    """Huge errors (features at the accepted bound, γ_d huge, fast drift) stay finite."""
    s = np.array([[1e3, -1e3], [-1e3, 1e3], [999.0, 1e3]])
    ctrl = TaskPriorityController(
        scheme=scheme,
        sigma_d=(-1e3, 1e3),
        gamma_d=1e6,
        k_sigma=1e6,
        k_gamma=1e6,
        max_uav_speed_mps=5.0,
        max_ugv_speed_mps=1.0,
        formation_radius_m=1e7,
    )
    out = ctrl.command(
        s,
        np.array([1e-3, 1e5, 1.0]),
        camera_rotation(0.3, -0.2, 1.0),
        np.full(3, 1e3),
        positions=np.array([[1e7, -1e7], [0, 0], [1, 1]]),
        obstacles=[CircleObstacle((0.0, 0.0), 1.0)],
    )
    _assert_finite(out)
    assert 0.0 < out.saturation < 1e-3
    assert np.linalg.norm(out.v_c) <= 5.0 * (1 + 1e-12)
    assert np.max(np.linalg.norm(out.v_g, axis=1)) <= 1.0 * (1 + 1e-12)


def _rotation(rng):
    return exp_so3(rng.normal(size=3) * rng.uniform(0, 3))


@settings(max_examples=150, deadline=None)
@given(
    seed=seeds,
    n=st.integers(1, 12),
    scheme=st.sampled_from([1, 2]),
    strategy=st.sampled_from(["add", "override", "priority"]),
    log_scale=st.floats(-6, 3),
)
# N = 2 (always collinear) 1e6 m apart: μ² = ε² was lost in q + μ², C stayed singular
@example(seed=223, n=2, scheme=1, strategy="add", log_scale=0.0)
def test_finite_output_for_any_accepted_input(seed, n, scheme, strategy, log_scale):
    """Fuzz: any finite in-range input (arbitrary rotation, scales, coincident rows, lost
    robots) gives a finite command within the speed limits."""
    rng = np.random.default_rng(seed)
    scale = 10.0**log_scale
    s = np.clip(rng.normal(size=(n, 2)) * scale, -1e3, 1e3)
    if rng.random() < 0.3:
        s[:] = s[0]  # coincident
    z = np.exp(rng.uniform(np.log(1e-3), np.log(1e5), n))
    visible = rng.random(n) < 0.8 if rng.random() < 0.5 else None
    p = np.clip(rng.normal(size=(n, 2)) * 10 ** rng.uniform(-3, 7), -1e7, 1e7)
    if rng.random() < 0.3:
        p[:] = p[0]
    obstacles = [
        CircleObstacle(tuple(p[0] + 0.01), 0.5),
        PolygonObstacle(((0.0, 0.0), (1.0, 0.0), (0.0, 1.0))),
    ]
    ctrl = TaskPriorityController(
        scheme=scheme,
        obstacle_strategy=strategy,
        k_sigma=10 ** rng.uniform(-3, 3),
        k_gamma=10 ** rng.uniform(-3, 3),
        gamma_d=10 ** rng.uniform(-6, 3),
        sigma_d=tuple(rng.uniform(-10, 10, 2)),
        formation_radius_m=10 ** rng.uniform(-3, 3),
        max_uav_speed_mps=3.0,
        max_ugv_speed_mps=1.5,
    )
    out = ctrl.command(
        s,
        z,
        _rotation(rng),
        rng.uniform(-1e3, 1e3, 3),
        positions=p,
        obstacles=obstacles,
        nav_velocity=rng.uniform(-10, 10, 2),
        visible=visible,
    )
    _assert_finite(out)
    assert 0.0 < out.saturation <= 1.0
    assert np.linalg.norm(out.v_c) <= 3.0 * (1 + 1e-12)
    assert np.max(np.linalg.norm(out.v_g, axis=1)) <= 1.5 * (1 + 1e-12)


# --- saturation -----------------------------------------------------------------------------
@settings(max_examples=40, deadline=None)
@given(seed=seeds, n=st.integers(1, 30), vmax_c=st.floats(0.01, 5.0), vmax_g=st.floats(0.01, 5.0))
def test_saturation_keeps_direction_and_limits(seed, n, vmax_c, vmax_g):
    """Saturated command = α · unsaturated command, α ∈ (0, 1], limits respected, tight."""
    rng = np.random.default_rng(seed)
    state = random_state(rng, n)
    s, z = observe(state)
    kw = dict(
        scheme=2, k_sigma=3.0, k_gamma=3.0, sigma_d=(0.3, -0.3), gamma_d=0.1, formation_radius_m=2.0
    )
    free = TaskPriorityController(**kw).command(s, z, state.rot_c, np.zeros(3), positions=state.p)
    sat = TaskPriorityController(max_uav_speed_mps=vmax_c, max_ugv_speed_mps=vmax_g, **kw).command(
        s, z, state.rot_c, np.zeros(3), positions=state.p
    )
    a = sat.saturation
    assert 0.0 < a <= 1.0
    np.testing.assert_allclose(sat.v_c, a * free.v_c, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(sat.v_g, a * free.v_g, rtol=1e-12, atol=1e-15)
    speed_c = np.linalg.norm(sat.v_c)
    speed_g = np.max(np.linalg.norm(sat.v_g, axis=1))
    assert speed_c <= vmax_c * (1 + 1e-12) and speed_g <= vmax_g * (1 + 1e-12)
    expected = min(
        1.0, vmax_c / np.linalg.norm(free.v_c), vmax_g / np.max(np.linalg.norm(free.v_g, axis=1))
    )
    assert a == pytest.approx(expected, rel=1e-12)


# --- purity ---------------------------------------------------------------------------------
def test_command_is_pure():
    """command() mutates neither its inputs nor the controller; equal calls, equal outputs."""
    rng = np.random.default_rng(4)
    state = random_state(rng, 7)
    s, z = observe(state)
    args = [s, z, state.rot_c, rng.normal(size=3)]
    kw = dict(
        positions=state.p,
        obstacles=[CircleObstacle(tuple(state.p[0]), 0.3)],
        nav_velocity=np.array([0.1, 0.2]),
        visible=np.ones(7, dtype=bool),
    )
    copies = [a.copy() for a in args], {k: np.copy(v) for k, v in kw.items() if k != "obstacles"}
    ctrl = TaskPriorityController(scheme=2, formation_radius_m=1.0, obstacle_strategy="priority")
    before = repr(ctrl)
    out1 = ctrl.command(*args, **kw)
    out2 = ctrl.command(*args, **kw)
    for a, b in zip(args, copies[0], strict=True):
        np.testing.assert_array_equal(a, b)
    for k, v in copies[1].items():
        np.testing.assert_array_equal(kw[k], v)
    assert repr(ctrl) == before
    for a, b in zip(_all_outputs(out1), _all_outputs(out2), strict=True):
        np.testing.assert_array_equal(a, b)


# --- validation -----------------------------------------------------------------------------
GOOD = dict(
    features=np.array([[0.1, 0.0], [-0.1, 0.05], [0.0, -0.1]]),
    depths=np.full(3, 5.0),
    rot_c=LEVEL,
    omega_c=np.zeros(3),
)


@pytest.mark.parametrize(
    "bad, name",
    [
        (dict(features=np.zeros((3, 3))), "features"),
        (dict(features=np.zeros((0, 2))), "features"),
        (dict(features=np.array([[np.nan, 0.0], [0.0, 0.0], [1.0, 1.0]])), "features"),
        (dict(features=np.array([[1e4, 0.0], [0.0, 0.0], [1.0, 1.0]])), "features"),
        (dict(depths=np.array([5.0, -1.0, 5.0])), "depths"),
        (dict(depths=np.array([5.0, np.inf, 5.0])), "depths"),
        (dict(depths=np.full(2, 5.0)), "depths"),
        (dict(rot_c=2.0 * np.eye(3)), "rot_c"),
        (dict(rot_c=np.diag([1.0, 1.0, -1.0])), "rot_c"),
        (dict(rot_c=np.eye(2)), "rot_c"),
        (dict(omega_c=np.zeros(2)), "omega_c"),
        (dict(omega_c=np.array([0.0, np.nan, 0.0])), "omega_c"),
        (dict(positions=np.zeros((2, 2))), "positions"),
        (dict(positions=np.full((3, 2), np.inf)), "positions"),
        (dict(nav_velocity=np.zeros(3)), "nav_velocity"),
        (dict(nav_velocity=np.array([np.nan, 0.0])), "nav_velocity"),
        (dict(visible=np.ones(2, dtype=bool)), "visible"),
        (dict(visible=np.ones(3)), "visible"),
        (dict(obstacles=[(0.0, 0.0)]), "obstacles"),
    ],
)
def test_command_validation(bad, name):
    kw = GOOD | bad
    with pytest.raises(ValueError, match=name):
        TaskPriorityController().command(**kw)


def test_positions_required_with_formation():
    with pytest.raises(ValueError, match="positions"):
        TaskPriorityController(formation_radius_m=1.0).command(**GOOD)
    with pytest.raises(ValueError, match="positions"):
        TaskPriorityController().command(**GOOD, obstacles=[CircleObstacle((0, 0), 1.0)])


@pytest.mark.parametrize(
    "field, value",
    [
        ("scheme", 3),
        ("scheme", True),
        ("k_sigma", 0.0),
        ("k_sigma", (1.0, -1.0)),
        ("k_sigma", (1.0, 2.0, 3.0)),
        ("k_gamma", -1.0),
        ("k_gamma", np.nan),
        ("sigma_d", (0.0,)),
        ("sigma_d", (np.inf, 0.0)),
        ("gamma_d", 0.0),
        ("formation_radius_m", -1.0),
        ("k_formation", 0.0),
        ("formation_damping_m", 0.0),
        ("obstacle_strategy", "ignore"),
        ("obstacle_gain", -0.1),
        ("obstacle_influence_m", 0.0),
        ("obstacle_max_speed_mps", 0.0),
        ("max_uav_speed_mps", 0.0),
        ("max_ugv_speed_mps", -1.0),
        ("damping_rel", 0.0),
        ("damping_rel", 0.9),
    ],
)
def test_gain_validation(field, value):
    """Invalid gains raise ValueError naming the field and the value."""
    with pytest.raises(ValueError, match=field) as info:
        TaskPriorityController(**{field: value})
    assert repr(value) in str(info.value) or str(value) in str(info.value)


def test_unknown_keyword_and_positional():
    with pytest.raises(TypeError):
        TaskPriorityController(k_sigmaa=1.0)
    with pytest.raises(TypeError):
        TaskPriorityController(1)


def test_primary_task_validation():
    with pytest.raises(ValueError, match="visible"):
        primary_task(
            GOOD["features"], GOOD["depths"], LEVEL, (0, 0), 0.05, visible=np.zeros(3, dtype=bool)
        )
    with pytest.raises(ValueError, match="gamma_d"):
        primary_task(GOOD["features"], GOOD["depths"], LEVEL, (0, 0), -1.0)
    with pytest.raises(ValueError, match="sigma_d"):
        primary_task(GOOD["features"], GOOD["depths"], LEVEL, (0, 0, 0), 0.05)


# --- linear algebra -------------------------------------------------------------------------
@settings(max_examples=100, deadline=None)
@given(seed=seeds, size=st.sampled_from([2, 3]), log_cond=st.floats(0, 12))
def test_closed_form_eigen_and_damped_solve(seed, size, log_cond):
    """Closed-form extreme eigenvalues match eigvalsh (to 1e-8 λ_max, the documented worst
    case); the solve is exact (λ = 0) while s_min ≥ ε_rel s_max, and otherwise finite with
    its gain bounded by 1/ε², also for tiny ε_rel."""
    rng = np.random.default_rng(seed)
    q, _ = np.linalg.qr(rng.normal(size=(size, size)))
    sv = np.geomspace(1.0, 10.0**-log_cond, size) * 10 ** rng.uniform(-4, 4)
    a = (q * sv**2) @ q.T
    a = 0.5 * (a + a.T)
    lo, hi = sym_eig_extremes(a)
    ref = np.linalg.eigvalsh(a)
    assert lo == pytest.approx(ref[0], abs=1e-8 * ref[-1])
    assert hi == pytest.approx(ref[-1], rel=1e-12)
    b = rng.normal(size=size)
    y, lam2 = damped_gram_solve(a, b, 1e-3)
    assert np.all(np.isfinite(y))
    if sv[-1] >= 1.01e-3 * sv[0]:
        assert lam2 == 0.0
        np.testing.assert_allclose(a @ y, b, rtol=1e-6, atol=1e-9 * np.linalg.norm(b) * hi)
    elif sv[-1] < 0.99e-3 * sv[0]:
        assert lam2 > 0.0
        assert np.linalg.norm(y) <= 1.0001 * np.linalg.norm(b) / (1e-6 * hi)
    y, lam2 = damped_gram_solve(a, b, 1e-6)
    assert np.all(np.isfinite(y))
    assert np.linalg.norm(y) <= 1.01 * np.linalg.norm(b) / (1e-12 * hi)
