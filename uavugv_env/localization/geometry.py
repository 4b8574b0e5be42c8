"""The UAV's yaw-aligned frame Y, back-projection into it, and the UAV's own state filter.

Frame Y (the frame every relative estimate lives in): origin on the ground straight below
the camera focus, z up, x and y axes rotated from the world's by the UAV yaw ψ:

    p^Y = Rz(ψ)^T (p - x_c[:2])                 (ground point p in W, m)
    θ^Y = θ - ψ                                  (a UGV heading, rad, CCW)

With ``R_c = Rz(ψ) Ry(pitch) Rx(roll) · diag(1, -1, -1)`` (design.md §2) the tilt part
``R_t = Rz(ψ)^T R_c = Ry(pitch) Rx(roll) diag(1, -1, -1)`` does not depend on ψ, so the
back-projection of a normalized feature ``ŝ = (s, 1)`` into Y needs only the height h,
roll and pitch:

    r = R_t ŝ,     z = -h / r_z (depth, m),     p^Y = z (r_x, r_y)

The yaw enters only through the motion of Y: between frames Y turns by the yaw increment
Δψ (from the gyro) and moves by the UAV's horizontal displacement, ``Rz(ψ)^T v_c[:2] Δt``
in Y axes.

:class:`UAVStateFilter` is the UAV's own estimator that the localization relies on: a
complementary filter that integrates the gyro (Euler-angle rates) and corrects roll, pitch
and yaw by ``α`` times the IMU error each frame, and a height filter that integrates the
known vertical velocity and corrects it by the sonar height ``range · cos(roll) cos(pitch)``.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "UAVStateFilter",
    "back_project_yaw_frame",
    "ground_noise_var",
    "heading_to_yaw_frame",
    "project_yaw_frame",
    "tilt_rotation",
    "to_yaw_frame",
    "from_yaw_frame",
]


def tilt_rotation(roll: float, pitch: float) -> np.ndarray:
    """``R_t = Ry(pitch) Rx(roll) diag(1, -1, -1)``: camera axes in Y axes (3, 3)."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    # Ry(pitch) Rx(roll), then negate the last two columns.
    return np.array(
        [
            [cp, -(sp * sr), -(sp * cr)],
            [0.0, -cr, sr],
            [-sp, -(cp * sr), -(cp * cr)],
        ]
    )


def back_project_yaw_frame(features, height_m: float, roll: float, pitch: float) -> np.ndarray:
    """Ground points (M, 2) in frame Y seen at normalized ``features`` (M, 2).

    Rays that do not point down (depth not positive) give NaN.
    """
    s = np.asarray(features, dtype=float).reshape(-1, 2)
    r = tilt_rotation(roll, pitch)
    rays = s @ r[:, :2].T + r[:, 2]  # R_t ŝ, (M, 3)
    with np.errstate(divide="ignore", invalid="ignore"):
        z = np.where(rays[:, 2] < 0, -float(height_m) / rays[:, 2], np.nan)
    return z[:, None] * rays[:, :2]


def project_yaw_frame(points_y, height_m: float, roll: float, pitch: float):
    """Normalized features (M, 2) and depths (M,) of ground points (M, 2) given in Y.

    Inverse of :func:`back_project_yaw_frame`; points behind the camera get depth <= 0
    (their features are then meaningless, check the depth).
    """
    p = np.asarray(points_y, dtype=float).reshape(-1, 2)
    r = tilt_rotation(roll, pitch)
    # x^c = R_t^T (p^Y - (0, 0, h)) with p^Y = (p, 0).
    xc = p @ r[:2, :] - float(height_m) * r[2, :]
    z = xc[:, 2]
    safe = np.where(np.abs(z) > 1e-9, z, 1e-9)
    return xc[:, :2] / safe[:, None], z


def predicted_view(points_y, height_m: float, roll: float, pitch: float, camera) -> tuple:
    """Predicted normalized features (M, 2) of ground points in Y (NaN behind the camera, or
    all NaN without a valid height) and whether each projects inside the image (M,).

    ``camera`` is a :class:`~uavugv_env.sim.CameraConfig` (image size, f, principal point).
    """
    pts = np.asarray(points_y, dtype=float)
    if not (math.isfinite(height_m) and height_m > 0):
        return np.full((pts.shape[0], 2), np.nan), np.zeros(pts.shape[0], dtype=bool)
    s_pred, z_pred = project_yaw_frame(pts, height_m, roll, pitch)
    f = float(camera.focal_px)
    cu, cv = camera.principal_point_px
    u = f * s_pred[:, 0] + cu
    v = f * s_pred[:, 1] + cv
    in_view = (z_pred > 0) & (u >= 0) & (u <= camera.width_px) & (v >= 0) & (v <= camera.height_px)
    return np.where((z_pred > 0)[:, None], s_pred, np.nan), in_view


def ground_noise_var(
    features,
    points_y,
    height_m: float,
    feature_var: float,
    tilt_var: float,
    height_var: float,
) -> np.ndarray:
    """Isotropic variance (M,) of back-projected points, per axis (m²).

    First order: a feature error δs moves the point by about ``h (1 + |s|²) δs``, a tilt
    error δ by about ``h (1 + |s|²) δ``, and a height error δh scales the point by
    ``δh / h``. ``feature_var`` is the variance of each feature component (pixel variance
    over f²), ``tilt_var`` of each tilt angle (rad²), ``height_var`` of the height (m²).
    """
    s = np.asarray(features, dtype=float).reshape(-1, 2)
    p = np.asarray(points_y, dtype=float).reshape(-1, 2)
    h = max(float(height_m), 1e-3)
    g = h * (1.0 + np.sum(s * s, axis=1))
    return g * g * (feature_var + tilt_var) + np.sum(p * p, axis=1) * (height_var / (h * h))


def to_yaw_frame(points_w, cam_pos, yaw: float) -> np.ndarray:
    """World ground points (..., 2) to frame Y of a UAV at ``cam_pos`` with yaw ψ."""
    p = np.asarray(points_w, dtype=float)
    c, s = math.cos(yaw), math.sin(yaw)
    d = p - np.asarray(cam_pos, dtype=float)[:2]
    return np.stack([c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]], axis=-1)


def from_yaw_frame(points_y, cam_pos, yaw: float) -> np.ndarray:
    """Inverse of :func:`to_yaw_frame`."""
    p = np.asarray(points_y, dtype=float)
    c, s = math.cos(yaw), math.sin(yaw)
    base = np.asarray(cam_pos, dtype=float)[:2]
    return np.stack([c * p[..., 0] - s * p[..., 1], s * p[..., 0] + c * p[..., 1]], axis=-1) + base


def heading_to_yaw_frame(heading, yaw: float):
    """World headings θ (rad) to frame Y, ``wrap(θ - ψ)``."""
    return (np.asarray(heading, dtype=float) - yaw + np.pi) % (2.0 * np.pi) - np.pi


def _wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


class UAVStateFilter:
    """Complementary attitude and height filter of the UAV (module docstring).

    Args:
        attitude_gain: α ∈ (0, 1]; 1 returns the IMU attitude unchanged.
        height_gain: sonar correction gain ∈ (0, 1]; 1 returns the sonar height.
    """

    def __init__(self, attitude_gain: float, height_gain: float) -> None:
        self.attitude_gain = float(attitude_gain)
        self.height_gain = float(height_gain)
        self.reset()

    def reset(self) -> None:
        self.initialized = False
        self.roll = 0.0
        self.pitch = 0.0
        self.yaw = 0.0
        self.height_m = float("nan")

    def update(
        self,
        attitude_rpy,
        gyro_radps,
        sonar_range_m: float,
        sonar_valid: bool,
        vertical_velocity_mps: float,
        dt: float,
    ) -> float:
        """Fold in one frame; returns the yaw increment Δψ (rad) integrated from the gyro.

        ``gyro_radps`` is the body rate in the camera frame over the last frame (rad/s),
        ``attitude_rpy`` the IMU's (roll, pitch, yaw) (rad).
        """
        r_m, p_m, y_m = (float(v) for v in attitude_rpy)
        dpsi = 0.0
        if not self.initialized:
            self.roll, self.pitch, self.yaw = r_m, p_m, _wrap(y_m)
        else:
            # Body rates of the level (forward-left-up) frame: ω_b = diag(1, -1, -1) ω_c.
            wx, wy, wz = (float(v) for v in gyro_radps)
            p, q, r = wx, -wy, -wz
            sr, cr = math.sin(self.roll), math.cos(self.roll)
            cp = max(math.cos(self.pitch), 1e-6)
            tp = math.sin(self.pitch) / cp
            roll = self.roll + dt * (p + (sr * q + cr * r) * tp)
            pitch = self.pitch + dt * (cr * q - sr * r)
            dpsi = dt * (sr * q + cr * r) / cp
            yaw = self.yaw + dpsi
            a = self.attitude_gain
            self.roll = roll + a * (r_m - roll)
            self.pitch = pitch + a * (p_m - pitch)
            self.yaw = _wrap(yaw + a * _wrap(y_m - yaw))
        if self.initialized and math.isfinite(self.height_m):
            self.height_m += float(vertical_velocity_mps) * dt
        if sonar_valid:
            h_m = float(sonar_range_m) * max(math.cos(self.roll) * math.cos(self.pitch), 0.0)
            if math.isfinite(self.height_m):
                self.height_m += self.height_gain * (h_m - self.height_m)
            else:
                self.height_m = h_m
        self.initialized = True
        return dpsi
