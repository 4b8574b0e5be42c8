"""Batched simulator pieces: B worlds' UAVs and sensors as arrays with a leading axis B.

The batched vector env (:mod:`uavugv_env.envs.vector`) runs B worlds with one numpy call
per quantity instead of B Python objects. This module holds the maths: the kinematic UAV
of eq. (1) (no attitude drift), camera rotations, projection, the anonymous detector,
sonar, IMU, wheel encoders and odometry, each the same model as the single-world class
it mirrors (:class:`~uavugv_env.sim.uav.KinematicUAV`,
:class:`~uavugv_env.sim.camera.PinholeCamera`, :mod:`uavugv_env.sim.sensors`).

Randomness is separated from the maths. :class:`FrameNoise` holds every random number one
frame needs, for B worlds; it is drawn either

- per world, from each world's own generator in exactly the order the single-world
  :meth:`Simulator.sense <uavugv_env.sim.simulator.Simulator.sense>` draws them
  (:func:`draw_noise_per_world`): world b then gives the same detections and readings as
  a single simulator with that generator, or
- for the whole batch from one generator (:func:`draw_noise_batched`): a few large draws,
  the fast choice at large B, where a world's stream then depends on the batch.

:func:`detect` turns the true pixels and a :class:`FrameNoise` into the batch's
detections, padded to a common length with a count per world.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .config import CameraConfig, SensorConfig, UAVConfig, UGVConfig

__all__ = [
    "BatchDetections",
    "FrameNoise",
    "camera_rotations",
    "detect",
    "draw_noise_batched",
    "draw_noise_per_world",
    "odometry_step",
    "project",
    "sonar_ranges",
    "uav_step",
]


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


def uav_step(position, velocity_cmd, dt: float, config: UAVConfig):
    """The kinematic UAV of eq. (1) for B worlds: saturate, integrate, keep the envelope.

    Args:
        position: (B, 3) positions (m); not modified.
        velocity_cmd: (B, 3) world-frame velocity commands (m/s).
        dt: step (s).
        config: limits (``max_speed_xy_mps``, ``max_speed_z_mps``, the altitude envelope).
    Returns:
        ``(new_position, applied_velocity)``, both (B, 3).
    """
    v = np.array(velocity_cmd, dtype=float, copy=True)
    speed = np.hypot(v[:, 0], v[:, 1])
    vmax = config.max_speed_xy_mps
    over = speed > vmax
    if over.any():
        v[over, :2] *= (vmax / speed[over])[:, None]
    np.clip(v[:, 2], -config.max_speed_z_mps, config.max_speed_z_mps, out=v[:, 2])
    z = position[:, 2]
    z_next = z + v[:, 2] * dt
    lo, hi = config.min_height_m, config.max_height_m
    below, above = z_next <= lo, z_next >= hi
    v[:, 2] = np.where(below, (lo - z) / dt, np.where(above, (hi - z) / dt, v[:, 2]))
    new = position + v * dt
    limit = below | above
    if limit.any():  # land exactly on the limit (no rounding drift)
        new[limit, 2] = np.clip(new[limit, 2], lo, hi)
    return new, v


def project(points, cam_pos, rot):
    """Camera-frame depths and normalized features of ground points, for B worlds.

    Args:
        points: (B, N, 2) ground points (z = 0).
        cam_pos: (B, 3) camera positions.
        rot: (B, 3, 3) camera-to-world rotations R_c.
    Returns:
        ``(features (B, N, 2), depths (B, N))``: ``x^c = R_cᵀ (x - x_c)``, ``s = x^c_xy / z``
        (NaN where the depth is not positive).
    """
    dx = points[..., 0] - cam_pos[:, None, 0]
    dy = points[..., 1] - cam_pos[:, None, 1]
    dz = -cam_pos[:, None, 2]
    # x^c_j = Σ_i d_i R_ij
    xc = [
        dx * rot[:, None, 0, j] + dy * rot[:, None, 1, j] + dz * rot[:, None, 2, j]
        for j in range(3)
    ]
    z = xc[2]
    with np.errstate(divide="ignore", invalid="ignore"):
        ok = z > 0
        s = np.stack([np.where(ok, xc[0] / z, np.nan), np.where(ok, xc[1] / z, np.nan)], axis=-1)
    return s, z


@dataclass
class FrameNoise:
    """Every random number one frame of sensing needs, for B worlds (module docstring).

    Attributes:
        hit: (B, N) uniforms for the detection draws, in each world's canonical order.
        pixel: (B, N, 2) standard normals for the pixel noise, canonical order.
        clutter: (B, C, 2) uniforms for the clutter positions (C the batch's maximum).
        clutter_count: (B,) clutter detections per world.
        order: (B, N + C) each world's permutation of its detections (the first
            ``count`` entries; the rest is the identity).
        sonar: (B,) standard normals; imu: (B, 3); gyro: (B, 3); encoders: (B, N, 2).
    """

    hit: np.ndarray
    pixel: np.ndarray
    clutter: np.ndarray
    clutter_count: np.ndarray
    order: np.ndarray
    sonar: np.ndarray
    imu: np.ndarray
    gyro: np.ndarray
    encoders: np.ndarray


def _detection_candidates(visible_canonical, hit_u, detection_prob):
    """Per world, the points that are detected, in canonical order: (B, N) bool."""
    return visible_canonical & (hit_u < detection_prob)


def draw_noise_per_world(
    gens, num_ugvs: int, visible_canonical, camera: CameraConfig
) -> FrameNoise:
    """One frame's noise drawn from each world's generator in the single simulator's order.

    ``gens`` holds B generators; ``visible_canonical`` (B, N) says which points are in the
    image, in each world's canonical order (the permutation's length depends on it).
    """
    b_count, n = len(gens), num_ugvs
    hit = np.empty((b_count, n))
    pixel = np.empty((b_count, n, 2))
    counts = np.zeros(b_count, dtype=np.int64)
    clutter_lists = []
    perms = []
    sonar = np.empty(b_count)
    imu = np.empty((b_count, 3))
    gyro = np.empty((b_count, 3))
    enc = np.empty((b_count, n, 2))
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
        sonar[b] = g.standard_normal()
        imu[b] = g.standard_normal(3)
        gyro[b] = g.standard_normal(3)
        enc[b] = g.standard_normal((n, 2))
    c_max = int(counts.max()) if b_count else 0
    clutter = np.zeros((b_count, c_max, 2))
    order = np.broadcast_to(np.arange(n + c_max), (b_count, n + c_max)).copy()
    for b in range(b_count):
        if counts[b]:
            clutter[b, : counts[b]] = clutter_lists[b]
        order[b, : perms[b].shape[0]] = perms[b]
    return FrameNoise(hit, pixel, clutter, counts, order, sonar, imu, gyro, enc)


def draw_noise_batched(
    rng: np.random.Generator, batch: int, num_ugvs: int, visible_canonical, camera: CameraConfig
) -> FrameNoise:
    """One frame's noise for the whole batch from one generator, in a few large draws."""
    n = num_ugvs
    hit = rng.random((batch, n))
    pixel = rng.standard_normal((batch, n, 2))
    lam = camera.clutter_rate
    counts = rng.poisson(lam, batch) if lam > 0 else np.zeros(batch, dtype=np.int64)
    c_max = int(counts.max()) if batch else 0
    clutter = rng.random((batch, c_max, 2))
    total = (
        np.count_nonzero(
            _detection_candidates(visible_canonical, hit, camera.detection_prob), axis=1
        )
        + counts
    )
    keys = rng.random((batch, n + c_max))
    keys[np.arange(n + c_max)[None, :] >= total[:, None]] = 2.0  # padding keeps its place
    order = np.argsort(keys, axis=1, kind="stable")
    sonar = rng.standard_normal(batch)
    imu = rng.standard_normal((batch, 3))
    gyro = rng.standard_normal((batch, 3))
    enc = rng.standard_normal((batch, n, 2))
    return FrameNoise(hit, pixel, clutter, counts, order, sonar, imu, gyro, enc)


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


def detect(pixels, visible, canonical, noise: FrameNoise, camera: CameraConfig) -> BatchDetections:
    """The detector of :meth:`PinholeCamera.detect_projected` for B worlds.

    Args:
        pixels: (B, N, 2) true pixels; visible: (B, N) in-image mask; canonical: (B, N)
            from :func:`canonical_order`; noise: the frame's noise; camera: its config.
    """
    b_count, n = visible.shape
    vis_c = np.take_along_axis(visible, canonical, axis=1)
    det_c = _detection_candidates(vis_c, noise.hit, camera.detection_prob)
    pix_c = np.take_along_axis(pixels, canonical[..., None], axis=1)
    c_max = noise.clutter.shape[1]
    cand = np.empty((b_count, n + c_max, 2))
    cand[:, :n] = pix_c + noise.pixel * camera.pixel_noise_std_px
    cand[:, n:] = noise.clutter * np.array([camera.width_px, camera.height_px], dtype=float)
    valid = np.empty((b_count, n + c_max), dtype=bool)
    valid[:, :n] = det_c
    valid[:, n:] = np.arange(c_max)[None, :] < noise.clutter_count[:, None]
    src = np.empty((b_count, n + c_max), dtype=np.int64)
    src[:, :n] = canonical
    src[:, n:] = -1
    # Valid entries to the front, keeping their order; then each world's permutation.
    front = np.argsort(~valid, axis=1, kind="stable")
    idx = np.take_along_axis(front, noise.order, axis=1)
    count = valid.sum(axis=1)
    pix = np.take_along_axis(cand, idx[..., None], axis=1)
    src = np.take_along_axis(src, idx, axis=1)
    ok = np.arange(n + c_max)[None, :] < count[:, None]
    pix[~ok] = 0.0
    src[~ok] = -1
    cu, cv = camera.principal_point_px
    f = camera.focal_px
    feats = np.stack([(pix[..., 0] - cu) / f, (pix[..., 1] - cv) / f], axis=-1)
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


def odometry_step(poses, wheel_increments, ugv: UGVConfig):
    """Dead-reckon one frame for B worlds (:class:`~uavugv_env.sim.sensors.Odometry`).

    Args:
        poses: (B, N, 3) odometry poses, updated in place.
        wheel_increments: (B, N, 2) noisy (right, left) wheel increments (rad).
    Returns:
        (B, N, 3) robot-frame increments (Δx, Δy, Δθ).
    """
    d = wheel_increments * ugv.wheel_radius_m
    ds = 0.5 * (d[..., 0] + d[..., 1])
    dth = (d[..., 0] - d[..., 1]) / ugv.wheel_base_m
    inc = np.stack([ds * np.cos(0.5 * dth), ds * np.sin(0.5 * dth), dth], axis=-1)
    th = poses[..., 2]
    c, s = np.cos(th), np.sin(th)
    poses[..., 0] += c * inc[..., 0] - s * inc[..., 1]
    poses[..., 1] += s * inc[..., 0] + c * inc[..., 1]
    out = (th + inc[..., 2] + np.pi) % (2.0 * np.pi) - np.pi
    poses[..., 2] = np.where(out >= np.pi, out - 2.0 * np.pi, out)
    return inc
