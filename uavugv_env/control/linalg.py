"""Damped least-squares solves for the small Gram matrices of the task-priority controller.

Every right inverse used by the controller has the form ``G b = Jᵀ (J Jᵀ + λ² I)⁻¹ b`` with
``J`` of 2 or 3 rows, so all that is ever inverted is the symmetric positive-semidefinite
Gram matrix ``A = J Jᵀ`` (2×2 or 3×3). The damping (Nakamura–Hanafusa / Chiaverini style)
depends on the smallest singular value ``s_min = √λ_min(A)`` of ``J``:

    ε²  = max(ε_rel² λ_max(A), ε_abs²)
    λ²  = max(0, ε² − λ_min(A))

so that

* away from singularity (``s_min ≥ ε``) there is no damping at all: ``G`` is the exact right
  inverse ``Jᵀ (J Jᵀ)⁻¹`` (for a square ``J`` this is ``J⁻¹``), and ``J G = I``;
* near singularity the damped matrix has ``λ_min(A + λ² I) = ε²``, hence the gain of ``G``
  is at most ``1/ε`` in any direction, and it is continuous in ``J``;
* ``ε_rel`` is relative (``ε = ε_rel · s_max``), so it is independent of units and scale.

The 2×2 and 3×3 cases use closed forms (trigonometric eigenvalues, adjugate inverse) on
Python floats: on such tiny matrices this is several times faster than ``np.linalg``. The
closed forms lose accuracy on ill-conditioned 3×3 matrices (the trigonometric λ_min has an
absolute error up to ~1e-8 λ_max when two eigenvalues nearly coincide; the adjugate
determinant loses ~λ_max²/(λ_2 λ_3) digits), so when ``λ_min < max(10 ε², 1e-5 λ_max)``
the damping decision and the solve use LAPACK (``eigvalsh``, LU ``solve``) instead.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["damped_gram_solve", "sym_eig_extremes"]

#: Absolute floor of the damping threshold ε² (in the units of A).
_EPS_ABS2 = 1e-30
#: λ_min/λ_max above which the 3×3 closed forms are used (cond(A) ≤ 1e5).
_FAST_PATH_RATIO = 1e-5


def sym_eig_extremes(a: np.ndarray) -> tuple[float, float]:
    """(λ_min, λ_max) of a symmetric 2×2 or 3×3 matrix, in closed form."""
    n = a.shape[0]
    if n == 2:
        a00, a01, a11 = float(a[0, 0]), float(a[0, 1]), float(a[1, 1])
        m = 0.5 * (a00 + a11)
        r = math.hypot(0.5 * (a00 - a11), a01)
        return m - r, m + r
    if n != 3:
        raise ValueError(f"a has shape {a.shape}; expected (2, 2) or (3, 3)")
    (a00, a01, a02), (_, a11, a12), (_, _, a22) = a.tolist()
    p1 = a01 * a01 + a02 * a02 + a12 * a12
    q = (a00 + a11 + a22) / 3.0
    b00, b11, b22 = a00 - q, a11 - q, a22 - q
    p2 = b00 * b00 + b11 * b11 + b22 * b22 + 2.0 * p1
    if p2 <= 0.0:
        return q, q
    p = math.sqrt(p2 / 6.0)
    det_b = (
        b00 * (b11 * b22 - a12 * a12)
        - a01 * (a01 * b22 - a12 * a02)
        + a02 * (a01 * a12 - b11 * a02)
    )
    r = max(-1.0, min(1.0, det_b / (2.0 * p * p * p)))
    phi = math.acos(r) / 3.0
    lam_max = q + 2.0 * p * math.cos(phi)
    lam_min = q + 2.0 * p * math.cos(phi + 2.0 * math.pi / 3.0)
    return lam_min, lam_max


def damped_gram_solve(a: np.ndarray, b: np.ndarray, eps_rel: float) -> tuple[np.ndarray, float]:
    """Solve ``(A + λ² I) y = b`` for a symmetric PSD 2×2 or 3×3 ``A`` (see module docs).

    Args:
        a: (n, n) Gram matrix ``J Jᵀ``, n ∈ {2, 3}.
        b: (n,) right-hand side.
        eps_rel: relative singular-value threshold ε_rel ∈ (0, 1).

    Returns:
        ``(y, λ²)``; ``λ² = 0`` means the solve was exact.
    """
    lam_min, lam_max = sym_eig_extremes(a)
    eps2 = max(eps_rel * eps_rel * lam_max, _EPS_ABS2)
    if a.shape[0] == 2:
        lam2 = eps2 - lam_min if lam_min < eps2 else 0.0
        a00, a01, a11 = float(a[0, 0]) + lam2, float(a[0, 1]), float(a[1, 1]) + lam2
        b0, b1 = float(b[0]), float(b[1])
        det = a00 * a11 - a01 * a01
        return np.array([(a11 * b0 - a01 * b1) / det, (a00 * b1 - a01 * b0) / det]), lam2
    if lam_min < max(10.0 * eps2, _FAST_PATH_RATIO * lam_max):
        # Ill-conditioned or near the threshold: the closed forms are not accurate enough
        # (trigonometric λ_min, adjugate determinant), so decide and solve with LAPACK.
        lam_min = float(np.linalg.eigvalsh(a)[0])
        lam2 = eps2 - lam_min if lam_min < eps2 else 0.0
        return np.linalg.solve(a + lam2 * np.eye(3), b), lam2
    # Well conditioned (cond ≤ 1e5): no damping, adjugate inverse on Python floats.
    (a00, a01, a02), (_, a11, a12), (_, _, a22) = a.tolist()
    b0, b1, b2 = b.tolist()
    c00 = a11 * a22 - a12 * a12
    c01 = a02 * a12 - a01 * a22
    c02 = a01 * a12 - a02 * a11
    c11 = a00 * a22 - a02 * a02
    c12 = a01 * a02 - a00 * a12
    c22 = a00 * a11 - a01 * a01
    det = a00 * c00 + a01 * c01 + a02 * c02
    return (
        np.array(
            [
                (c00 * b0 + c01 * b1 + c02 * b2) / det,
                (c01 * b0 + c11 * b1 + c12 * b2) / det,
                (c02 * b0 + c12 * b1 + c22 * b2) / det,
            ]
        ),
        0.0,
    )
