"""The numpy sensing of B worlds that the compiled kernels replace: their test oracles.

Readable definitions, whole-batch numpy, from the same inputs as the kernels of
:mod:`uavugv_env.sim.kernels` (``tests/sim/test_kernels.py`` compares them): the level
camera's projection (:func:`level_features`), the anonymous detector (:func:`detect`) and
its tagged variant (:func:`tagged_features`) from a frame's drawn noise
(:class:`~uavugv_env.sim.batch.FrameNoise`), and the odometry (:func:`odometry_step`).
"""

from __future__ import annotations

import numpy as np

from uavugv_env.sim.batch import BatchDetections, FrameNoise, gather_rows
from uavugv_env.sim.config import CameraConfig, UGVConfig
from uavugv_env.sim.geometry import wrap_angle


def row_count(mask) -> np.ndarray:
    """Number of True entries per row of a (B, N) mask, int64."""
    return np.einsum("bn->b", mask, dtype=np.int64, casting="unsafe")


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
