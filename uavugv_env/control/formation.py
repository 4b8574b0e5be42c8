"""Formation on a circle of radius R about the UGVs' centroid (paper Sect. V-A, eq. 16, 19).

Symbols: ``p_k ∈ R²`` the planar position of UGV k (m, any frame consistent with the
velocities; only relative positions matter), ``p̄ = (1/N) Σ p_k``, ``d_k = p_k - p̄``,
``q_k = |d_k|²``, ``v_g,k`` the UGV velocity (m/s), ``v̄_g`` their mean.

    e_φ,k  = R²/2 - q_k/2                                  (m²)
    ė_φ,k  = -d_kᵀ (v_g,k - v̄_g)  =  (J_φ v_g)_k
    J_φ    = -blockdiag(d_1ᵀ … d_Nᵀ) · ((I_N - 11ᵀ/N) ⊗ I_2)          (N × 2N)
    ṽ_g    = -J_φ† K_φ e_φ                                  (paper eq. 19, m/s)

so ``ė_φ = -K_φ e_φ`` while ``J_φ`` has full row rank. The pseudoinverse is applied in O(N)
without building J_φ: ``J_φ† b = J_φᵀ M⁻¹ b`` with

    M = J_φ J_φᵀ = diag(q_k) - (1/N) D Dᵀ                 (D = [d_1 … d_N]ᵀ, N×2)

a diagonal minus a rank-2 matrix, inverted by Woodbury with the 2×2 capacitance matrix
``C = N I_2 - Dᵀ A⁻¹ D``:

    M_λ⁻¹ = A⁻¹ + A⁻¹ D C⁻¹ Dᵀ A⁻¹,      A = diag(q̃_k + μ²)

and finally ``(J_φᵀ y)_k = -(y_k d_k - (1/N) Σ_j y_j d_j)``. Hence
``ṽ_g,k = y_k d_k - mean_j(y_j d_j)`` with ``y = M_λ⁻¹ K_φ e_φ``: a UGV inside the circle
moves outward along d_k, and ``Σ_k ṽ_g,k = 0`` (the formation term never moves the
centroid — the reason for Prop. 2).

Singularities and damping. ``M`` is singular when (a) a UGV sits on the centroid
(``q_k = 0``) or (b) all ``d_k`` are collinear (``C`` singular; always so for N = 2, whose
two errors are identical, and trivially for N = 1, where ``J_φ = 0``). With a damping length
ε (m):

    d̃_k = ε d_k/|d_k|  (or 2 d_k and damped)  if q_k < ε²     (per-robot lift, below)
    ρ   = λ_min(C)/N ∈ [0, 1]   (computed with μ = 0; 1/2 for a regular polygon)
    μ²  = max(ε², 1e-6 max A) (1 - ρ/ρ₀)²  if ρ < ρ₀ = 1e-3  else 0  (collinearity damping)

Because ``λ_min(M) ≥ min_k q_k · ρ``, both factors together bound ``‖J_φ†‖``; away from the
singular set (every ``q_k ≥ ε²`` and ``ρ ≥ ρ₀``) there is no damping and the result is the
exact Moore–Penrose pseudoinverse. The cost is O(N).

A UGV near the centroid. Damping it (``q_k + w_k`` in ``A``, as this module did until
issue 15) makes its speed ∝ |d_k| → 0: a UGV on the centroid never leaves, and one at
0.04 R leaves so slowly that e_φ,k falls behind exp(-K_φ t) (the hypothesis example
seed=72292, n=3 kept in
``tests/control/test_control_closed_loop.py::test_formation_converges``). Instead the row
of such a UGV (ε/2 ≤ |d_k| < ε) is *lifted* to the circle of radius ε:
``d̃_k = ε d_k/|d_k|``, ``q̃_k = ε²``, and the term is ``-J̃_φ† K_φ e_φ``. Since the true
row is ``(|d_k|/ε)`` times the lifted one,

    ė_φ,k = -K_φ e_φ,k                 for every UGV with |d_k| ≥ ε (exact)
    ė_φ,k = -K_φ (|d_k|/ε) e_φ,k       for a lifted UGV, which leaves the centroid
                                        radially at the finite speed of a UGV at |d| = ε

Closer still (|d_k| < ε/2) the row is scaled by 2 (``d̃_k = 2 d_k``, so |d̃_k| < ε) and
damped, ``A_kk = q̃_k + ε² (1 - q̃_k/ε²)²``: the term stays continuous through the centroid
(a direction chosen at ``d_k = 0`` would jump), and is zero only on it.
"""

from __future__ import annotations

import math

import numpy as np

from . import _validation as val

__all__ = [
    "COLLINEAR_THRESHOLD",
    "DEFAULT_DAMPING_REL",
    "MIN_DAMPING_M",
    "formation_error",
    "formation_jacobian",
    "formation_pinv",
    "formation_pinv_dense",
    "formation_velocity",
    "formation_velocity_dense",
    "ring_spread_velocity",
]

#: ρ₀: collinearity measure below which the uniform damping μ² switches on.
COLLINEAR_THRESHOLD = 1e-3
#: Default damping length ε as a fraction of the radius R (module docstring).
DEFAULT_DAMPING_REL = 0.05
#: Smallest accepted damping length ε (m).
MIN_DAMPING_M = 1e-9


def _check_positions(positions) -> np.ndarray:
    p = val.check_array("positions", positions, (None, 2), val.MAX_POSITION_M)
    if p.shape[0] < 1:
        raise ValueError("positions must hold at least one robot, got shape (0, 2)")
    return p


def formation_error(positions, radius_m: float) -> np.ndarray:
    """``e_φ,k = R²/2 - |p_k - p̄|²/2`` (N,) in m²."""
    p = _check_positions(positions)
    r = val.check_scalar("radius_m", radius_m, 0.0, val.MAX_POSITION_M, low_open=True)
    d = p - p.mean(axis=0)
    return 0.5 * r * r - 0.5 * np.einsum("ki,ki->k", d, d)


def formation_jacobian(positions) -> np.ndarray:
    """Dense ``J_φ`` (N × 2N) — reference for tests; O(N²) memory."""
    p = _check_positions(positions)
    n = p.shape[0]
    d = p - p.mean(axis=0)
    proj = np.kron(np.eye(n) - np.full((n, n), 1.0 / n), np.eye(2))
    blk = np.zeros((n, 2 * n))
    blk[np.arange(n)[:, None], 2 * np.arange(n)[:, None] + np.arange(2)] = d
    return -blk @ proj


def _capacitance(ia: np.ndarray, dt: np.ndarray) -> tuple[float, float, float, float]:
    """Entries (c00, c01, c11) of ``C = N I - Dᵀ A⁻¹ D`` (``ia = diag(A⁻¹)``, ``dt = Dᵀ``)
    and ``ρ = λ_min(C)/N``."""
    n = ia.shape[0]
    (s00, s01), (_, s11) = ((dt * ia) @ dt.T).tolist()
    c00, c01, c11 = n - s00, -s01, n - s11
    rho = (0.5 * (c00 + c11) - math.hypot(0.5 * (c00 - c11), c01)) / n
    return c00, c01, c11, rho


#: Lift zone: rows with ε/LIFT_RATIO ≤ |d_k| < ε are lifted to radius ε; closer ones are
#: scaled by LIFT_RATIO and damped (module docstring).
LIFT_RATIO = 2.0


def _lift(dt: np.ndarray, q: np.ndarray, eps2: float) -> tuple[np.ndarray, np.ndarray, bool]:
    """``(D̃ᵀ, diag(A) = q̃ + w, any row lifted or damped)`` (module docstring)."""
    near = q < eps2
    if not near.any():
        return dt, q, False
    dt = dt.copy()
    r = np.sqrt(q[near])
    eps = math.sqrt(eps2)
    scale = np.where(r * LIFT_RATIO >= eps, eps / np.maximum(r, 1e-300), LIFT_RATIO)
    dt[:, near] *= scale
    a = q.copy()
    qt = (r * scale) ** 2
    a[near] = qt + np.where(qt < eps2, eps2 * (1.0 - qt / eps2) ** 2, 0.0)
    return np.ascontiguousarray(dt), a, True


def _pinv_apply(
    dt: np.ndarray, q: np.ndarray, b: np.ndarray, eps2: float
) -> tuple[np.ndarray, bool]:
    """``J̃_φᵀ M̃_λ⁻¹ b`` as (2, N) (``dt = Dᵀ``, C-contiguous; rows within ε lifted) and
    whether a row was lifted or the collinearity damping acted."""
    n = q.shape[0]
    dt, a, any_damped = _lift(dt, q, eps2)
    ia = 1.0 / a
    c00, c01, c11, rho = _capacitance(ia, dt)
    if rho < COLLINEAR_THRESHOLD:
        # at least 1e-6 of the largest A_kk: far from the centroid (q ≫ ε²) an ε² alone is
        # lost in the rounding of q + μ² and C stays singular (N = 2 at 1e6 m)
        mu2 = max(eps2, 1e-6 * float(a.max())) * (1.0 - max(rho, 0.0) / COLLINEAR_THRESHOLD) ** 2
        ia = 1.0 / (a + mu2)
        c00, c01, c11, _ = _capacitance(ia, dt)
        any_damped = True
    t = ia * b
    r0, r1 = (dt @ t).tolist()
    det = c00 * c11 - c01 * c01
    z0 = (c11 * r0 - c01 * r1) / det
    z1 = (c00 * r1 - c01 * r0) / det
    y = t + ia * (z0 * dt[0] + z1 * dt[1])
    yd = dt * y
    yd -= yd.sum(axis=1, keepdims=True) * (1.0 / n)
    return np.negative(yd, out=yd), any_damped


def _relative(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``Dᵀ`` (2, N) C-contiguous, and ``q_k = |d_k|²``."""
    pt = p.T
    dt = pt - pt.sum(axis=1, keepdims=True) * (1.0 / p.shape[0])
    return dt, dt[0] * dt[0] + dt[1] * dt[1]


def formation_pinv(positions, rhs, damping_m: float) -> np.ndarray:
    """``J_φ† b`` (N, 2) in O(N) (damped near singularity; see the module docstring).

    Args:
        positions: (N, 2) UGV positions (m).
        rhs: (N,) the vector ``b`` (m²/s for a velocity).
        damping_m: damping length ε (m) > 0.
    """
    p = _check_positions(positions)
    n = p.shape[0]
    b = val.check_array("rhs", rhs, (n,), 1e30)
    eps = val.check_scalar("damping_m", damping_m, MIN_DAMPING_M, val.MAX_POSITION_M)
    dt, q = _relative(p)
    return _pinv_apply(dt, q, b, eps * eps)[0].T


def formation_velocity(
    positions, radius_m: float, gain: float, damping_m: float | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """The formation term ``ṽ_g = -J_φ† K_φ e_φ`` (paper eq. 19), O(N).

    Args:
        positions: (N, 2) UGV positions (m).
        radius_m: circle radius R (m) > 0.
        gain: K_φ (1/s) > 0.
        damping_m: damping length ε (m) > 0; ``None`` means ``DEFAULT_DAMPING_REL · R``
            (0.05 R).

    Returns:
        ``(velocity (N, 2) m/s, error e_φ (N,) m²)``.
    """
    p = _check_positions(positions)
    r = val.check_scalar("radius_m", radius_m, 0.0, val.MAX_POSITION_M, low_open=True)
    k = val.check_scalar("gain", gain, 0.0, val.MAX_PARAM, low_open=True)
    eps = (
        max(DEFAULT_DAMPING_REL * r, MIN_DAMPING_M)
        if damping_m is None
        else val.check_scalar("damping_m", damping_m, MIN_DAMPING_M, val.MAX_POSITION_M)
    )
    return formation_velocity_unchecked(p, r, k, eps)


def formation_velocity_unchecked(
    p: np.ndarray, radius_m: float, gain: float, damping_m: float
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`formation_velocity` without input validation."""
    dt, q = _relative(p)
    e = 0.5 * radius_m * radius_m - 0.5 * q
    v, _ = _pinv_apply(dt, q, gain * e, damping_m * damping_m)
    return np.negative(v, out=v).T, e


def formation_pinv_dense(positions, rhs) -> np.ndarray:
    """Reference ``J_φ† b`` with ``np.linalg.pinv`` (tests only; O(N³), no damping)."""
    jac = formation_jacobian(positions)
    return (np.linalg.pinv(jac) @ np.asarray(rhs, dtype=float)).reshape(-1, 2)


def formation_velocity_dense(positions, radius_m: float, gain: float) -> np.ndarray:
    """Reference ``-J_φ† K_φ e_φ`` with ``np.linalg.pinv`` (tests only)."""
    return -formation_pinv_dense(positions, gain * formation_error(positions, radius_m))


def ring_spread_velocity(positions, gain: float, damping_m: float) -> np.ndarray:
    """The ring-spread term ``ṽ_ρ`` (N, 2) m/s: even angular spacing on the formation
    circle, in the null space of the formation task (O(N log N): one sort of the angles).

    The formation error fixes only each robot's distance from the centroid, so robots at
    the same angle satisfy it (a "ring" of touching pairs). With the robots off the
    centroid (``|d_k| ≥ ε``) ordered by their angle ``θ_k`` of ``d_k`` about ``p̄``, the
    angular gaps ahead and behind, ``g_k⁺ = θ_next - θ_k`` and ``g_k⁻ = θ_k - θ_prev``
    (mod 2π), and the counter-clockwise tangent ``τ_k = S d_k/|d_k|``::

        t_k   = K_ρ |d_k| (g_k⁺ - g_k⁻)/2 · τ_k               (gap consensus)
        ṽ_ρ   = P t - mean(P t),    P = I - J_φ† J_φ           (formation null space)

    Alone on the circle, ``θ̇_k = K_ρ (g_k⁺ - g_k⁻)/2``, so the gaps diffuse
    (``ġ_k = K_ρ (g_{k+1} - 2 g_k + g_{k-1})/2``) to ``2π/N``: the robots spread evenly.
    ``P`` removes what would change ``e_φ`` (``J_φ ṽ_ρ = 0`` wherever ``J_φ†`` is exact), and
    subtracting the mean (a common translation, also in the null space) keeps the centroid
    still. Robots within ε of the centroid get no tangential term (their angle is
    undefined). ``ε`` is the formation's damping length.
    """
    p = _check_positions(positions)
    k = val.check_scalar("gain", gain, 0.0, val.MAX_PARAM, low_open=True)
    eps = val.check_scalar("damping_m", damping_m, MIN_DAMPING_M, val.MAX_POSITION_M)
    return ring_spread_velocity_unchecked(p, k, eps)


def ring_spread_velocity_unchecked(p: np.ndarray, gain: float, damping_m: float) -> np.ndarray:
    """:func:`ring_spread_velocity` without input validation."""
    n = p.shape[0]
    out = np.zeros((n, 2))
    dt, q = _relative(p)
    off = np.flatnonzero(q >= damping_m * damping_m)
    if off.shape[0] < 2:
        return out
    theta = np.arctan2(dt[1, off], dt[0, off])
    order = np.argsort(theta, kind="stable")
    ts = theta[order]
    ahead = np.empty_like(ts)
    ahead[:-1] = ts[1:] - ts[:-1]
    ahead[-1] = ts[0] + 2.0 * np.pi - ts[-1]
    behind = np.roll(ahead, 1)
    idx = off[order]
    radius = np.sqrt(q[idx])
    speed = 0.5 * gain * radius * (ahead - behind)  # m/s along the tangent
    t = np.zeros((2, n))
    t[0, idx] = -speed * dt[1, idx] / radius
    t[1, idx] = speed * dt[0, idx] / radius
    # P t = t - J_φ† (J_φ t),  (J_φ t)_k = -d_kᵀ (t_k - t̄)
    tc = t - t.mean(axis=1, keepdims=True)
    jt = -(dt[0] * tc[0] + dt[1] * tc[1])
    corr, _ = _pinv_apply(dt, q, jt, damping_m * damping_m)
    v = t - corr
    v -= v.mean(axis=1, keepdims=True)
    return v.T
