"""Evaluation metrics for relative localization with identities.

Shapes: ``est`` and ``truth`` are (T, N, 2) positions (or (N, 2) for one frame), identity k
of the estimate meant to be UGV k of the truth; ``times`` is (T,) in seconds.

- :func:`nearest_identity`: for each estimate, the index of the nearest true UGV.
- :func:`matched_identity`: (T, N) the true UGV each estimate is matched to, by either
  method below.
- :func:`identity_correct`: (T, N) booleans, identity k right at time t. ``"nearest"``: the
  estimate of k is nearer to true UGV k than to any other; ``"assignment"``: an optimal
  one-to-one matching of estimates to truths (Euclidean,
  ``scipy.optimize.linear_sum_assignment``) pairs k with k. With a gate, a match
  farther than ``gate_m`` counts as wrong (the assignment alone would call the last
  identity right whatever its error once the others are right).
- :func:`identity_accuracy`: the fraction of correct (t, k) entries (optionally masked).
- :func:`time_to_lock`: the first time after which all identities are right until the end
  (``dwell_s=None``), or for at least ``dwell_s`` seconds (a run that reaches the end of
  the record also counts); ``inf`` if there is none.
- :func:`identity_switches`: how often an identity's matched true UGV changes between
  consecutive frames, summed over identities (a swap of two identities counts 2).
- :func:`position_rmse`: root mean square of the position error (m) over the entries.
- :func:`ospa`: the optimal sub-pattern assignment distance of Schuhmacher, Vo & Vo (2008)
  between two finite point sets with cutoff c and order p::

      d_p^c(X, Y) = ( (1/n) ( min_π Σ_{i≤m} min(c, |x_i - y_π(i)|)^p + c^p (n - m) ) )^(1/p)

  for ``|X| = m ≤ n = |Y|`` (symmetric), 0 when both are empty; it lies in [0, c].
"""

from __future__ import annotations

import math

import numpy as np
from scipy.optimize import linear_sum_assignment

__all__ = [
    "identity_accuracy",
    "identity_correct",
    "identity_switches",
    "matched_identity",
    "nearest_identity",
    "ospa",
    "position_rmse",
    "time_to_lock",
]


def _as_seq(a) -> np.ndarray:
    arr = np.asarray(a, dtype=float)
    if arr.ndim == 2:
        arr = arr[None]
    if arr.ndim != 3 or arr.shape[-1] != 2:
        raise ValueError(f"positions have shape {np.shape(a)}; expected (T, N, 2) or (N, 2)")
    return arr


def _points(name: str, x) -> np.ndarray:
    a = np.asarray(x, dtype=float)
    if a.size == 0:
        return np.empty((0, 0))
    if a.ndim != 2:
        raise ValueError(f"{name} has shape {a.shape}; expected (n, d) points")
    return a


def ospa(x, y, cutoff_m: float, order_p: float = 1.0) -> float:
    """OSPA distance between point sets ``x`` (m, d) and ``y`` (n, d) (module docstring)."""
    if not (math.isfinite(cutoff_m) and cutoff_m > 0):
        raise ValueError(f"cutoff_m={cutoff_m!r} must be finite and > 0")
    if not (math.isfinite(order_p) and order_p >= 1):
        raise ValueError(f"order_p={order_p!r} must be finite and >= 1")
    a, b = _points("x", x), _points("y", y)
    if a.shape[0] and b.shape[0] and a.shape[1] != b.shape[1]:
        raise ValueError(f"x has points of dimension {a.shape[1]} but y of {b.shape[1]}")
    m, n = a.shape[0], b.shape[0]
    if m == 0 and n == 0:
        return 0.0
    if m == 0 or n == 0:
        return float(cutoff_m)
    if m > n:
        a, b, m, n = b, a, n, m
    d = np.sqrt(((a[:, None, :] - b[None, :, :]) ** 2).sum(axis=2))
    dc = np.minimum(d, cutoff_m) ** order_p
    rows, cols = linear_sum_assignment(dc)
    total = float(dc[rows, cols].sum()) + cutoff_m**order_p * (n - m)
    return float((total / n) ** (1.0 / order_p))


def nearest_identity(est, truth) -> np.ndarray:
    """(T, N) index of the true UGV nearest to each estimate."""
    e, t = _as_seq(est), _as_seq(truth)
    d2 = ((e[:, :, None, :] - t[:, None, :, :]) ** 2).sum(axis=3)
    return np.argmin(d2, axis=2)


def matched_identity(
    est, truth, method: str = "nearest", gate_m: float | None = None
) -> np.ndarray:
    """(T, N) index of the true UGV each estimate is matched to (module docstring).

    With ``gate_m``, a match farther than ``gate_m`` metres is no match (-1).
    """
    e, t = _as_seq(est), _as_seq(truth)
    if e.shape != t.shape:
        raise ValueError(f"est has shape {e.shape} but truth has {t.shape}")
    d = np.sqrt(((e[:, :, None, :] - t[:, None, :, :]) ** 2).sum(axis=3))  # (T, N, N)
    if method == "nearest":
        out = np.argmin(d, axis=2)
    elif method == "assignment":
        out = np.empty(e.shape[:2], dtype=np.int64)
        for i in range(e.shape[0]):
            rows, cols = linear_sum_assignment(d[i])
            out[i, rows] = cols
    else:
        raise ValueError(f"method={method!r} is not one of ('nearest', 'assignment')")
    if gate_m is not None:
        far = np.take_along_axis(d, out[:, :, None], axis=2)[:, :, 0] > gate_m
        out = np.where(far, -1, out)
    return out


def identity_correct(
    est, truth, method: str = "nearest", gate_m: float | None = None
) -> np.ndarray:
    """(T, N) booleans: is identity k right at time t? (module docstring)."""
    matched = matched_identity(est, truth, method, gate_m)
    return matched == np.arange(matched.shape[1])[None, :]


def identity_accuracy(correct, mask=None) -> float:
    """Fraction of True entries of ``correct`` (where ``mask``); NaN if there are none."""
    c = np.asarray(correct, dtype=bool)
    if mask is not None:
        c = c[np.broadcast_to(np.asarray(mask, dtype=bool), c.shape)]
    return float(c.mean()) if c.size else float("nan")


def time_to_lock(times, correct, dwell_s: float | None = None) -> float:
    """First time from which all identities stay right (module docstring); ``inf`` if never."""
    t = np.asarray(times, dtype=float)
    c = np.asarray(correct, dtype=bool)
    ok = c.all(axis=1) if c.ndim == 2 else c
    if t.shape != ok.shape:
        raise ValueError(f"times has shape {t.shape} but correct has {np.shape(correct)}")
    if ok.size == 0:
        return float("inf")
    if dwell_s is None:
        if not ok[-1]:
            return float("inf")
        bad = np.nonzero(~ok)[0]
        return float(t[bad[-1] + 1] if bad.size else t[0])
    if not (math.isfinite(dwell_s) and dwell_s >= 0):
        raise ValueError(f"dwell_s={dwell_s!r} must be finite and >= 0")
    # Runs of consecutive True frames: [start, end] inclusive.
    padded = np.concatenate([[False], ok, [False]])
    edges = np.diff(padded.astype(np.int8))
    starts = np.nonzero(edges == 1)[0]
    ends = np.nonzero(edges == -1)[0] - 1
    for s, e in zip(starts.tolist(), ends.tolist(), strict=True):
        if t[e] - t[s] >= dwell_s - 1e-12 or e == ok.size - 1:
            return float(t[s])
    return float("inf")


def identity_switches(matched) -> int:
    """Changes of each identity's matched true UGV between consecutive frames, summed."""
    a = np.asarray(matched)
    if a.ndim != 2:
        raise ValueError(f"matched has shape {a.shape}; expected (T, N)")
    if a.shape[0] < 2:
        return 0
    return int(np.count_nonzero(a[1:] != a[:-1]))


def position_rmse(est, truth, mask=None) -> float:
    """RMS position error (m) over (t, k) entries (where ``mask``); NaN if none."""
    e, t = _as_seq(est), _as_seq(truth)
    if e.shape != t.shape:
        raise ValueError(f"est has shape {e.shape} but truth has {t.shape}")
    err2 = ((e - t) ** 2).sum(axis=2)
    if mask is not None:
        err2 = err2[np.broadcast_to(np.asarray(mask, dtype=bool), err2.shape)]
    return float(np.sqrt(err2.mean())) if err2.size else float("nan")
