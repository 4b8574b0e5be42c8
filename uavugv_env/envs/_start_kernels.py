"""Compiled (numba) preparation of the random starts' regions (:mod:`uavugv_env.envs.start`).

:func:`prepare_regions` turns k camera footprints into the UGVs' starting regions and
says which of them certainly pass the per-world checks of ``start._check_capacity``
and :class:`~uavugv_env.sim.PolygonObstacle` (the others take those checks in Python).

- The regions ``centre + init_spread · (footprint - centre)`` (``centre`` the corner
  sums over their count), the arena test ``|x|, |y| <= lim``, the bounding boxes and the
  counter-clockwise vertex order are the numpy expressions' values exactly: only IEEE
  ``+ - * /`` (correctly rounded), exact comparisons, ``min``/``max`` and copies,
  fastmath off (no fused multiply-adds).
- The checks compare sums of K terms with thresholds. Each term is rounded as in the
  Python checks (the same operations), the sums are taken in vertex order (numpy may
  order them otherwise) and the turn angles come from the C library's ``atan2`` (numpy's
  may be a SIMD one): a sum of K <= 8 terms moves by less than ``2 K ε Σ|term|``
  (ε = 2⁻⁵³) and an angle by a few ulps. A region counts as certain only when every
  comparison clears its threshold by far more (relative slack 1e-10, 1e-9 rad on the
  total turn), so the Python checks would pass it too, and wind it the same way.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def prepare_regions(fp, sums, count, spread, lim, n_ugvs, dist, region, inside, sure, ccw, lo, hi):
    """The starting regions of k footprints and their certainty (module docstring).

    Args:
        fp: (k, K, 2) footprints; ``sums`` (k, 2) numpy's ``add.reduce`` of each over its
            corners, ``count`` their number (float).
        spread, lim: ``init_spread`` and the bound of random UGV centres.
        n_ugvs, dist: the UGVs to place and their least centre distance (the capacity).
        region: (k, K, 2) written: the regions.
        inside: (k,) bool written: every vertex within ``[-lim, lim]²`` (no clipping).
        sure: (k,) bool written: inside and certainly passing both checks.
        ccw: (k, K, 2) written where ``sure``: the region counter-clockwise (reversed
            when it winds clockwise, as ``PolygonObstacle`` stores it).
        lo, hi: (k, 2) written where ``sure``: the region's bounding box.
    """
    k, nv = fp.shape[0], fp.shape[1]
    sqrt3 = math.sqrt(3.0)
    for w in range(k):
        cx = sums[w, 0] / count
        cy = sums[w, 1] / count
        ok = True
        for i in range(nv):
            x = cx + spread * (fp[w, i, 0] - cx)
            y = cy + spread * (fp[w, i, 1] - cy)
            region[w, i, 0] = x
            region[w, i, 1] = y
            if not (abs(x) <= lim and abs(y) <= lim):
                ok = False
        inside[w] = ok
        sure[w] = False
        if not ok or nv < 3:
            continue
        area2 = 0.0
        scale = 0.0
        perimeter = 0.0
        turn = 0.0
        convex_pos = True  # every cross >= -1e-12 (the test for a positive area)
        convex_neg = True  # every -cross >= -1e-12 (for a negative one)
        zero_edge = False
        for i in range(nv):
            j = i + 1 if i + 1 < nv else 0
            m = j + 1 if j + 1 < nv else 0
            x0, y0 = region[w, i, 0], region[w, i, 1]
            x1, y1 = region[w, j, 0], region[w, j, 1]
            t = x0 * y1 - x1 * y0
            area2 += t
            scale += abs(t)
            d0, d1 = x1 - x0, y1 - y0
            e0, e1 = region[w, m, 0] - x1, region[w, m, 1] - y1
            cross = d0 * e1 - d1 * e0
            dot = d0 * e0 + d1 * e1
            if not cross >= -1e-12:
                convex_pos = False
            if not -cross >= -1e-12:
                convex_neg = False
            turn += math.atan2(cross, dot)
            len2 = d0 * d0 + d1 * d1
            if len2 == 0.0:
                zero_edge = True
            perimeter += math.sqrt(len2)
        slack = 1e-10 * scale
        convex = convex_pos if area2 > 0.0 else convex_neg
        polygon_ok = (
            abs(area2) - slack > 1e-12 and convex and abs(abs(turn) - 2.0 * np.pi) < 1e-6 - 1e-9
        )
        area = 0.5 * abs(area2)
        most = 2.0 * area / (sqrt3 * dist * dist) + perimeter / (2.0 * dist) + 1.0
        tol = 1e-10 * (1.0 + most + scale / (dist * dist) + perimeter / dist)
        if not (polygon_ok and most - n_ugvs > tol and not zero_edge):
            continue
        sure[w] = True
        for i in range(nv):
            src = nv - 1 - i if area2 < 0.0 else i
            ccw[w, i, 0] = region[w, src, 0]
            ccw[w, i, 1] = region[w, src, 1]
        lo[w, 0] = hi[w, 0] = region[w, 0, 0]
        lo[w, 1] = hi[w, 1] = region[w, 0, 1]
        for i in range(1, nv):
            for c in range(2):
                v = region[w, i, c]
                if v < lo[w, c]:
                    lo[w, c] = v
                if v > hi[w, c]:
                    hi[w, c] = v
