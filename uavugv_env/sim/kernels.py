"""Compiled (numba) kernels for one frame of B worlds' sensing, observations and reward.

Each public function here computes what a readable numpy function computes (named in its
docstring: the oracle of ``tests/sim/test_kernels.py``; those marked *reference* live in
``tests/sim/_batch_reference.py``), from the same inputs, in one pass over the worlds
without the numpy path's temporaries:

- :func:`project_ground`: projection of ground points through a general (tilted) camera
  per world, depths, pixels, the in-view mask and the canonical order of the draws
  (``PinholeCamera.project`` / ``in_view``, the reference ``level_features``,
  :func:`~.batch.canonical_order`, :func:`~.batch.gather_rows`), fused;
- :func:`detect_anonymous` and :func:`detect_tagged`: the detector from pre-drawn noise
  (the references ``detect`` and ``tagged_features``). The noise *draws* stay in
  numpy (:func:`~.batch.draw_noise_batched` / :func:`~.batch.draw_noise_per_world`), so
  the random streams are those of the numpy path;
- :func:`task_errors`: the σ/γ task errors from features and a validity mask (the
  env's ``_task_errors``);
- :func:`evaluate_frame`: the ground-truth metrics (centroid error, variance error,
  formation error, in-view count, smallest pair distance) and the reward's terms and sum
  (the vector env's ``_evaluate`` with :func:`~uavugv_env.envs.reward.reward_terms`),
  fused; :func:`reward_params` packs its constants from an env config;
- :func:`relative_ground_positions`
  (:func:`~uavugv_env.envs.modes.relative_ground_positions`), :func:`odometry_step` (the
  reference ``odometry_step``) and :func:`encoder_odometry` (encoder reading and odometry
  of the vector env's ``_sense``, fused).

Conventions. Arrays are plain numpy arrays with a leading batch axis B: float64 for
values, bool for masks, int64 for indices and counts. Every function takes optional
``out`` arrays (written in place and returned; allocated when ``None``) so that a caller
can keep its buffers. Inputs are not validated (this is the hot path: the callers check
their state once, upstream); shapes are as documented. Units: metres, radians, pixels
(px) and normalized image coordinates (features, ``(pixel - principal point) / f``).

Each kernel exists as a serial and a parallel (``prange`` over the worlds) variant; a
call runs the parallel one for at least :data:`PARALLEL_MIN_WORLDS` worlds when more than
one thread is asked for (:mod:`uavugv_env.sim.threads`, which it applies to numba). A serial
kernel takes tens of microseconds per thousand worlds, so threads pay only for large
batches on free cores: on a loaded machine, GNU OpenMP (numba's default threading layer
where it is installed) spin-waits its workers after each parallel region, and a frame of
seven parallel kernels at B = 1024 took 20× *longer* than the serial ones (2 cores, load
5); with ``OMP_WAIT_POLICY=PASSIVE`` or ``NUMBA_THREADING_LAYER=workqueue`` the parallel
projection gained 1.3–1.6× at B = 4096–16384, N = 16 on the same machine. Hence the
default threshold (8192 worlds); lower it (``kernels.PARALLEL_MIN_WORLDS = ...``) on a
machine with free cores.

No ``fastmath``: the results match the numpy functions to rounding (sums run in another
order than numpy's ``einsum``, and libm's sin/cos may differ from numpy's in the last
bit; the projection, the detector and the pair distances are bit-identical). The
simulator's own cosines and sines (the camera rotations, the UAV state's yaw, the
odometry headings) are taken with :func:`cos` and :func:`sin`, libm's through numba, in
numpy code and in compiled code alike: numpy may use SIMD versions of its own on some
CPUs, which would part the two paths in the last bit.

Noise dtype: the kernels take the standard normals as float32 or float64 and round
their product with a standard deviation in that dtype, as numpy multiplies a float32
array by a Python float in float32 (the standard deviation is cast to the noise array's
dtype); both noise modes now draw float64.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange, vectorize

from . import threads

__all__ = [
    "PARALLEL_MIN_WORLDS",
    "add_one",
    "clip_unit_finite",
    "cos",
    "count_step",
    "pairwise_sum",
    "scale_actions",
    "sin",
    "REWARD_PARAMS",
    "detect_anonymous",
    "detect_tagged",
    "encoder_odometry",
    "evaluate_frame",
    "odometry_step",
    "project_ground",
    "relative_ground_positions",
    "reward_params",
    "task_errors",
]


@vectorize(["float64(float64)"], cache=True)
def _cos(x):
    return math.cos(x)


@vectorize(["float64(float64)"], cache=True)
def _sin(x):
    return math.sin(x)


#: libm's cosine and sine as numpy ufuncs (numba's compilations, without the Python-level
#: dispatch of its DUFunc wrapper): the one cosine and sine of the numpy and compiled paths.
cos, sin = _cos.ufunc, _sin.ufunc


#: Worlds from which a call runs the parallel variant of a kernel (module docstring).
PARALLEL_MIN_WORLDS = 8192

#: The layout of :func:`reward_params`' array (the constants of :func:`evaluate_frame`).
REWARD_PARAMS = (
    "sigma_d_u",  # desired centroid, normalized (2)
    "sigma_d_v",
    "gamma_d",  # desired variance, normalized²
    "focal_px",
    "focal_px2",  # f**2
    "half_r2",  # 0.5 R² (m²), R the formation radius
    "num_ugvs",
    "diag_px",  # hypot(W/2, H/2)
    "variance_target_px2",
    "w_centroid",
    "w_variance",
    "w_formation",
    "w_in_view",
    "w_collision",
    "w_effort",
    "w_alive",
    "formation_cap_m2",  # formation error at which the formation term saturates
)
_P = {name: i for i, name in enumerate(REWARD_PARAMS)}


def _parallel(b: int) -> bool:
    """Whether a call over b worlds runs the parallel variant: b large enough and more
    than one thread asked for (:mod:`uavugv_env.sim.threads`, applied to numba)."""
    if b < PARALLEL_MIN_WORLDS or threads.get_num_threads() < 2:
        return False
    threads.apply_to_numba()
    return True


def _variants(factory):
    """``(serial, parallel)`` compilations of a kernel written once as ``factory(loop)``:
    its world loop is ``loop(B)``, ``range`` or ``prange``. (Two closures, not one
    function compiled twice: numba's cache tells them apart by their closure cells, and
    a per-world helper function called from two drivers cost ~0.4 µs a world in argument
    passing.)"""
    return njit(cache=True)(factory(range)), njit(cache=True, parallel=True)(factory(prange))


@njit(cache=True)
def clip_unit_finite(a) -> bool:
    """Clip the C-contiguous float64 array ``a`` to [-1, 1] in place if every entry is
    finite (``np.clip``'s values) and return True; return False, ``a`` untouched, if
    one is not. (One compiled pass for the actions' check: numpy's ``isfinite``,
    ``all`` and two clipping ufuncs cost ~3 µs for a team's action.)"""
    flat = a.reshape(a.size)
    for x in flat:
        if not math.isfinite(x):
            return False
    for i in range(flat.size):
        x = flat[i]
        flat[i] = 1.0 if x > 1.0 else (-1.0 if x < -1.0 else x)
    return True


@njit(cache=True)
def _pairwise_block(x, lo, n):
    """numpy's pairwise sum of ``x[lo:lo + n]`` for n <= 128: a plain sum from 0 below 8
    terms, else eight accumulators, combined as a tree, then the tail."""
    if n < 8:
        res = 0.0
        for i in range(lo, lo + n):
            res += x[i]
        return res
    r0, r1, r2, r3 = x[lo], x[lo + 1], x[lo + 2], x[lo + 3]
    r4, r5, r6, r7 = x[lo + 4], x[lo + 5], x[lo + 6], x[lo + 7]
    i = lo + 8
    end = lo + n - n % 8
    while i < end:
        r0 += x[i]
        r1 += x[i + 1]
        r2 += x[i + 2]
        r3 += x[i + 3]
        r4 += x[i + 4]
        r5 += x[i + 5]
        r6 += x[i + 6]
        r7 += x[i + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    for j in range(i, lo + n):
        res += x[j]
    return res


@njit(cache=True)
def pairwise_sum(x):
    """``np.add.reduce(x)`` of a 1-D float64 array, the same bits: numpy's pairwise
    summation (blocks of up to 128 terms, :func:`_pairwise_block`; above, the sum of
    the two halves, the first a multiple of 8 long), here without recursion (numba
    cannot cache recursive functions): a stack of the nodes still to add."""
    n = x.shape[0]
    if n <= 128:  # (0.0 + : numpy adds the sum to its +0 identity, so -0 sums give +0)
        return 0.0 + _pairwise_block(x, 0, n)
    task_lo = np.empty(192, np.int64)  # depth <= 60 for any int64 length
    task_n = np.empty(192, np.int64)  # -1: add the last two values
    vals = np.empty(64)
    top, nv = 1, 0
    task_lo[0], task_n[0] = 0, n
    while top > 0:
        top -= 1
        lo, m = task_lo[top], task_n[top]
        if m < 0:
            nv -= 1
            vals[nv - 1] += vals[nv]
        elif m <= 128:
            vals[nv] = _pairwise_block(x, lo, m)
            nv += 1
        else:
            m2 = m // 2
            m2 -= m2 % 8
            task_n[top] = -1  # after both halves
            task_lo[top + 1], task_n[top + 1] = lo + m2, m - m2  # the second half
            task_lo[top + 2], task_n[top + 2] = lo, m2  # the first half, done first
            top += 3
    return 0.0 + vals[0]


@njit(cache=True)
def scale_actions(actions, scale, uav_out, ugv_out) -> None:
    """The commands of actions (B, 3 + 2N), in place: ``uav_out`` (B, 3) the first three
    entries times ``scale[:3]``, ``ugv_out`` (B, N, 2) the rest times ``scale[3:]`` as
    (x, y) pairs (the products of ``actions * scale``, bit for bit)."""
    b, n = actions.shape[0], ugv_out.shape[1]
    if (
        actions.shape[1] != 3 + 2 * n
        or scale.shape[0] != actions.shape[1]
        or uav_out.shape[0] != b
        or uav_out.shape[1] != 3
        or ugv_out.shape[0] != b
        or ugv_out.shape[2] != 2
    ):
        raise ValueError("scale_actions: the shapes do not match (B, 3 + 2N) actions")
    for w in range(b):
        for i in range(3):
            uav_out[w, i] = actions[w, i] * scale[i]
        for k in range(n):
            for i in range(2):
                j = 3 + 2 * k + i
                ugv_out[w, k, i] = actions[w, j] * scale[j]


@njit(cache=True)
def add_one(counts, worlds) -> None:
    """``counts[worlds] += 1`` in place (``worlds`` distinct): one compiled call, a
    quarter of numpy's in-place add on a few worlds."""
    for w in worlds:
        counts[w] += 1


@njit(cache=True)
def count_step(actions, worlds, collisions, steps, action_sq, total_collisions) -> None:
    """The env core's per-step counters of the worlds ``worlds``, in place: ``steps``
    + 1, ``action_sq`` the mean squared action (``np.mean(a ** 2, axis=1)``'s bits:
    numpy's pairwise sum, :func:`pairwise_sum`) and
    ``total_collisions`` + the step's contacts (``collisions`` (B, 3)).

    ``actions`` (B, D) C-contiguous float64 (only the rows of ``worlds`` are read)."""
    d = actions.shape[1]
    sq = np.empty(d)
    for w in worlds:
        steps[w] += 1
        for i in range(d):
            sq[i] = actions[w, i] * actions[w, i]
        action_sq[w] = pairwise_sum(sq) / d
        total_collisions[w] += collisions[w, 0] + collisions[w, 1] + collisions[w, 2]


def _out(out, shape, dtype):
    if out is None:
        return np.empty(shape, dtype=dtype)
    return out


# --------------------------------------------------------------------------------------
# Projection, visibility and the canonical order
# --------------------------------------------------------------------------------------
@njit(cache=True)
def _lt(a, b):
    """numpy's sort order for floats: ``a < b`` with NaN after every number."""
    return a < b or (b != b and a == a)


def _project_kernel(loop):
    def kernel(
        points, cam_pos, rot, f, cu, cv, width, height, feats, depths, pix, vis, canon, vis_c
    ):
        for b in loop(points.shape[0]):
            n = points.shape[1]
            cx, cy, cz = cam_pos[b, 0], cam_pos[b, 1], cam_pos[b, 2]
            for k in range(n):
                dx = points[b, k, 0] - cx
                dy = points[b, k, 1] - cy
                dz = 0.0 - cz
                # x^c = R_cᵀ (x - x_c): column j of R_c dotted with the offset.
                x0 = rot[b, 0, 0] * dx + rot[b, 1, 0] * dy + rot[b, 2, 0] * dz
                x1 = rot[b, 0, 1] * dx + rot[b, 1, 1] * dy + rot[b, 2, 1] * dz
                z = rot[b, 0, 2] * dx + rot[b, 1, 2] * dy + rot[b, 2, 2] * dz
                depths[b, k] = z
                if z > 0.0:
                    s0 = x0 / z
                    s1 = x1 / z
                else:
                    s0 = np.nan
                    s1 = np.nan
                feats[b, k, 0] = s0
                feats[b, k, 1] = s1
                u = s0 * f + cu
                v = s1 * f + cv
                pix[b, k, 0] = u
                pix[b, k, 1] = v
                vis[b, k] = z > 0.0 and u >= 0.0 and u <= width and v >= 0.0 and v <= height
            # Canonical order: by u, then v, then index (numpy's stable lexsort; NaN last).
            for k in range(n):
                canon[b, k] = k
            for i in range(1, n):
                key = canon[b, i]
                ku, kv = pix[b, key, 0], pix[b, key, 1]
                j = i - 1
                while j >= 0:
                    o = canon[b, j]
                    ou, ov = pix[b, o, 0], pix[b, o, 1]
                    if _lt(ku, ou) or (not _lt(ou, ku) and _lt(kv, ov)):
                        canon[b, j + 1] = o
                        j -= 1
                    else:
                        break
                canon[b, j + 1] = key
            for k in range(n):
                vis_c[b, k] = vis[b, canon[b, k]]

    return kernel


_project = _variants(_project_kernel)
#: The serial projection kernel (:func:`project_ground`'s, called with its arguments).
project_serial = _project[0]


def project_ground(
    points, cam_pos, rot, focal_px, principal_point_px, width_px, height_px, out=None
):
    """Project B worlds' ground points through their cameras, with the in-view mask and
    the canonical order of the frame's draws.

    For world b, ``x^c = R_cᵀ (x - x_c)`` with ``x = (p, 0)``; the depth is ``z = x^c_3``,
    the normalized feature ``s = (x^c_1, x^c_2) / z`` (NaN for ``z <= 0``, as
    :meth:`PinholeCamera.project <uavugv_env.sim.camera.PinholeCamera.project>`), the
    pixel ``f s + (c_u, c_v)``; a point is in view when ``z > 0`` and its pixel lies in
    ``[0, W] × [0, H]``. The canonical order sorts each world's points by true pixel (u,
    then v, then index; NaN last): :func:`~.batch.canonical_order`. With a level camera
    (``R_c = camera_rotations(0, 0, ψ)``) the features are the reference ``level_features``'
    exactly (the depth is then the height).

    Args:
        points: (B, N, 2) ground points (m).
        cam_pos: (B, 3) camera positions (m).
        rot: (B, 3, 3) camera-to-world rotations ``R_c``
            (:func:`~.batch.camera_rotations`).
        focal_px, principal_point_px, width_px, height_px: the intrinsics (px).
        out: ``None`` or the tuple of the six outputs below, to fill.

    Returns:
        ``(features (B, N, 2), depths (B, N) m, pixels (B, N, 2) px, visible (B, N) bool,
        canonical (B, N) int64, visible_canonical (B, N) bool)``, where
        ``visible_canonical[b, j] = visible[b, canonical[b, j]]``
        (:func:`~.batch.gather_rows`, the mask the noise draws take).
    """
    b, n = points.shape[:2]
    if out is None:
        out = (
            np.empty((b, n, 2)),
            np.empty((b, n)),
            np.empty((b, n, 2)),
            np.empty((b, n), dtype=np.bool_),
            np.empty((b, n), dtype=np.int64),
            np.empty((b, n), dtype=np.bool_),
        )
    cu, cv = principal_point_px
    run = _project[_parallel(b)]
    run(
        points,
        cam_pos,
        rot,
        float(focal_px),
        float(cu),
        float(cv),
        float(width_px),
        float(height_px),
        *out,
    )
    return out


# --------------------------------------------------------------------------------------
# Detector
# --------------------------------------------------------------------------------------
def _detect_kernel(loop):
    def kernel(
        pixels,
        canonical,
        keys,
        noise,
        std,
        clutter,
        width,
        height,
        f,
        cu,
        cv,
        out_pix,
        out_feat,
        out_src,
        out_count,
        out_valid,
        order,
    ):
        for b in loop(pixels.shape[0]):
            n = canonical.shape[1]
            c_max = clutter.shape[1]
            width_all = n + c_max
            # order[b]: the candidates sorted by key (stable insertion sort; inf = not detected).
            for j in range(width_all):
                order[b, j] = j
            for i in range(1, width_all):
                key = order[b, i]
                kk = keys[b, key]
                j = i - 1
                while j >= 0 and kk < keys[b, order[b, j]]:
                    order[b, j + 1] = order[b, j]
                    j -= 1
                order[b, j + 1] = key
            count = 0
            for j in range(width_all):
                e = order[b, j]
                if keys[b, e] < np.inf:
                    count += 1
                    if e < n:
                        src = canonical[b, e]
                        # numpy: the noise times the deviation in the noise's dtype, then added.
                        u = pixels[b, src, 0] + np.float64(noise[b, e, 0] * std)
                        v = pixels[b, src, 1] + np.float64(noise[b, e, 1] * std)
                    else:
                        src = -1
                        u = clutter[b, e - n, 0] * width
                        v = clutter[b, e - n, 1] * height
                    out_pix[b, j, 0] = u
                    out_pix[b, j, 1] = v
                    out_feat[b, j, 0] = (u - cu) / f
                    out_feat[b, j, 1] = (v - cv) / f
                    out_src[b, j] = src
                    out_valid[b, j] = True
                else:
                    out_pix[b, j, 0] = 0.0
                    out_pix[b, j, 1] = 0.0
                    out_feat[b, j, 0] = 0.0
                    out_feat[b, j, 1] = 0.0
                    out_src[b, j] = -1
                    out_valid[b, j] = False
            out_count[b] = count

    return kernel


_detect = _variants(_detect_kernel)


def detect_anonymous(
    pixels,
    canonical,
    keys,
    pixel_noise,
    clutter,
    pixel_noise_std_px,
    focal_px,
    principal_point_px,
    width_px,
    height_px,
    out=None,
):
    """The anonymous detector (the reference ``detect``) from a frame's drawn noise.

    The candidates are the N points in canonical order, each at its true pixel plus
    ``pixel_noise · σ_px``, then the C clutter slots at ``clutter · (W, H)``; the
    detections are the candidates with a finite key, sorted by key (ties in candidate
    order), packed at the front of each row; the rest is padding (zeros, source -1).

    Args:
        pixels: (B, N, 2) true pixels (px); canonical: (B, N) int64 canonical order.
        keys: (B, N + C) sort keys (``FrameNoise.keys``; inf: not a detection).
        pixel_noise: (B, N, 2) standard normals in canonical order (``FrameNoise.pixel``,
            float32 or float64: the product with σ_px is rounded in that dtype, as numpy).
        clutter: (B, C, 2) uniforms (``FrameNoise.clutter``).
        pixel_noise_std_px, focal_px, principal_point_px, width_px, height_px: the camera.
        out: ``None`` or ``(pixels, features, source, count, valid)`` to fill.

    Returns:
        ``(pixels (B, L, 2) px, features (B, L, 2) normalized, source (B, L) int64 (UGV
        index, -1 for clutter and padding), count (B,) int64, valid (B, L) bool)`` with
        ``L = N + C``: the fields of :class:`~.batch.BatchDetections`.
    """
    b, n = canonical.shape
    width_all = n + clutter.shape[1]
    if keys.shape[1] != width_all:
        raise ValueError(
            f"keys has width {keys.shape[1]}; expected N + C = {width_all} (a FrameNoise "
            "drawn with permute=False has no order: use detect_tagged)"
        )
    if out is None:
        out = (
            np.empty((b, width_all, 2)),
            np.empty((b, width_all, 2)),
            np.empty((b, width_all), dtype=np.int64),
            np.empty(b, dtype=np.int64),
            np.empty((b, width_all), dtype=np.bool_),
        )
    order = np.empty((b, width_all), dtype=np.int64)
    std = pixel_noise.dtype.type(pixel_noise_std_px)
    cu, cv = principal_point_px
    run = _detect[_parallel(b)]
    run(
        pixels,
        canonical,
        keys,
        pixel_noise,
        std,
        clutter,
        float(width_px),
        float(height_px),
        float(focal_px),
        float(cu),
        float(cv),
        *out,
        order,
    )
    return out


def _tagged_kernel(loop):
    def kernel(pixels, visible, canonical, hit, noise, std, p_d, f, cu, cv, feats, det):
        for b in loop(pixels.shape[0]):
            n = canonical.shape[1]
            for j in range(n):
                k = canonical[b, j]
                d = visible[b, k] and hit[b, j] < p_d
                det[b, k] = d
                if d:
                    u = pixels[b, k, 0] + np.float64(noise[b, j, 0] * std)
                    v = pixels[b, k, 1] + np.float64(noise[b, j, 1] * std)
                    feats[b, k, 0] = (u - cu) / f
                    feats[b, k, 1] = (v - cv) / f
                else:
                    feats[b, k, 0] = 0.0
                    feats[b, k, 1] = 0.0

    return kernel


_tagged = _variants(_tagged_kernel)


def detect_tagged(
    pixels,
    visible,
    canonical,
    hit,
    pixel_noise,
    pixel_noise_std_px,
    detection_prob,
    focal_px,
    principal_point_px,
    out=None,
):
    """Each point's detection in identity order (tagged robots; the reference ``tagged_features``).

    Point ``k = canonical[b, j]`` is detected when in view and ``hit[b, j] < p_d``; its
    feature is that of its true pixel plus ``pixel_noise[b, j] · σ_px`` (zero when not
    detected).

    Args:
        pixels: (B, N, 2) true pixels (px); visible: (B, N) bool in identity order;
        canonical: (B, N) int64; hit: (B, N) uniforms and pixel_noise: (B, N, 2)
        normals, both in canonical order (``FrameNoise.hit`` / ``.pixel``);
        pixel_noise_std_px, detection_prob, focal_px, principal_point_px: the camera.
        out: ``None`` or ``(features, detected)`` to fill.

    Returns:
        ``(features (B, N, 2) normalized, detected (B, N) bool)``.
    """
    b, n = canonical.shape
    if out is None:
        out = (np.empty((b, n, 2)), np.empty((b, n), dtype=np.bool_))
    std = pixel_noise.dtype.type(pixel_noise_std_px)
    cu, cv = principal_point_px
    run = _tagged[_parallel(b)]
    run(
        pixels,
        visible,
        canonical,
        hit,
        pixel_noise,
        std,
        float(detection_prob),
        float(focal_px),
        float(cu),
        float(cv),
        *out,
    )
    return out


# --------------------------------------------------------------------------------------
# Task errors
# --------------------------------------------------------------------------------------
def _task_kernel(loop):
    def kernel(feats, valid, sd0, sd1, gamma_d, f, hw, hh, out):
        for b in loop(feats.shape[0]):
            m = feats.shape[1]
            count = 0
            s0 = 0.0
            s1 = 0.0
            for j in range(m):
                if valid[b, j]:
                    count += 1
                    s0 += feats[b, j, 0]
                    s1 += feats[b, j, 1]
            if count == 0:
                out[b, 0] = 0.0
                out[b, 1] = 0.0
                out[b, 2] = 0.0
            else:
                s0 /= count
                s1 /= count
                sq = 0.0
                for j in range(m):
                    if valid[b, j]:
                        d0 = feats[b, j, 0] - s0
                        d1 = feats[b, j, 1] - s1
                        sq += d0 * d0 + d1 * d1
                gamma = 0.5 * sq / count
                out[b, 0] = (sd0 - s0) * f / hw
                out[b, 1] = (sd1 - s1) * f / hh
                out[b, 2] = (gamma_d - gamma) / gamma_d

    return kernel


_task = _variants(_task_kernel)


def task_errors(features, valid, sigma_d, gamma_d, focal_px, half_size_px, out=None):
    """The task errors (B, 3) of the valid features of each world.

    With ``σ`` the mean and ``γ = ½ mean |s - σ|²`` of the world's valid features:
    ``(e_σ f / (W/2, H/2), (γ_d - γ) / γ_d)``, i.e. the centroid error in image-normalized
    units and the relative variance error (``UavUgvCore._task_errors``); 0 for a world
    without a valid feature. Entries where ``valid`` is False are ignored (the numpy
    path requires them to be zero; here they may hold anything).

    Args:
        features: (B, M, 2) normalized features; valid: (B, M) bool.
        sigma_d: (σ_d,u, σ_d,v) the desired centroid; gamma_d: γ_d > 0.
        focal_px: f (px); half_size_px: (W/2, H/2) (px).
        out: ``None`` or a (B, 3) float64 array to fill.
    """
    b = features.shape[0]
    out = _out(out, (b, 3), np.float64)
    run = _task[_parallel(b)]
    run(
        features,
        valid,
        float(sigma_d[0]),
        float(sigma_d[1]),
        float(gamma_d),
        float(focal_px),
        float(half_size_px[0]),
        float(half_size_px[1]),
        out,
    )
    return out


# --------------------------------------------------------------------------------------
# Metrics and reward
# --------------------------------------------------------------------------------------
@njit(cache=True, inline="always")
def _min_pair_world(b, pts):
    """Smallest distance between two of world b's points ``pts[b]`` (N, 2) (m), exact;
    ``inf`` with fewer than two points (:func:`uavugv_env.control.separation.min_pair_distances`).
    A loop over the N(N-1)/2 pairs without any array."""
    n = pts.shape[1]
    best = np.inf
    for i in range(n):
        xi, yi = pts[b, i, 0], pts[b, i, 1]
        for j in range(i + 1, n):
            dx = xi - pts[b, j, 0]
            dy = yi - pts[b, j, 1]
            d2 = dx * dx + dy * dy
            if d2 < best:
                best = d2
    # sqrt is monotone and correctly rounded: sqrt(min d²) = min sqrt(d²).
    return math.sqrt(best)


def reward_params(config) -> np.ndarray:
    """The constants of :func:`evaluate_frame` from an env config (``EnvConfig``), in the
    order of :data:`REWARD_PARAMS` (float64)."""
    cfg = config
    w = cfg.reward_weights
    cam = cfg.sim.camera
    values = {
        "sigma_d_u": cfg.sigma_d[0],
        "sigma_d_v": cfg.sigma_d[1],
        "gamma_d": cfg.gamma_d,
        "focal_px": cam.focal_px,
        "focal_px2": cam.focal_px**2,
        "half_r2": 0.5 * cfg.formation_radius_m**2,
        "num_ugvs": cfg.num_ugvs,
        "diag_px": float(np.hypot(cam.width_px / 2.0, cam.height_px / 2.0)),
        "variance_target_px2": cfg.variance_target_px2,
        "w_centroid": w.centroid,
        "w_variance": w.variance,
        "w_formation": w.formation,
        "w_in_view": w.in_view,
        "w_collision": w.collision,
        "w_effort": w.effort,
        "w_alive": w.alive,
        "formation_cap_m2": cfg.formation_cap,
    }
    return np.array([float(values[k]) for k in REWARD_PARAMS])


@njit(cache=True, inline="always")
def _frame_errors(s, i, p, j, prm):
    """One world's (centroid error px, variance error px², formation error m²) from its
    true features ``s[i]`` (N, 2) (all N points) and ground points ``p[j]`` (N, 2);
    ``prm`` as :func:`reward_params` (shared by :func:`evaluate_frame` and the fused
    frame kernel; rows by index, not as views: a view is a reference count to keep, two
    atomic operations a world)."""
    n = s.shape[1]
    # Features' centroid and variance (all N points, in view or not).
    m0 = 0.0
    m1 = 0.0
    for k in range(n):
        m0 += s[i, k, 0]
        m1 += s[i, k, 1]
    m0 /= n
    m1 /= n
    sq = 0.0
    for k in range(n):
        d0 = s[i, k, 0] - m0
        d1 = s[i, k, 1] - m1
        sq += d0 * d0 + d1 * d1
    gamma = 0.5 * (sq / n)
    e0 = prm[0] - m0
    e1 = prm[1] - m1
    c_err = math.sqrt(e0 * e0 + e1 * e1) * prm[3]
    v_err = abs(prm[2] - gamma) * prm[4]
    # Formation: e_φ,k = ½R² - ½|p_k - p̄|², error sqrt(mean e_φ²).
    q0 = 0.0
    q1 = 0.0
    for k in range(n):
        q0 += p[j, k, 0]
        q1 += p[j, k, 1]
    q0 /= n
    q1 /= n
    ee = 0.0
    for k in range(n):
        d0 = p[j, k, 0] - q0
        d1 = p[j, k, 1] - q1
        e_phi = prm[5] - 0.5 * (d0 * d0 + d1 * d1)
        ee += e_phi * e_phi
    return c_err, v_err, math.sqrt(ee / n)


@njit(cache=True, inline="always")
def _reward_terms(c_err, v_err, f_err, in_view, collisions, action_sq, prm):
    """The reward's seven terms (envs.reward.reward_terms, in ``REWARD_TERMS`` order) and
    their sum, for one world."""
    t0 = -prm[9] * min(c_err / prm[7], 1.0)
    t1 = -prm[10] * min(v_err / prm[8], 1.0)
    t2 = -prm[11] * min(f_err / prm[16], 1.0)
    t3 = -prm[12] * (1.0 - in_view / prm[6])
    t4 = -prm[13] * collisions
    t5 = -prm[14] * action_sq
    t6 = prm[15] + 0.0 * action_sq
    return t0, t1, t2, t3, t4, t5, t6, 0.0 + t0 + t1 + t2 + t3 + t4 + t5 + t6


def _evaluate_kernel(loop):
    def kernel(
        s,
        vis,
        p,
        sep,
        collisions,
        action_sq,
        prm,
        centroid,
        variance,
        formation,
        in_fov,
        min_dist,
        terms,
        reward,
    ):
        for b in loop(s.shape[0]):
            n = s.shape[1]
            c_err, v_err, f_err = _frame_errors(s, b, p, b, prm)
            count = 0
            for k in range(n):
                if vis[b, k]:
                    count += 1
            centroid[b] = c_err
            variance[b] = v_err
            formation[b] = f_err
            in_fov[b] = count
            min_dist[b] = _min_pair_world(b, sep)
            t = _reward_terms(c_err, v_err, f_err, count, collisions[b], action_sq[b], prm)
            for j in range(7):
                terms[b, j] = t[j]
            reward[b] = t[7]

    return kernel


_evaluate = _variants(_evaluate_kernel)


def evaluate_frame(
    true_features, visible, points, separation_points, collisions, action_sq, params, out=None
):
    """The frame's ground-truth metrics and the reward's terms for B worlds, fused.

    Metrics (the env docstring's *Info*; the vector env's ``_evaluate``), with ``σ`` the
    mean and ``γ = ½ mean |s - σ|²`` of all N true features:

    - ``centroid_error_px = |σ_d - σ| f``; ``variance_error_px2 = |γ_d - γ| f²``;
    - ``formation_error_m2 = sqrt(mean_k (½R² - ½|p_k - p̄|²)²)`` over the ground points;
    - ``ugvs_in_fov``: the number of in-view points;
    - ``min_ugv_distance_m``: the smallest distance between two ``separation_points``.

    Reward terms (:func:`uavugv_env.envs.reward.reward_terms`, in the order of
    ``REWARD_TERMS``: centroid, variance, formation, in_view, collision, effort, alive)
    and their sum, the reward.

    Args:
        true_features: (B, N, 2) true normalized features (finite);
        visible: (B, N) bool in-view mask; points: (B, N, 2) the UGVs' ground points (m);
        separation_points: (B, N, 2) the points of the pair distance (the UGVs' centres,
            ``poses[..., :2]``; any strides);
        collisions: (B,) int64 contacts begun in the step (0 at a reset);
        action_sq: (B,) mean squared action;
        params: :func:`reward_params` of the env config.
        out: ``None`` or ``(centroid, variance, formation, in_fov, min_distance, terms,
            reward)``: (B,) float64 ×3, (B,) int64, (B,) float64, (B, 7) float64, (B,)
            float64, to fill.

    Returns:
        ``(centroid_error_px, variance_error_px2, formation_error_m2, ugvs_in_fov,
        min_ugv_distance_m, terms (B, 7), reward (B,))``.
    """
    b = true_features.shape[0]
    if out is None:
        out = (
            np.empty(b),
            np.empty(b),
            np.empty(b),
            np.empty(b, dtype=np.int64),
            np.empty(b),
            np.empty((b, 7)),
            np.empty(b),
        )
    run = _evaluate[_parallel(b)]
    run(true_features, visible, points, separation_points, collisions, action_sq, params, *out)
    return out


# --------------------------------------------------------------------------------------
# Relative positions, odometry
# --------------------------------------------------------------------------------------


def _relative_kernel(loop):
    def kernel(feats, visible, height, rot, out):
        for b in loop(feats.shape[0]):
            n = feats.shape[1]
            r00, r01, r02 = rot[b, 0, 0], rot[b, 0, 1], rot[b, 0, 2]
            r10, r11, r12 = rot[b, 1, 0], rot[b, 1, 1], rot[b, 1, 2]
            r20, r21, r22 = rot[b, 2, 0], rot[b, 2, 1], rot[b, 2, 2]
            h = height[b]
            cnt = 0
            c0 = 0.0
            c1 = 0.0
            for k in range(n):
                s0, s1 = feats[b, k, 0], feats[b, k, 1]
                down = r20 * s0 + r21 * s1 + r22
                if visible[b, k] and down < -1e-9:
                    z = -h / down
                    g0 = z * (r00 * s0 + r01 * s1 + r02)
                    g1 = z * (r10 * s0 + r11 * s1 + r12)
                    out[b, k, 0] = g0
                    out[b, k, 1] = g1
                    c0 += g0
                    c1 += g1
                    cnt += 1
            if cnt > 0:
                c0 /= cnt
                c1 /= cnt
            for k in range(n):
                down = r20 * feats[b, k, 0] + r21 * feats[b, k, 1] + r22
                if visible[b, k] and down < -1e-9:
                    out[b, k, 0] -= c0
                    out[b, k, 1] -= c1
                else:
                    out[b, k, 0] = 0.0
                    out[b, k, 1] = 0.0

    return kernel


_relative = _variants(_relative_kernel)


def relative_ground_positions(features, visible, height, rot, out=None):
    """``rel_position`` (B, N, 2): the back-projected ground points of the visible
    features minus their centroid, :func:`uavugv_env.envs.modes.relative_ground_positions`.

    Feature k of world b is back-projected from the camera at ``(0, 0, h_b)`` with
    ``R_c = rot[b]`` when ``visible[b, k]`` and its ray points down
    (``e3ᵀ R_c ŝ < -1e-9``); the others get 0 and are left out of the centroid.

    Args:
        features: (B, N, 2) normalized features (finite); visible: (B, N) bool;
        height: (B,) heights (m); rot: (B, 3, 3) camera rotations.
        out: ``None`` or a (B, N, 2) float64 array to fill.
    """
    b, n = features.shape[:2]
    out = _out(out, (b, n, 2), np.float64)
    run = _relative[_parallel(b)]
    run(features, visible, height, rot, out)
    return out


@njit(cache=True)
def _wrap(a):
    """:func:`~.geometry.wrap_angle` of a scalar: to [-π, π). ``(a + π) mod 2π`` without
    the C library's ``fmod`` where it is exact without it (``fmod(x, 2π) = x`` for
    ``|x| < 2π``; the remainder then adds 2π to a negative x, and is +0 at x = ±0), the
    same bits as numpy's ``remainder``."""
    x = a + np.pi
    two_pi = 2.0 * np.pi
    if 0.0 < x < two_pi:
        m = x
    elif -two_pi < x < 0.0:
        m = x + two_pi
    elif x == 0.0:
        m = 0.0
    else:
        m = x % two_pi
    out = m - np.pi
    if out >= np.pi:
        out -= two_pi
    return out


@njit(cache=True, inline="always")
def _odometry_world(b, poses, wheel, r, base, inc):
    """World b's dead-reckoning step, in place (:func:`odometry_step`'s docstring)."""
    for k in range(poses.shape[1]):
        d_right = wheel[b, k, 0] * r
        d_left = wheel[b, k, 1] * r
        ds = 0.5 * (d_right + d_left)
        dth = (d_right - d_left) / base
        half = 0.5 * dth
        i0 = ds * math.cos(half)
        i1 = ds * math.sin(half)
        th = poses[b, k, 2]
        c, s = math.cos(th), math.sin(th)
        poses[b, k, 0] += c * i0 - s * i1
        poses[b, k, 1] += s * i0 + c * i1
        poses[b, k, 2] = _wrap(th + dth)
        inc[b, k, 0] = i0
        inc[b, k, 1] = i1
        inc[b, k, 2] = dth


def _odometry_kernel(loop):
    def kernel(poses, wheel, r, base, inc):
        for b in loop(poses.shape[0]):
            _odometry_world(b, poses, wheel, r, base, inc)

    return kernel


_odometry = _variants(_odometry_kernel)


def odometry_step(poses, wheel_increments, wheel_radius_m, wheel_base_m, out=None):
    """Dead-reckon one frame for B worlds (the reference ``odometry_step``).

    With ``d = r_w Δφ`` per wheel: ``Δs = ½(d_R + d_L)``, ``Δθ = (d_R - d_L)/L``, the
    robot-frame increment ``(Δs cos ½Δθ, Δs sin ½Δθ, Δθ)``, rotated by the pose's θ and
    added; θ is wrapped to [-π, π).

    Args:
        poses: (B, N, 3) odometry poses (m, m, rad), updated in place.
        wheel_increments: (B, N, 2) (right, left) wheel increments (rad), any strides.
        wheel_radius_m, wheel_base_m: r_w and L (m).
        out: ``None`` or a (B, N, 3) float64 array for the increments.

    Returns:
        (B, N, 3) robot-frame increments (Δx, Δy, Δθ).
    """
    b, n = poses.shape[:2]
    inc = _out(out, (b, n, 3), np.float64)
    run = _odometry[_parallel(b)]
    run(poses, wheel_increments, float(wheel_radius_m), float(wheel_base_m), inc)
    return inc


def _encoder_kernel(loop):
    def kernel(angles, last, noise, std, poses, r, base, inc, wheel):
        for b in loop(angles.shape[0]):
            for k in range(poses.shape[1]):
                for w in range(2):
                    a = angles[b, k, w]
                    wheel[b, k, w] = (a - last[b, k, w]) + np.float64(noise[b, k, w] * std)
                    last[b, k, w] = a
            _odometry_world(b, poses, wheel, r, base, inc)

    return kernel


_encoder = _variants(_encoder_kernel)
#: The serial encoder kernel (:func:`encoder_odometry`'s, called with its arguments).
encoder_serial = _encoder[0]


def encoder_odometry(
    wheel_angles,
    last_angles,
    encoder_noise,
    encoder_noise_std_rad,
    poses,
    wheel_radius_m,
    wheel_base_m,
    out=None,
):
    """The encoders' noisy increments and one odometry step, fused (the vector env's
    ``_sense``): ``Δφ = (φ - φ_last) + noise · σ_enc``, then ``φ_last ← φ`` and
    :func:`odometry_step` with ``Δφ``.

    Args:
        wheel_angles: (B, N, 2) true wheel angles φ (rad).
        last_angles: (B, N, 2) the angles of the previous reading, updated in place.
        encoder_noise: (B, N, 2) standard normals (``FrameNoise.encoders``; float32 or
            float64, the product rounded in that dtype as numpy does).
        encoder_noise_std_rad: σ_enc (rad).
        poses: (B, N, 3) odometry poses, updated in place.
        wheel_radius_m, wheel_base_m: r_w and L (m).
        out: ``None`` or ``(increments (B, N, 3), wheel_increments (B, N, 2))`` to fill.

    Returns:
        ``(increments (B, N, 3) (Δx, Δy, Δθ), wheel_increments (B, N, 2) rad)``.
    """
    b, n = poses.shape[:2]
    if out is None:
        out = (np.empty((b, n, 3)), np.empty((b, n, 2)))
    std = encoder_noise.dtype.type(encoder_noise_std_rad)
    run = _encoder[_parallel(b)]
    run(
        wheel_angles,
        last_angles,
        encoder_noise,
        std,
        poses,
        float(wheel_radius_m),
        float(wheel_base_m),
        *out,
    )
    return out
