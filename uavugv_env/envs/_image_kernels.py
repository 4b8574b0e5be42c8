"""Compiled (numba) rasterizer behind :func:`uavugv_env.envs.image.render_camera_images`.

Imported lazily by :mod:`uavugv_env.envs.image` so that importing the env does not import
numba. The arithmetic of every quantity that decides a pixel (the ray's ``down``
component, the ground point, the obstacle and disc tests, the disc's pixel window) is
written out in the same order as the numpy reference of the tests
(``tests/envs/test_image.py``), with no fused multiply-adds, so the two agree bit for bit.
The obstacle windows (:func:`_shape_window`) are not part of the picture: they only
restrict which pixels are tested and are conservative (a margin of one pixel plus a
slightly enlarged circle), so they cannot change a pixel.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

_CIRCLE_SIDES = 8  # circles are windowed through a circumscribed octagon
_CIRCLE_INFLATE = 1.0 / math.cos(math.pi / _CIRCLE_SIDES) * (1.0 + 1e-6)


@njit(cache=True, error_model="numpy")
def input_error(positions, rotations, points, tol):
    """True when an entry is not finite or a rotation is not orthonormal within ``tol``
    (max |RᵀR - I|); the caller then finds and names the entry."""
    for b in range(positions.shape[0]):
        for k in range(3):
            if not math.isfinite(positions[b, k]):
                return True
        r = rotations[b]
        for i in range(3):
            for j in range(3):
                if not math.isfinite(r[i, j]):
                    return True
        for i in range(3):
            for j in range(3):
                g = r[0, i] * r[0, j] + r[1, i] * r[1, j] + r[2, i] * r[2, j]
                if abs(g - (1.0 if i == j else 0.0)) > tol:
                    return True
        for k in range(points.shape[1]):
            if not (math.isfinite(points[b, k, 0]) and math.isfinite(points[b, k, 1])):
                return True
    return False


@njit(cache=True, error_model="numpy")
def _to_int_clamped(x, lo, hi):
    """``int(x)`` (truncation toward zero, as Python's ``int``) of a float clamped to
    [lo, hi] first, so infinities and huge values stay representable."""
    if x < lo:
        x = lo
    elif x > hi:
        x = hi
    return int(x)


@njit(cache=True, error_model="numpy")
def _grid_coords(q0, q1, c, r, cam, sx, sy):
    """Grid coordinates (column, row) of the ground point (q0, q1, 0); pixel (i, j) of
    the output has its sample at (j, i). ``cam = (f, cu, cv, width, height)``,
    ``sx = W / width``, ``sy = H / height``."""
    d0 = q0 - c[0]
    d1 = q1 - c[1]
    d2 = -c[2]
    x = d0 * r[0, 0] + d1 * r[1, 0] + d2 * r[2, 0]
    y = d0 * r[0, 1] + d1 * r[1, 1] + d2 * r[2, 1]
    z = d0 * r[0, 2] + d1 * r[1, 2] + d2 * r[2, 2]
    return (cam[0] * (x / z) + cam[1]) * sx - 0.5, (cam[0] * (y / z) + cam[2]) * sy - 0.5


@njit(cache=True, error_model="numpy")
def _depth(q0, q1, c, r):
    """Depth (m) in C of the ground point (q0, q1, 0)."""
    return (q0 - c[0]) * r[0, 2] + (q1 - c[1]) * r[1, 2] + (-c[2]) * r[2, 2]


@njit(cache=True, error_model="numpy")
def _shape_window(px, py, n, c, r, z_clip, cam, h, w):
    """Pixel window (i0, i1, j0, j1), inclusive, that holds every pixel whose ground point
    can lie in the convex polygon ``(px[k], py[k]), k < n``; empty when i0 > i1.

    Every ground point that a pixel sees lies at depth >= 2 z_clip (the caller's bound), so
    the polygon is first clipped to depth >= z_clip; the clipped polygon projects to the
    convex hull of its projected vertices (a homography on the half-space in front of the
    camera), whose bounding box plus one pixel is the window.
    """
    sx = w / cam[3]
    sy = h / cam[4]
    umin = np.inf
    umax = -np.inf
    vmin = np.inf
    vmax = -np.inf
    for k in range(n):
        k2 = k + 1 if k + 1 < n else 0
        a0, a1, b0, b1 = px[k], py[k], px[k2], py[k2]
        da = _depth(a0, a1, c, r)
        db = _depth(b0, b1, c, r)
        if da >= z_clip:
            u, v = _grid_coords(a0, a1, c, r, cam, sx, sy)
            umin, umax, vmin, vmax = min(umin, u), max(umax, u), min(vmin, v), max(vmax, v)
        if (da >= z_clip) != (db >= z_clip):
            t = (z_clip - da) / (db - da)
            u, v = _grid_coords(a0 + t * (b0 - a0), a1 + t * (b1 - a1), c, r, cam, sx, sy)
            umin, umax, vmin, vmax = min(umin, u), max(umax, u), min(vmin, v), max(vmax, v)
    if not (umin <= umax and vmin <= vmax):  # nothing in front (or NaN): empty window
        return 0, -1, 0, -1
    j0 = max(_to_int_clamped(math.floor(umin) - 1.0, -2.0, w + 2.0), 0)
    j1 = min(_to_int_clamped(math.ceil(umax) + 1.0, -2.0, w + 2.0), w - 1)
    i0 = max(_to_int_clamped(math.floor(vmin) - 1.0, -2.0, h + 2.0), 0)
    i1 = min(_to_int_clamped(math.ceil(vmax) + 1.0, -2.0, h + 2.0), h - 1)
    return i0, i1, j0, j1


@njit(cache=True, error_model="numpy")
def _z_clip(su, sv, c, r):
    """Half the smallest depth (m) of a ground point seen by any pixel, or 0 when there is
    no such bound (the focus is not above the ground): ``down`` is at most
    ``|R20| max|s1| + |R21| max|s2| + |R22|`` in size, the depth is ``-c_z / down``."""
    su_max = 0.0
    for j in range(su.shape[0]):
        su_max = max(su_max, abs(su[j]))
    sv_max = 0.0
    for i in range(sv.shape[0]):
        sv_max = max(sv_max, abs(sv[i]))
    bound = abs(r[2, 0]) * su_max + abs(r[2, 1]) * sv_max + abs(r[2, 2])
    z_clip = 0.5 * c[2] / bound
    if c[2] > 0.0 and z_clip > 0.0 and math.isfinite(z_clip):
        return z_clip
    return 0.0


@njit(cache=True, error_model="numpy")
def _circle_outline(cx, cy, radius, px, py):
    """Fill px, py with the octagon circumscribed about the circle, enlarged by 1e-6 (so a
    ground point that tests inside the circle after rounding is inside it); returns 8."""
    rad = radius * _CIRCLE_INFLATE
    for k in range(_CIRCLE_SIDES):
        ang = 2.0 * math.pi * k / _CIRCLE_SIDES
        px[k] = cx + rad * math.cos(ang)
        py[k] = cy + rad * math.sin(ang)
    return _CIRCLE_SIDES


@njit(cache=True, error_model="numpy")
def _obstacle_window(s, shapes, c, r, cam, z_clip, h, w, px, py):
    """Pixel window (i0, i1, j0, j1), inclusive, of shape s: a polygon's own outline, a
    circle's circumscribed octagon (enlarged by 1e-6), through :func:`_shape_window`; the
    whole picture when ``z_clip == 0``."""
    kind, circle, vstart, verts = shapes[0], shapes[1], shapes[2], shapes[3]
    if z_clip <= 0.0:
        return 0, h - 1, 0, w - 1
    if kind[s] == 0:
        n = _circle_outline(circle[s, 0], circle[s, 1], circle[s, 2], px, py)
    else:
        n = vstart[s + 1] - vstart[s]
        for k in range(n):
            px[k] = verts[vstart[s] + k, 0]
            py[k] = verts[vstart[s] + k, 1]
    return _shape_window(px, py, n, c, r, z_clip, cam, h, w)


@njit(cache=True, error_model="numpy")
def _max_sides(vstart):
    m = _CIRCLE_SIDES
    for s in range(vstart.shape[0] - 1):
        m = max(m, vstart[s + 1] - vstart[s])
    return m


@njit(cache=True, error_model="numpy")
def obstacle_windows(su, sv, cam, positions, rotations, shapes, h, w):
    """The pixel windows (S, 4) = (i0, i1, j0, j1), inclusive, in which
    :func:`render_batch` tests each obstacle of each world (empty when i0 > i1);
    ``shapes`` as there. For tests and diagnostics."""
    world_start = shapes[0]
    out = np.empty((world_start[-1], 4), dtype=np.int64)
    px = np.empty(_max_sides(shapes[3]))
    py = np.empty(px.shape[0])
    for b in range(positions.shape[0]):
        z_clip = _z_clip(su, sv, positions[b], rotations[b])
        for s in range(world_start[b], world_start[b + 1]):
            win = _obstacle_window(
                s, shapes[1:], positions[b], rotations[b], cam, z_clip, h, w, px, py
            )
            out[s, 0], out[s, 1], out[s, 2], out[s, 3] = win
    return out


@njit(cache=True, error_model="numpy")
def _paint_obstacles(img, su, sv, c, r, cam, value, shapes, s0, s1, z_clip, px, py):
    """Paint ``value`` on the pixels whose ground point is in one of the shapes
    ``s0 <= s < s1`` (see :func:`render_batch`), testing only their windows."""
    kind, circle, vstart, verts, normals = shapes
    h, w = img.shape
    # Locals, so that LLVM need not reload them after each store to img (and can
    # vectorize the branch-free row loops).
    r00, r01, r02, r10, r11, r12 = r[0, 0], r[0, 1], r[0, 2], r[1, 0], r[1, 1], r[1, 2]
    r20, r21, r22 = r[2, 0], r[2, 1], r[2, 2]
    c0, c1, mc2 = c[0], c[1], -c[2]
    for s in range(s0, s1):
        i0, i1, j0, j1 = _obstacle_window(s, shapes, c, r, cam, z_clip, h, w, px, py)
        cx, cy, rad = circle[s, 0], circle[s, 1], circle[s, 2]
        v0, v1 = vstart[s], vstart[s + 1]
        for i in range(i0, i1 + 1):
            row = img[i]
            b = sv[i]
            t = b * r21
            if kind[s] == 0:
                for j in range(j0, j1 + 1):
                    a = su[j]
                    down = a * r20 + t + r22
                    z = mc2 / down  # garbage where down >= 0; masked below
                    d0 = c0 + z * (a * r00 + b * r01 + r02) - cx
                    d1 = c1 + z * (a * r10 + b * r11 + r12) - cy
                    inside = math.sqrt(d0 * d0 + d1 * d1) - rad <= 0.0
                    row[j] = value if (down < 0.0 and inside) else row[j]
            else:
                for j in range(j0, j1 + 1):
                    a = su[j]
                    down = a * r20 + t + r22
                    z = mc2 / down
                    g0 = c0 + z * (a * r00 + b * r01 + r02)
                    g1 = c1 + z * (a * r10 + b * r11 + r12)
                    hmax = -np.inf
                    for k in range(v0, v1):
                        hk = (g0 - verts[k, 0]) * normals[k, 0] + (g1 - verts[k, 1]) * normals[k, 1]
                        hmax = max(hmax, hk)
                    row[j] = value if (down < 0.0 and hmax <= 0.0) else row[j]


@njit(cache=True, error_model="numpy")
def _paint_discs(img, su, sv, c, r, cam, value, pts, radius, r2, z_clip, px, py):
    """Paint ``value`` on the pixels of each disc's window (module docstring of
    envs/image.py) whose ground point is within ``radius`` of the disc's centre
    (``r2 = radius**2``, as the caller computes it). Only the part of the window that can
    hold such pixels is tested: its intersection with the window of the disc's
    circumscribed octagon (:func:`_shape_window`), which changes no pixel."""
    h, w = img.shape
    f, cu, cv, width, height = cam[0], cam[1], cam[2], cam[3], cam[4]
    reach_scale = max(w / width, h / height)
    r00, r01, r02, r10, r11, r12 = r[0, 0], r[0, 1], r[0, 2], r[1, 0], r[1, 1], r[1, 2]
    r20, r21, r22 = r[2, 0], r[2, 1], r[2, 2]
    c0, c1, mc2 = c[0], c[1], -c[2]
    for k in range(pts.shape[0]):
        p0, p1 = pts[k, 0], pts[k, 1]
        d0 = p0 - c[0]
        d1 = p1 - c[1]
        d2 = 0.0 - c[2]
        x = d0 * r[0, 0] + d1 * r[1, 0] + d2 * r[2, 0]
        y = d0 * r[0, 1] + d1 * r[1, 1] + d2 * r[2, 1]
        z = d0 * r[0, 2] + d1 * r[1, 2] + d2 * r[2, 2]
        if not z > 0.0:
            continue
        gx = (f * (x / z) + cu) * w / width - 0.5
        gy = (f * (y / z) + cv) * h / height - 0.5
        if not (math.isfinite(gx) and math.isfinite(gy)):
            continue
        reach = 2.0 * f * radius / z * reach_scale + 2.0
        x0 = max(_to_int_clamped(gx - reach, -2.0, w + 2.0), 0)
        x1 = min(_to_int_clamped(gx + reach, -2.0, w + 2.0) + 2, w)
        y0 = max(_to_int_clamped(gy - reach, -2.0, h + 2.0), 0)
        y1 = min(_to_int_clamped(gy + reach, -2.0, h + 2.0) + 2, h)
        if z_clip > 0.0:
            n = _circle_outline(p0, p1, radius, px, py)
            i0, i1, j0, j1 = _shape_window(px, py, n, c, r, z_clip, cam, h, w)
            x0, x1 = max(x0, j0), min(x1, j1 + 1)
            y0, y1 = max(y0, i0), min(y1, i1 + 1)
        for i in range(y0, y1):
            row = img[i]
            b = sv[i]
            t = b * r21
            for j in range(x0, x1):
                a = su[j]
                down = a * r20 + t + r22
                zz = mc2 / down  # garbage where down >= 0; masked below
                e0 = c0 + zz * (a * r00 + b * r01 + r02) - p0
                e1 = c1 + zz * (a * r10 + b * r11 + r12) - p1
                row[j] = value if (down < 0.0 and e0 * e0 + e1 * e1 <= r2) else row[j]


@njit(cache=True, error_model="numpy")
def _render_world(img, su, sv, cam, values, c, r, pts, radius, r2, shapes, s0, s1, px, py):
    """World (c, r)'s picture into ``img`` (H, W): nothing / floor, then its obstacles
    (shapes s0 <= s < s1), then its discs."""
    h, w = img.shape
    r20, r21, r22 = r[2, 0], r[2, 1], r[2, 2]
    nothing, floor = values[0], values[1]  # locals: img's stores cannot change them
    for i in range(h):
        t = sv[i] * r21
        for j in range(w):
            down = su[j] * r20 + t + r22
            img[i, j] = floor if down < 0.0 else nothing
    z_clip = _z_clip(su, sv, c, r)
    if s1 > s0:
        _paint_obstacles(img, su, sv, c, r, cam, values[2], shapes, s0, s1, z_clip, px, py)
    _paint_discs(img, su, sv, c, r, cam, values[3], pts, radius, r2, z_clip, px, py)


_RENDER_DOC = """Paint ``out`` (B, H, W) uint8 in place, world by world ({how}).

    ``su`` (W,), ``sv`` (H,): the normalized features of the output columns and rows;
    ``cam = (f, cu, cv, width, height)``; ``values = (nothing, floor, obstacle, disc)``.
    ``shapes = (world_start, kind, circle, vstart, verts, normals)``: world b's obstacles
    are the shapes ``world_start[b] <= s < world_start[b + 1]``, each a circle
    (``kind[s] == 0``, ``circle[s] = (cx, cy, radius)``) or a convex polygon (``kind 1``,
    vertices ``verts[vstart[s]:vstart[s + 1]]`` counter-clockwise, with the outward unit
    edge normals in the same rows of ``normals``).
    """


@njit(cache=True, parallel=True, error_model="numpy")
def render_batch(su, sv, cam, values, positions, rotations, points, radius, r2, shapes, out):
    world_start = shapes[0]
    polygons = shapes[1:]
    max_sides = _max_sides(shapes[3])
    for b in prange(positions.shape[0]):
        px = np.empty(max_sides)
        py = np.empty(max_sides)
        _render_world(
            out[b], su, sv, cam, values, positions[b], rotations[b], points[b], radius, r2,
            polygons, world_start[b], world_start[b + 1], px, py,
        )  # fmt: skip


@njit(cache=True, error_model="numpy")
def render_serial(su, sv, cam, values, positions, rotations, points, radius, r2, shapes, out):
    world_start = shapes[0]
    polygons = shapes[1:]
    max_sides = _max_sides(shapes[3])
    px = np.empty(max_sides)
    py = np.empty(max_sides)
    for b in range(positions.shape[0]):
        _render_world(
            out[b], su, sv, cam, values, positions[b], rotations[b], points[b], radius, r2,
            polygons, world_start[b], world_start[b + 1], px, py,
        )  # fmt: skip


render_batch.__doc__ = _RENDER_DOC.format(how="in parallel over worlds")
render_serial.__doc__ = _RENDER_DOC.format(how="in one thread, for small batches")
