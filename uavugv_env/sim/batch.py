"""The frame's randomness for B worlds, and the readable numpy sensing it feeds.

:class:`~uavugv_env.sim.world.World` draws every random number of a frame here and
hands it to the compiled kernels (:mod:`uavugv_env.sim.kernels`). :class:`FrameNoise`
holds the draws of B worlds; they are drawn either

- per world, from each world's own generator in one fixed order
  (:func:`draw_noise_per_world`: the detector's draws of :func:`draw_detector_noise`, then
  the sonar, the IMU and the encoders): world b then gives the same detections and
  readings as a one-world simulator with that generator, or
- for the whole batch from one generator (:func:`draw_noise_batched`): a few large draws,
  the fast choice at large B, where a world's stream then depends on the batch.

The numpy functions here are the readable definitions the kernels are tested against
(``tests/sim/test_kernels.py``): camera rotations, the level camera's projection, the
canonical order of the draws, the anonymous detector (:func:`detect`) and its tagged
variant, the sonar (:func:`sonar_ranges`, which the simulator runs), the IMU
(:func:`imu_readings`, likewise) and the odometry.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .config import CameraConfig, SensorConfig, UGVConfig
from .geometry import wrap_angle

__all__ = [
    "BatchDetections",
    "FrameNoise",
    "camera_rotations",
    "canonical_order",
    "detect",
    "draw_detector_noise",
    "draw_noise_batched",
    "draw_noise_batched_raw",
    "draw_noise_per_world",
    "imu_readings",
    "gather_rows",
    "level_features",
    "odometry_step",
    "row_count",
    "row_sum",
    "scatter_rows",
    "sonar_ranges",
    "tagged_features",
]


def row_sum(x) -> np.ndarray:
    """Σ over axis 1 of (B, N, ...) floats: (B, ...). (einsum: several times faster than
    ``sum(axis=1)`` over a short middle axis.)"""
    return np.einsum("bn...->b...", x)


def row_count(mask) -> np.ndarray:
    """Number of True entries per row of a (B, N) mask, int64."""
    return np.einsum("bn->b", mask, dtype=np.int64, casting="unsafe")


def camera_rotations(roll, pitch, yaw) -> np.ndarray:
    """Camera-to-world rotations (..., 3, 3) of :func:`~uavugv_env.sim.geometry.camera_rotation`."""
    cr, sr = np.cos(roll), np.sin(roll)
    cp, sp = np.cos(pitch), np.sin(pitch)
    cy, sy = np.cos(yaw), np.sin(yaw)
    r = np.empty(np.shape(yaw) + (3, 3))
    # Rz(yaw) Ry(pitch) Rx(roll), then the camera's y and z columns negated.
    r[..., 0, 0] = cy * cp
    r[..., 0, 1] = -(cy * sp * sr - sy * cr)
    r[..., 0, 2] = -(cy * sp * cr + sy * sr)
    r[..., 1, 0] = sy * cp
    r[..., 1, 1] = -(sy * sp * sr + cy * cr)
    r[..., 1, 2] = -(sy * sp * cr - cy * sr)
    r[..., 2, 0] = -sp
    r[..., 2, 1] = -(cp * sr)
    r[..., 2, 2] = -(cp * cr)
    return r


def level_features(points, cam_pos, yaw_cos, yaw_sin) -> np.ndarray:
    """Normalized features (B, N, 2) of ground points seen by level cameras.

    With ``R_c = Rz(ψ) diag(1, -1, -1)`` (no roll or pitch), ``x^c = R_cᵀ (x - x_c)`` is
    ``(c dx + s dy, s dx - c dy, h)``: every ground point has the depth h, the height.

    Args:
        points: (B, N, 2) ground points; cam_pos: (B, 3) camera positions;
        yaw_cos, yaw_sin: (B,) cos ψ and sin ψ.
    """
    dx = points[..., 0] - cam_pos[:, None, 0]
    dy = points[..., 1] - cam_pos[:, None, 1]
    c, s = yaw_cos[:, None], yaw_sin[:, None]
    h = cam_pos[:, None, 2]
    out = np.empty(points.shape)
    np.divide(dx * c + dy * s, h, out=out[..., 0])
    np.divide(dx * s - dy * c, h, out=out[..., 1])
    return out


@dataclass
class FrameNoise:
    """Every random number one frame of sensing needs, for B worlds (module docstring).

    Attributes:
        hit: (B, N) uniforms for the detection draws, in each world's canonical order.
        pixel: (B, N, 2) standard normals for the pixel noise, canonical order.
        clutter: (B, C, 2) uniforms for the clutter positions (C the batch's maximum).
        clutter_count: (B,) clutter detections per world.
        keys: (B, N + C) sort keys of the candidate detections (the N points in
            canonical order, then the C clutter slots): sorted by key, the detections
            come out in the frame's random order; entries that are not detections get
            a key above every real one. Width 0 when drawn without the order
            (``draw_noise_batched(permute=False)``, for :func:`tagged_features`).
        sonar: (B,) standard normals; imu: (B, 3); gyro: (B, 3); encoders: (B, N, 2).
    """

    hit: np.ndarray
    pixel: np.ndarray
    clutter: np.ndarray
    clutter_count: np.ndarray
    keys: np.ndarray
    sonar: np.ndarray
    imu: np.ndarray
    gyro: np.ndarray
    encoders: np.ndarray


def draw_detector_noise(gens, num_ugvs: int, visible_canonical, camera: CameraConfig):
    """The detector's draws of one frame from each world's generator, in the detector's
    order: hit uniforms (N,), pixel normals (N, 2), the clutter count and positions, the
    permutation of the detections.

    ``gens`` holds K generators; ``visible_canonical`` (K, N) says which points are in the
    image, in each world's canonical order (the permutation's length depends on it).
    Returns ``(hit (K, N), pixel (K, N, 2), clutter (K, C, 2), clutter_count (K,),
    keys (K, N + C))`` as in :class:`FrameNoise`.
    """
    b_count, n = len(gens), num_ugvs
    hit = np.empty((b_count, n))
    pixel = np.empty((b_count, n, 2))
    counts = np.zeros(b_count, dtype=np.int64)
    clutter_lists = []
    perms = []
    lam, p_d = camera.clutter_rate, camera.detection_prob
    for b, g in enumerate(gens):
        hit[b] = g.random(n)
        pixel[b] = g.standard_normal((n, 2))
        detected = int(np.count_nonzero(visible_canonical[b] & (hit[b] < p_d)))
        if lam > 0:
            nc = int(g.poisson(lam))
            clutter_lists.append(g.random((nc, 2)))
            counts[b] = nc
        else:
            clutter_lists.append(None)
        perms.append(g.permutation(detected + int(counts[b])))
    c_max = int(counts.max()) if b_count else 0
    clutter = np.zeros((b_count, c_max, 2))
    valid = _candidates(visible_canonical, hit, p_d, counts, c_max)
    # The detector permutes the list of detections (points, then clutter): entry j of
    # that list lands at position inv[j], inv the inverse permutation.
    keys = np.full((b_count, n + c_max), np.inf)
    for b in range(b_count):
        if counts[b]:
            clutter[b, : counts[b]] = clutter_lists[b]
        inv = np.empty_like(perms[b])
        inv[perms[b]] = np.arange(perms[b].shape[0])
        keys[b, valid[b]] = inv
    return hit, pixel, clutter, counts, keys


def draw_noise_per_world(
    gens, num_ugvs: int, visible_canonical, camera: CameraConfig
) -> FrameNoise:
    """One frame's noise drawn from each world's generator, in the frame's order: the
    detector's draws (:func:`draw_detector_noise`), the sonar normal, the IMU's attitude (3)
    and gyro (3) normals, the encoder normals (N, 2).

    ``gens`` holds B generators; ``visible_canonical`` (B, N) as for the detector.
    """
    hit, pixel, clutter, counts, keys = draw_detector_noise(
        gens, num_ugvs, visible_canonical, camera
    )
    b_count, n = len(gens), num_ugvs
    sonar = np.empty(b_count)
    imu = np.empty((b_count, 3))
    gyro = np.empty((b_count, 3))
    enc = np.empty((b_count, n, 2))
    for b, g in enumerate(gens):  # each world's own stream: its order is what counts
        sonar[b] = g.standard_normal()
        imu[b] = g.standard_normal(3)
        gyro[b] = g.standard_normal(3)
        enc[b] = g.standard_normal((n, 2))
    return FrameNoise(hit, pixel, clutter, counts, keys, sonar, imu, gyro, enc)


def imu_readings(attitude, omega_c, attitude_noise, gyro_noise, sensors: SensorConfig):
    """Noisy IMU readings of K worlds: ``(attitude + n_a σ_a (yaw wrapped), ω_c + n_g σ_g)``.

    Args:
        attitude: (K, 3) true roll, pitch, yaw (rad); omega_c: (K, 3) body rates (rad/s).
        attitude_noise, gyro_noise: (K, 3) standard normals.
    """
    att = attitude + attitude_noise * sensors.imu_attitude_noise_std_rad
    att[:, 2] = wrap_angle(att[:, 2])
    return att, omega_c + gyro_noise * sensors.gyro_noise_std_radps


def _candidates(visible_canonical, hit, detection_prob, clutter_count, c_max: int):
    """(B, N + C): which candidate entries are detections (points, then clutter slots)."""
    b_count, n = hit.shape
    valid = np.empty((b_count, n + c_max), dtype=bool)
    np.less(hit, detection_prob, out=valid[:, :n])
    valid[:, :n] &= visible_canonical
    if c_max:
        valid[:, n:] = np.arange(c_max)[None, :] < clutter_count[:, None]
    return valid


def draw_noise_batched_raw(
    rng: np.random.Generator,
    batch: int,
    num_ugvs: int,
    camera: CameraConfig,
    permute: bool = True,
    out=None,
):
    """The draws of :func:`draw_noise_batched`, in its order, before the detection mask.

    Returns ``(hit (B, N), normals (B, 4N + 7) float32, clutter_count (B,), clutter (B, C,
    2), keys (B, N + C))``: ``normals`` holds the pixel noise (2N), the encoders' (2N), the
    sonar's (1), the IMU's (3) and the gyro's (3) normals; the keys are not yet set to inf
    where a candidate is not a detection (width 0 with ``permute=False``). ``out``:
    ``None`` or C-contiguous ``(hit, normals)`` arrays to draw into (the same numbers).
    """
    n = num_ugvs
    if out is None:
        hit = rng.random((batch, n))
        # Every normal of the frame in one float32 draw (twice as fast as float64; the
        # noise is scaled by standard deviations far above float32's resolution).
        normals = rng.standard_normal((batch, 4 * n + 7), dtype=np.float32)
    else:
        hit, normals = out
        rng.random(out=hit)
        rng.standard_normal(dtype=np.float32, out=normals)
    lam = camera.clutter_rate
    if lam > 0 and permute:
        counts = rng.poisson(lam, batch)
    else:
        counts = np.zeros(batch, dtype=np.int64)
    c_max = int(counts.max()) if batch else 0
    clutter = rng.random((batch, c_max, 2))
    keys = rng.random((batch, n + c_max)) if permute else np.zeros((batch, 0))
    return hit, normals, counts, clutter, keys


def draw_noise_batched(
    rng: np.random.Generator,
    batch: int,
    num_ugvs: int,
    visible_canonical,
    camera: CameraConfig,
    permute: bool = True,
) -> FrameNoise:
    """One frame's noise for the whole batch from one generator, in a few large draws
    (:func:`draw_noise_batched_raw`, then the keys of non-detections set to inf).

    ``permute=False`` skips the clutter and the random order (observations that keep
    only tagged detections, in identity order, do not depend on them).
    """
    n = num_ugvs
    hit, normals, counts, clutter, keys = draw_noise_batched_raw(rng, batch, n, camera, permute)
    pixel = normals[:, : 2 * n].reshape(batch, n, 2)
    enc = normals[:, 2 * n : 4 * n].reshape(batch, n, 2)
    sonar, imu, gyro = normals[:, 4 * n], normals[:, 4 * n + 1 : 4 * n + 4], normals[:, 4 * n + 4 :]
    if permute:
        valid = _candidates(visible_canonical, hit, camera.detection_prob, counts, clutter.shape[1])
        keys[~valid] = np.inf
    return FrameNoise(hit, pixel, clutter, counts, keys, sonar, imu, gyro, enc)


@dataclass
class BatchDetections:
    """The batch's anonymous detections, padded.

    Attributes:
        pixels: (B, L, 2) pixel coordinates; entries past ``count`` are padding (zeros).
        features: (B, L, 2) normalized features of the pixels (padding zeros).
        source: (B, L) the index of the UGV a detection comes from, -1 for clutter and
            padding (ground truth: observations must not use it in untagged modes).
        count: (B,) number of detections per world.
        valid: (B, L) ``index < count``.
    """

    pixels: np.ndarray
    features: np.ndarray
    source: np.ndarray
    count: np.ndarray
    valid: np.ndarray


def canonical_order(pixels) -> np.ndarray:
    """(B, N) each world's points sorted by true pixel (u, then v): the draws' order."""
    return np.lexsort((pixels[..., 1], pixels[..., 0]), axis=-1)


def gather_rows(values, index) -> np.ndarray:
    """``values[b, index[b, j]]`` for (B, N, ...) values and a (B, J) index (one gather)."""
    b_count, n = values.shape[:2]
    flat = index + (np.arange(b_count) * n)[:, None]
    return values.reshape((b_count * n,) + values.shape[2:])[flat]


def scatter_rows(values, index) -> np.ndarray:
    """The inverse of :func:`gather_rows`: ``out[b, index[b, j]] = values[b, j]``."""
    b_count, n = values.shape[:2]
    flat = (index + (np.arange(b_count) * n)[:, None]).ravel()
    out = np.empty((b_count * n,) + values.shape[2:], dtype=values.dtype)
    out[flat] = values.reshape((b_count * n,) + values.shape[2:])
    return out.reshape(values.shape)


def tagged_features(pixels, visible, canonical, noise: FrameNoise, camera: CameraConfig):
    """Each point's detection in identity order, for tagged robots: (features, detected).

    The detector's points with their noise, without the random order and the clutter
    (which a tagged observation discards): ``features`` (B, N, 2) is zero where a point
    was not detected.
    """
    hit = scatter_rows(noise.hit, canonical)
    detected = visible & (hit < camera.detection_prob)
    noisy = pixels + scatter_rows(noise.pixel, canonical) * camera.pixel_noise_std_px
    cu, cv = camera.principal_point_px
    f = camera.focal_px
    feats = np.empty(noisy.shape)
    np.subtract(noisy[..., 0], cu, out=feats[..., 0])
    np.subtract(noisy[..., 1], cv, out=feats[..., 1])
    feats /= f
    feats[~detected] = 0.0
    return feats, detected


def detect(pixels, canonical, noise: FrameNoise, camera: CameraConfig) -> BatchDetections:
    """The detector of :meth:`PinholeCamera.detect_projected` for B worlds.

    Args:
        pixels: (B, N, 2) true pixels; canonical: (B, N) from :func:`canonical_order`;
        noise: the frame's noise (its keys say which candidates are detections);
        camera: its config.
    """
    b_count, n = canonical.shape
    c_max = noise.clutter.shape[1]
    width = n + c_max
    cand = np.empty((b_count, width, 2))
    cand[:, :n] = gather_rows(pixels, canonical)
    cand[:, :n] += noise.pixel * camera.pixel_noise_std_px
    src = np.empty((b_count, width), dtype=np.int64)
    src[:, :n] = canonical
    if c_max:
        cand[:, n:] = noise.clutter * np.array([camera.width_px, camera.height_px], dtype=float)
        src[:, n:] = -1
    idx = np.argsort(noise.keys, axis=1, kind="stable")
    keys = np.take_along_axis(noise.keys, idx, axis=1)
    ok = keys < np.inf
    count = row_count(ok)
    pix = gather_rows(cand, idx)
    src = gather_rows(src, idx)
    pix[~ok] = 0.0
    src[~ok] = -1
    cu, cv = camera.principal_point_px
    f = camera.focal_px
    feats = np.empty_like(pix)
    np.subtract(pix[..., 0], cu, out=feats[..., 0])
    np.subtract(pix[..., 1], cv, out=feats[..., 1])
    feats /= f
    feats[~ok] = 0.0
    return BatchDetections(pix, feats, src, count, ok)


def sonar_ranges(height, cos_tilt, noise, sensors: SensorConfig):
    """Quantized noisy slant ranges (B,) and validity, as :meth:`Sonar.read` per world."""
    with np.errstate(divide="ignore"):
        r = np.where(cos_tilt > 1e-6, height / np.where(cos_tilt > 1e-6, cos_tilt, 1.0), np.inf)
    finite = np.isfinite(r)
    lo, hi = sensors.sonar_min_range_m, sensors.sonar_max_range_m
    valid = finite & (lo <= r) & (r <= hi)
    r = np.where(finite, r, hi) + noise * sensors.sonar_noise_std_m
    q = sensors.sonar_quantum_m
    if q > 0:
        r = np.round(r / q) * q
        lo, hi = np.ceil(lo / q - 1e-9) * q, np.floor(hi / q + 1e-9) * q
    return np.minimum(np.maximum(r, lo), hi), valid


def odometry_step(poses, wheel_increments, ugv: UGVConfig) -> np.ndarray:
    """Dead-reckon one frame for B worlds (:class:`~uavugv_env.sim.sensors.Odometry`).

    Args:
        poses: (B, N, 3) odometry poses, updated in place.
        wheel_increments: (B, N, 2) noisy (right, left) wheel increments (rad).
    Returns:
        (B, N, 3) robot-frame increments (Δx, Δy, Δθ).
    """
    r = ugv.wheel_radius_m
    d_right = wheel_increments[..., 0] * r
    d_left = wheel_increments[..., 1] * r
    inc = np.empty(poses.shape)
    ds = 0.5 * (d_right + d_left)
    dth = np.divide(d_right - d_left, ugv.wheel_base_m, out=inc[..., 2])
    half = 0.5 * dth
    np.multiply(ds, np.cos(half), out=inc[..., 0])
    np.multiply(ds, np.sin(half), out=inc[..., 1])
    th = poses[..., 2]
    c, s = np.cos(th), np.sin(th)
    poses[..., 0] += c * inc[..., 0] - s * inc[..., 1]
    poses[..., 1] += s * inc[..., 0] + c * inc[..., 1]
    poses[..., 2] = wrap_angle(th + dth)
    return inc
