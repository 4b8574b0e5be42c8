"""Input checks shared by the control package.

Every public entry point validates its arrays here and raises ``ValueError`` naming the
argument, its shape or value and what is allowed. The magnitude bounds keep every
intermediate product of the control law inside float64 range, so a finite input always
gives a finite command (see :mod:`uavugv_env.control`, "Robustness").
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

#: Largest accepted |normalized feature| (a ray 89.94° off the optical axis).
MAX_FEATURE = 1e3
#: Accepted depth range (m).
MIN_DEPTH_M = 1e-3
MAX_DEPTH_M = 1e5
#: Largest accepted |body rate| component (rad/s).
MAX_OMEGA_RADPS = 1e3
#: Largest accepted |position| component (m).
MAX_POSITION_M = 1e7
#: Largest accepted |navigation velocity| component (m/s).
MAX_NAV_SPEED_MPS = 1e4
#: Largest accepted gain or scale parameter.
MAX_PARAM = 1e6


def check_scalar(
    name: str,
    value: Any,
    low: float,
    high: float,
    *,
    low_open: bool = False,
) -> float:
    """A finite number in ``[low, high]`` (``(low, high]`` if ``low_open``), as float."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name}={value!r} is not a number")
    v = float(value)
    lb = "(" if low_open else "["
    if not math.isfinite(v) or v < low or v > high or (low_open and v == low):
        raise ValueError(f"{name}={value!r} is outside the allowed range {lb}{low!r}, {high!r}]")
    return v


def check_shape(name: str, value: Any, shape: tuple[int | None, ...]) -> np.ndarray:
    """``value`` as a float array of the given shape (``None`` = any length); values unchecked."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} cannot be converted to a float array: {exc}") from exc
    if arr.ndim != len(shape) or any(
        want is not None and got != want for got, want in zip(arr.shape, shape, strict=True)
    ):
        dims = ["N" if s is None else str(s) for s in shape]
        want_txt = "(" + ", ".join(dims) + ("," if len(dims) == 1 else "") + ")"
        raise ValueError(f"{name} has shape {arr.shape}; expected {want_txt}")
    return arr


def check_array(
    name: str,
    value: Any,
    shape: tuple[int | None, ...],
    bound: float | None = None,
    mask: np.ndarray | None = None,
) -> np.ndarray:
    """A float array of the given shape (``None`` = any length), finite and ``|x| <= bound``.

    With ``mask`` (boolean over the first axis) only the selected rows are checked for
    finiteness and bound; the other rows may hold anything (e.g. NaN for lost features).
    """
    arr = check_shape(name, value, shape)
    sel = arr if mask is None else arr[mask]
    if sel.size:
        peak = float(np.abs(sel).max())  # NaN propagates, so one reduction checks both
        limit = np.inf if bound is None else bound
        if not peak <= limit:
            if not np.all(np.isfinite(sel)):
                raise ValueError(f"{name} contains non-finite values (NaN or inf)")
            raise ValueError(
                f"{name} has an entry of magnitude > {limit:g}, outside the allowed range "
                f"[-{limit:g}, {limit:g}]"
            )
    return arr


def check_visible(value: Any, n: int) -> np.ndarray:
    """The boolean visibility mask of length ``n`` (``None`` means all visible)."""
    if value is None:
        return np.ones(n, dtype=bool)
    arr = np.asarray(value)
    if arr.shape != (n,):
        raise ValueError(f"visible has shape {arr.shape}; expected ({n},)")
    if arr.dtype != bool:
        raise ValueError(f"visible must be a boolean mask, got dtype {arr.dtype}")
    return arr


def check_rotation(value: Any, name: str = "rot_c") -> np.ndarray:
    """A 3×3 rotation matrix (orthonormal within 1e-6, determinant +1)."""
    r = check_array(name, value, (3, 3), bound=1.0 + 1e-6)
    (a, b, c), (d, e, f), (g, h, i) = r.tolist()
    # columns orthonormal (R^T R = I) and det R = +1, on Python floats (fast for 3×3)
    gram_err = max(
        abs(a * a + d * d + g * g - 1.0),
        abs(b * b + e * e + h * h - 1.0),
        abs(c * c + f * f + i * i - 1.0),
        abs(a * b + d * e + g * h),
        abs(a * c + d * f + g * i),
        abs(b * c + e * f + h * i),
    )
    det = a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g)
    if gram_err > 1e-6 or det < 0.0:
        raise ValueError(f"{name} is not a rotation matrix (R^T R != I or det R != +1)")
    return r


def check_gain(name: str, value: Any, size: int) -> np.ndarray:
    """A positive gain: a scalar, or a vector of ``size`` positive entries (diagonal gain)."""
    arr = np.asarray(value, dtype=float) if not isinstance(value, bool) else None
    if arr is None or arr.ndim > 1 or (arr.ndim == 1 and arr.shape[0] != size):
        raise ValueError(f"{name}={value!r} must be a positive number or {size} positive numbers")
    if not np.all(np.isfinite(arr)) or np.any(arr <= 0.0) or np.any(arr > MAX_PARAM):
        raise ValueError(f"{name}={value!r} is outside the allowed range (0, {MAX_PARAM:g}]")
    return np.broadcast_to(arr, (size,)).astype(float)
