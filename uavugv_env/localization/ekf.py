"""Vectorized extended Kalman filter for UGV poses in the moving frame Y.

State of one hypothesis: the wheel-axle pose ``x = (p_x, p_y, θ)`` in frame Y (m, m, rad).
Every function works on K hypotheses at once: means (K, 3), covariances (K, 3, 3).

Motion over one frame (robot-frame odometry increment ``δ = (δx, δy, δθ)`` of the axle,
UAV displacement ``t = Rz(ψ)^T v_c[:2] Δt`` in Y axes, frame rotation Δψ):

    p' = Rz(Δψ)^T (p + R(θ) δ_xy - t),        θ' = θ + δθ - Δψ

with Jacobian ``F = diag(Rz(Δψ)^T, 1) · [[I, R'(θ) δ_xy], [0, 1]]`` and process noise
``Q = q_pos I₂ ⊕ q_θ`` plus the odometry's travel noise ``q_s`` along the new heading.

Measurement: the representative point B, ``h(x) = p + b (cos θ, sin θ)``, with
``H = [[1, 0, -b sin θ], [0, 1, b cos θ]]`` and isotropic noise variance r per detection.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "innovation_stats",
    "predict",
    "point_b",
    "point_b_covariance",
    "seed",
    "update",
]

_LOG_2PI = float(np.log(2.0 * np.pi))


def predict(
    mean: np.ndarray,
    cov: np.ndarray,
    odometry: np.ndarray,
    shift: np.ndarray,
    dpsi: float,
    q_pos: float,
    q_heading: float,
    q_travel: float,
) -> tuple[np.ndarray, np.ndarray]:
    """One motion step for K hypotheses (module docstring); returns new (mean, cov).

    Args:
        mean: (K, 3) axle poses in Y.
        cov: (K, 3, 3).
        odometry: (K, 3) robot-frame increments (δx, δy, δθ).
        shift: (2,) UAV displacement over the frame, in the Y axes of its start (m).
        dpsi: yaw increment Δψ (rad).
        q_pos: isotropic position process variance per frame (m²).
        q_heading: heading process variance per frame (rad²).
        q_travel: variance of the odometry travel along the heading (m²).
    """
    th = mean[:, 2]
    c, s = np.cos(th), np.sin(th)
    dx, dy, dth = odometry[:, 0], odometry[:, 1], odometry[:, 2]
    gx = -s * dx - c * dy  # ∂p'/∂θ before the frame rotation
    gy = c * dx - s * dy
    px = mean[:, 0] + c * dx - s * dy - shift[0]
    py = mean[:, 1] + s * dx + c * dy - shift[1]
    cz, sz = np.cos(dpsi), np.sin(dpsi)
    out = np.empty_like(mean)
    out[:, 0] = cz * px + sz * py
    out[:, 1] = -sz * px + cz * py
    out[:, 2] = (th + dth - dpsi + np.pi) % (2.0 * np.pi) - np.pi
    k = mean.shape[0]
    f = np.zeros((k, 3, 3))
    f[:, 0, 0] = cz
    f[:, 0, 1] = sz
    f[:, 0, 2] = cz * gx + sz * gy
    f[:, 1, 0] = -sz
    f[:, 1, 1] = cz
    f[:, 1, 2] = -sz * gx + cz * gy
    f[:, 2, 2] = 1.0
    new = f @ cov @ f.transpose(0, 2, 1)
    uc, us = np.cos(out[:, 2]), np.sin(out[:, 2])
    new[:, 0, 0] += q_pos + q_travel * uc * uc
    new[:, 1, 1] += q_pos + q_travel * us * us
    new[:, 0, 1] += q_travel * uc * us
    new[:, 1, 0] += q_travel * uc * us
    new[:, 2, 2] += q_heading
    return out, new


def point_b(mean: np.ndarray, offset_b: float) -> np.ndarray:
    """Points B (K, 2) of axle poses (K, 3)."""
    th = mean[:, 2]
    out = mean[:, :2].copy()
    out[:, 0] += offset_b * np.cos(th)
    out[:, 1] += offset_b * np.sin(th)
    return out


def point_b_covariance(mean: np.ndarray, cov: np.ndarray, offset_b: float) -> np.ndarray:
    """Covariance (K, 3, 3) of (B_x, B_y, θ) from the axle-pose covariance."""
    th = mean[:, 2]
    j = np.zeros((mean.shape[0], 3, 3))
    j[:, 0, 0] = 1.0
    j[:, 1, 1] = 1.0
    j[:, 2, 2] = 1.0
    j[:, 0, 2] = -offset_b * np.sin(th)
    j[:, 1, 2] = offset_b * np.cos(th)
    return j @ cov @ j.transpose(0, 2, 1)


def _pht(mean: np.ndarray, cov: np.ndarray, offset_b: float):
    """``P H^T`` (K, 3, 2) and the three entries of ``H P H^T``."""
    th = mean[:, 2]
    bs, bc = offset_b * np.sin(th), offset_b * np.cos(th)
    pht = np.empty((mean.shape[0], 3, 2))
    pht[:, :, 0] = cov[:, :, 0] - bs[:, None] * cov[:, :, 2]
    pht[:, :, 1] = cov[:, :, 1] + bc[:, None] * cov[:, :, 2]
    a00 = pht[:, 0, 0] - bs * pht[:, 2, 0]
    a01 = pht[:, 0, 1] - bs * pht[:, 2, 1]
    a11 = pht[:, 1, 1] + bc * pht[:, 2, 1]
    return pht, a00, a01, a11


def innovation_stats(
    mean: np.ndarray, cov: np.ndarray, offset_b: float, points: np.ndarray, noise_var: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Mahalanobis² (K, M) and Gaussian log-densities (K, M) of M detections.

    Args:
        points: (M, 2) detections in Y.
        noise_var: (M,) isotropic measurement variance of each detection (m²).
    """
    hb = point_b(mean, offset_b)
    _, a00, a01, a11 = _pht(mean, cov, offset_b)
    s00 = a00[:, None] + noise_var[None, :]
    s11 = a11[:, None] + noise_var[None, :]
    s01 = a01[:, None]
    det = s00 * s11 - s01 * s01
    nu0 = points[None, :, 0] - hb[:, None, 0]
    nu1 = points[None, :, 1] - hb[:, None, 1]
    d2 = (s11 * nu0 * nu0 - 2.0 * s01 * nu0 * nu1 + s00 * nu1 * nu1) / det
    log_g = -0.5 * d2 - 0.5 * np.log(det) - _LOG_2PI
    return d2, log_g


def gated_innovation_stats(
    mean: np.ndarray,
    cov: np.ndarray,
    offset_b: float,
    points: np.ndarray,
    noise_var: np.ndarray,
    gate_chi2: float,
    dense_below: int = 4096,
) -> tuple[np.ndarray, np.ndarray, int]:
    """:func:`innovation_stats` inside the gate: Mahalanobis² ``d2 < gate_chi2``.

    Pairs outside the gate get ``d2 = inf`` and ``log_g = -inf`` (a zero likelihood).
    The gate is exact: since ``S = H P Hᵀ + r I``, ``d2 ≥ |ν|² / λ_max(S)``, so only
    detections within ``sqrt(gate_chi2 · (λ_max(H P Hᵀ) + max r))`` of a hypothesis'
    point B can pass; when ``K · M ≥ dense_below`` those candidates come from a k-d tree
    over the detections (cost ``O((K + M) log M + pairs)`` instead of ``O(K M)``
    evaluations), otherwise every pair is evaluated. The result is the same either way.

    Returns:
        ``(d2, log_g, evaluated)``: the (K, M) arrays and the number of (hypothesis,
        detection) pairs whose likelihood was evaluated.
    """
    k, m = mean.shape[0], points.shape[0]
    if k * m < dense_below:
        d2, log_g = innovation_stats(mean, cov, offset_b, points, noise_var)
        out = d2 >= gate_chi2
        d2[out] = np.inf
        log_g[out] = -np.inf
        return d2, log_g, k * m
    from scipy.spatial import cKDTree

    hb = point_b(mean, offset_b)
    _, a00, a01, a11 = _pht(mean, cov, offset_b)
    lam = 0.5 * (a00 + a11) + np.sqrt(0.25 * (a00 - a11) ** 2 + a01 * a01)
    radius = np.sqrt(gate_chi2 * (lam + float(noise_var.max())))
    lists = cKDTree(points).query_ball_point(hb, radius, return_sorted=True)
    counts = np.fromiter((len(x) for x in lists), dtype=np.int64, count=k)
    rows = np.repeat(np.arange(k), counts)
    cols = (
        np.concatenate([np.asarray(x, dtype=np.int64) for x in lists])
        if rows.size
        else np.empty(0, dtype=np.int64)
    )
    r = noise_var[cols]
    s00 = a00[rows] + r
    s11 = a11[rows] + r
    s01 = a01[rows]
    det = s00 * s11 - s01 * s01
    nu0 = points[cols, 0] - hb[rows, 0]
    nu1 = points[cols, 1] - hb[rows, 1]
    dd = (s11 * nu0 * nu0 - 2.0 * s01 * nu0 * nu1 + s00 * nu1 * nu1) / det
    lg = -0.5 * dd - 0.5 * np.log(det) - _LOG_2PI
    inside = dd < gate_chi2
    d2 = np.full((k, m), np.inf)
    log_g = np.full((k, m), -np.inf)
    d2[rows[inside], cols[inside]] = dd[inside]
    log_g[rows[inside], cols[inside]] = lg[inside]
    return d2, log_g, int(rows.size)


def update(
    mean: np.ndarray,
    cov: np.ndarray,
    offset_b: float,
    points: np.ndarray,
    noise_var: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """EKF update of K hypotheses, each with its own detection ``points[k]`` (K, 2) and
    variance ``noise_var[k]`` (K,). Returns new (mean, cov) (the inputs are not changed)."""
    hb = point_b(mean, offset_b)
    pht, a00, a01, a11 = _pht(mean, cov, offset_b)
    s00 = a00 + noise_var
    s11 = a11 + noise_var
    det = s00 * s11 - a01 * a01
    i00, i01, i11 = s11 / det, -a01 / det, s00 / det
    gain = np.empty_like(pht)
    gain[:, :, 0] = pht[:, :, 0] * i00[:, None] + pht[:, :, 1] * i01[:, None]
    gain[:, :, 1] = pht[:, :, 0] * i01[:, None] + pht[:, :, 1] * i11[:, None]
    nu = points - hb
    out = mean + np.einsum("kij,kj->ki", gain, nu)
    out[:, 2] = (out[:, 2] + np.pi) % (2.0 * np.pi) - np.pi
    new = cov - gain @ pht.transpose(0, 2, 1)
    new = 0.5 * (new + new.transpose(0, 2, 1))
    return out, new


def seed(
    points: np.ndarray,
    noise_var: np.ndarray,
    headings: np.ndarray,
    heading_var: float,
    offset_b: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Hypotheses whose point B is at ``points`` (K, 2) with the given ``headings`` (K,).

    The axle is at ``B - b (cos θ, sin θ)``; its covariance follows from an isotropic
    variance ``noise_var`` (K,) on B and ``heading_var`` on θ.
    """
    c, s = np.cos(headings), np.sin(headings)
    k = points.shape[0]
    mean = np.empty((k, 3))
    mean[:, 0] = points[:, 0] - offset_b * c
    mean[:, 1] = points[:, 1] - offset_b * s
    mean[:, 2] = (headings + np.pi) % (2.0 * np.pi) - np.pi
    # axle = B - b u(θ): J = [[1, 0, b s], [0, 1, -b c], [0, 0, 1]].
    jx, jy = offset_b * s, -offset_b * c
    cov = np.zeros((k, 3, 3))
    cov[:, 0, 0] = noise_var + jx * jx * heading_var
    cov[:, 1, 1] = noise_var + jy * jy * heading_var
    cov[:, 0, 1] = cov[:, 1, 0] = jx * jy * heading_var
    cov[:, 0, 2] = cov[:, 2, 0] = jx * heading_var
    cov[:, 1, 2] = cov[:, 2, 1] = jy * heading_var
    cov[:, 2, 2] = heading_var
    return mean, cov
