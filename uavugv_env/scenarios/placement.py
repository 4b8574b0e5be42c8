"""Random, non-overlapping placement of UGVs inside a convex polygon (e.g. the camera
footprint), clear of obstacles.

:func:`sample_poses_in_polygon` runs the compiled sampler of
:mod:`~uavugv_env.scenarios._placement_kernels` (the same draws, decisions and poses as
:func:`sample_poses_reference`, the readable numpy loop it is tested against);
:func:`sample_worlds` places the UGVs of k worlds, each from its own generator, in one
compiled call.
"""

from __future__ import annotations

import ctypes

import numpy as np

from ..sim._generator_kernels import held
from ..sim.config import CircleObstacle, PolygonObstacle

__all__ = ["sample_poses_in_polygon", "sample_poses_reference", "sample_worlds"]


def sample_poses_in_polygon(
    rng: np.random.Generator,
    n: int,
    polygon,
    radius_m: float,
    margin_m: float = 0.0,
    obstacles: tuple = (),
    clearance_m: float = 0.05,
    max_tries: int = 10_000,
) -> np.ndarray:
    """Draw N poses (x, y, θ) uniformly inside a convex polygon, non-overlapping.

    Discs of ``radius_m`` (plus ``clearance_m``) do not overlap each other or the obstacles,
    and their centres keep ``margin_m`` from the polygon's border. Raises ``ValueError`` if
    no placement is found in ``max_tries`` draws (the region is too small for N robots).

    The draws and the result are those of :func:`sample_poses_reference` (bit-identical,
    and ``rng`` is left in the same state); a generator that is not a numpy
    ``Generator``, an obstacle of another type, a polygon with an edge of zero length
    (:func:`has_zero_edge`) or a non-integer ``max_tries`` runs that reference itself.
    """
    poly = np.asarray(polygon, dtype=float)
    region = PolygonObstacle(tuple(map(tuple, poly)))  # built (and validated) once
    if not (_compiles(rng, obstacles, max_tries) and not has_zero_edge(region.vertices)):
        return sample_poses_reference(
            rng, n, poly, radius_m, margin_m, obstacles, clearance_m, max_tries
        )
    ccw = np.asarray(region.vertices)[None]
    poses, placed = sample_worlds(
        [rng],
        n,
        ccw,
        np.array([ccw.shape[1]]),
        poly.min(axis=0)[None],
        poly.max(axis=0)[None],
        radius_m,
        [tuple(obstacles)],
        margin_m=margin_m,
        clearance_m=clearance_m,
        max_tries=max_tries,
    )
    if placed[0] < n:
        raise ValueError(placement_failure(n, radius_m, poly, int(placed[0])))
    return poses[0]


def placement_failure(n: int, radius_m, poly: np.ndarray, placed: int) -> str:
    """The message of a failed placement (``poly`` the region as given)."""
    return (
        f"could not place {n} UGVs of radius {radius_m} m without overlap in the "
        f"region {poly.tolist()} (placed {placed}); enlarge it or use fewer robots"
    )


def _compiles(rng, obstacles, max_tries) -> bool:
    """Whether the compiled sampler applies (else the reference runs)."""
    return (
        isinstance(rng, np.random.Generator)
        and isinstance(max_tries, (int, np.integer))
        and not isinstance(max_tries, (bool, np.bool_))
        and compiled_obstacles(obstacles)
    )


def compiled_obstacles(obstacles) -> bool:
    """Whether :func:`sample_worlds` takes these obstacles: circles and polygons (exactly
    these types) without an edge of zero length."""
    return all(
        type(ob) is CircleObstacle
        or (type(ob) is PolygonObstacle and not has_zero_edge(ob.vertices))
        for ob in obstacles
    )


def has_zero_edge(vertices) -> bool:
    """Whether a polygon has an edge of zero squared length (a repeated vertex, which
    convexity allows on a straight side). ``PolygonObstacle.signed_distance`` is NaN
    everywhere for such a polygon (0/0 normals): as the region it keeps no draw, as an
    obstacle it blocks none. The reference sampler runs for it (the compiled one would
    divide by zero)."""
    a = np.asarray(vertices, dtype=float)
    e = np.roll(a, -1, axis=0) - a
    return bool(np.any(e[:, 0] * e[:, 0] + e[:, 1] * e[:, 1] == 0.0))


def sample_poses_reference(
    rng: np.random.Generator,
    n: int,
    polygon,
    radius_m: float,
    margin_m: float = 0.0,
    obstacles: tuple = (),
    clearance_m: float = 0.05,
    max_tries: int = 10_000,
) -> np.ndarray:
    """The readable rejection sampler (:func:`sample_poses_in_polygon`'s specification).

    Each try draws ``p = lo + rng.random(2) * (hi - lo)`` in the polygon's bounding box
    and ``θ = rng.uniform(-π, π)``, and keeps the pose when ``p`` is inside the polygon
    by ``margin_m`` (``signed_distance <= -margin_m``), at least ``2 radius_m +
    clearance_m`` from every placed centre and at least ``radius_m + clearance_m``
    (signed distance) from every obstacle.
    """
    poly = np.asarray(polygon, dtype=float)
    region = PolygonObstacle(tuple(map(tuple, poly)))  # built (and validated) once
    lo, hi = poly.min(axis=0), poly.max(axis=0)
    out = np.empty((n, 3))
    placed = 0
    tries = 0
    while placed < n:
        if tries >= max_tries:
            raise ValueError(placement_failure(n, radius_m, poly, placed))
        tries += 1
        p = lo + rng.random(2) * (hi - lo)
        theta = rng.uniform(-np.pi, np.pi)
        if not region.signed_distance(p[None])[0] <= -margin_m:
            continue
        if (
            placed
            and np.min(np.linalg.norm(out[:placed, :2] - p, axis=1)) < 2 * radius_m + clearance_m
        ):
            continue
        if any(ob.signed_distance(p[None])[0] < radius_m + clearance_m for ob in obstacles):
            continue
        out[placed] = (p[0], p[1], theta)
        placed += 1
    return out


#: numpy's bit generators, whose ``next_double`` is one C function per class (set in
#: their ``__init__``), so its address is looked up once per class.
_NUMPY_BITGENS = (
    np.random.PCG64,
    np.random.PCG64DXSM,
    np.random.MT19937,
    np.random.Philox,
    np.random.SFC64,
)
_NEXT_DOUBLE: dict[type, int] = {}


def _bitgen_addresses(gens) -> tuple[np.ndarray, np.ndarray]:
    """(next_double addresses, state addresses) of the generators' bit generators."""
    k = len(gens)
    fns = np.empty(k, np.uintp)
    states = np.empty(k, np.uintp)
    for j, g in enumerate(gens):
        bg = g.bit_generator
        c = bg.ctypes  # built once per bit generator, then cached by numpy
        states[j] = c.state_address
        t = type(bg)
        fn = _NEXT_DOUBLE.get(t)
        if fn is None:
            fn = ctypes.cast(c.next_double, ctypes.c_void_p).value
            if t in _NUMPY_BITGENS:
                _NEXT_DOUBLE[t] = fn
        fns[j] = fn
    return fns, states


def _pack_obstacles(obstacles: list) -> tuple:
    """Per-world obstacle tuples as padded arrays: circles (k, C, 3) and their counts,
    counter-clockwise polygons (k, P, Q, 2), their vertex counts (k, P) and counts."""
    k = len(obstacles)
    shared = all(obs is obstacles[0] for obs in obstacles)
    rows = obstacles[:1] if shared else obstacles
    circ = [[(*ob.center, ob.radius) for ob in obs if type(ob) is CircleObstacle] for obs in rows]
    poly = [[ob.vertices for ob in obs if type(ob) is PolygonObstacle] for obs in rows]
    nc = max((len(c) for c in circ), default=0)
    npoly = max((len(p) for p in poly), default=0)
    q = max((len(v) for p in poly for v in p), default=0)
    circles = np.zeros((len(rows), nc, 3))
    polys = np.zeros((len(rows), npoly, q, 2))
    poly_m = np.zeros((len(rows), npoly), np.int64)
    for w in range(len(rows)):
        if circ[w]:
            circles[w, : len(circ[w])] = circ[w]
        for j, v in enumerate(poly[w]):
            polys[w, j, : len(v)] = v
            poly_m[w, j] = len(v)
    n_circles = np.array([len(c) for c in circ], np.int64)
    n_polys = np.array([len(p) for p in poly], np.int64)
    if shared and k != 1:
        circles = np.repeat(circles, k, axis=0)
        polys = np.repeat(polys, k, axis=0)
        poly_m = np.repeat(poly_m, k, axis=0)
        n_circles = np.repeat(n_circles, k)
        n_polys = np.repeat(n_polys, k)
    return circles, n_circles, polys, poly_m, n_polys


def sample_worlds(
    gens: list,
    n: int,
    region: np.ndarray,
    region_m: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    radius_m: float,
    obstacles: list,
    margin_m: float = 0.0,
    clearance_m: float = 0.05,
    max_tries: int = 10_000,
) -> tuple[np.ndarray, np.ndarray]:
    """The placements of k worlds, world j drawing from ``gens[j]`` as
    :func:`sample_poses_reference` would (one compiled call, worlds in order).

    Args:
        gens: k numpy Generators.
        n: poses per world.
        region: (k, M, 2) each world's convex region, counter-clockwise (the vertices of
            its :class:`~uavugv_env.sim.config.PolygonObstacle`), ``region_m`` (k,) of
            them used.
        lo, hi: (k, 2) the bounding boxes of the regions as given.
        radius_m, margin_m, clearance_m, max_tries: as in :func:`sample_poses_in_polygon`.
        obstacles: k tuples of :class:`~uavugv_env.sim.config.CircleObstacle` and
            :class:`~uavugv_env.sim.config.PolygonObstacle` (exactly these types, as
            :func:`compiled_obstacles` checks; no region has an edge of zero length).

    Returns:
        (poses (k, n, 3), placed (k,) int64): a world with ``placed[j] < n`` gave up after
        ``max_tries`` draws (the reference raises there), its poses past ``placed[j]``
        unset.
    """
    from ._placement_kernels import sample_worlds as kernel

    k = len(gens)
    fns, states = _bitgen_addresses(gens)
    circles, n_circles, polys, poly_m, n_polys = _pack_obstacles(list(obstacles))
    out = np.empty((k, n, 3))
    placed = np.zeros(k, np.int64)
    # numpy's own draws hold each bit generator's lock; so does the compiled sampler,
    # which draws through their C interface (the distinct ones, in a fixed order)
    with held(gens):
        kernel(
            fns,
            states,
            int(n),
            np.ascontiguousarray(region, dtype=float),
            np.asarray(region_m, np.int64),
            np.ascontiguousarray(lo, dtype=float),
            np.ascontiguousarray(hi, dtype=float),
            float(-margin_m),
            float(2 * radius_m + clearance_m),
            float(radius_m + clearance_m),
            circles,
            n_circles,
            polys,
            poly_m,
            n_polys,
            int(max_tries),
            out,
            placed,
        )
    return out, placed
