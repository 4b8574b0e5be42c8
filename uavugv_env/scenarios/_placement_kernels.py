"""Compiled (numba) rejection sampler of :func:`~uavugv_env.scenarios.sample_poses_in_polygon`.

:func:`sample_worlds` places the UGVs of k independent worlds in one call. Each world
draws from its own numpy ``BitGenerator`` through the generator's C interface
(``bit_generator.ctypes``: the address of its state and of its ``next_double``
function), so the draws are the generator's own: ``Generator.random(2)`` is two
``next_double`` calls and ``Generator.uniform(-π, π)`` is ``-π + 2π · next_double``
(numpy's ``random_uniform``), exactly as the loop below makes them (through
:func:`~uavugv_env.sim._generator_kernels.call_double`), and the generator's state
afterwards is the one the Python loop leaves.

Every accept/reject decision is the Python reference's, made from the same floating-point
values: a try ``p = lo + u · (hi - lo)`` is kept when

- ``region.signed_distance(p) <= -margin`` (the region a counter-clockwise convex polygon);
- every placed centre is at least ``pair`` away (``sqrt(dx² + dy²)``, numpy's
  ``linalg.norm`` of a 2-vector: ``add.reduce`` of the squares, then ``sqrt``);
- every obstacle's ``signed_distance(p) >= obstacle`` (circles: ``|p - c| - r``).

The signed distances repeat :meth:`PolygonObstacle.distance_and_normal
<uavugv_env.sim.config.PolygonObstacle.distance_and_normal>` operation by operation (edge
vectors, ``len²``, unit normals ``(e_y, -e_x) / sqrt(len²)``, edge-line distances
``h = rel_x n_x + rel_y n_y``; inside ``max h``, outside the nearest segment distance),
each value rounded the same way: only IEEE ``+ - * /`` and ``sqrt`` (correctly rounded),
exact ``min``/``max``/comparisons, fastmath off (no contraction into fused multiply-adds).
The maximum and minimum over edges and the "any" over obstacles do not depend on the
order of their terms. The tests compare poses and generator states with the Python
reference over random seeds, polygons, obstacles and crowded regions.

The worlds are visited in order, one after the other (two worlds may share one
generator: the second then draws after the first, as in a Python loop over the worlds).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..sim._generator_kernels import call_double

__all__ = ["sample_worlds"]


@njit(cache=True)
def _edges(verts, m, e, len2, nrm):
    """Edge vectors, squared lengths and outward unit normals of the counter-clockwise
    polygon ``verts[:m]``, as ``PolygonObstacle.distance_and_normal`` computes them."""
    for i in range(m):
        j = i + 1 if i + 1 < m else 0
        ex = verts[j, 0] - verts[i, 0]
        ey = verts[j, 1] - verts[i, 1]
        e[i, 0] = ex
        e[i, 1] = ey
        l2 = ex * ex + ey * ey
        len2[i] = l2
        s = math.sqrt(l2)
        nrm[i, 0] = ey / s
        nrm[i, 1] = -ex / s


@njit(cache=True)
def _polygon_rho(px, py, verts, m, e, len2, nrm):
    """Signed distance of ``(px, py)`` to the polygon (``distance_and_normal``'s ρ)."""
    h_max = -np.inf
    for i in range(m):
        rx = px - verts[i, 0]
        ry = py - verts[i, 1]
        h = rx * nrm[i, 0] + ry * nrm[i, 1]
        if h > h_max:
            h_max = h
    if h_max <= 0.0:
        return h_max
    d_out = np.inf
    for i in range(m):
        rx = px - verts[i, 0]
        ry = py - verts[i, 1]
        t = (rx * e[i, 0] + ry * e[i, 1]) / len2[i]
        t = min(max(t, 0.0), 1.0)
        gx = rx - t * e[i, 0]
        gy = ry - t * e[i, 1]
        seg = math.sqrt(gx * gx + gy * gy)
        if seg < d_out:
            d_out = seg
    return d_out


@njit(cache=True)
def sample_worlds(
    fns,
    states,
    n,
    region,
    region_m,
    lo,
    hi,
    inner,
    pair,
    obstacle,
    circles,
    n_circles,
    polys,
    poly_m,
    n_polys,
    max_tries,
    out,
    placed,
):
    """Place ``n`` poses in each of k worlds (module docstring); returns nothing.

    Args:
        fns, states: (k,) uintp, each world's ``next_double`` address and state address.
        n: poses per world.
        region: (k, M, 2) counter-clockwise vertices, ``region_m`` (k,) of them used.
        lo, hi: (k, 2) the bounding box of the region as given (draws are in it).
        inner: a centre is kept when the region's signed distance is ``<= inner``
            (``-margin_m``).
        pair: least distance between centres (``2 radius + clearance``).
        obstacle: least signed distance to an obstacle (``radius + clearance``).
        circles: (k, C, 3) centre and radius, ``n_circles`` (k,) of them used.
        polys: (k, P, Q, 2) counter-clockwise vertices, ``poly_m`` (k, P) of them used,
            ``n_polys`` (k,) polygons used. No polygon (nor the region) has an edge of
            zero length (the callers send those to the Python reference).
        max_tries: draws per world before giving up.
        out: (k, n, 3) the poses (x, y, θ), written.
        placed: (k,) int64, written: the poses placed (``n`` unless the world gave up).
    """
    k = states.shape[0]
    m_max = region.shape[1]
    e = np.empty((m_max, 2))
    len2 = np.empty(m_max)
    nrm = np.empty((m_max, 2))
    q_max = polys.shape[2]
    pe = np.empty((polys.shape[1], q_max, 2))
    pl2 = np.empty((polys.shape[1], q_max))
    pn = np.empty((polys.shape[1], q_max, 2))
    lower = -np.pi
    width = np.pi - lower
    for w in range(k):
        fn, st = fns[w], states[w]
        m = region_m[w]
        _edges(region[w], m, e, len2, nrm)
        for j in range(n_polys[w]):
            _edges(polys[w, j], poly_m[w, j], pe[j], pl2[j], pn[j])
        lo_x, lo_y = lo[w, 0], lo[w, 1]
        w_x, w_y = hi[w, 0] - lo_x, hi[w, 1] - lo_y
        count = 0
        tries = 0
        while count < n and tries < max_tries:
            tries += 1
            px = lo_x + call_double(fn, st) * w_x
            py = lo_y + call_double(fn, st) * w_y
            theta = lower + width * call_double(fn, st)
            if not _polygon_rho(px, py, region[w], m, e, len2, nrm) <= inner:
                continue
            ok = True
            for i in range(count):
                dx = out[w, i, 0] - px
                dy = out[w, i, 1] - py
                if math.sqrt(dx * dx + dy * dy) < pair:
                    ok = False
                    break
            if not ok:
                continue
            for i in range(n_circles[w]):
                dx = px - circles[w, i, 0]
                dy = py - circles[w, i, 1]
                if math.sqrt(dx * dx + dy * dy) - circles[w, i, 2] < obstacle:
                    ok = False
                    break
            if not ok:
                continue
            for j in range(n_polys[w]):
                if _polygon_rho(px, py, polys[w, j], poly_m[w, j], pe[j], pl2[j], pn[j]) < obstacle:
                    ok = False
                    break
            if not ok:
                continue
            out[w, count, 0] = px
            out[w, count, 1] = py
            out[w, count, 2] = theta
            count += 1
        placed[w] = count
