"""Compiled (numba) step of :class:`~uavugv_env.sim.kinematic_ground.BatchKinematicGround`.

One function, :func:`step_world`, advances one world by one control period: the free
motion (exact tractrix solution, or the midpoint substeps of saturated commands), the
broad phase, the contact intervals (Jacobi position projection against the other UGVs,
circles, convex polygons and the arena, then the contact-begin counting with its
hysteresis), the final velocities and the wheel encoders, all as documented in
:mod:`uavugv_env.sim.kinematic_ground`. It is the same model, written per robot in plain
float64 ``(x, y)`` / ``(cos θ, sin θ)`` pairs with the same floating-point operations, in
the same order, as the numpy reference ``BatchKinematicGround._step_reference`` (the test
oracle); fastmath is off, so the two agree to the last bits up to the differences
between numpy's and the C library's ``exp``/``atan2``/``hypot`` (≲ 1e-15 relative).

:func:`step_serial` loops over the worlds, :func:`step_parallel` does the same with
``prange`` (numba threads; :func:`uavugv_env.sim.set_num_threads`). Every world reads
only its own inputs and writes only its own outputs, and nothing is reduced across
worlds, so the results are bit-identical whatever the number of threads or the schedule.

Parameter vectors (built by ``BatchKinematicGround``):

- ``fp`` (float64): r, b, c, v_top, u_free, u_cap, half, slop, reach, dt, frame_dt,
  half_base, inv_rw, w_max;
- ``ip`` (int64): substeps, contact intervals, Taylor flag (1: the series of
  ``_expi_taylor``, 0: ``cos``/``sin``/``np.sinc``), max projection iterations.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

_TINY = 1e-300
_TOL = 1e-9  # projection tolerance (kinematic_ground._PROJECTION_TOL_M)


@njit(cache=True)
def _expi(a, taylor):
    """(cos a, sin a, sin(a)/a) as ``_expi_taylor`` (taylor) or ``_expi_exact``."""
    if taylor:
        a2 = a * a
        cos = 1.0 - (0.5 * a2) * (1.0 - ((1.0 / 12.0) * a2) * (1.0 - (1.0 / 30.0) * a2))
        sinc = 1.0 - ((1.0 / 6.0) * a2) * (1.0 - ((1.0 / 20.0) * a2) * (1.0 - (1.0 / 42.0) * a2))
        return cos, a * sinc, sinc
    x = a / np.pi
    y = np.pi * (x if x != 0.0 else 1.0e-20)
    return math.cos(a), math.sin(a), math.sin(y) / y


@njit(cache=True)
def _advance(px, py, zc, zs, U, s, sat, om, substeps, fp, taylor):
    """Motion of one world's robots over ``substeps`` physics steps (in place)."""
    b, c, v_top, dt = fp[1], fp[2], fp[3], fp[9]
    duration = substeps * dt
    k_free = -duration / b
    half = 0.5 * dt
    k_rot = -half / b
    for k in range(px.size):
        u1, u2 = U[k, 0], U[k, 1]
        c0, s0 = zc[k], zs[k]
        if not sat[k]:  # the exact closed loop (tractrix)
            zr = c0 * u1 + s0 * u2  # conj(z) U
            zi = c0 * u2 - s0 * u1
            a = s[k] + zr
            q = math.exp(s[k] * k_free)
            gr = a * a + q * (zi * zi)
            gi = (a * zi) * (1.0 - q)
            inv = 1.0 / (gr * gr + gi * gi + _TINY)
            rr = (gr * gr - gi * gi + _TINY) * inv
            ri = (gr * gi + gi * gr) * inv
            c1 = c0 * rr - s0 * ri
            s1 = c0 * ri + s0 * rr
            px[k] = px[k] + b * (c0 - c1) + u1 * duration
            py[k] = py[k] + b * (s0 - s1) + u2 * duration
            zc[k], zs[k] = c1, s1
            continue
        # explicit midpoint substeps of the limited law, exact arcs
        x, y = px[k], py[k]
        rr, ri, sinc = _expi(om[k] * half, taylor)
        for _ in range(substeps):
            zmr = c0 * rr - s0 * ri
            zmi = c0 * ri + s0 * rr
            qr = zmr * u1 + zmi * u2  # conj(v + i b ω)
            qi = zmi * u1 - zmr * u2
            peak = abs(qi) * c + abs(qr)
            peak = max(peak, v_top)
            f = v_top / peak
            qr *= f
            qi *= f
            rr, ri, sinc = _expi(qi * k_rot, taylor)
            zmr = c0 * rr - s0 * ri
            zmi = c0 * ri + s0 * rr
            t = qr * (sinc * dt)
            x += zmr * t
            y += zmi * t
            c0 = zmr * rr - zmi * ri
            s0 = zmr * ri + zmi * rr
        px[k], py[k] = x, y
        zc[k], zs[k] = c0, s0


@njit(cache=True)
def _busy(P, w, circ_c, circ_r, poly_c, poly_rad, pair_i, pair_j, fp):
    """The broad phase of world w at the start positions P (N, 2)."""
    r, half, reach = fp[0], fp[6], fp[8]
    n = P.shape[0]
    edge = half - reach
    for k in range(n):
        if abs(P[k, 0]) > edge or abs(P[k, 1]) > edge:
            return True
    lim = 2 * r + 2 * reach
    for p in range(pair_i.size):
        i, j = pair_i[p], pair_j[p]
        if math.hypot(P[j, 0] - P[i, 0], P[j, 1] - P[i, 1]) < lim:
            return True
    rr = r + reach
    for k in range(n):
        for m in range(circ_r.shape[1]):
            d = math.hypot(P[k, 0] - circ_c[w, m, 0], P[k, 1] - circ_c[w, m, 1])
            if d < rr + circ_r[w, m]:
                return True
        for m in range(poly_rad.shape[1]):
            d = math.hypot(P[k, 0] - poly_c[w, m, 0], P[k, 1] - poly_c[w, m, 1])
            if d < rr + poly_rad[w, m]:
                return True
    return False


@njit(cache=True)
def _unit(dx, dy, dist):
    """``D / max(|D|, 1e-12)``, (1, 0) where ``|D| <= 1e-12``."""
    if dist <= 1e-12:
        return 1.0, 0.0
    inv = 1.0 / max(dist, 1e-12)
    return dx * inv, dy * inv


@njit(cache=True)
def _detect(px, py, w, circ_c, circ_r, pa, pe, pn, pl2, pair_i, pair_j, fp,
            g_pair, d_pair, g_circ, d_circ, g_poly, d_poly, g_wall):  # fmt: skip
    """Gaps (negative = overlap) and push directions of every contact pair of world w,
    into the given buffers; returns the smallest gap."""
    r, half = fp[0], fp[6]
    n = px.size
    low = np.inf
    for p in range(pair_i.size):
        i, j = pair_i[p], pair_j[p]
        dx, dy = px[j] - px[i], py[j] - py[i]
        dist = math.hypot(dx, dy)
        g_pair[p] = dist - 2 * r
        d_pair[p, 0], d_pair[p, 1] = _unit(dx, dy, dist)
        low = min(low, g_pair[p])
    for k in range(n):
        x, y = px[k], py[k]
        for m in range(circ_r.shape[1]):
            dx, dy = x - circ_c[w, m, 0], y - circ_c[w, m, 1]
            dist = math.hypot(dx, dy)
            g_circ[k, m] = dist - (r + circ_r[w, m])
            d_circ[k, m, 0], d_circ[k, m, 1] = _unit(dx, dy, dist)
            low = min(low, g_circ[k, m])
        for m in range(pl2.shape[1]):  # point to convex polygon (CCW, outward normals)
            h_max, i_in = -np.inf, 0
            d_out, o_x, o_y = np.inf, 0.0, 0.0
            for v in range(pl2.shape[2]):
                rx, ry = x - pa[w, m, v, 0], y - pa[w, m, v, 1]
                ex, ey = pe[w, m, v, 0], pe[w, m, v, 1]
                h = rx * pn[w, m, v, 0] + ry * pn[w, m, v, 1]
                t = (rx * ex + ry * ey) / pl2[w, m, v]
                t = min(max(t, 0.0), 1.0)
                gx, gy = rx - t * ex, ry - t * ey
                seg = math.hypot(gx, gy)
                if v == 0 or h > h_max:
                    h_max, i_in = h, v
                if v == 0 or seg < d_out:
                    d_out, o_x, o_y = seg, gx, gy
            inside = h_max <= 0.0
            if inside or d_out < 1e-12:
                d_poly[k, m, 0], d_poly[k, m, 1] = pn[w, m, i_in, 0], pn[w, m, i_in, 1]
            else:
                inv = 1.0 / max(d_out, 1e-12)
                d_poly[k, m, 0], d_poly[k, m, 1] = o_x * inv, o_y * inv
            g_poly[k, m] = (h_max if inside else d_out) - r
            low = min(low, g_poly[k, m])
        g_wall[k, 0] = half - x
        g_wall[k, 1] = x + half
        g_wall[k, 2] = half - y
        g_wall[k, 3] = y + half
        for m in range(4):
            low = min(low, g_wall[k, m])
    return low


@njit(cache=True)
def _project(px, py, w, circ_c, circ_r, pa, pe, pn, pl2, pair_i, pair_j, fp, max_iter,
             in_pair, in_circ, in_poly, in_wall, counts, pwx, pwy):  # fmt: skip
    """Remove the overlaps of world w (positions in place): Jacobi iterations, then the
    contact states and begins (added to ``counts``); the total push into (pwx, pwy)."""
    r_slop = fp[7]
    half = fp[6]
    n, m = px.size, pair_i.size
    kc, kp = circ_r.shape[1], pl2.shape[1]
    g_pair = np.empty(m)
    d_pair = np.empty((m, 2))
    g_circ = np.empty((n, kc))
    d_circ = np.empty((n, kc, 2))
    g_poly = np.empty((n, kp))
    d_poly = np.empty((n, kp, 2))
    g_wall = np.empty((n, 4))
    low = _detect(px, py, w, circ_c, circ_r, pa, pe, pn, pl2, pair_i, pair_j, fp,
                  g_pair, d_pair, g_circ, d_circ, g_poly, d_poly, g_wall)  # fmt: skip
    # the contacts before projection (overlaps after the motion)
    pre_pair = g_pair < 0.0
    pre_circ = g_circ < 0.0
    pre_poly = g_poly < 0.0
    pre_wall = g_wall < 0.0
    x0 = px.copy()
    y0 = py.copy()
    fresh = True  # the gaps are those of the current positions
    if low < -_TOL:
        sx = np.empty(n)  # pair, circle and polygon sums of the Jacobi push
        sy = np.empty(n)
        cx = np.empty(n)
        cy = np.empty(n)
        for _ in range(max_iter):
            if not fresh:
                low = _detect(px, py, w, circ_c, circ_r, pa, pe, pn, pl2, pair_i, pair_j, fp,
                              g_pair, d_pair, g_circ, d_circ, g_poly, d_poly, g_wall)  # fmt: skip
                fresh = True
            if not low < -_TOL:
                break
            sx[:] = 0.0
            sy[:] = 0.0
            for p in range(m):  # half the overlap each, summed per robot in pair order
                pen = max(-g_pair[p], 0.0) * 0.5
                hx, hy = pen * d_pair[p, 0], pen * d_pair[p, 1]
                i, j = pair_i[p], pair_j[p]
                sx[j] += hx
                sy[j] += hy
                sx[i] += -hx
                sy[i] += -hy
            for k in range(n):
                dx, dy = sx[k], sy[k]
                if kc:
                    cx[k], cy[k] = 0.0, 0.0
                    for q in range(kc):
                        pen = max(-g_circ[k, q], 0.0)
                        cx[k] += pen * d_circ[k, q, 0]
                        cy[k] += pen * d_circ[k, q, 1]
                    dx += cx[k]
                    dy += cy[k]
                if kp:
                    ex, ey = 0.0, 0.0
                    for q in range(kp):
                        pen = max(-g_poly[k, q], 0.0)
                        ex += pen * d_poly[k, q, 0]
                        ey += pen * d_poly[k, q, 1]
                    dx += ex
                    dy += ey
                px[k] = min(max(px[k] + dx, -half), half)
                py[k] = min(max(py[k] + dy, -half), half)
            fresh = False
    if not fresh:  # the gaps after the last push
        _detect(px, py, w, circ_c, circ_r, pa, pe, pn, pl2, pair_i, pair_j, fp,
                g_pair, d_pair, g_circ, d_circ, g_poly, d_poly, g_wall)  # fmt: skip
    # contact states: overlapped after the motion, or in contact before and still within
    # the slop after the projection; a begin is a new contact
    for p in range(m):
        new = pre_pair[p] or (in_pair[w, p] and g_pair[p] <= r_slop)
        if new and not in_pair[w, p]:
            counts[0] += 1
        in_pair[w, p] = new
    for k in range(n):
        for q in range(kc):
            new = pre_circ[k, q] or (in_circ[w, k, q] and g_circ[k, q] <= r_slop)
            if new and not in_circ[w, k, q]:
                counts[1] += 1
            in_circ[w, k, q] = new
        for q in range(kp):
            new = pre_poly[k, q] or (in_poly[w, k, q] and g_poly[k, q] <= r_slop)
            if new and not in_poly[w, k, q]:
                counts[1] += 1
            in_poly[w, k, q] = new
        for q in range(4):
            new = pre_wall[k, q] or (in_wall[w, k, q] and g_wall[k, q] <= r_slop)
            if new and not in_wall[w, k, q]:
                counts[2] += 1
            in_wall[w, k, q] = new
        pwx[k] = px[k] - x0[k]
        pwy[k] = py[k] - y0[k]


@njit(cache=True)
def step_world(w, P0, z0, om0, U_in, circ_c, circ_r, poly_c, poly_rad, pa, pe, pn, pl2,
               pair_i, pair_j, fp, ip, in_pair, in_circ, in_poly, in_wall,
               P1, z1, V, Vp, omega, travel, collisions):  # fmt: skip
    """Advance world w one control period (module docstring); writes its outputs."""
    b, u_free, u_cap = fp[1], fp[4], fp[5]
    frame_dt, half_base, inv_rw, w_max = fp[10], fp[11], fp[12], fp[13]
    c, v_top = fp[2], fp[3]
    substeps, intervals, taylor, max_iter = ip[0], ip[1], ip[2] != 0, ip[3]
    n = P0.shape[1]
    U = np.empty((n, 2))
    s = np.empty(n)
    sat = np.empty(n, dtype=np.bool_)
    for k in range(n):  # commands: |u|, saturation, the cap
        u1, u2 = U_in[w, k, 0], U_in[w, k, 1]
        sk = math.hypot(u1, u2)
        sat[k] = sk > u_free
        if sk > u_cap:
            scale = u_cap / sk
            u1 *= scale
            u2 *= scale
            sk *= scale
        U[k, 0], U[k, 1], s[k] = u1, u2, sk
    px = P0[w, :, 0].copy()
    py = P0[w, :, 1].copy()
    zc = z0[w, :, 0].copy()
    zs = z0[w, :, 1].copy()
    om = om0[w]
    pwx = np.zeros(n)
    pwy = np.zeros(n)
    counts = collisions[w]
    counts[:] = 0
    busy = _busy(P0[w], w, circ_c, circ_r, poly_c, poly_rad, pair_i, pair_j, fp)
    if not busy:
        _advance(px, py, zc, zs, U, s, sat, om, substeps, fp, taylor)
    else:
        per = substeps // intervals if intervals > 1 else substeps
        for _ in range(intervals):
            _advance(px, py, zc, zs, U, s, sat, om, per, fp, taylor)
            _project(px, py, w, circ_c, circ_r, pa, pe, pn, pl2, pair_i, pair_j, fp,
                     max_iter, in_pair, in_circ, in_poly, in_wall, counts, pwx, pwy)  # fmt: skip
    limit = w_max * frame_dt
    inv_b = 1.0 / b
    for k in range(n):
        inv = 1.0 / math.hypot(zc[k], zs[k])
        c1, s1 = zc[k] * inv, zs[k] * inv
        u1, u2 = U[k, 0], U[k, 1]
        wr = c1 * u1 + s1 * u2  # conj(z1) U = v + i b ω, limited
        wi = c1 * u2 - s1 * u1
        if s[k] > (1.0 - 1e-6) * u_free:
            peak = max(abs(wi) * c + abs(wr), v_top)
            f = v_top / peak
            wr *= f
            wi *= f
        vx, vy = wr * c1, wr * s1
        mag = math.hypot(pwx[k], pwy[k])
        if mag > 0.0:  # a pushed robot: no velocity into its contact
            inv = 1.0 / max(mag, _TINY)
            nx, ny = pwx[k] * inv, pwy[k] * inv
            into = min(vx * nx + vy * ny, 0.0)
            vx -= into * nx
            vy -= into * ny
        om_k = wi * inv_b
        V[w, k, 0], V[w, k, 1] = vx, vy
        omega[w, k] = om_k
        Vp[w, k, 0] = vx - b * (om_k * s1)
        Vp[w, k, 1] = vy + b * (om_k * c1)
        P1[w, k, 0], P1[w, k, 1] = px[k], py[k]
        z1[w, k, 0], z1[w, k, 1] = c1, s1
        # encoders: travel along the mid-frame heading and the turn, clipped
        c0, s0 = z0[w, k, 0], z0[w, k, 1]
        turn = math.atan2(s1 * c0 - c1 * s0, c1 * c0 + s1 * s0) * half_base
        mx, my = c0 + c1, s0 + s1
        ds = ((px[k] - P0[w, k, 0]) * mx + (py[k] - P0[w, k, 1]) * my) / math.hypot(mx, my)
        tr0 = (ds + turn) * inv_rw
        tr1 = (ds - turn) * inv_rw
        travel[w, k, 0] = min(max(tr0, -limit), limit)
        travel[w, k, 1] = min(max(tr1, -limit), limit)


@njit(cache=True)
def step_serial(P0, z0, om0, U, circ_c, circ_r, poly_c, poly_rad, pa, pe, pn, pl2,
                pair_i, pair_j, fp, ip, in_pair, in_circ, in_poly, in_wall,
                P1, z1, V, Vp, omega, travel, collisions):  # fmt: skip
    """:func:`step_world` for every world, in order."""
    for w in range(P0.shape[0]):
        step_world(w, P0, z0, om0, U, circ_c, circ_r, poly_c, poly_rad, pa, pe, pn, pl2,
                   pair_i, pair_j, fp, ip, in_pair, in_circ, in_poly, in_wall,
                   P1, z1, V, Vp, omega, travel, collisions)  # fmt: skip


@njit(cache=True, parallel=True)
def step_parallel(P0, z0, om0, U, circ_c, circ_r, poly_c, poly_rad, pa, pe, pn, pl2,
                  pair_i, pair_j, fp, ip, in_pair, in_circ, in_poly, in_wall,
                  P1, z1, V, Vp, omega, travel, collisions):  # fmt: skip
    """:func:`step_world` for every world, over numba's threads (``prange``)."""
    for w in prange(P0.shape[0]):
        step_world(w, P0, z0, om0, U, circ_c, circ_r, poly_c, poly_rad, pa, pe, pn, pl2,
                   pair_i, pair_j, fp, ip, in_pair, in_circ, in_poly, in_wall,
                   P1, z1, V, Vp, omega, travel, collisions)  # fmt: skip
