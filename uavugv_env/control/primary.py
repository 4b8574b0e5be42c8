"""The identity-free primary task: centroid and variance of the UGV image features.

Symbols (design.md §2; paper Sect. IV, eq. 8–12). ``s_k ∈ R²`` is the normalized image
feature of UGV k (dimensionless), ``z_k`` its depth (m), ``R_c`` the camera-to-world rotation,
``v_c ∈ R³`` the UAV velocity in the world frame W (m/s), ``v_g,k ∈ R²`` the planar velocity
of UGV k in W (m/s), ``ω_c ∈ R³`` the body rate in the camera frame (rad/s, a drift). With
``L_k = [[1, 0, -s_k1], [0, 1, -s_k2]]`` the per-feature Jacobians are

    J_k^c = -(1/z_k) L_k R_cᵀ                 (2×3)
    J_k^g = +(1/z_k) L_k R_cᵀ[:, :2]          (2×2)
    J_k^ω = [[s1 s2, -(1+s1²), s2], [1+s2², -s1 s2, -s1]]     (2×3)

so that ``ṡ_k = J_k^ω ω_c + J_k^c v_c + J_k^g v_g,k`` (paper eq. 7). Over the set V of the
M visible features (``d_k = s_k - σ``):

    σ = (1/M) Σ_V s_k                   e_σ = σ_d - σ                  (paper eq. 8–9)
    γ = (1/2M) Σ_V |d_k|²               e_γ = γ_d - γ                  (paper eq. 10–11)
    J_σ^c = (1/M) Σ_V J_k^c             J_σ^g,k = (1/M) J_k^g
    J_γ^c = (1/M) Σ_V d_kᵀ J_k^c        J_γ^g,k = (1/M) d_kᵀ J_k^g
    J_σ^ω = (1/M) Σ_V J_k^ω             J_γ^ω = (1/M) Σ_V d_kᵀ J_k^ω
    J^c = [J_σ^c; J_γ^c] (3×3),  J^g_k = [J_σ^g,k; J_γ^g,k] (3×2),  J^ω (3×3)
    J = [J^c | J^g_1 … J^g_N]  (3 × (3+2N)),   ė = -J v - J^ω ω_c       (paper eq. 12)

Both σ and γ are symmetric in k, so no identities are needed. A robot that is not visible
(``visible[k] = False``) does not enter V and its block is ``J^g_k = 0``: its motion does
not move any feature. With a single visible feature ``γ ≡ 0`` and the variance row is
identically zero; the task then has ``rows = 2`` (centroid only) and the controller drops
the variance row.

Everything is computed with O(N) vector reductions; the per-robot blocks are stored stacked
by row as ``J_g_stack`` (3, N, 2), and :attr:`PrimaryTask.J_g` exposes them as (N, 3, 2).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import _validation as val

__all__ = ["PrimaryTask", "primary_task"]


@dataclass(frozen=True)
class PrimaryTask:
    """Centroid/variance task at one instant (see the module docstring for the symbols).

    Attributes:
        sigma: (2,) centroid σ of the visible features.
        gamma: variance γ of the visible features (0 for one feature).
        error: (3,) ``e = (σ_d - σ, γ_d - γ)``.
        J_c: (3, 3) ``J^c``, UAV columns (1/m).
        J_g_stack: (3, N, 2) the UGV blocks stacked by row, ``J_g_stack[i, k] = J^g_k[i]``;
            zero for robots that are not visible.
        J_w: (3, 3) ``J^ω`` (image units per radian: ė = ... - J^ω ω_c).
        visible: (N,) boolean mask of the features used.
        rows: 3, or 2 when only one feature is visible (the variance row is dropped).
    """

    sigma: np.ndarray
    gamma: float
    error: np.ndarray
    J_c: np.ndarray
    J_g_stack: np.ndarray
    J_w: np.ndarray
    visible: np.ndarray
    rows: int

    @property
    def J_g(self) -> np.ndarray:
        """(N, 3, 2) per-robot blocks ``J^g_k`` (a read-only view of ``J_g_stack``)."""
        return self.J_g_stack.transpose(1, 0, 2)

    @property
    def n_robots(self) -> int:
        return int(self.J_g_stack.shape[1])

    @property
    def n_visible(self) -> int:
        return int(np.count_nonzero(self.visible))

    def dense_jacobian(self) -> np.ndarray:
        """The dense ``J = [J^c | J^g_1 … J^g_N]`` (3 × (3+2N)); for tests and diagnostics."""
        return np.concatenate([self.J_c, self.J_g_stack.reshape(3, -1)], axis=1)

    def error_rate(self, v_c, v_g, omega_c) -> np.ndarray:
        """Predicted ``ė = -J^c v_c - Σ_k J^g_k v_g,k - J^ω ω_c`` (3,) (paper eq. 12)."""
        v_c = np.asarray(v_c, dtype=float)
        v_g = np.asarray(v_g, dtype=float)
        return -(
            self.J_c @ v_c
            + self.J_g_stack.reshape(3, -1) @ v_g.reshape(-1)
            + self.J_w @ np.asarray(omega_c, dtype=float)
        )


def primary_task(
    features,
    depths,
    rot_c,
    sigma_d,
    gamma_d: float,
    visible=None,
) -> PrimaryTask:
    """Centroid/variance errors and Jacobians of design.md §2 (paper eq. 8–12).

    Args:
        features: (N, 2) normalized features ``s_k``; rows with ``visible[k] = False`` are
            ignored and may hold NaN.
        depths: (N,) depths ``z_k`` (m) in [1e-3, 1e5] (visible rows).
        rot_c: (3, 3) camera-to-world rotation ``R_c``.
        sigma_d: (2,) desired centroid ``σ_d``.
        gamma_d: desired variance ``γ_d`` (> 0).
        visible: optional (N,) boolean mask; ``None`` means all visible. At least one
            feature must be visible.

    Raises:
        ValueError: naming the argument, for mis-shaped, non-finite or out-of-range input,
            or when no feature is visible.
    """
    s = val.check_shape("features", features, (None, 2))
    n = s.shape[0]
    vis = val.check_visible(visible, n)
    mask = None if vis.all() else vis
    s = val.check_array("features", s, (n, 2), val.MAX_FEATURE, mask)
    z = _check_depths(depths, n, mask)
    r = val.check_rotation(rot_c)
    sd = val.check_array("sigma_d", sigma_d, (2,), val.MAX_FEATURE)
    gd = val.check_scalar("gamma_d", gamma_d, 0.0, val.MAX_FEATURE**2, low_open=True)
    if not vis.any():
        raise ValueError("visible selects no feature; the primary task needs at least one")
    return compute_primary_task(s, z, r, sd, gd, vis)


def _check_depths(depths, n: int, mask) -> np.ndarray:
    z = val.check_array("depths", depths, (n,), val.MAX_DEPTH_M, mask)
    zs = z if mask is None else z[mask]
    if zs.size and float(np.min(zs)) < val.MIN_DEPTH_M:
        raise ValueError(
            f"depths has an entry {float(np.min(zs))!r} outside the allowed range "
            f"[{val.MIN_DEPTH_M:g}, {val.MAX_DEPTH_M:g}] m"
        )
    return z


def compute_primary_task(
    s: np.ndarray,
    z: np.ndarray,
    rot_c: np.ndarray,
    sigma_d: np.ndarray,
    gamma_d: float,
    visible: np.ndarray,
) -> PrimaryTask:
    """:func:`primary_task` without input validation (arrays already checked)."""
    n = s.shape[0]
    all_visible = bool(visible.all())
    if not all_visible:
        idx = np.flatnonzero(visible)
        s = s[idx]
        z = z[idx]
    m = s.shape[0]
    inv_m = 1.0 / m
    s1 = s[:, 0]
    s2 = s[:, 1]
    sig1 = float(s1.sum()) * inv_m
    sig2 = float(s2.sum()) * inv_m
    sigma = np.array([sig1, sig2])
    # Every moment needed below is one entry of M = U Vᵀ (a single BLAS call):
    #   U rows: 1/z, 1, d1, d2       V rows: 1, s1, s2, d·s, s1 s2, s1², s2², 1/z, d1, d2
    u = np.empty((4, m))
    v = np.empty((10, m))
    iz = np.divide(1.0, z, out=u[0])
    u[1] = 1.0
    if m == 1:  # exactly zero, not rounding noise
        u[2:4] = 0.0
    else:
        np.subtract(s1, sig1, out=u[2])
        np.subtract(s2, sig2, out=u[3])
    d1 = u[2]
    d2 = u[3]
    v[0] = 1.0
    v[1] = s1
    v[2] = s2
    np.multiply(s1, s2, out=v[4])
    np.multiply(s1, s1, out=v[5])
    np.multiply(s2, s2, out=v[6])
    v[3] = d1 * s1 + d2 * s2
    v[7] = iz
    v[8] = d1
    v[9] = d2
    (
        (a0, a11, a12, b0, _, _, _, _, _, _),
        (_, _, _, _, t12, t11, t22, _, _, _),
        (_, _, d1s2, _, d1s12, d1s11, _, b11, dd11, _),
        (_, d2s1, _, _, d2s12, _, d2s22, b12, _, dd22),
    ) = (u @ v.T).tolist()
    gamma = 0.5 * inv_m * (dd11 + dd22)

    rt = rot_c.T  # R_c^T; rows: rt[0], rt[1], rt[2]
    # J^c from moments: L_k R^T = R^T[:2] - s_k ⊗ R^T[2].
    j_c = (
        np.array(
            [
                [-a0 * inv_m, 0.0, a11 * inv_m],
                [0.0, -a0 * inv_m, a12 * inv_m],
                [-b11 * inv_m, -b12 * inv_m, b0 * inv_m],
            ]
        )
        @ rt
    )

    # J^ω: means of J_k^ω and of d_k^T J_k^ω (Σ d_k = 0 removes the constant terms).
    m12 = t12 * inv_m
    j_w = np.array(
        [
            [m12, -1.0 - t11 * inv_m, sig2],
            [1.0 + t22 * inv_m, -m12, -sig1],
            [(d1s12 + d2s22) * inv_m, -(d1s11 + d2s12) * inv_m, (d1s2 - d2s1) * inv_m],
        ]
    )

    # J^g blocks stacked by row, (3, M, 2): rows 0-1 are (1/(M z_k)) (R^T[:2,:2] - s_k ⊗ r3).
    w = (iz * inv_m)[:, None]
    r3 = rt[2, :2]
    jg_vis = np.empty((3, m, 2))
    np.subtract(rt[0, :2], s1[:, None] * r3, out=jg_vis[0])
    np.subtract(rt[1, :2], s2[:, None] * r3, out=jg_vis[1])
    jg_vis[:2] *= w
    np.multiply(d1[:, None], jg_vis[0], out=jg_vis[2])
    jg_vis[2] += d2[:, None] * jg_vis[1]
    if all_visible:
        jg = jg_vis
    else:
        jg = np.zeros((3, n, 2))
        jg[:, idx, :] = jg_vis

    error = np.array([sigma_d[0] - sigma[0], sigma_d[1] - sigma[1], gamma_d - gamma])
    for arr in (sigma, error, j_c, jg, j_w):
        arr.flags.writeable = False
    vis = visible.copy()
    vis.flags.writeable = False
    return PrimaryTask(
        sigma=sigma,
        gamma=gamma,
        error=error,
        J_c=j_c,
        J_g_stack=jg,
        J_w=j_w,
        visible=vis,
        rows=2 if m == 1 else 3,
    )
