"""UGV–UGV collision avoidance as an additional task, with a uniform-grid neighbour search.

Symbols: ``p_k ∈ R²`` the representative point of UGV k (m), ``d_s`` the safety distance
(m), ``d_ij = |p_i - p_j|``, ``n_ij = (p_i - p_j)/d_ij`` the unit direction from j to i.
Each *close pair* ``{i, j}`` (``i < j``, ``d_ij < d_s``) contributes one task row:

    e_ij   = d_s - d_ij  > 0                             (m; intrusion into the safety disc)
    ė_ij   = -n_ijᵀ (v_i - v_j)  =  (J_s v_g)_ij          (J_s: P × 2N, two blocks per row)
    ṽ_s    = -J_sᵀ (J_s J_sᵀ)_diag⁻¹ K_s e_s  =  -½ J_sᵀ K_s e_s
    ṽ_s,k  = (K_s/2) Σ_{j: d_kj < d_s} e_kj n_kj          (each robot pushed away from j)

Each row of ``J_s`` has squared norm 2, so ``(J_s J_sᵀ)_diag = 2 I``: ``ṽ_s`` is the
pseudoinverse term ``-J_s† K_s e_s`` exactly when the close pairs are disjoint (each robot in
at most one of them; then ``ė_ij = -K_s e_ij``), and its Jacobi approximation when a robot is
close to several others (the rows then overlap; the term is still the gradient descent
``-∂U/∂p`` of ``U = (K_s/4) Σ e_ij²``, so ``U`` never grows under it alone). The task is
unilateral: a pair outside the safety disc has no row, and the velocity is continuous at
``d_ij = d_s``. The pushes are pairwise opposite, so ``Σ_k ṽ_s,k = 0`` (the centroid
does not move: at hover with equal depths ``J_σ^g ṽ_s = 0``, Prop. 2's argument) while no
robot hits the cap: each robot's speed is capped at ``v_max``; coincident points
(``d_ij < 1e-9`` m) are pushed apart along ``±x`` (j's side fixed by the index order).

The term is composed with the others like the obstacle field, and compensated on the UAV
through ``Δv_g`` (:mod:`.controller`): the primary task is unaffected (Prop. 2's argument,
tested in ``tests/control/test_control_separation.py``). Distances are those of the points
B, which sit ``b`` ahead of the axle: to keep the bodies (radius r) apart take
``d_s ≥ 2r + 2b`` plus a margin.

Neighbour search (:func:`close_pairs`): a uniform grid of cells of side ``d_s``; a robot's
close neighbours lie in its own cell or one of the 8 around it, so each robot is compared
with the robots of 5 cells (its own and a half-stencil of 4, each pair once). Cells are
found by sorting the integer cell keys (``np.argsort``, O(N log N) in numpy's C code, tiny
against the pair arithmetic) and binary search; the candidate pairs are O(N) while the
density of robots per cell is bounded (robots that keep apart cannot crowd a cell), so
the cost is O(N) on average and no N×N matrix is built.
"""

from __future__ import annotations

import numpy as np

from . import _validation as val

__all__ = [
    "close_pairs",
    "separation_error",
    "separation_jacobian_dense",
    "separation_velocity",
    "min_pair_distances",
]

#: Half-stencil of neighbour cells (own cell first): each unordered cell pair once.
_STENCIL = ((0, 0), (1, -1), (1, 0), (1, 1), (0, 1))
#: Below this distance (m) two points count as coincident.
_COINCIDENT_M = 1e-9


def _check(positions, safety_distance_m) -> tuple[np.ndarray, float]:
    p = val.check_array("positions", positions, (None, 2), val.MAX_POSITION_M)
    ds = val.check_scalar(
        "safety_distance_m", safety_distance_m, 0.0, val.MAX_POSITION_M, low_open=True
    )
    return p, ds


def _candidate_pairs(p: np.ndarray, cell_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Index pairs (i, j) of robots in the same or adjacent grid cells, each pair once."""
    n = p.shape[0]
    if n < 2:
        empty = np.zeros(0, dtype=np.int64)
        return empty, empty
    cells = np.floor((p - p.min(axis=0)) / cell_m).astype(np.int64)
    width = int(cells[:, 1].max()) + 3  # a key row is wider than any cell row (+ stencil)
    keys = cells[:, 0] * width + cells[:, 1]
    order = np.argsort(keys, kind="stable")
    sorted_keys = keys[order]
    firsts, seconds = [], []
    for dx, dy in _STENCIL:
        target = keys + (dx * width + dy)
        lo = np.searchsorted(sorted_keys, target, side="left")
        hi = np.searchsorted(sorted_keys, target, side="right")
        counts = hi - lo
        total = int(counts.sum())
        if total == 0:
            continue
        i = np.repeat(np.arange(n), counts)
        # position of each candidate inside its robot's run of matches
        run_start = np.repeat(np.cumsum(counts) - counts, counts)
        j = order[np.repeat(lo, counts) + (np.arange(total) - run_start)]
        if dx == 0 and dy == 0:
            keep = j > i  # own cell: each pair once, never a robot with itself
            i, j = i[keep], j[keep]
        firsts.append(i)
        seconds.append(j)
    if not firsts:
        empty = np.zeros(0, dtype=np.int64)
        return empty, empty
    i = np.concatenate(firsts)
    j = np.concatenate(seconds)
    swap = i > j
    return np.where(swap, j, i), np.where(swap, i, j)


def close_pairs(positions, safety_distance_m: float) -> tuple[np.ndarray, np.ndarray, int]:
    """The close pairs ``{i, j}`` (``d_ij < d_s``) found through the uniform grid.

    Args:
        positions: (N, 2) points (m).
        safety_distance_m: d_s (m) > 0, also the grid's cell side.

    Returns:
        ``(pairs (P, 2) int with i < j sorted lexicographically, distances (P,) m,
        candidates)``, where ``candidates`` is the number of pair distances evaluated
        (O(N) for spread-out robots; at most N(N-1)/2).
    """
    p, ds = _check(positions, safety_distance_m)
    return _close_pairs(p, ds)


def _close_pairs(p: np.ndarray, ds: float) -> tuple[np.ndarray, np.ndarray, int]:
    i, j = _candidate_pairs(p, ds)
    diff = p[i] - p[j]
    dist = np.sqrt(diff[:, 0] * diff[:, 0] + diff[:, 1] * diff[:, 1])
    near = dist < ds
    pairs = np.stack([i[near], j[near]], axis=1)
    dist = dist[near]
    order = np.lexsort((pairs[:, 1], pairs[:, 0]))
    return pairs[order], dist[order], int(i.shape[0])


def _directions(p: np.ndarray, pairs: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """``n_ij = (p_i - p_j)/d_ij`` (P, 2); ``+x`` for coincident points."""
    diff = p[pairs[:, 0]] - p[pairs[:, 1]]
    ok = dist >= _COINCIDENT_M
    safe = np.where(ok, dist, 1.0)
    return np.where(ok[:, None], diff / safe[:, None], np.array([1.0, 0.0]))


def separation_error(positions, safety_distance_m: float) -> tuple[np.ndarray, np.ndarray]:
    """``(pairs (P, 2), e (P,))`` with ``e_ij = d_s - d_ij`` for the close pairs (m)."""
    p, ds = _check(positions, safety_distance_m)
    pairs, dist, _ = _close_pairs(p, ds)
    return pairs, ds - dist


def separation_jacobian_dense(positions, safety_distance_m: float) -> np.ndarray:
    """Dense ``J_s`` (P × 2N) of the close pairs, in the order of :func:`close_pairs`
    (tests and reference; the controller never builds it)."""
    p, ds = _check(positions, safety_distance_m)
    pairs, dist, _ = _close_pairs(p, ds)
    n_ij = _directions(p, pairs, dist)
    jac = np.zeros((pairs.shape[0], 2 * p.shape[0]))
    rows = np.arange(pairs.shape[0])
    for c in range(2):
        jac[rows, 2 * pairs[:, 0] + c] = -n_ij[:, c]
        jac[rows, 2 * pairs[:, 1] + c] = n_ij[:, c]
    return jac


def separation_velocity(
    positions, safety_distance_m: float, gain: float, max_speed_mps: float
) -> tuple[np.ndarray, np.ndarray]:
    """The collision-avoidance term ``ṽ_s`` (module docstring).

    Args:
        positions: (N, 2) UGV points (m).
        safety_distance_m: d_s (m) > 0.
        gain: K_s (1/s) > 0.
        max_speed_mps: cap on each robot's separation speed (m/s) > 0.

    Returns:
        ``(velocity (N, 2) m/s, active (N,) bool: the robot is in a close pair)``.
    """
    p, ds = _check(positions, safety_distance_m)
    k = val.check_scalar("gain", gain, 0.0, val.MAX_PARAM, low_open=True)
    vmax = val.check_scalar("max_speed_mps", max_speed_mps, 0.0, val.MAX_PARAM, low_open=True)
    return separation_velocity_unchecked(p, ds, k, vmax)


def separation_velocity_unchecked(
    p: np.ndarray, ds: float, gain: float, max_speed_mps: float
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`separation_velocity` without input validation."""
    n = p.shape[0]
    v = np.zeros((n, 2))
    active = np.zeros(n, dtype=bool)
    pairs, dist, _ = _close_pairs(p, ds)
    if pairs.shape[0] == 0:
        return v, active
    push = (0.5 * gain * (ds - dist))[:, None] * _directions(p, pairs, dist)
    np.add.at(v, pairs[:, 0], push)
    np.add.at(v, pairs[:, 1], -push)
    active[pairs.ravel()] = True
    speed = np.sqrt(v[:, 0] * v[:, 0] + v[:, 1] * v[:, 1])
    over = speed > max_speed_mps
    if over.any():
        v[over] *= (max_speed_mps / speed[over])[:, None]
    return v, active


def min_pair_distances(points) -> np.ndarray:
    """Smallest distance between two of the points of each world (m), exact.

    Args:
        points: (B, N, 2) points of B worlds (or (N, 2) for one world).

    Returns:
        (B,) (or a float for one world); ``inf`` with fewer than two points. A metric,
        not a control term: it visits the N(N-1)/2 pairs (a (B, P) array, never N×N),
        cheap for the team sizes of the envs (N ≤ 64).
    """
    p = np.asarray(points, dtype=float)
    single = p.ndim == 2
    if single:
        p = p[None]
    if p.ndim != 3 or p.shape[2] != 2:
        raise ValueError(f"points has shape {np.shape(points)}; expected (B, N, 2) or (N, 2)")
    n = p.shape[1]
    if n < 2:
        out = np.full(p.shape[0], np.inf)
    else:
        i, j = _triu(n)
        diff = p[:, i] - p[:, j]
        out = np.sqrt(diff[..., 0] * diff[..., 0] + diff[..., 1] * diff[..., 1]).min(axis=1)
    return float(out[0]) if single else out


_TRIU: dict[int, tuple[np.ndarray, np.ndarray]] = {}


def _triu(n: int) -> tuple[np.ndarray, np.ndarray]:
    if n not in _TRIU:
        _TRIU[n] = np.triu_indices(n, 1)
    return _TRIU[n]
