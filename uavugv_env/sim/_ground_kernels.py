"""Compiled (numba) step of :class:`~uavugv_env.sim.kinematic_ground.BatchKinematicGround`.

One pass of :func:`step_range` per world advances it by one control period: the free
motion (exact tractrix solution, or the midpoint substeps of saturated commands), the
broad phase, the contact intervals (Jacobi position projection against the other UGVs,
circles, convex polygons and the arena, then the contact-begin counting with its
hysteresis), the final velocities and the wheel encoders, all as documented in
:mod:`uavugv_env.sim.kinematic_ground`. It is the same model, written per robot in plain
float64 ``(x, y)`` / ``(cos θ, sin θ)`` pairs with the floating-point operations of the
numpy reference ``tests/sim/_kinematic_reference.py`` (the test oracle), in the same
order, fastmath off. They differ only in rounding: lengths are ``sqrt(x² + y²)`` here
(numpy's complex ``abs`` is a differently rounded ``hypot``; the reference measures
every contact gap as ``sqrt(x² + y²)`` too, its ``_length``, since the sign of a gap of
a pair left touching by a projection decides a contact begin), and numpy's SIMD
``exp``/``atan2`` are not the C library's; the tests bound the results at 1e-12 on
contact-free motion (measured ≲ 3e-15) and 1e-9 per step with contacts, with identical
contact counts. The broad phase compares squared distances (its flag only decides
whether the contact code runs; near its threshold nothing can touch).

:func:`step_range` loops over a range of worlds, :func:`step_parallel` splits them into
contiguous chunks run with ``prange`` (numba threads, :mod:`uavugv_env.sim.threads`).
Every world reads only its own inputs and writes only its own outputs, and nothing is
reduced across worlds, so the results are bit-identical whatever the number of threads
or the schedule.

Parameter vectors (built by ``BatchKinematicGround``):

- ``fp`` (float64): r, b, c, v_top, u_free, u_cap, half, slop, reach, dt, frame_dt,
  half_base, inv_rw, w_max;
- ``ip`` (int64): substeps, contact intervals, Taylor flag (1: the series of
  the reference's ``_expi_taylor``, 0: ``cos``/``sin``/``np.sinc``), max projection iterations.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

_TINY = 1e-300
_TOL = 1e-9  # projection tolerance (the module docstring of kinematic_ground: 1e-9 m)


@njit(cache=True)
def _norm(x, y):
    """``|(x, y)|`` as ``sqrt(x² + y²)`` (within an ulp of ``hypot``, several times
    faster). No length measured with it comes near overflow; below ~1e-154 it gives 0,
    which its callers treat as they treat every length under 1e-12."""
    return math.sqrt(x * x + y * y)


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
def _free_robot(x, y, c0, s0, u1, u2, sm, duration, k_free, b):
    """The exact closed loop (tractrix) over ``duration``, ``k_free = -duration / b``:
    ``tan(ψ/2)`` decays as ``exp(-|u| t / b)`` and ``p_B`` moves at exactly ``u``."""
    zr = c0 * u1 + s0 * u2  # conj(z) U = |u| e^{iψ}
    zi = c0 * u2 - s0 * u1
    # a = |u| + Re ζ, as β² / (|u| - Re ζ) when Re ζ < 0 (no cancellation near ψ = π)
    a = sm + zr if zr >= 0.0 else (zi * zi) / (sm - zr)
    q = math.exp(sm * k_free)
    gr = a * a + q * (zi * zi)  # g ∝ e^{i(ψ - ψ')/2}
    gi = (a * zi) * (1.0 - q)
    inv = 1.0 / (gr * gr + gi * gi + _TINY)
    rr = (gr * gr - gi * gi + _TINY) * inv  # g² / |g|²
    ri = (gr * gi + gi * gr) * inv
    c1 = c0 * rr - s0 * ri
    s1 = c0 * ri + s0 * rr
    return x + b * (c0 - c1) + u1 * duration, y + b * (s0 - s1) + u2 * duration, c1, s1


@njit(cache=True)
def _midpoint_robot(x, y, c0, s0, u1, u2, om, substeps, dt, b, c, v_top, taylor):
    """Saturated commands: ``substeps`` explicit-midpoint steps (the limited law at the
    heading predicted for the middle of the substep from the previous substep's turn,
    ``om`` before the first), each an exact arc."""
    half = 0.5 * dt
    k_rot = -half / b
    rr, ri, sinc = _expi(om * half, taylor)
    for _ in range(substeps):
        zmr = c0 * rr - s0 * ri
        zmi = c0 * ri + s0 * rr
        qr = zmr * u1 + zmi * u2  # conj(v + i b ω)
        qi = zmi * u1 - zmr * u2
        peak = abs(qi) * c + abs(qr)
        peak = max(peak, v_top)
        f = v_top / peak  # the common wheel-speed factor
        qr *= f
        qi *= f
        rr, ri, sinc = _expi(qi * k_rot, taylor)  # half the turn of the substep
        zmr = c0 * rr - s0 * ri
        zmi = c0 * ri + s0 * rr
        t = qr * (sinc * dt)
        x += zmr * t
        y += zmi * t
        c0 = zmr * rr - zmi * ri
        s0 = zmr * ri + zmi * rr
    return x, y, c0, s0


@njit(cache=True, inline="always")
def _advance(st, U, sat, om0, w, substeps, fp, taylor):
    """World w's robots over ``substeps`` physics steps (``om0[w]`` their turn rates
    before); state rows of ``st``: |u|, x, y, cos θ, sin θ (in place)."""
    b, c, v_top, dt = fp[1], fp[2], fp[3], fp[9]
    duration = substeps * dt
    k_free = -duration / b
    for k in range(U.shape[0]):
        if sat[k]:
            x, y, c1, s1 = _midpoint_robot(st[1, k], st[2, k], st[3, k], st[4, k], U[k, 0],
                                           U[k, 1], om0[w, k], substeps, dt, b, c, v_top, taylor)  # fmt: skip
        else:
            x, y, c1, s1 = _free_robot(st[1, k], st[2, k], st[3, k], st[4, k], U[k, 0],
                                       U[k, 1], st[0, k], duration, k_free, b)  # fmt: skip
        st[1, k], st[2, k], st[3, k], st[4, k] = x, y, c1, s1


@njit(cache=True)
def _unit(dx, dy, dist):
    """``D / max(|D|, 1e-12)``, (1, 0) where ``|D| <= 1e-12``."""
    if dist <= 1e-12:
        return 1.0, 0.0
    inv = 1.0 / max(dist, 1e-12)
    return dx * inv, dy * inv


@njit(cache=True, inline="always")
def _detect(st, w, circ_c, circ_r, pa, pe, pn, pl2, pair_i, pair_j, fp,
            g_pair, d_pair, g_circ, d_circ, g_poly, d_poly, g_wall):  # fmt: skip
    """Gaps (negative = overlap) and push directions of every contact pair of world w
    (positions: rows 1 and 2 of ``st``), into the given buffers; returns the smallest
    gap. (Inlined, and every array is read by index, not through a row view: a view
    or a call's array argument costs two atomic reference-count updates, which made
    most of the contact path's time.)"""
    r, half = fp[0], fp[6]
    n = st.shape[1]
    low = np.inf
    for p in range(pair_i.size):
        i, j = pair_i[p], pair_j[p]
        dx, dy = st[1, j] - st[1, i], st[2, j] - st[2, i]
        dist = _norm(dx, dy)
        g_pair[p] = dist - 2 * r
        d_pair[p, 0], d_pair[p, 1] = _unit(dx, dy, dist)
        low = min(low, g_pair[p])
    for k in range(n):
        x, y = st[1, k], st[2, k]
        for m in range(circ_r.shape[1]):
            dx, dy = x - circ_c[w, m, 0], y - circ_c[w, m, 1]
            dist = _norm(dx, dy)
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
                seg = _norm(gx, gy)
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


@njit(cache=True, inline="always")
def _project(st, w, circ_c, circ_r, pa, pe, pn, pl2, pair_i, pair_j, fp, max_iter,
             in_pair, in_circ, in_poly, in_wall, collisions, work, g_pair, d_pair,
             g_circ, d_circ, g_poly, d_poly, g_wall, pre_pair, pre_circ, pre_poly,
             pre_wall):  # fmt: skip
    """Remove the overlaps of world w (positions: rows 1 and 2 of ``st``, in place):
    Jacobi iterations, then the contact states and begins (added to
    ``collisions[w]``); the total push into rows 5 and 6. The other arrays are scratch
    buffers (:func:`step_range`); rows by index, as :func:`_detect`."""
    r_slop = fp[7]
    half = fp[6]
    n, m = st.shape[1], pair_i.size
    kc, kp = circ_r.shape[1], pl2.shape[1]
    low = _detect(st, w, circ_c, circ_r, pa, pe, pn, pl2, pair_i, pair_j, fp,
                  g_pair, d_pair, g_circ, d_circ, g_poly, d_poly, g_wall)  # fmt: skip
    # the contacts before projection (overlaps after the motion)
    for p in range(m):
        pre_pair[p] = g_pair[p] < 0.0
    for k in range(n):
        for q in range(kc):
            pre_circ[k, q] = g_circ[k, q] < 0.0
        for q in range(kp):
            pre_poly[k, q] = g_poly[k, q] < 0.0
        for q in range(4):
            pre_wall[k, q] = g_wall[k, q] < 0.0
    # work rows: 0, 1 the positions before; 2, 3 the pair sums of the Jacobi push;
    # 4, 5 the circle sums
    for k in range(n):
        work[0, k] = st[1, k]
        work[1, k] = st[2, k]
    fresh = True  # the gaps are those of the current positions
    if low < -_TOL:
        for _ in range(max_iter):
            if not fresh:
                low = _detect(st, w, circ_c, circ_r, pa, pe, pn, pl2, pair_i, pair_j, fp,
                              g_pair, d_pair, g_circ, d_circ, g_poly, d_poly, g_wall)  # fmt: skip
                fresh = True
            if not low < -_TOL:
                break
            for k in range(n):
                work[2, k] = 0.0
                work[3, k] = 0.0
            for p in range(m):  # half the overlap each, summed per robot in pair order
                pen = max(-g_pair[p], 0.0) * 0.5
                hx, hy = pen * d_pair[p, 0], pen * d_pair[p, 1]
                i, j = pair_i[p], pair_j[p]
                work[2, j] += hx
                work[3, j] += hy
                work[2, i] += -hx
                work[3, i] += -hy
            for k in range(n):
                dx, dy = work[2, k], work[3, k]
                if kc:
                    work[4, k], work[5, k] = 0.0, 0.0
                    for q in range(kc):
                        pen = max(-g_circ[k, q], 0.0)
                        work[4, k] += pen * d_circ[k, q, 0]
                        work[5, k] += pen * d_circ[k, q, 1]
                    dx += work[4, k]
                    dy += work[5, k]
                if kp:
                    ex, ey = 0.0, 0.0
                    for q in range(kp):
                        pen = max(-g_poly[k, q], 0.0)
                        ex += pen * d_poly[k, q, 0]
                        ey += pen * d_poly[k, q, 1]
                    dx += ex
                    dy += ey
                st[1, k] = min(max(st[1, k] + dx, -half), half)
                st[2, k] = min(max(st[2, k] + dy, -half), half)
            fresh = False
    if not fresh:  # the gaps after the last push
        _detect(st, w, circ_c, circ_r, pa, pe, pn, pl2, pair_i, pair_j, fp,
                g_pair, d_pair, g_circ, d_circ, g_poly, d_poly, g_wall)  # fmt: skip
    # contact states: overlapped after the motion, or in contact before and still within
    # the slop after the projection; a begin is a new contact
    for p in range(m):
        new = pre_pair[p] or (in_pair[w, p] and g_pair[p] <= r_slop)
        if new and not in_pair[w, p]:
            collisions[w, 0] += 1
        in_pair[w, p] = new
    for k in range(n):
        for q in range(kc):
            new = pre_circ[k, q] or (in_circ[w, k, q] and g_circ[k, q] <= r_slop)
            if new and not in_circ[w, k, q]:
                collisions[w, 1] += 1
            in_circ[w, k, q] = new
        for q in range(kp):
            new = pre_poly[k, q] or (in_poly[w, k, q] and g_poly[k, q] <= r_slop)
            if new and not in_poly[w, k, q]:
                collisions[w, 1] += 1
            in_poly[w, k, q] = new
        for q in range(4):
            new = pre_wall[k, q] or (in_wall[w, k, q] and g_wall[k, q] <= r_slop)
            if new and not in_wall[w, k, q]:
                collisions[w, 2] += 1
            in_wall[w, k, q] = new
        st[5, k] = st[1, k] - work[0, k]
        st[6, k] = st[2, k] - work[1, k]


@njit(cache=True, inline="always")
def _heading(c, s):
    """The heading θ in [-π, π) of the unit vector (cos θ, sin θ) = (c, s)."""
    th = math.atan2(s, c)
    return th - 2.0 * math.pi if th >= math.pi else th


@njit(cache=True)
def poses_of(P, z, out):
    """``out`` (B, N, 3) ← the poses ``(x, y, θ)`` of the positions ``P`` and headings
    ``z`` (B, N, 2) float64 ``(x, y)`` and ``(cos θ, sin θ)`` pairs (the step's own)."""
    for w in range(P.shape[0]):
        for k in range(P.shape[1]):
            out[w, k, 0] = P[w, k, 0]
            out[w, k, 1] = P[w, k, 1]
            out[w, k, 2] = _heading(z[w, k, 0], z[w, k, 1])
    return out


@njit(cache=True)
def step_range(lo, hi, P0, z0, om0, U_in, circ_c, circ_r, poly_c, poly_rad, pa, pe, pn,
                pl2, pair_i, pair_j, fp, ip, in_pair, in_circ, in_poly, in_wall,
                wheel0, P1, z1, V, Vp, omega, wheel1, speeds, collisions,
                points):  # fmt: skip
    """Advance the worlds lo..hi-1 one control period each (module docstring).

    ``points`` (B, N, 2) gets the points B, ``P + b z`` in the operations of numpy's
    complex ``P + b * z`` (``b`` taken as ``b + 0j``), so the same bits (the poses'
    headings are left to :func:`poses_of`, for the callers that read them).

    One set of scratch buffers serves every world (each overwrites them before reading
    them). The common case, a world the broad phase clears, runs inline here."""
    r, b, c, v_top, u_free, u_cap = fp[0], fp[1], fp[2], fp[3], fp[4], fp[5]
    half, reach, dt = fp[6], fp[8], fp[9]
    frame_dt, half_base, inv_rw, w_max = fp[10], fp[11], fp[12], fp[13]
    substeps, intervals, taylor, max_iter = ip[0], ip[1], ip[2] != 0, ip[3]
    per = substeps // intervals
    n = P0.shape[1]
    m = pair_i.size
    kc, kp = circ_r.shape[1], pl2.shape[1]
    st = np.empty((7, n))  # |u|, x, y, cos θ, sin θ, push x, push y
    U = np.empty((n, 2))
    sat = np.empty(n, dtype=np.bool_)
    work = np.empty((6, n))
    g_pair = np.empty(m)
    d_pair = np.empty((m, 2))
    g_circ = np.empty((n, kc))
    d_circ = np.empty((n, kc, 2))
    g_poly = np.empty((n, kp))
    d_poly = np.empty((n, kp, 2))
    g_wall = np.empty((n, 4))
    pre_pair = np.empty(m, dtype=np.bool_)
    pre_circ = np.empty((n, kc), dtype=np.bool_)
    pre_poly = np.empty((n, kp), dtype=np.bool_)
    pre_wall = np.empty((n, 4), dtype=np.bool_)
    duration = substeps * dt
    k_free = -duration / b
    edge = half - reach
    lim_pair = 2 * r + 2 * reach
    lim_pair2 = lim_pair * lim_pair
    r_reach = r + reach
    limit = w_max * frame_dt
    inv_frame = 1.0 / frame_dt
    inv_b = 1.0 / b
    for w in range(lo, hi):
        # commands: |u|, saturation, the cap; the broad phase on the start positions
        # (squared distances: the flag only decides whether the contact code runs)
        busy = False
        for k in range(n):
            u1, u2 = U_in[w, k, 0], U_in[w, k, 1]
            sq = u1 * u1 + u2 * u2
            # hypot only where the squares over- or underflow (any finite command)
            sk = math.sqrt(sq) if 1e-290 < sq < 1e290 else math.hypot(u1, u2)
            sat[k] = sk > u_free
            if sk > u_cap:
                scale = u_cap / sk
                u1 *= scale
                u2 *= scale
                sk *= scale
            U[k, 0], U[k, 1] = u1, u2
            x, y = P0[w, k, 0], P0[w, k, 1]
            st[0, k], st[1, k], st[2, k] = sk, x, y
            st[3, k], st[4, k] = z0[w, k, 0], z0[w, k, 1]
            st[5, k], st[6, k] = 0.0, 0.0
            if abs(x) > edge or abs(y) > edge:
                busy = True
            for q in range(kc):
                dx, dy = x - circ_c[w, q, 0], y - circ_c[w, q, 1]
                d = r_reach + circ_r[w, q]
                busy |= dx * dx + dy * dy < d * d
            for q in range(kp):
                dx, dy = x - poly_c[w, q, 0], y - poly_c[w, q, 1]
                d = r_reach + poly_rad[w, q]
                busy |= dx * dx + dy * dy < d * d
        for p in range(m):
            i, j = pair_i[p], pair_j[p]
            dx, dy = P0[w, j, 0] - P0[w, i, 0], P0[w, j, 1] - P0[w, i, 1]
            busy |= dx * dx + dy * dy < lim_pair2
        for i in range(collisions.shape[1]):  # (by index, as in _project)
            collisions[w, i] = 0
        if busy:  # contact intervals: the motion, then the projection (last push: st[5:7])
            for _ in range(intervals):
                _advance(st, U, sat, om0, w, per, fp, taylor)
                _project(
                    st, w, circ_c, circ_r, pa, pe, pn, pl2, pair_i, pair_j, fp, max_iter,
                    in_pair, in_circ, in_poly, in_wall, collisions, work, g_pair, d_pair,
                    g_circ, d_circ, g_poly, d_poly, g_wall, pre_pair, pre_circ, pre_poly,
                    pre_wall,
                )  # fmt: skip
        else:
            for k in range(n):
                if sat[k]:
                    x, y, c1, s1 = _midpoint_robot(st[1, k], st[2, k], st[3, k], st[4, k],
                                                   U[k, 0], U[k, 1], om0[w, k], substeps, dt,
                                                   b, c, v_top, taylor)  # fmt: skip
                else:
                    x, y, c1, s1 = _free_robot(st[1, k], st[2, k], st[3, k], st[4, k],
                                               U[k, 0], U[k, 1], st[0, k], duration, k_free,
                                               b)  # fmt: skip
                st[1, k], st[2, k], st[3, k], st[4, k] = x, y, c1, s1
        for k in range(n):  # headings, velocities, encoders
            inv = 1.0 / _norm(st[3, k], st[4, k])
            c1, s1 = st[3, k] * inv, st[4, k] * inv
            u1, u2 = U[k, 0], U[k, 1]
            wr = c1 * u1 + s1 * u2  # conj(z1) U = v + i b ω, limited
            wi = c1 * u2 - s1 * u1
            if st[0, k] > (1.0 - 1e-6) * u_free:
                peak = max(abs(wi) * c + abs(wr), v_top)
                f = v_top / peak
                wr *= f
                wi *= f
            vx, vy = wr * c1, wr * s1
            pwx, pwy = st[5, k], st[6, k]
            if pwx != 0.0 or pwy != 0.0:  # pushed: no velocity into the contact
                inv = 1.0 / max(_norm(pwx, pwy), _TINY)
                nx, ny = pwx * inv, pwy * inv
                into = min(vx * nx + vy * ny, 0.0)
                vx -= into * nx
                vy -= into * ny
            om_k = wi * inv_b
            V[w, k, 0], V[w, k, 1] = vx, vy
            omega[w, k] = om_k
            Vp[w, k, 0] = vx - b * (om_k * s1)
            Vp[w, k, 1] = vy + b * (om_k * c1)
            x, y = st[1, k], st[2, k]
            P1[w, k, 0], P1[w, k, 1] = x, y
            z1[w, k, 0], z1[w, k, 1] = c1, s1
            points[w, k, 0] = x + (b * c1 - 0.0 * s1)
            points[w, k, 1] = y + (b * s1 + 0.0 * c1)
            # encoders: travel along the mid-frame heading and the turn, clipped
            c0, s0 = z0[w, k, 0], z0[w, k, 1]
            turn = math.atan2(s1 * c0 - c1 * s0, c1 * c0 + s1 * s0) * half_base
            mx, my = c0 + c1, s0 + s1
            ds = ((x - P0[w, k, 0]) * mx + (y - P0[w, k, 1]) * my) / _norm(mx, my)
            tr0 = (ds + turn) * inv_rw
            tr1 = (ds - turn) * inv_rw
            tr0 = min(max(tr0, -limit), limit)
            tr1 = min(max(tr1, -limit), limit)
            wheel1[w, k, 0] = wheel0[w, k, 0] + tr0
            wheel1[w, k, 1] = wheel0[w, k, 1] + tr1
            speeds[w, k, 0] = tr0 * inv_frame
            speeds[w, k, 1] = tr1 * inv_frame


@njit(cache=True, parallel=True)
def step_parallel(chunks, P0, z0, om0, U, circ_c, circ_r, poly_c, poly_rad, pa, pe, pn,
                  pl2, pair_i, pair_j, fp, ip, in_pair, in_circ, in_poly, in_wall,
                  wheel0, P1, z1, V, Vp, omega, wheel1, speeds, collisions,
                  points):  # fmt: skip
    """Every world, in ``chunks`` contiguous runs of worlds over numba's threads
    (``prange``); which thread runs a world never changes its result."""
    b = P0.shape[0]
    for i in prange(chunks):
        step_range(i * b // chunks, (i + 1) * b // chunks, P0, z0, om0, U, circ_c, circ_r,
                    poly_c, poly_rad, pa, pe, pn, pl2, pair_i, pair_j, fp, ip, in_pair,
                    in_circ, in_poly, in_wall, wheel0, P1, z1, V, Vp, omega, wheel1,
                    speeds, collisions, points)  # fmt: skip
