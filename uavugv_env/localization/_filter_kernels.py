"""Compiled (numba) frame update of the relative localization filter, for B worlds.

The readable reference is :class:`uavugv_env.localization.filter.RelativeLocalizer`
(its module docstring is the specification); these kernels run the same frame, step for
step, on each world's fixed-size slot arrays (leading batch axis), and are tested against
it (``tests/localization/test_batch_filter.py``). A frame is two kernels because the
filter's only random draw (the seed headings' offsets, ``rng.random((N, M))`` from each
world's own generator, drawn only when some detection needs seeding) sits between
"prune and drop duplicates" and "seed": :func:`frames_a` runs the UAV state filter,
prediction, gate, association, evidence, branching, EKF update, pruning and duplicates,
and says which worlds need the draw; the caller draws; :func:`frames_b` seeds, assigns
the identities and writes the estimate.

What is reproduced exactly (not only to rounding): every discrete decision of the
reference, given equal floating-point inputs: ``argmax`` ties (first index), the stable
sorts (``np.argsort(kind="stable")``, ``np.lexsort``, ``np.unique``), the slot
allocation, the duplicate rule, and :func:`lsap`, a shortest-augmenting-path solver
(Crouse 2016) with the tie-breaking of ``scipy.optimize.linear_sum_assignment``
(remaining columns scanned from the last; among equal reduced costs the first free
column), so that exact ties (e.g. the 0-evidence seeds of a first frame) are resolved
the same way. Sums of more than two terms that numpy reduces (``np.sum``) use numpy's
pairwise summation (:func:`_pairwise_sum`). What may differ by rounding: 3 × 3 matrix
products (numpy may call BLAS, with fused multiply-adds) and the elementary functions
(numpy's SIMD ``exp``/``log``/``sin``/``cos`` against libm), a few ulps per frame.

Dead slots are not predicted (their content is never read: slot allocation overwrites
every field), so the only output that can differ beyond rounding is the diagnostic
``likelihood_evaluations`` in the k-d tree regime (K · M >= 4096 pairs): here it counts
the live hypotheses' candidate pairs (the ones whose likelihoods are evaluated), the
reference also the dead slots' (evaluated there and discarded). In the dense regime both
report K · M.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

_BIG = 1e12
_DUMMY = 1e11
_LOG_2PI = float(np.log(2.0 * np.pi))
_PI = math.pi
_TWO_PI = 2.0 * math.pi
_INF = np.inf

# Indices into the float parameter vector ``fp`` (:func:`uavugv_env.localization.batch`).
F_DT = 0
F_B = 1
F_BETA = 2
F_FEATURE_VAR = 3
F_TILT_VAR = 4
F_HEIGHT_VAR = 5
F_HEADING_SEED_VAR = 6
F_Q_TRAVEL = 7
F_Q_POS = 8
F_Q_HEADING = 9
F_Q_POS_CONTACT = 10
F_Q_HEADING_CONTACT = 11
F_RADIUS = 12
F_CONTACT_MARGIN = 13
F_LOST_MARGIN = 14
F_PD = 15
F_CLUTTER = 16
F_GATE = 17
F_BRANCH = 18
F_MIN_SCORE = 19
F_MERGE = 20
F_SAME_TARGET = 21
F_FOCAL = 22
F_CU = 23
F_CV = 24
F_WIDTH = 25
F_HEIGHT = 26
F_AREA_PER_H2 = 27
F_ATT_GAIN = 28
F_HEIGHT_GAIN = 29
NUM_F = 30
# Indices into the int parameter vector ``ip``.
I_N = 0
I_M = 1
I_HEADINGS = 2
I_CONFIRM = 3
I_TENTATIVE_MISSES = 4
I_MAX_MISSES = 5
I_LOST_MISSES = 6
I_DENSE_BELOW = 7
NUM_I = 8
# Columns of the UAV state filter's state ``uav`` (B, 4) and of ``hrp`` (K, 3).
U_ROLL = 0
U_PITCH = 1
U_YAW = 2
U_HEIGHT = 3


@njit(cache=True)
def _wrap(a):
    """``(a + π) % 2π - π`` (Python's float modulo, as numpy's), bit for bit; the
    modulo is skipped where it is the identity (``0 <= a + π < 2π``)."""
    x = a + _PI
    if x >= 0.0 and x < _TWO_PI:
        return x - _PI
    return x % _TWO_PI - _PI


@njit(cache=True)
def _pairwise_leaf(a, lo, n):
    """numpy's pairwise summation of ``a[lo:lo + n]`` for n <= 128 (one block)."""
    if n < 8:
        res = 0.0
        for i in range(lo, lo + n):
            res += a[i]
        return res
    r0 = a[lo]
    r1 = a[lo + 1]
    r2 = a[lo + 2]
    r3 = a[lo + 3]
    r4 = a[lo + 4]
    r5 = a[lo + 5]
    r6 = a[lo + 6]
    r7 = a[lo + 7]
    i = 8
    stop = n - (n % 8)
    while i < stop:
        r0 += a[lo + i]
        r1 += a[lo + i + 1]
        r2 += a[lo + i + 2]
        r3 += a[lo + i + 3]
        r4 += a[lo + i + 4]
        r5 += a[lo + i + 5]
        r6 += a[lo + i + 6]
        r7 += a[lo + i + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        res += a[lo + i]
        i += 1
    return res


@njit(cache=True)
def _pairwise_sum(a, lo, n):
    """``np.sum(a[lo:lo + n])`` with numpy's pairwise summation (bit-identical): blocks
    of at most 128 terms, halves (rounded down to a multiple of 8) above. Iterative (an
    explicit stack): numba's cache mishandles recursive functions."""
    if n <= 128:
        return _pairwise_leaf(a, lo, n)
    s_lo = np.empty(64, dtype=np.int64)
    s_n = np.empty(64, dtype=np.int64)
    s_stage = np.zeros(64, dtype=np.int64)
    vals = np.empty(64)
    nv = 0
    top = 0
    s_lo[0] = lo
    s_n[0] = n
    while top >= 0:
        lo_t, n_t = s_lo[top], s_n[top]
        if n_t <= 128:
            vals[nv] = _pairwise_leaf(a, lo_t, n_t)
            nv += 1
            top -= 1
            continue
        n2 = n_t // 2
        n2 -= n2 % 8
        if s_stage[top] == 0:
            s_stage[top] = 1
            top += 1
            s_lo[top], s_n[top], s_stage[top] = lo_t, n2, 0
        elif s_stage[top] == 1:
            s_stage[top] = 2
            top += 1
            s_lo[top], s_n[top], s_stage[top] = lo_t + n2, n_t - n2, 0
        else:
            vals[nv - 2] = vals[nv - 2] + vals[nv - 1]
            nv -= 1
            top -= 1
    return vals[0]


@njit(cache=True)
def lsap(cost):
    """Minimum-cost assignment of every row of ``cost`` (nr, nc), nr <= nc, all finite.

    Returns ``col4row`` (nr,): the column of each row. The shortest augmenting path
    algorithm (Crouse, "On implementing 2D rectangular assignment algorithms", IEEE TAES
    52(4), 2016), one row at a time, with dual variables u, v; ties are broken as in
    ``scipy.optimize.linear_sum_assignment`` (module docstring), so the two return the
    same assignment, ties included.
    """
    nr, nc = cost.shape
    col4row = np.empty(nr, dtype=np.int64)
    _lsap(cost, col4row, np.empty(nr), np.empty(nc), np.empty(nc), np.empty(nc, dtype=np.int64),
          np.empty(nc, dtype=np.int64), np.empty(nr, dtype=np.bool_),
          np.empty(nc, dtype=np.bool_), np.empty(nc, dtype=np.int64))  # fmt: skip
    return col4row


@njit(cache=True)
def _lsap(cost, col4row, u, v, spc, path, row4col, in_sr, in_sc, remaining):
    """:func:`lsap` into ``col4row`` (nr,) with work arrays of at least nr (``u``,
    ``in_sr``) and nc (the others) entries."""
    nr, nc = cost.shape
    for i in range(nr):
        u[i] = 0.0
        col4row[i] = -1
    for j in range(nc):
        v[j] = 0.0
        path[j] = -1
        row4col[j] = -1
    for cur in range(nr):
        min_val = 0.0
        n_rem = nc
        for it in range(nc):
            remaining[it] = nc - it - 1
        for i in range(nr):
            in_sr[i] = False
        for j in range(nc):
            in_sc[j] = False
            spc[j] = _INF
        sink = -1
        i = cur
        while sink == -1:
            index = -1
            lowest = _INF
            in_sr[i] = True
            for it in range(n_rem):
                j = remaining[it]
                r = min_val + cost[i, j] - u[i] - v[j]
                if r < spc[j]:
                    path[j] = i
                    spc[j] = r
                if spc[j] < lowest or (spc[j] == lowest and row4col[j] == -1):
                    lowest = spc[j]
                    index = it
            min_val = lowest
            if index < 0 or min_val == _INF:  # infeasible (not with finite costs)
                col4row[:nr] = -1
                return
            j = remaining[index]
            if row4col[j] == -1:
                sink = j
            else:
                i = row4col[j]
            in_sc[j] = True
            n_rem -= 1
            remaining[index] = remaining[n_rem]
        u[cur] += min_val
        for i in range(nr):
            if in_sr[i] and i != cur:
                u[i] += min_val - spc[col4row[i]]
        for j in range(nc):
            if in_sc[j]:
                v[j] -= min_val - spc[j]
        j = sink
        while True:
            i = path[j]
            row4col[j] = i
            prev = col4row[i]
            col4row[i] = j
            j = prev
            if i == cur:
                break


@njit(cache=True)
def _copy_pose(mean, cov, k, mean_out, cov_out, i):
    """``mean_out[i], cov_out[i] = mean[k], cov[k]`` (element loops: numba's slice
    assignment is slow for 3-vectors)."""
    for a in range(3):
        mean_out[i, a] = mean[k, a]
        for c in range(3):
            cov_out[i, a, c] = cov[k, a, c]


@njit(cache=True)
def _tilt(roll, pitch):
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    r = np.empty((3, 3))
    r[0, 0] = cp
    r[0, 1] = -(sp * sr)
    r[0, 2] = -(sp * cr)
    r[1, 0] = 0.0
    r[1, 1] = -cr
    r[1, 2] = sr
    r[2, 0] = -sp
    r[2, 1] = -(cp * sr)
    r[2, 2] = -(cp * cr)
    return r


@njit(cache=True)
def _uav_update(uav, w, initialized, att, gyro, sonar_r, sonar_v, vz, dt, a_gain, h_gain):
    """:meth:`UAVStateFilter.update` on ``uav[w]`` = (roll, pitch, yaw, height); returns Δψ."""
    r_m, p_m, y_m = att[0], att[1], att[2]
    dpsi = 0.0
    if not initialized:
        uav[w, U_ROLL] = r_m
        uav[w, U_PITCH] = p_m
        uav[w, U_YAW] = _wrap(y_m)
    else:
        p, q, r = gyro[0], -gyro[1], -gyro[2]
        roll0, pitch0 = uav[w, U_ROLL], uav[w, U_PITCH]
        sr, cr = math.sin(roll0), math.cos(roll0)
        cp = max(math.cos(pitch0), 1e-6)
        tp = math.sin(pitch0) / cp
        roll = roll0 + dt * (p + (sr * q + cr * r) * tp)
        pitch = pitch0 + dt * (cr * q - sr * r)
        dpsi = dt * (sr * q + cr * r) / cp
        yaw = uav[w, U_YAW] + dpsi
        uav[w, U_ROLL] = roll + a_gain * (r_m - roll)
        uav[w, U_PITCH] = pitch + a_gain * (p_m - pitch)
        uav[w, U_YAW] = _wrap(yaw + a_gain * _wrap(y_m - yaw))
    if initialized and math.isfinite(uav[w, U_HEIGHT]):
        uav[w, U_HEIGHT] += vz * dt
    if sonar_v:
        h_m = sonar_r * max(math.cos(uav[w, U_ROLL]) * math.cos(uav[w, U_PITCH]), 0.0)
        if math.isfinite(uav[w, U_HEIGHT]):
            uav[w, U_HEIGHT] += h_gain * (h_m - uav[w, U_HEIGHT])
        else:
            uav[w, U_HEIGHT] = h_m
    return dpsi


@njit(cache=True)
def _in_contact(mean, alive, leads, n, margin, radius, out):
    """:meth:`RelativeLocalizer.in_contact` into ``out`` (N,) (brute force over pairs)."""
    out[:] = False
    lim = np.nextafter(2.0 * radius + margin, 0.0)
    lim2 = lim * lim
    for a in range(n):
        la = leads[a]
        if la < 0 or not alive[la]:
            continue
        for c in range(a + 1, n):
            lc = leads[c]
            if lc < 0 or not alive[lc]:
                continue
            dx = mean[la, 0] - mean[lc, 0]
            dy = mean[la, 1] - mean[lc, 1]
            if dx * dx + dy * dy <= lim2:
                out[a] = True
                out[c] = True


@njit(cache=True)
def _mat3_sandwich(f, p, out, t):
    """``out = f @ p @ f.T`` for 3 × 3 arrays (sums in index order; ``t`` 3 × 3 scratch;
    ``out`` may be ``p``)."""
    for i in range(3):
        for j in range(3):
            t[i, j] = f[i, 0] * p[0, j] + f[i, 1] * p[1, j] + f[i, 2] * p[2, j]
    for i in range(3):
        for j in range(3):
            out[i, j] = t[i, 0] * f[j, 0] + t[i, 1] * f[j, 1] + t[i, 2] * f[j, 2]


@njit(cache=True)
def _pht(cov, k, bs, bc, pht):
    """``P H^T`` of hypothesis k into ``pht`` (3, 2), and the entries a00, a01, a11 of
    ``H P H^T`` (``bs, bc = b sin θ, b cos θ``)."""
    for i in range(3):
        pht[i, 0] = cov[k, i, 0] - bs * cov[k, i, 2]
        pht[i, 1] = cov[k, i, 1] + bc * cov[k, i, 2]
    a00 = pht[0, 0] - bs * pht[2, 0]
    a01 = pht[0, 1] - bs * pht[2, 1]
    a11 = pht[1, 1] + bc * pht[2, 1]
    return a00, a01, a11


@njit(cache=True)
def _allocate(want, score, alive, leads, protect, n, m, flat_out, col_out):
    """:meth:`RelativeLocalizer._allocate`: ``want`` (N, X) requests; ``protect`` (K,)
    slots not to use. Writes the served (flat slot, column) pairs; returns their count.

    The reference sorts each identity's slots by priority (dead -inf, live their
    evidence, leads and protected +inf; stably) and gives the r-th request the r-th
    slot if its priority is negative: the same as the dead free slots in slot order,
    then the live ones with negative evidence by evidence (stably), which is what is
    built here in O(M) per identity (plus an insertion sort of the few negative ones).
    """
    x = want.shape[1]
    cand = np.empty(m, dtype=np.int64)
    is_lead = np.zeros(n * m, dtype=np.bool_)
    for kk in range(n):
        if leads[kk] >= 0:
            is_lead[leads[kk]] = True
    cnt = 0
    for k in range(n):
        nreq = 0
        for c in range(x):
            if want[k, c]:
                nreq += 1
        if nreq == 0:
            continue
        nc = 0
        for s in range(m):
            f = k * m + s
            if alive[f] or protect[f] or is_lead[f]:
                continue
            cand[nc] = s
            nc += 1
        n_dead = nc
        if nreq > n_dead:
            for s in range(m):
                f = k * m + s
                if not alive[f] or protect[f] or is_lead[f] or not score[f] < 0.0:
                    continue
                v = score[f]
                pos = nc
                while pos > n_dead and score[k * m + cand[pos - 1]] > v:
                    cand[pos] = cand[pos - 1]
                    pos -= 1
                cand[pos] = s
                nc += 1
        rank = 0
        for c in range(x):
            if not want[k, c]:
                continue
            if rank < nc:
                flat_out[cnt] = k * m + cand[rank]
                col_out[cnt] = c
                cnt += 1
            rank += 1
    return cnt


@njit(cache=True)
def _world_a(
    w, mean, cov, score, alive, age, misses, assoc, leads, uav, uav_init, evals,
    feats, count, sonar_r, sonar_v, att, gyro, odo, vel, fp, ip,
    pts, rvar, det_index, want, hrp,
):  # fmt: skip
    """Steps 1-7 (up to the seeds' draw) of one world; returns (n_det, needs_draw)."""
    n, m = ip[I_N], ip[I_M]
    kk_all = n * m
    dt, b = fp[F_DT], fp[F_B]
    gate = fp[F_GATE]
    p_det = fp[F_PD]
    mean = mean[w]
    cov = cov[w]
    score = score[w]
    alive = alive[w]
    age = age[w]
    misses = misses[w]
    assoc = assoc[w]
    leads = leads[w]

    yaw_prev = uav[w, U_YAW]
    first = not uav_init[w]
    dpsi = _uav_update(
        uav, w, uav_init[w], att, gyro, sonar_r, sonar_v, vel[2], dt,
        fp[F_ATT_GAIN], fp[F_HEIGHT_GAIN],
    )  # fmt: skip
    uav_init[w] = True
    height, roll, pitch = uav[w, U_HEIGHT], uav[w, U_ROLL], uav[w, U_PITCH]
    hrp[0], hrp[1], hrp[2] = height, roll, pitch

    any_alive = False
    for k in range(kk_all):
        if alive[k]:
            any_alive = True
            break
    # cos, sin of every slot's heading after the prediction (steps 3 and 5 reuse them)
    cth = np.empty(kk_all)
    sth = np.empty(kk_all)
    scratch = np.empty((3, 3))
    pht = np.empty((3, 2))

    # 1. Predict.
    predicted = not first and any_alive
    if predicted:
        cy, sy = math.cos(yaw_prev), math.sin(yaw_prev)
        sh0 = (cy * vel[0] + sy * vel[1]) * dt
        sh1 = (-sy * vel[0] + cy * vel[1]) * dt
        touch = np.zeros(kk_all, dtype=np.bool_)
        if fp[F_Q_POS_CONTACT] != 0.0 or fp[F_Q_HEADING_CONTACT] != 0.0:
            c_in = np.zeros(n, dtype=np.bool_)
            _in_contact(mean, alive, leads, n, fp[F_CONTACT_MARGIN], fp[F_RADIUS], c_in)
            for a in range(n):
                if c_in[a]:
                    touch[leads[a]] = True
            _in_contact(mean, alive, leads, n, fp[F_LOST_MARGIN], fp[F_RADIUS], c_in)
            for a in range(n):
                if c_in[a] and misses[max(leads[a], 0)] >= ip[I_LOST_MISSES]:
                    touch[leads[a]] = True
        cz, sz = math.cos(dpsi), math.sin(dpsi)
        f = np.zeros((3, 3))
        f[2, 2] = 1.0
        q_travel = fp[F_Q_TRAVEL]
        for k in range(kk_all):
            if not alive[k]:  # a dead slot's content is never read
                continue
            ident = k // m
            th = mean[k, 2]
            c, s = math.cos(th), math.sin(th)
            dx, dy, dth = odo[ident, 0], odo[ident, 1], odo[ident, 2]
            gx = -s * dx - c * dy
            gy = c * dx - s * dy
            px = mean[k, 0] + c * dx - s * dy - sh0
            py = mean[k, 1] + s * dx + c * dy - sh1
            mean[k, 0] = cz * px + sz * py
            mean[k, 1] = -sz * px + cz * py
            mean[k, 2] = _wrap(th + dth - dpsi)
            f[0, 0] = cz
            f[0, 1] = sz
            f[0, 2] = cz * gx + sz * gy
            f[1, 0] = -sz
            f[1, 1] = cz
            f[1, 2] = -sz * gx + cz * gy
            _mat3_sandwich(f, cov[k], cov[k], scratch)
            if touch[k]:
                q_pos = fp[F_Q_POS] + fp[F_Q_POS_CONTACT]
                q_head = fp[F_Q_HEADING] + fp[F_Q_HEADING_CONTACT]
            else:
                q_pos = fp[F_Q_POS]
                q_head = fp[F_Q_HEADING]
            uc, us = math.cos(mean[k, 2]), math.sin(mean[k, 2])
            cth[k], sth[k] = uc, us
            cov[k, 0, 0] += q_pos + q_travel * uc * uc
            cov[k, 1, 1] += q_pos + q_travel * us * us
            cov[k, 0, 1] += q_travel * uc * us
            cov[k, 1, 0] += q_travel * uc * us
            cov[k, 2, 2] += q_head
    else:
        for k in range(kk_all):
            if not alive[k]:  # a dead slot's content is never read
                continue
            cth[k], sth[k] = math.cos(mean[k, 2]), math.sin(mean[k, 2])

    # 2. Detections in Y.
    have_height = math.isfinite(height) and height > 0
    n_det = 0
    rot = _tilt(roll, pitch)
    if have_height and count:
        hh = max(height, 1e-3)
        for i in range(count):
            s0, s1 = feats[i, 0], feats[i, 1]
            r0 = s0 * rot[0, 0] + s1 * rot[0, 1] + rot[0, 2]
            r1 = s0 * rot[1, 0] + s1 * rot[1, 1] + rot[1, 2]
            r2 = s0 * rot[2, 0] + s1 * rot[2, 1] + rot[2, 2]
            if not r2 < 0:
                continue
            z = -height / r2
            x0, x1 = z * r0, z * r1
            if not (math.isfinite(x0) and math.isfinite(x1)):
                continue
            pts[n_det, 0] = x0
            pts[n_det, 1] = x1
            g = hh * (1.0 + (s0 * s0 + s1 * s1))
            rvar[n_det] = g * g * (fp[F_FEATURE_VAR] + fp[F_TILT_VAR]) + (x0 * x0 + x1 * x1) * (
                fp[F_HEIGHT_VAR] / (hh * hh)
            )
            det_index[n_det] = i
            n_det += 1

    # 3. In view, likelihood ratios, associations.
    in_view = np.zeros(kk_all, dtype=np.bool_)
    area = 1.0
    if have_height:
        for k in range(kk_all):
            if not alive[k]:  # a dead slot's content is never read
                continue
            h0 = mean[k, 0] + b * cth[k]
            h1 = mean[k, 1] + b * sth[k]
            xc0 = h0 * rot[0, 0] + h1 * rot[1, 0] - height * rot[2, 0]
            xc1 = h0 * rot[0, 1] + h1 * rot[1, 1] - height * rot[2, 1]
            xc2 = h0 * rot[0, 2] + h1 * rot[1, 2] - height * rot[2, 2]
            safe = xc2 if abs(xc2) > 1e-9 else 1e-9
            u_pix = fp[F_FOCAL] * (xc0 / safe) + fp[F_CU]
            v_pix = fp[F_FOCAL] * (xc1 / safe) + fp[F_CV]
            in_view[k] = (
                xc2 > 0
                and u_pix >= 0
                and u_pix <= fp[F_WIDTH]
                and v_pix >= 0
                and v_pix <= fp[F_HEIGHT]
            )
        area = fp[F_AREA_PER_H2] * height * height
    best = np.zeros(kk_all, dtype=np.int64)
    hit = np.zeros(kk_all, dtype=np.bool_)
    log_lr = np.empty(kk_all)
    # (rows of the live slots only are written and read)
    d2 = np.empty((kk_all, max(n_det, 1)))
    log_g = np.empty((kk_all, max(n_det, 1)))
    lam = 1.0
    if n_det and any_alive:
        ev = 0
        dense = kk_all * n_det < ip[I_DENSE_BELOW]
        if dense:
            ev = kk_all * n_det
        rmax = -_INF
        for j in range(n_det):
            rmax = max(rmax, rvar[j])
        lik_row = np.empty(n_det)
        lam = (fp[F_CLUTTER] + p_det * (n - 1) + 0.1) / area
        for k in range(kk_all):
            if not alive[k]:
                continue
            h0 = mean[k, 0] + b * cth[k]
            h1 = mean[k, 1] + b * sth[k]
            a00, a01, a11 = _pht(cov, k, b * sth[k], b * cth[k], pht)
            # An exact pre-gate: S = H P H^T + r I, so d2 >= |ν|² / (λ_max(H P H^T) + r):
            # pairs farther than sqrt(gate (λ_max + max r)) cannot pass (a relative margin
            # of 1e-9 keeps the borderline ones for the exact test).
            lmax = 0.5 * (a00 + a11) + math.sqrt(0.25 * (a00 - a11) ** 2 + a01 * a01)
            far2 = gate * (lmax + rmax) * (1.0 + 1e-9)
            if not dense:  # the k-d tree's candidate count (live slots, module docstring)
                rad = math.sqrt(gate * (lmax + rmax))
                for j in range(n_det):
                    e0 = pts[j, 0] - h0
                    e1 = pts[j, 1] - h1
                    if math.sqrt(e0 * e0 + e1 * e1) <= rad:
                        ev += 1
            bj = 0
            bg = -_INF
            for j in range(n_det):
                nu0 = pts[j, 0] - h0
                nu1 = pts[j, 1] - h1
                if nu0 * nu0 + nu1 * nu1 > far2:
                    d2[k, j] = _INF
                    log_g[k, j] = -_INF
                    lik_row[j] = 0.0
                    continue
                s00 = a00 + rvar[j]
                s11 = a11 + rvar[j]
                det = s00 * s11 - a01 * a01
                dd = (s11 * nu0 * nu0 - 2.0 * a01 * nu0 * nu1 + s00 * nu1 * nu1) / det
                if dd < gate:
                    d2[k, j] = dd
                    lg = -0.5 * dd - 0.5 * math.log(det) - _LOG_2PI
                    log_g[k, j] = lg
                    lik_row[j] = math.exp(lg)
                    if lg > bg:
                        bg = lg
                        bj = j
                else:
                    d2[k, j] = _INF
                    log_g[k, j] = -_INF
                    lik_row[j] = 0.0
            best[k] = bj
            hit[k] = d2[k, bj] < gate
            lik = _pairwise_sum(lik_row, 0, n_det) / lam
            p_d = p_det if in_view[k] else 0.0
            log_lr[k] = math.log(1.0 - p_d + p_d * lik)
        evals[w] = ev
        # Global nearest neighbour for the leads.
        nl = 0
        lead_rows = np.empty(n, dtype=np.int64)
        for a in range(n):
            la = leads[a]
            if la >= 0 and alive[la]:
                lead_rows[nl] = la
                nl += 1
        if nl:
            cost = np.empty((nl, n_det + nl))
            for r in range(nl):
                for j in range(n_det):
                    cost[r, j] = min(d2[lead_rows[r], j], gate)
                for j in range(n_det, n_det + nl):
                    cost[r, j] = gate
            cols = lsap(cost)
            for r in range(nl):
                li = lead_rows[r]
                cj = cols[r]
                ok = cj < n_det and d2[li, min(cj, n_det - 1)] < gate
                if ok:
                    best[li] = cj
                hit[li] = ok
    else:
        evals[w] = 0
        log_miss = math.log(1.0 - p_det)
        for k in range(kk_all):
            log_lr[k] = log_miss if in_view[k] else 0.0  # log(1 - 0) = 0
    prior = np.empty(kk_all)
    for k in range(kk_all):
        prior[k] = fp[F_BETA] * score[k]
        if alive[k]:
            score[k] = prior[k] + log_lr[k]

    # 4. Branching.
    n_src = 0
    src = np.empty(kk_all, dtype=np.int64)
    any_hit = False
    for k in range(kk_all):
        if hit[k]:
            any_hit = True
            break
    if any_hit and fp[F_BRANCH] < gate:
        for k in range(kk_all):
            if hit[k] and d2[k, best[k]] > fp[F_BRANCH]:
                src[n_src] = k
                n_src += 1
    br_mean = np.empty((n_src, 3))
    br_cov = np.empty((n_src, 3, 3))
    br_score = np.empty(n_src)
    br_age = np.empty(n_src, dtype=np.int64)
    br_misses = np.empty(n_src, dtype=np.int64)
    if n_src:
        log_pd, log_lam = math.log(p_det), math.log(lam)
        for i in range(n_src):
            k = src[i]
            score[k] = prior[k] + (log_pd + log_g[k, best[k]] - log_lam)
            _copy_pose(mean, cov, k, br_mean, br_cov, i)
            br_score[i] = prior[k] + (math.log(1.0 - p_det) if in_view[k] else 0.0)
            br_age[i] = age[k] + 1
            br_misses[i] = misses[k] + (1 if in_view[k] else 0)

    # 5. EKF update of the hypotheses with a detection.
    gain = np.empty((3, 2))
    for k in range(kk_all):
        if not hit[k]:
            continue
        j = best[k]
        h0 = mean[k, 0] + b * cth[k]
        h1 = mean[k, 1] + b * sth[k]
        a00, a01, a11 = _pht(cov, k, b * sth[k], b * cth[k], pht)
        s00 = a00 + rvar[j]
        s11 = a11 + rvar[j]
        det = s00 * s11 - a01 * a01
        i00, i01, i11 = s11 / det, -a01 / det, s00 / det
        nu0 = pts[j, 0] - h0
        nu1 = pts[j, 1] - h1
        for i in range(3):
            gain[i, 0] = pht[i, 0] * i00 + pht[i, 1] * i01
            gain[i, 1] = pht[i, 0] * i01 + pht[i, 1] * i11
        for i in range(3):
            mean[k, i] = mean[k, i] + (gain[i, 0] * nu0 + gain[i, 1] * nu1)
        mean[k, 2] = _wrap(mean[k, 2])
        for i in range(3):
            for jj in range(3):
                scratch[i, jj] = cov[k, i, jj] - (gain[i, 0] * pht[jj, 0] + gain[i, 1] * pht[jj, 1])
        for i in range(3):
            for jj in range(3):
                cov[k, i, jj] = 0.5 * (scratch[i, jj] + scratch[jj, i])
    for k in range(kk_all):
        if alive[k]:
            age[k] += 1
        if hit[k]:
            assoc[k] = best[k]
            misses[k] = 0
        else:
            assoc[k] = -1
            if alive[k] and in_view[k]:
                misses[k] += 1
    if n_src:
        wantb = np.zeros((n, m), dtype=np.bool_)
        protect = np.zeros(kk_all, dtype=np.bool_)
        for i in range(n_src):
            wantb[src[i] // m, src[i] % m] = True
            protect[src[i]] = True
        flat = np.empty(kk_all, dtype=np.int64)
        cols = np.empty(kk_all, dtype=np.int64)
        cnt = _allocate(wantb, score, alive, leads, protect, n, m, flat, cols)
        for i in range(cnt):
            target = (flat[i] // m) * m + cols[i]
            pos = 0
            while src[pos] != target:
                pos += 1
            fs = flat[i]
            _copy_pose(br_mean, br_cov, pos, mean, cov, fs)
            score[fs] = br_score[pos]
            alive[fs] = True
            age[fs] = br_age[pos]
            misses[fs] = br_misses[pos]
            assoc[fs] = -1

    # 6. Prune, then drop duplicates.
    kill = np.zeros(kk_all, dtype=np.bool_)
    for k in range(kk_all):
        tentative = age[k] <= ip[I_CONFIRM]
        kill[k] = (
            (tentative and misses[k] >= ip[I_TENTATIVE_MISSES])
            or misses[k] > ip[I_MAX_MISSES]
            or score[k] < fp[F_MIN_SCORE]
        )
    for a in range(n):
        if leads[a] >= 0:
            kill[leads[a]] = False
    for k in range(kk_all):
        alive[k] = alive[k] and not kill[k]
    _drop_duplicates(mean, score, alive, assoc, m, fp[F_MERGE])

    # 7. Unexplained detections (seeded in frames_b, after the draw).
    need = False
    for a in range(n):
        for j in range(n_det):
            want[a, j] = True
    for k in range(kk_all):
        if alive[k] and assoc[k] >= 0:
            want[k // m, assoc[k]] = False
    for a in range(n):
        for j in range(n_det):
            if want[a, j]:
                need = True
    return n_det, need


@njit(cache=True)
def _drop_duplicates(mean, score, alive, assoc, m, merge):
    """:meth:`RelativeLocalizer._drop_duplicates` (in place on ``alive``).

    The reference's ``lexsort((θ, key))`` orders the live associated hypotheses by
    identity, detection, then heading, ties in slot order; here each identity's (slots
    are grouped by identity already) are insertion-sorted by (detection, heading),
    which is the same stable order.
    """
    kk_all = alive.shape[0]
    n = kk_all // m
    grp = np.empty(m, dtype=np.int64)
    loser = np.zeros(m, dtype=np.bool_)
    for a in range(n):
        cnt = 0
        for s in range(m):
            k = a * m + s
            if not (alive[k] and assoc[k] >= 0):
                continue
            ka, th = assoc[k], mean[k, 2]
            pos = cnt
            while pos > 0:
                prev = grp[pos - 1]
                pa = assoc[prev]
                if pa > ka or (pa == ka and mean[prev, 2] > th):
                    grp[pos] = prev
                    pos -= 1
                else:
                    break
            grp[pos] = k
            cnt += 1
        if cnt < 2:
            continue
        for i in range(cnt):
            loser[i] = False
        first = 0
        for i in range(cnt):
            if i > 0 and assoc[grp[i]] != assoc[grp[i - 1]]:
                first = i
            end = i == cnt - 1 or assoc[grp[i + 1]] != assoc[grp[i]]
            j = first if end else i + 1
            if j == i:
                continue
            d = abs(_wrap(mean[grp[j], 2] - mean[grp[i], 2]))
            if d < merge:
                if score[grp[i]] >= score[grp[j]]:
                    loser[j] = True
                else:
                    loser[i] = True
        for i in range(cnt):
            if loser[i]:
                alive[grp[i]] = False


@njit(cache=True)
def _world_b(
    w, mean, cov, score, alive, age, misses, assoc, leads, frames, uav, fp, ip,
    n_det, pts, rvar, det_index, want, need, offsets, hrp,
    o_pos, o_heading, o_cov, o_conf, o_assigned, o_det, o_feat, o_view,
):  # fmt: skip
    """Steps 7-8 of one world: the seeds (with the drawn ``offsets``) and the estimate."""
    n, m, nh = ip[I_N], ip[I_M], ip[I_HEADINGS]
    kk_all = n * m
    b = fp[F_B]
    mean = mean[w]
    cov = cov[w]
    score = score[w]
    alive = alive[w]
    age = age[w]
    misses = misses[w]
    assoc = assoc[w]
    leads = leads[w]
    height, roll, pitch = hrp[0], hrp[1], hrp[2]
    step = 2.0 * _PI / nh

    # 7. Seeds.
    if n_det and need:
        wrep = np.zeros((n, n_det * nh), dtype=np.bool_)
        for a in range(n):
            for j in range(n_det):
                if want[a, j]:
                    for h in range(nh):
                        wrep[a, j * nh + h] = True
        protect = np.zeros(kk_all, dtype=np.bool_)
        flat = np.empty(kk_all, dtype=np.int64)
        cols = np.empty(kk_all, dtype=np.int64)
        cnt = _allocate(wrep, score, alive, leads, protect, n, m, flat, cols)
        hv = fp[F_HEADING_SEED_VAR]
        for i in range(cnt):
            fs = flat[i]
            a = fs // m
            det = cols[i] // nh
            head = offsets[a, det] * step + (cols[i] % nh) * step
            c, s = math.cos(head), math.sin(head)
            mean[fs, 0] = pts[det, 0] - b * c
            mean[fs, 1] = pts[det, 1] - b * s
            mean[fs, 2] = _wrap(head)
            jx, jy = b * s, -b * c
            r = rvar[det]
            cov[fs, 0, 0] = r + jx * jx * hv
            cov[fs, 1, 1] = r + jy * jy * hv
            cov[fs, 0, 1] = jx * jy * hv
            cov[fs, 1, 0] = jx * jy * hv
            cov[fs, 0, 2] = jx * hv
            cov[fs, 2, 0] = jx * hv
            cov[fs, 1, 2] = jy * hv
            cov[fs, 2, 1] = jy * hv
            cov[fs, 2, 2] = hv
            score[fs] = 0.0
            alive[fs] = True
            age[fs] = 0
            misses[fs] = 0
            assoc[fs] = det

    # 8. Assignment.
    frames[w] += 1
    n_alive = 0
    for k in range(kk_all):
        if alive[k]:
            n_alive += 1
    aidx = np.empty(n_alive, dtype=np.int64)
    c = 0
    for k in range(kk_all):
        if alive[k]:
            aidx[c] = k
            c += 1
    tgt = np.empty(n_alive, dtype=np.int64)
    keep = np.empty(n_alive, dtype=np.bool_)
    n_coast = 0
    for i in range(n_alive):
        tgt[i] = assoc[aidx[i]]
        keep[i] = tgt[i] >= 0
        if not keep[i]:
            n_coast += 1
    n_tgt = n_det
    if n_coast:
        # Each identity's three best coasting hypotheses (lexsort by identity, then by
        # -score), then all of them by -score, stably.
        sel = np.empty(n_coast, dtype=np.int64)
        taken = np.zeros(n_alive, dtype=np.bool_)
        n_sel = 0
        i = 0
        while i < n_alive:
            a = aidx[i] // m
            j = i
            while j < n_alive and aidx[j] // m == a:
                j += 1
            # the first three of a stable sort by -score: the best, ties by position
            for _ in range(3):
                pick = -1
                for t in range(i, j):
                    if keep[t] or taken[t]:
                        continue
                    if pick < 0 or score[aidx[t]] > score[aidx[pick]]:
                        pick = t
                if pick < 0:
                    break
                sel[n_sel] = pick
                taken[pick] = True
                n_sel += 1
            i = j
        # all of them by -score, stably (insertion sort)
        order = np.empty(n_sel, dtype=np.int64)
        for q in range(n_sel):
            v = score[aidx[sel[q]]]
            pos = q
            while pos > 0 and score[aidx[order[pos - 1]]] < v:
                order[pos] = order[pos - 1]
                pos -= 1
            order[pos] = sel[q]
        hb = np.empty((n_sel, 2))
        for q in range(n_sel):
            k = aidx[order[q]]
            hb[q, 0] = mean[k, 0] + b * math.cos(mean[k, 2])
            hb[q, 1] = mean[k, 1] + b * math.sin(mean[k, 2])
        r2 = fp[F_SAME_TARGET] ** 2
        label = np.empty(n_sel, dtype=np.int64)
        heads = np.empty(n_sel, dtype=np.int64)
        n_heads = 0
        for q in range(n_sel):
            found = False
            for hh in range(n_heads):
                h = heads[hh]
                dx = hb[q, 0] - hb[h, 0]
                dy = hb[q, 1] - hb[h, 1]
                if dx * dx + dy * dy < r2:
                    label[q] = label[h]
                    found = True
                    break
            if not found:
                label[q] = n_tgt
                heads[n_heads] = q
                n_heads += 1
                n_tgt += 1
        for q in range(n_sel):
            tgt[order[q]] = label[q]
            keep[order[q]] = True
    nt1 = max(n_tgt, 1)
    best_score = np.full((n, nt1), -_INF)
    best_hyp = np.full((n, nt1), -1, dtype=np.int64)
    for i in range(n_alive):
        if keep[i]:
            k = aidx[i]
            a = k // m
            t = tgt[i]
            if score[k] > best_score[a, t]:
                best_score[a, t] = score[k]
                best_hyp[a, t] = k
    ncol = nt1 + n
    cost = np.empty((n, ncol))
    for a in range(n):
        for t in range(nt1):
            v = best_score[a, t]
            cost[a, t] = -v if math.isfinite(v) else _BIG
        for t in range(nt1, ncol):
            cost[a, t] = _DUMMY
    t_of = np.empty(n, dtype=np.int64)
    c2 = np.empty(n, dtype=np.int64)
    w_u = np.empty(n)
    w_v = np.empty(ncol)
    w_spc = np.empty(ncol)
    w_path = np.empty(ncol, dtype=np.int64)
    w_r4c = np.empty(ncol, dtype=np.int64)
    w_sr = np.empty(n, dtype=np.bool_)
    w_sc = np.empty(ncol, dtype=np.bool_)
    w_rem = np.empty(ncol, dtype=np.int64)
    _lsap(cost, t_of, w_u, w_v, w_spc, w_path, w_r4c, w_sr, w_sc, w_rem)
    assigned = np.zeros(n, dtype=np.bool_)
    chosen = np.full(n, -1, dtype=np.int64)
    tk = np.zeros(n, dtype=np.int64)
    for a in range(n):
        if n_tgt:
            tk[a] = min(t_of[a], n_tgt - 1)
            assigned[a] = t_of[a] < n_tgt and math.isfinite(best_score[a, tk[a]])
        if assigned[a]:
            chosen[a] = best_hyp[a, tk[a]]
    vals = np.empty(n)
    for a in range(n):
        vals[a] = cost[a, t_of[a]]
    total = _pairwise_sum(vals, 0, n)
    for a in range(n):
        o_conf[w, a] = 0.0
        if not assigned[a]:
            continue
        keep_v = cost[a, t_of[a]]
        cost[a, t_of[a]] = _BIG
        _lsap(cost, c2, w_u, w_v, w_spc, w_path, w_r4c, w_sr, w_sc, w_rem)
        for r in range(n):
            vals[r] = cost[r, c2[r]]
        margin = _pairwise_sum(vals, 0, n) - total
        cost[a, t_of[a]] = keep_v
        o_conf[w, a] = 1.0 / (1.0 + math.exp(-min(margin, 700.0)))
    for a in range(n):
        o_assigned[w, a] = assigned[a]
        o_det[w, a] = det_index[tk[a]] if (assigned[a] and tk[a] < n_det) else -1
        if chosen[a] < 0:
            bk = -1
            bs = -_INF
            for k in range(a * m, (a + 1) * m):
                if alive[k] and (bk < 0 or score[k] > bs):
                    bk = k
                    bs = score[k]
            chosen[a] = bk
        leads[a] = chosen[a]
    have_h = math.isfinite(height) and height > 0
    rot = _tilt(roll, pitch)
    jac = np.eye(3)
    scratch = np.empty((3, 3))
    for a in range(n):
        k = chosen[a]
        if k >= 0:
            th = mean[k, 2]
            jac[0, 2] = -b * math.sin(th)
            jac[1, 2] = b * math.cos(th)
            _mat3_sandwich(jac, cov[k], o_cov[w, a], scratch)
            o_heading[w, a] = th
            p0 = mean[k, 0] + b * math.cos(th)
            p1 = mean[k, 1] + b * math.sin(th)
        else:
            o_cov[w, a] = 0.0
            o_cov[w, a, 0, 0] = 1e4
            o_cov[w, a, 1, 1] = 1e4
            o_cov[w, a, 2, 2] = _PI**2
            o_heading[w, a] = 0.0
            p0 = 0.0
            p1 = 0.0
        o_pos[w, a, 0] = p0
        o_pos[w, a, 1] = p1
        o_view[w, a] = False
        o_feat[w, a, 0] = np.nan
        o_feat[w, a, 1] = np.nan
        if have_h:
            xc0 = p0 * rot[0, 0] + p1 * rot[1, 0] - height * rot[2, 0]
            xc1 = p0 * rot[0, 1] + p1 * rot[1, 1] - height * rot[2, 1]
            xc2 = p0 * rot[0, 2] + p1 * rot[1, 2] - height * rot[2, 2]
            safe = xc2 if abs(xc2) > 1e-9 else 1e-9
            s0, s1 = xc0 / safe, xc1 / safe
            u_pix = fp[F_FOCAL] * s0 + fp[F_CU]
            v_pix = fp[F_FOCAL] * s1 + fp[F_CV]
            if xc2 > 0:
                o_feat[w, a, 0] = s0
                o_feat[w, a, 1] = s1
                o_view[w, a] = (
                    k >= 0
                    and u_pix >= 0
                    and u_pix <= fp[F_WIDTH]
                    and v_pix >= 0
                    and v_pix <= fp[F_HEIGHT]
                )


@njit(cache=True)
def _frames_a_range(
    lo, hi, index, mean, cov, score, alive, age, misses, assoc, leads, uav, uav_init, evals,
    feats, counts, sonar_r, sonar_v, att, gyro, odo, vel, fp, ip,
    pts, rvar, det_index, want, hrp, n_det, need,
):  # fmt: skip
    for j in range(lo, hi):
        nd, nd_need = _world_a(
            index[j], mean, cov, score, alive, age, misses, assoc, leads, uav, uav_init,
            evals, feats[j], counts[j], sonar_r[j], sonar_v[j], att[j], gyro[j], odo[j],
            vel[j], fp, ip, pts[j], rvar[j], det_index[j], want[j], hrp[j],
        )  # fmt: skip
        n_det[j] = nd
        need[j] = nd_need


@njit(cache=True, parallel=True)
def _frames_a_parallel(
    chunks, index, mean, cov, score, alive, age, misses, assoc, leads, uav, uav_init, evals,
    feats, counts, sonar_r, sonar_v, att, gyro, odo, vel, fp, ip,
    pts, rvar, det_index, want, hrp, n_det, need,
):  # fmt: skip
    k = index.shape[0]
    for c in prange(chunks):
        _frames_a_range(
            c * k // chunks, (c + 1) * k // chunks, index, mean, cov, score, alive, age,
            misses, assoc, leads, uav, uav_init, evals, feats, counts, sonar_r, sonar_v,
            att, gyro, odo, vel, fp, ip, pts, rvar, det_index, want, hrp, n_det, need,
        )  # fmt: skip


@njit(cache=True)
def _frames_b_range(
    lo, hi, index, mean, cov, score, alive, age, misses, assoc, leads, frames, uav, fp, ip,
    n_det, pts, rvar, det_index, want, need, offsets, hrp,
    o_pos, o_heading, o_cov, o_conf, o_assigned, o_det, o_feat, o_view,
):  # fmt: skip
    for j in range(lo, hi):
        _world_b(
            index[j], mean, cov, score, alive, age, misses, assoc, leads, frames, uav, fp,
            ip, n_det[j], pts[j], rvar[j], det_index[j], want[j], need[j], offsets[j],
            hrp[j], o_pos, o_heading, o_cov, o_conf, o_assigned, o_det, o_feat, o_view,
        )  # fmt: skip


@njit(cache=True, parallel=True)
def _frames_b_parallel(
    chunks, index, mean, cov, score, alive, age, misses, assoc, leads, frames, uav, fp, ip,
    n_det, pts, rvar, det_index, want, need, offsets, hrp,
    o_pos, o_heading, o_cov, o_conf, o_assigned, o_det, o_feat, o_view,
):  # fmt: skip
    k = index.shape[0]
    for c in prange(chunks):
        _frames_b_range(
            c * k // chunks, (c + 1) * k // chunks, index, mean, cov, score, alive, age,
            misses, assoc, leads, frames, uav, fp, ip, n_det, pts, rvar, det_index, want,
            need, offsets, hrp, o_pos, o_heading, o_cov, o_conf, o_assigned, o_det, o_feat,
            o_view,
        )  # fmt: skip
