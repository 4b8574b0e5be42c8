"""Calibrated pinhole camera looking down from the UAV, its image Jacobians and detector.

Frames and symbols follow design.md §2. The camera frame C has its origin at the focus,
z along the optical axis, x to image-right and y to image-down; ``R_c`` (3×3) rotates C
into the world frame W and ``x_c`` (3,) is the focus in W (metres). For a ground point
``x_k`` (z = 0):

    x_k^c = R_c^T (x_k - x_c)            point in C (m)
    z_k   = e3^T x_k^c                   depth (m), > 0 in front of the camera
    s_k   = (x_k^c[0], x_k^c[1]) / z_k   normalized image feature (dimensionless)
    u = f s_k1 + cu,  v = f s_k2 + cv    pixels

Its motion is ``ṡ_k = J_k^ω ω_c + J_k^c v_c + J_k^g v_g,k`` with ``v_c`` the UAV velocity
in W (m/s), ``ω_c`` the body rate in C (rad/s) and ``v_g,k`` the ground point's planar
velocity in W (m/s):

    L_k   = [[1, 0, -s_k1], [0, 1, -s_k2]]
    J_k^c = -(1/z_k) L_k R_c^T               (2×3)
    J_k^g = +(1/z_k) L_k R_c^T[:, :2]        (2×2)
    J_k^ω = [[s1 s2, -(1+s1²), s2], [1+s2², -s1 s2, -s1]]   (2×3)

Every function here is vectorized over robots: points are arrays of shape (N, 2) or
(N, 3), Jacobians come back stacked as (N, 2, 3) or (N, 2, 2).

Detections (:meth:`PinholeCamera.detect`) model an untagged detector: each UGV whose true
projection lies in the image is detected with probability ``detection_prob``; its pixel
gets zero-mean Gaussian noise of variance ``pixel_noise_var_px2`` on each axis (a noisy
pixel may fall slightly outside the image and is kept); a Poisson number of clutter
points with mean ``clutter_rate`` is drawn uniformly over the image; the list is then
shuffled, so its order carries no identity.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .config import CameraConfig

__all__ = ["Detections", "PinholeCamera", "image_jacobians", "image_moments"]


def _as_ground_points(points) -> np.ndarray:
    p = np.asarray(points, dtype=float)
    if p.ndim == 1:
        p = p[None, :]
    if p.ndim != 2 or p.shape[1] not in (2, 3):
        raise ValueError(f"points has shape {np.shape(points)}; expected (N, 2) or (N, 3)")
    if p.shape[1] == 2:
        p = np.concatenate([p, np.zeros((p.shape[0], 1))], axis=1)
    return p


def image_jacobians(features, depths, rot_c):
    """The image Jacobians of design.md §2 for N features.

    Args:
        features: (N, 2) normalized features ``s_k``.
        depths: (N,) depths ``z_k`` (m), positive.
        rot_c: (3, 3) camera-to-world rotation ``R_c``.

    Returns:
        ``(J_c, J_g, J_w)`` of shapes (N, 2, 3), (N, 2, 2), (N, 2, 3).
    """
    s = np.asarray(features, dtype=float)
    z = np.asarray(depths, dtype=float)
    rt = np.asarray(rot_c, dtype=float).T  # R_c^T
    s1, s2 = s[:, 0], s[:, 1]
    # L_k R_c^T = R_c^T[:2] - s_k ⊗ R_c^T[2]
    lrt = rt[None, :2, :] - s[:, :, None] * rt[None, 2:3, :]  # (N, 2, 3)
    inv_z = (1.0 / z)[:, None, None]
    j_c = -inv_z * lrt
    j_g = inv_z * lrt[:, :, :2]
    j_w = np.empty((s.shape[0], 2, 3))
    j_w[:, 0, 0] = s1 * s2
    j_w[:, 0, 1] = -(1.0 + s1 * s1)
    j_w[:, 0, 2] = s2
    j_w[:, 1, 0] = 1.0 + s2 * s2
    j_w[:, 1, 1] = -s1 * s2
    j_w[:, 1, 2] = -s1
    return j_c, j_g, j_w


@dataclass(frozen=True)
class Detections:
    """One frame of anonymous detections.

    Attributes:
        pixels: (M, 2) pixel coordinates (u, v), in random order.
        features: (M, 2) the same as normalized features ``((u - cu)/f, (v - cv)/f)``.
        source: (M,) ground truth for evaluation only: the index of the UGV each detection
            came from, or -1 for clutter. Policies and filters must not read it.
    """

    pixels: np.ndarray
    features: np.ndarray
    source: np.ndarray

    def __len__(self) -> int:
        return int(self.pixels.shape[0])


def image_moments(features, valid=None):
    """The image moments of the paper: centroid σ and variance γ of features, per world.

    ``σ = (1/m) Σ_k s_k`` and ``γ = (1/(2m)) Σ_k |s_k - σ|²`` over the m valid features of
    each world (normalized coordinates; design.md §2).

    Args:
        features: (K, L, 2) normalized features.
        valid: (K, L) bool mask of the features to use (None: all).

    Returns:
        ``(sigma (K, 2), gamma (K,), count (K,))``; a world without a valid feature gets
        σ = 0 and γ = 0 (its ``count`` is 0).

    >>> s = np.array([[[1.0, 0.0], [-1.0, 0.0], [5.0, 5.0]]])
    >>> sigma, gamma, count = image_moments(s, np.array([[True, True, False]]))
    >>> sigma.tolist(), gamma.tolist(), count.tolist()
    ([[0.0, 0.0]], [0.5], [2])
    """
    s = np.asarray(features, dtype=float)
    if valid is None:
        count = np.full(s.shape[0], s.shape[1], dtype=np.int64)
        total = s.sum(axis=1)
    else:
        valid = np.asarray(valid, dtype=bool)
        count = np.count_nonzero(valid, axis=1)
        s = np.where(valid[..., None], s, 0.0)
        total = s.sum(axis=1)
    safe = np.maximum(count, 1)
    sigma = total / safe[:, None]
    dev = s - sigma[:, None, :]
    sq = dev[..., 0] ** 2 + dev[..., 1] ** 2
    if valid is not None:
        sq = np.where(valid, sq, 0.0)
    gamma = 0.5 * sq.sum(axis=1) / safe
    return sigma, gamma, count


class PinholeCamera:
    """The calibrated down-looking camera of design.md §2.

    Args:
        config: intrinsics and detector settings (:class:`~uavugv_env.sim.config.CameraConfig`).
    """

    def __init__(self, config: CameraConfig | None = None) -> None:
        self.config = config if config is not None else CameraConfig()
        self.f = float(self.config.focal_px)
        self.cu, self.cv = self.config.principal_point_px
        self.width = int(self.config.width_px)
        self.height = int(self.config.height_px)

    # --- geometry -----------------------------------------------------------------
    def to_camera_frame(self, points, cam_pos, rot_c) -> np.ndarray:
        """Points in C, ``x^c = R_c^T (x - x_c)``: (N, 3) from (N, 2) or (N, 3) world points."""
        p = _as_ground_points(points)
        return (p - np.asarray(cam_pos, dtype=float)[None, :]) @ np.asarray(rot_c, dtype=float)

    def project(self, points, cam_pos, rot_c):
        """Normalized features and depths of world points.

        Returns ``(features (N, 2), depths (N,))``. Points behind the camera (depth <= 0)
        get NaN features; use :meth:`in_view` before using them.
        """
        xc = self.to_camera_frame(points, cam_pos, rot_c)
        z = xc[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            s = np.where(z[:, None] > 0, xc[:, :2] / z[:, None], np.nan)
        return s, z

    def features_to_pixels(self, features) -> np.ndarray:
        s = np.asarray(features, dtype=float)
        return np.stack([self.f * s[..., 0] + self.cu, self.f * s[..., 1] + self.cv], axis=-1)

    def pixels_to_features(self, pixels) -> np.ndarray:
        p = np.asarray(pixels, dtype=float)
        return np.stack([(p[..., 0] - self.cu) / self.f, (p[..., 1] - self.cv) / self.f], axis=-1)

    def project_pixels(self, points, cam_pos, rot_c) -> np.ndarray:
        """Pixel coordinates (N, 2) of world points (NaN behind the camera)."""
        s, _ = self.project(points, cam_pos, rot_c)
        return self.features_to_pixels(s)

    def pixels_in_image(self, pixels) -> np.ndarray:
        """Boolean mask of pixels inside the image rectangle [0, W] × [0, H]."""
        p = np.asarray(pixels, dtype=float)
        with np.errstate(invalid="ignore"):
            return (
                (p[..., 0] >= 0.0)
                & (p[..., 0] <= self.width)
                & (p[..., 1] >= 0.0)
                & (p[..., 1] <= self.height)
            )

    def in_view(self, points, cam_pos, rot_c) -> np.ndarray:
        """Boolean mask (N,): in front of the camera and projecting inside the image."""
        s, z = self.project(points, cam_pos, rot_c)
        return (z > 0) & self.pixels_in_image(self.features_to_pixels(s))

    def ground_depths(self, features, height_m: float, rot_c) -> np.ndarray:
        """Depths of features that lie on the ground, from the height and attitude.

        The ray ``R_c ŝ_k`` meets the ground at ``z_k = -h / (e3^T R_c ŝ_k)`` (design.md §2).
        Rays that do not point down get ``inf``.
        """
        s = np.asarray(features, dtype=float)
        r = np.asarray(rot_c, dtype=float)
        down = r[2, 0] * s[:, 0] + r[2, 1] * s[:, 1] + r[2, 2]
        with np.errstate(divide="ignore"):
            return np.where(down < 0, -float(height_m) / down, np.inf)

    def back_project(self, features, cam_pos, rot_c) -> np.ndarray:
        """Ground points (N, 2) in W seen at normalized ``features`` from the given pose."""
        s = np.asarray(features, dtype=float)
        cam = np.asarray(cam_pos, dtype=float)
        r = np.asarray(rot_c, dtype=float)
        z = self.ground_depths(s, cam[2], r)
        rays = np.concatenate([s, np.ones((s.shape[0], 1))], axis=1) @ r.T  # R_c ŝ, (N, 3)
        return cam[None, :2] + z[:, None] * rays[:, :2]

    def footprint(self, cam_pos, rot_c) -> np.ndarray:
        """The image's footprint on the ground: (4, 2) corners in W, in image order
        (top-left, top-right, bottom-right, bottom-left). Raises if a corner ray misses
        the ground (camera tilted past the horizon)."""
        corners = np.array(
            [[0.0, 0.0], [self.width, 0.0], [self.width, self.height], [0.0, self.height]]
        )
        s = self.pixels_to_features(corners)
        r = np.asarray(rot_c, dtype=float)
        down = s @ r[2, :2] + r[2, 2]
        if np.any(down >= 0):
            raise ValueError("footprint: an image corner ray does not meet the ground")
        return self.back_project(s, cam_pos, r)

    def jacobians(self, points, cam_pos, rot_c):
        """Image Jacobians ``(J_c, J_g, J_w)`` at the true projections of ``points``."""
        s, z = self.project(points, cam_pos, rot_c)
        return image_jacobians(s, z, rot_c)

    # --- detector -----------------------------------------------------------------
    def detect(self, points, cam_pos, rot_c, rng: np.random.Generator) -> Detections:
        """Anonymous, noisy detections of the ground points (see the module docstring).

        Random numbers are drawn from ``rng`` in a fixed order (detection draws, pixel
        noise, clutter count, clutter positions, shuffle), so a seed fixes the stream. The
        per-point draws are assigned in order of the true pixel coordinates, not of the
        robot index: relabelling the robots gives the same detections.
        """
        pts = _as_ground_points(points)
        s, z = self.project(pts, cam_pos, rot_c)
        return self.detect_projected(self.features_to_pixels(s), z, rng)

    def detect_projected(self, pix, depths, rng: np.random.Generator) -> Detections:
        """:meth:`detect` from the true pixels (N, 2) and depths (N,) of the points.

        The one-world view of the batched detector (:func:`~uavugv_env.sim.batch.draw_detector_noise`
        then :func:`~uavugv_env.sim.kernels.detect_anonymous`), the one the simulator runs."""
        from . import kernels
        from .batch import canonical_order, draw_detector_noise, gather_rows

        cfg = self.config
        pix = np.asarray(pix, dtype=float)
        z = np.asarray(depths, dtype=float)
        visible = (z > 0) & self.pixels_in_image(pix)
        # The per-point draws go in an identity-free order (by true pixel), so that
        # relabelling the robots leaves the detections unchanged.
        canonical = canonical_order(pix[None])
        vis_c = gather_rows(visible[None], canonical)
        _, pixel, clutter, _, keys = draw_detector_noise([rng], pix.shape[0], vis_c, cfg)
        pixels, feats, source, count, _ = kernels.detect_anonymous(
            np.where(visible[:, None], pix, 0.0)[None],
            canonical,
            keys,
            pixel,
            clutter,
            cfg.pixel_noise_std_px,
            self.f,
            (self.cu, self.cv),
            self.width,
            self.height,
        )
        c = int(count[0])
        return Detections(pixels=pixels[0, :c], features=feats[0, :c], source=source[0, :c])
