"""The fused sensing kernel of the env core: one compiled pass from drawn noise to the
observation row, the metrics and the reward, for the ``known_ids`` and ``anonymous``
observation modes with circle obstacles.

:func:`sense_worlds` computes, for each world it is given, exactly what the generic path
of :class:`~uavugv_env.envs.core.Core` computes (``World.sense``, then the core's
``_sense`` and ``_evaluate``) from the same inputs, bit for bit:

- the true projection, the in-view mask and the canonical order
  (:func:`uavugv_env.sim.kernels.project_ground`);
- the tagged detections (``known_ids``: :func:`~uavugv_env.sim.kernels.detect_tagged`)
  or the anonymous detections and their slots (``anonymous``:
  :func:`~uavugv_env.sim.kernels.detect_anonymous`; the keys may be unmasked, the
  kernel applies the detection mask of :func:`~uavugv_env.sim.batch.draw_noise_batched`);
- the sonar (:func:`~uavugv_env.sim.batch.sonar_ranges`), the gyro, the camera rotation
  estimate (:func:`~uavugv_env.sim.batch.camera_rotations`), the height estimate and ``uav_state``;
- the task errors (:func:`~uavugv_env.sim.kernels.task_errors`), ``rel_position``
  (:func:`~uavugv_env.sim.kernels.relative_ground_positions`), the circle obstacles'
  reading (the core's ``_obstacle_sensing``), the odometry part;
- every part written at its layout offset in the float32 observation row, clipped to the
  team space's bounds as ``np.clip`` does (NaN kept; ``x > low ? x : low``, then
  ``< high``);
- the metrics and the reward terms (:func:`~uavugv_env.sim.kernels.evaluate_frame`, with
  ``np.nan_to_num`` of the true features) and the out-of-view counters.

It also reads the encoders and steps the odometry (the per-world step of
:func:`~uavugv_env.sim.kernels.encoder_odometry`). The noise is drawn before it
(:class:`~uavugv_env.sim.batch.BatchNoise` or the worlds' generators, the same numbers
as the generic path's); for one world, :func:`sense_one_drawn` (its own generator)
and :func:`sense_one_batched` (the batch's stream) draw and sense in one call. Its
cosines and sines are libm's, as the generic path's (:func:`~uavugv_env.sim.kernels.cos`,
:func:`~uavugv_env.sim.kernels.sin`).
The equivalence with the generic path is tested in ``tests/envs/test_fused.py``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from ..sim._generator_kernels import draw_frames
from ..sim._noise_kernels import draw_frames_serial
from ..sim.kernels import (
    _frame_errors,
    _lt,
    _min_pair_world,
    _odometry_world,
    _reward_terms,
    _wrap,
    project_serial,
)

__all__ = [
    "PARTS",
    "sense_one_batched",
    "sense_one_drawn",
    "sense_worlds",
    "sense_worlds_parallel",
]

#: The parts the kernel writes, in the order of its offset arrays.
PARTS = (
    "detections",
    "mask",
    "features",
    "visible",
    "uav_state",
    "task",
    "own_feature",
    "own_visible",
    "rel_position",
    "odometry",
    "obstacle",
)
_DET, _MASK, _FEAT, _VIS, _STATE, _TASK, _OWNF, _OWNV, _REL, _ODO, _OBST = range(11)


@njit(cache=True)
def sense_worlds(  # noqa: PLR0912, PLR0913, PLR0915
    lo,
    hi,
    worlds,
    anonymous,
    # world state (B, ...) arrays
    points,
    positions,
    cam_pos,
    rot,
    omega,
    circles,
    kind,
    collisions_in,
    steps,
    action_sq,
    # noise (K, ...) in the order of `worlds`
    hit,
    pixel,
    keys,
    clutter,
    clutter_count,
    sonar_noise,
    gyro_noise,
    imu_noise,
    # the true attitude (B, 3); the encoders and odometry (B, ...)
    attitude,
    wheel_angles,
    enc_last,
    enc_noise,
    wheel_geom,
    odo,
    odo_inc,
    wheel_inc,
    # constants
    cam,
    sonar_prm,
    std,
    task_prm,
    prm,
    obstacle_range,
    dt,
    n_slots,
    uav_off,
    ugv_off,
    du,
    dg,
    low,
    high,
    # outputs (B, ...)
    obs,
    true_features,
    true_visible,
    out_of_view,
    uav_state,
    task,
    est_height,
    est_rot,
    id_features,
    id_visible,
    metrics_f,
    metrics_i,
    terms,
    reward,
):
    """Sense and evaluate the worlds ``worlds[lo:hi]`` (module docstring).

    Args:
        lo, hi: the rows of ``worlds`` (and of the noise and numpy-side arrays) to do.
        worlds: (K,) int64 world indices; noise and numpy-side rows j belong to
            ``worlds[j]``.
        anonymous: True for the ``anonymous`` mode, False for ``known_ids``.
        points: (B, N, 2) the UGVs' points; positions: (B, N, 2) their axle positions.
        cam_pos, rot, omega: (B, 3), (B, 3, 3), (B, 3) the UAVs' position, R_c, ω_c.
        circles: (B, S, 3) circle slots; kind: (B, S) int8 (0 empty, 1 circle).
        collisions_in: (B, 3) int64 the step's contacts; steps: (B,) int64;
            action_sq: (B,) the mean squared actions.
        hit, pixel, keys, clutter, clutter_count, sonar_noise, gyro_noise: the frame's
            noise (``FrameNoise`` fields; keys masked or not); imu_noise: (K, 3) the
            IMU's standard normals.
        attitude: (B, 3) the true (roll, pitch, yaw); the IMU reads ``attitude + σ_att
            ξ``, yaw wrapped (``World.sense``'s ``imu_readings``).
        wheel_angles: (B, N, 2) the true wheel angles; enc_last: (B, N, 2) the last
            reading's, updated; enc_noise: (K, N, 2) the encoders' standard normals;
            wheel_geom: (r_w, L) (m); odo: (B, N, 3) the odometry poses, updated;
            odo_inc (B, N, 3), wheel_inc (B, N, 2): outputs, the odometry and wheel
            increments (:func:`~uavugv_env.sim.kernels.encoder_odometry`, fused here).
        cam: (f, c_u, c_v, W, H, p_d, scale_u, scale_v) float64.
        sonar_prm: (lo, hi, q, lo_q, hi_q) float64: the sonar's range, quantum and
            quantized range (:func:`~uavugv_env.sim.batch.sonar_ranges`).
        std: (σ_px, σ_sonar, σ_gyro, σ_enc, σ_att) in the noise's dtype (the products
            round in it).
        task_prm: (σ_d,u, σ_d,v, γ_d, f, W/2, H/2).
        prm: :func:`~uavugv_env.sim.kernels.reward_params`.
        obstacle_range: the obstacle sensor's range (m); dt: the frame period (s).
        n_slots: M, the detection slots.
        uav_off, ugv_off: (11,) int64 offsets of :data:`PARTS` in the UAV vector and in
            a UGV vector (-1: not in the layout); du, dg: the vectors' sizes.
        low, high: (D,) float32 the team space's bounds.
        obs ... reward: the core's arrays, written at the rows ``worlds``;
            metrics_f: (5, B) float64, the rows (centroid, variance, formation,
            uav_height, min_distance); metrics_i: (3, B) int64, the rows (in_fov,
            collisions, contacts); terms: (7, B) float64, the reward terms in
            ``REWARD_TERMS`` order.
    """
    n = points.shape[1]
    width_all = keys.shape[1] if anonymous else 0
    f, cu, cv, cam_w, cam_h = cam[0], cam[1], cam[2], cam[3], cam[4]
    p_d, scale_u, scale_v = cam[5], cam[6], cam[7]
    std_px, std_sonar, std_gyro, std_enc, std_att = std[0], std[1], std[2], std[3], std[4]
    wheel_r, wheel_base = wheel_geom[0], wheel_geom[1]
    s_lo, s_hi, s_q = sonar_prm[0], sonar_prm[1], sonar_prm[2]
    s_lo_q, s_hi_q = sonar_prm[3], sonar_prm[4]
    feats = np.empty((n, 2))
    pix = np.empty((n, 2))
    vis = np.empty(n, dtype=np.bool_)
    canon = np.empty(n, dtype=np.int64)
    vis_c = np.empty(n, dtype=np.bool_)
    eff = np.empty(max(width_all, 1))
    order = np.empty(max(width_all, 1), dtype=np.int64)
    det = np.zeros((max(width_all, n), 2))
    tvis = np.zeros(n, dtype=np.bool_)
    rel = np.zeros((n, 2))
    obst = np.zeros((n, 3))
    sep = positions
    row = np.zeros(obs.shape[1])
    finite = np.zeros((1, n, 2))
    offs = np.empty((2, uav_off.shape[0]), np.int64)  # (UAV, UGV) part offsets (an index,
    offs[0] = uav_off  # not an array variable per side: no reference counting per world)
    offs[1] = ugv_off
    for j in range(lo, hi):
        w = worlds[j]
        # --- encoders and odometry (kernels.encoder_odometry) --------------------------
        for k in range(n):
            for i in range(2):
                a = wheel_angles[w, k, i]
                wheel_inc[w, k, i] = (a - enc_last[w, k, i]) + np.float64(
                    enc_noise[j, k, i] * std_enc
                )
                enc_last[w, k, i] = a
        _odometry_world(w, odo, wheel_inc, wheel_r, wheel_base, odo_inc)
        # --- projection (kernels.project_ground) -----------------------------------
        cx, cy, cz = cam_pos[w, 0], cam_pos[w, 1], cam_pos[w, 2]
        for k in range(n):
            dx = points[w, k, 0] - cx
            dy = points[w, k, 1] - cy
            dz = 0.0 - cz
            x0 = rot[w, 0, 0] * dx + rot[w, 1, 0] * dy + rot[w, 2, 0] * dz
            x1 = rot[w, 0, 1] * dx + rot[w, 1, 1] * dy + rot[w, 2, 1] * dz
            z = rot[w, 0, 2] * dx + rot[w, 1, 2] * dy + rot[w, 2, 2] * dz
            if z > 0.0:
                s0 = x0 / z
                s1 = x1 / z
            else:
                s0 = np.nan
                s1 = np.nan
            feats[k, 0] = s0
            feats[k, 1] = s1
            u = s0 * f + cu
            v = s1 * f + cv
            pix[k, 0] = u
            pix[k, 1] = v
            vis[k] = z > 0.0 and u >= 0.0 and u <= cam_w and v >= 0.0 and v <= cam_h
            true_features[w, k, 0] = s0
            true_features[w, k, 1] = s1
            true_visible[w, k] = vis[k]
            if vis[k]:
                out_of_view[w, k] = 0
            else:
                out_of_view[w, k] += 1
        for k in range(n):
            canon[k] = k
        for i in range(1, n):
            key = canon[i]
            ku, kv = pix[key, 0], pix[key, 1]
            q = i - 1
            while q >= 0:
                o = canon[q]
                ou, ov = pix[o, 0], pix[o, 1]
                if _lt(ku, ou) or (not _lt(ou, ku) and _lt(kv, ov)):
                    canon[q + 1] = o
                    q -= 1
                else:
                    break
            canon[q + 1] = key
        for k in range(n):
            vis_c[k] = vis[canon[k]]
        # --- the IMU's rotation estimate, sonar, height, gyro -------------------------
        roll = attitude[w, 0] + np.float64(imu_noise[j, 0] * std_att)
        pitch = attitude[w, 1] + np.float64(imu_noise[j, 1] * std_att)
        yaw = _wrap(attitude[w, 2] + np.float64(imu_noise[j, 2] * std_att))
        cr, sr, cp, sp = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch)
        yaw_w = _wrap(yaw)  # camera_rotations of wrap_angle(yaw), as the generic path
        cyw, syw = math.cos(yaw_w), math.sin(yaw_w)
        r00 = cyw * cp
        r01 = -(cyw * sp * sr - syw * cr)
        r02 = -(cyw * sp * cr + syw * sr)
        r10 = syw * cp
        r11 = -(syw * sp * sr + cyw * cr)
        r12 = -(syw * sp * cr - cyw * sr)
        r20 = -sp
        r21 = -(cp * sr)
        r22 = -(cp * cr)
        est_rot[w, 0, 0] = r00
        est_rot[w, 0, 1] = r01
        est_rot[w, 0, 2] = r02
        est_rot[w, 1, 0] = r10
        est_rot[w, 1, 1] = r11
        est_rot[w, 1, 2] = r12
        est_rot[w, 2, 0] = r20
        est_rot[w, 2, 1] = r21
        est_rot[w, 2, 2] = r22
        cos_tilt = -rot[w, 2, 2]
        if cos_tilt > 1e-6:
            rng_m = cz / cos_tilt
        else:
            rng_m = np.inf
        if not math.isfinite(rng_m):
            rng_m = s_hi
        rng_m = rng_m + np.float64(sonar_noise[j] * std_sonar)
        lo_r, hi_r = s_lo, s_hi
        if s_q > 0:
            rng_m = np.rint(rng_m / s_q) * s_q
            lo_r, hi_r = s_lo_q, s_hi_q
        if not rng_m > lo_r:
            rng_m = lo_r
        if not rng_m < hi_r:
            rng_m = hi_r
        tilt = -r22
        if not (tilt > 0.0 or tilt != tilt):
            tilt = 0.0
        height = rng_m * tilt
        est_height[w] = height
        uav_state[w, 0] = height
        uav_state[w, 1] = roll
        uav_state[w, 2] = pitch
        uav_state[w, 3] = math.cos(yaw)
        uav_state[w, 4] = math.sin(yaw)
        for i in range(3):
            uav_state[w, 5 + i] = omega[w, i] + np.float64(gyro_noise[j, i] * std_gyro)
        # --- detections and the task errors -------------------------------------------
        count = 0
        if anonymous:
            for e in range(width_all):
                if e < n:
                    ok = vis_c[e] and hit[j, e] < p_d
                else:
                    ok = e - n < clutter_count[j]
                eff[e] = keys[j, e] if ok else np.inf
                order[e] = e
            for i in range(1, width_all):
                key = order[i]
                kk = eff[key]
                q = i - 1
                while q >= 0 and kk < eff[order[q]]:
                    order[q + 1] = order[q]
                    q -= 1
                order[q + 1] = key
            for q in range(width_all):
                e = order[q]
                if eff[e] < np.inf:
                    if e < n:
                        src = canon[e]
                        u = pix[src, 0] + np.float64(pixel[j, e, 0] * std_px)
                        v = pix[src, 1] + np.float64(pixel[j, e, 1] * std_px)
                    else:
                        u = clutter[j, e - n, 0] * cam_w
                        v = clutter[j, e - n, 1] * cam_h
                    det[count, 0] = (u - cu) / f
                    det[count, 1] = (v - cv) / f
                    count += 1
        else:
            for q in range(n):
                k = canon[q]
                d = vis[k] and hit[j, q] < p_d
                tvis[k] = d
                if d:
                    u = pix[k, 0] + np.float64(pixel[j, q, 0] * std_px)
                    v = pix[k, 1] + np.float64(pixel[j, q, 1] * std_px)
                    det[k, 0] = (u - cu) / f
                    det[k, 1] = (v - cv) / f
                else:
                    det[k, 0] = 0.0
                    det[k, 1] = 0.0
            for k in range(n):
                id_features[w, k, 0] = det[k, 0]
                id_features[w, k, 1] = det[k, 1]
                id_visible[w, k] = tvis[k]
        # task errors (kernels.task_errors) over the valid features, in their order
        tc = 0
        t0 = 0.0
        t1 = 0.0
        lim = count if anonymous else n
        for q in range(lim):
            if anonymous or tvis[q]:
                tc += 1
                t0 += det[q, 0]
                t1 += det[q, 1]
        if tc == 0:
            e0 = 0.0
            e1 = 0.0
            e2 = 0.0
        else:
            t0 /= tc
            t1 /= tc
            sq = 0.0
            for q in range(lim):
                if anonymous or tvis[q]:
                    d0 = det[q, 0] - t0
                    d1 = det[q, 1] - t1
                    sq += d0 * d0 + d1 * d1
            gamma = 0.5 * sq / tc
            e0 = (task_prm[0] - t0) * task_prm[3] / task_prm[4]
            e1 = (task_prm[1] - t1) * task_prm[3] / task_prm[5]
            e2 = (task_prm[2] - gamma) / task_prm[2]
        task[w, 0] = e0
        task[w, 1] = e1
        task[w, 2] = e2
        # rel_position (kernels.relative_ground_positions)
        if not anonymous:
            cnt = 0
            c0 = 0.0
            c1 = 0.0
            for k in range(n):
                s0, s1 = det[k, 0], det[k, 1]
                down = r20 * s0 + r21 * s1 + r22
                if tvis[k] and down < -1e-9:
                    z = -height / down
                    g0 = z * (r00 * s0 + r01 * s1 + r02)
                    g1 = z * (r10 * s0 + r11 * s1 + r12)
                    rel[k, 0] = g0
                    rel[k, 1] = g1
                    c0 += g0
                    c1 += g1
                    cnt += 1
            if cnt > 0:
                c0 /= cnt
                c1 /= cnt
            for k in range(n):
                down = r20 * det[k, 0] + r21 * det[k, 1] + r22
                if tvis[k] and down < -1e-9:
                    rel[k, 0] -= c0
                    rel[k, 1] -= c1
                else:
                    rel[k, 0] = 0.0
                    rel[k, 1] = 0.0
        # obstacle reading (the core's _obstacle_sensing, circles)
        for k in range(n):
            px, py = points[w, k, 0], points[w, k, 1]
            best = np.inf
            o0 = 0.0
            o1 = 0.0
            o2 = 0.0
            for c in range(circles.shape[1]):
                if kind[w, c] == 0:
                    continue
                ddx = px - circles[w, c, 0]
                ddy = py - circles[w, c, 1]
                dist = math.sqrt(ddx * ddx + ddy * ddy)
                if dist < 1e-12:
                    n0, n1 = 1.0, 0.0
                else:
                    n0, n1 = ddx / dist, ddy / dist
                rho = dist - circles[w, c, 2]
                if rho < best and rho < obstacle_range:
                    best = rho
                    o0 = (px - rho * n0) - px
                    o1 = (py - rho * n1) - py
                    o2 = 1.0 - (rho if rho > 0.0 else 0.0) / obstacle_range
            obst[k, 0] = o0
            obst[k, 1] = o1
            obst[k, 2] = o2
        # --- the observation row ------------------------------------------------------
        for side in range(n + 1):
            ks = 0 if side == 0 else 1
            base = 0 if side == 0 else du + (side - 1) * dg
            if offs[ks, _DET] >= 0:
                c0_ = base + offs[ks, _DET]
                c1_ = base + offs[ks, _MASK]
                for q in range(n_slots):
                    if q < count:
                        row[c0_ + 2 * q] = det[q, 0] * scale_u
                        row[c0_ + 2 * q + 1] = det[q, 1] * scale_v
                        row[c1_ + q] = 1.0
                    else:
                        row[c0_ + 2 * q] = 0.0
                        row[c0_ + 2 * q + 1] = 0.0
                        row[c1_ + q] = 0.0
            if offs[ks, _FEAT] >= 0:
                c0_ = base + offs[ks, _FEAT]
                c1_ = base + offs[ks, _VIS]
                for k in range(n):
                    vk = 1.0 if tvis[k] else 0.0
                    row[c0_ + 2 * k] = det[k, 0] * scale_u * vk
                    row[c0_ + 2 * k + 1] = det[k, 1] * scale_v * vk
                    row[c1_ + k] = vk
            if offs[ks, _STATE] >= 0:
                c0_ = base + offs[ks, _STATE]
                for i in range(8):
                    row[c0_ + i] = uav_state[w, i]
            if offs[ks, _TASK] >= 0:
                c0_ = base + offs[ks, _TASK]
                row[c0_] = e0
                row[c0_ + 1] = e1
                row[c0_ + 2] = e2
            if side > 0:
                k = side - 1
                if offs[ks, _OWNF] >= 0:
                    vk = 1.0 if tvis[k] else 0.0
                    c0_ = base + offs[ks, _OWNF]
                    row[c0_] = det[k, 0] * scale_u * vk
                    row[c0_ + 1] = det[k, 1] * scale_v * vk
                    row[base + offs[ks, _OWNV]] = vk
                if offs[ks, _REL] >= 0:
                    c0_ = base + offs[ks, _REL]
                    row[c0_] = rel[k, 0]
                    row[c0_ + 1] = rel[k, 1]
                if offs[ks, _ODO] >= 0:
                    c0_ = base + offs[ks, _ODO]
                    row[c0_] = odo_inc[w, k, 0] / dt
                    row[c0_ + 1] = odo_inc[w, k, 2] / dt
                    row[c0_ + 2] = math.cos(odo[w, k, 2])
                    row[c0_ + 3] = math.sin(odo[w, k, 2])
                if offs[ks, _OBST] >= 0:
                    c0_ = base + offs[ks, _OBST]
                    row[c0_] = obst[k, 0]
                    row[c0_ + 1] = obst[k, 1]
                    row[c0_ + 2] = obst[k, 2]
        # float32, clipped as np.clip does (NaN kept; x > low ? x : low, then < high),
        # written without branches (selects, which the compiler vectorizes)
        for c in range(row.shape[0]):
            x = np.float32(row[c])
            lo_c, hi_c = low[c], high[c]
            y = x if x > lo_c else lo_c
            y = y if y < hi_c else hi_c
            obs[w, c] = x if x != x else y
        # --- metrics and reward (kernels.evaluate_frame) ------------------------------
        for k in range(n):  # np.nan_to_num
            for i in range(2):
                x = feats[k, i]
                if x != x:
                    x = 0.0
                elif x == np.inf:
                    x = 1.7976931348623157e308
                elif x == -np.inf:
                    x = -1.7976931348623157e308
                finite[0, k, i] = x
        started = steps[w] > 0
        coll = 0
        if started:
            for i in range(collisions_in.shape[1]):
                coll += collisions_in[w, i]
        c_err, v_err, f_err = _frame_errors(finite, 0, points, w, prm)
        in_view = 0
        for k in range(n):
            if vis[k]:
                in_view += 1
        metrics_f[0, w] = c_err
        metrics_f[1, w] = v_err
        metrics_f[2, w] = f_err
        metrics_f[3, w] = cz
        metrics_f[4, w] = _min_pair_world(w, sep)
        metrics_i[0, w] = in_view
        metrics_i[1, w] = coll
        metrics_i[2, w] = collisions_in[w, 0] if started else 0
        # (inlined from sim/kernels.py, whose changes numba's cache of this file does not
        # see: `make clean-jit` after editing it; it reads prm[16], the formation cap)
        t = _reward_terms(c_err, v_err, f_err, in_view, coll, action_sq[w], prm)
        for i in range(7):
            terms[i, w] = t[i]
        reward[w] = t[7]


@njit(cache=True, parallel=True)
def sense_worlds_parallel(chunks, worlds, *args):
    """:func:`sense_worlds` of every row of ``worlds``, in ``chunks`` contiguous runs over
    numba's threads (``prange``); ``args`` are :func:`sense_worlds`' from ``anonymous``
    on. Each world's result depends only on its own rows, whichever thread runs it."""
    k = worlds.shape[0]
    for i in prange(chunks):
        sense_worlds(i * k // chunks, (i + 1) * k // chunks, worlds, *args)


@njit(cache=True)
def sense_one_drawn(fns, bitgens, p_d, clutter_rate, proj, proj_out, noise, worlds, anonymous,
                    points, positions, cam_pos, rot, omega, circles, kind, collisions_in,
                    steps, action_sq, attitude, wheel_angles, enc_last, wheel_geom, odo,
                    odo_inc, wheel_inc, *tail):  # fmt: skip
    """One world's frame with per-world noise in one call: the projection
    (:func:`~uavugv_env.sim.kernels.project_serial` into ``proj_out``, with ``proj`` =
    (f, c_u, c_v, W, H)), the world's draws from its generator
    (:func:`~uavugv_env.sim._generator_kernels.draw_frames`, into ``noise`` = (hit,
    pixel, counts, sonar, imu, gyro, encoders), the caller holding the generator's
    lock), then :func:`sense_worlds` (``tail``: its arguments from ``cam`` on). The
    same calls as the env core's separate ones, so the same numbers; returns the
    draws' ``(clutter, keys)``."""
    feats, depths, pix, vis, canon, vis_c = proj_out
    hit, pixel, counts, sonar, imu, gyro, enc = noise
    project_serial(points, cam_pos, rot, proj[0], proj[1], proj[2], proj[3], proj[4], feats,
                   depths, pix, vis, canon, vis_c)  # fmt: skip
    clutter, keys = draw_frames(fns, bitgens, points.shape[1], vis_c, p_d, clutter_rate, hit,
                                pixel, counts, sonar, imu, gyro, enc)  # fmt: skip
    sense_worlds(0, 1, worlds, anonymous, points, positions, cam_pos, rot, omega, circles,
                 kind, collisions_in, steps, action_sq, hit, pixel, keys, clutter, counts,
                 sonar, gyro, imu, attitude, wheel_angles, enc_last, enc, wheel_geom, odo,
                 odo_inc, wheel_inc, *tail)  # fmt: skip
    return clutter, keys


@njit(cache=True)
def sense_one_batched(key, frames, clutter_rate, permute, normals, noise, worlds, anonymous,
                      points, positions, cam_pos, rot, omega, circles, kind, collisions_in,
                      steps, action_sq, attitude, wheel_angles, enc_last, wheel_geom, odo,
                      odo_inc, wheel_inc, *tail):  # fmt: skip
    """One world's frame with the batch's noise in one call: the stream's next frame of
    the world (:func:`~uavugv_env.sim._noise_kernels.draw_frames_serial`, its normals
    into the (1, 4N + 7) scratch ``normals``, then copied into ``noise`` = (hit, pixel,
    counts, sonar, imu, gyro, encoders) as :func:`~uavugv_env.sim.batch.split_normals`
    splits them), then :func:`sense_worlds` (``tail``: its arguments from ``cam`` on).
    The same calls as the env core's separate ones, so the same numbers."""
    hit, pixel, counts, sonar, imu, gyro, enc = noise
    clutter, keys = draw_frames_serial(key, worlds, frames, clutter_rate, permute, hit, normals,
                                       counts)  # fmt: skip
    n = hit.shape[1]
    for k in range(n):
        for i in range(2):
            pixel[0, k, i] = normals[0, 2 * k + i]
            enc[0, k, i] = normals[0, 2 * n + 2 * k + i]
    sonar[0] = normals[0, 4 * n]
    for i in range(3):
        imu[0, i] = normals[0, 4 * n + 1 + i]
        gyro[0, i] = normals[0, 4 * n + 4 + i]
    sense_worlds(0, 1, worlds, anonymous, points, positions, cam_pos, rot, omega, circles,
                 kind, collisions_in, steps, action_sq, hit, pixel, keys, clutter, counts,
                 sonar, gyro, imu, attitude, wheel_angles, enc_last, enc, wheel_geom, odo,
                 odo_inc, wheel_inc, *tail)  # fmt: skip
