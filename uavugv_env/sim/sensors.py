"""Proprioceptive sensors: sonar altimeter, IMU and wheel encoders with odometry.

Every ``read`` takes the simulation's ``np.random.Generator`` explicitly; nothing here
keeps a generator of its own. Units: metres, radians, seconds.

- :class:`Sonar`: slant range along the camera's optical axis to the flat ground,
  ``r = h / cos(tilt)`` with ``cos(tilt) = -e3^T R_c e3``; Gaussian noise of standard
  deviation ``sonar_noise_std_m`` is added and the result is rounded to the nearest
  multiple of ``sonar_quantum_m`` (2.56 cm in the paper), then kept between the grid
  points nearest inside ``[sonar_min_range_m, sonar_max_range_m]``; a true range outside
  that interval is flagged invalid. :meth:`Sonar.height` turns a range into a height with the IMU attitude.
- :class:`IMU`: attitude (roll, pitch, yaw) with zero-mean Gaussian noise of variance
  ``imu_attitude_noise_var_deg2`` (deg²) on each angle, and gyro rates (the body rate
  ω_c in the camera frame) with noise ``gyro_noise_std_radps``.
- :class:`WheelEncoders`: per frame, the increments of the right and left wheel angles
  with Gaussian noise ``encoder_noise_std_rad`` each.
- :class:`Odometry`: dead reckoning of every UGV's axle pose from the noisy increments
  (midpoint integration of the unicycle); it also returns the increments in each robot's
  own frame, which is what a localization filter consumes. Its heading error is a random
  walk: after n frames its variance is ``n · 2 σ_e² r² / L²``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .config import SensorConfig, UGVConfig
from .geometry import wrap_angle

__all__ = ["Sonar", "SonarReading", "IMU", "IMUReading", "WheelEncoders", "Odometry"]


@dataclass(frozen=True)
class SonarReading:
    range_m: float
    valid: bool


class Sonar:
    """Quantized, noisy sonar slant range over flat ground (module docstring)."""

    def __init__(self, config: SensorConfig | None = None) -> None:
        self.config = config if config is not None else SensorConfig()

    def true_range(self, position, rot_c) -> float:
        cos_tilt = -float(np.asarray(rot_c)[2, 2])
        if cos_tilt <= 1e-6:
            return float("inf")
        return float(np.asarray(position)[2]) / cos_tilt

    def read(self, position, rot_c, rng: np.random.Generator) -> SonarReading:
        cfg = self.config
        r = self.true_range(position, rot_c)
        noise = rng.standard_normal() * cfg.sonar_noise_std_m
        valid = bool(np.isfinite(r) and cfg.sonar_min_range_m <= r <= cfg.sonar_max_range_m)
        if not np.isfinite(r):
            r = cfg.sonar_max_range_m
        r = r + noise
        lo, hi = cfg.sonar_min_range_m, cfg.sonar_max_range_m
        q = cfg.sonar_quantum_m
        if q > 0:
            # Round to the grid, then clip to the grid points inside [min, max].
            r = round(r / q) * q
            lo, hi = math.ceil(lo / q - 1e-9) * q, math.floor(hi / q + 1e-9) * q
        r = min(max(r, lo), hi)
        return SonarReading(range_m=float(r), valid=valid)

    @staticmethod
    def height(range_m: float, rot_c) -> float:
        """Height above the ground from a slant range and an attitude estimate."""
        return float(range_m) * max(-float(np.asarray(rot_c)[2, 2]), 0.0)


@dataclass(frozen=True)
class IMUReading:
    attitude_rpy: np.ndarray  # (3,) rad
    gyro_radps: np.ndarray  # (3,) rad/s, camera frame


class IMU:
    """Noisy attitude and gyro (module docstring)."""

    def __init__(self, config: SensorConfig | None = None) -> None:
        self.config = config if config is not None else SensorConfig()

    def read(self, attitude_rpy, omega_c, rng: np.random.Generator) -> IMUReading:
        cfg = self.config
        att = (
            np.asarray(attitude_rpy, dtype=float)
            + rng.standard_normal(3) * cfg.imu_attitude_noise_std_rad
        )
        att[2] = float(wrap_angle(att[2]))
        gyro = np.asarray(omega_c, dtype=float) + rng.standard_normal(3) * cfg.gyro_noise_std_radps
        return IMUReading(attitude_rpy=att, gyro_radps=gyro)


class WheelEncoders:
    """Noisy wheel-angle increments since the previous read, (N, 2) = (right, left)."""

    def __init__(self, num_ugvs: int, config: SensorConfig | None = None) -> None:
        self.config = config if config is not None else SensorConfig()
        self.n = int(num_ugvs)
        self._last = np.zeros((self.n, 2))

    def reset(self, wheel_angles) -> None:
        self._last = np.array(wheel_angles, dtype=float, copy=True).reshape(self.n, 2)

    def read(self, wheel_angles, rng: np.random.Generator) -> np.ndarray:
        angles = np.asarray(wheel_angles, dtype=float).reshape(self.n, 2)
        inc = angles - self._last
        self._last = angles.copy()
        return inc + rng.standard_normal((self.n, 2)) * self.config.encoder_noise_std_rad


class Odometry:
    """Dead reckoning of the axle poses from wheel increments (module docstring)."""

    def __init__(self, num_ugvs: int, ugv: UGVConfig | None = None) -> None:
        self.ugv = ugv if ugv is not None else UGVConfig()
        self.n = int(num_ugvs)
        self.poses = np.zeros((self.n, 3))

    def reset(self, poses) -> None:
        self.poses = np.array(poses, dtype=float, copy=True).reshape(self.n, 3)

    def increments(self, wheel_increments) -> np.ndarray:
        """Robot-frame pose increments (N, 3) = (Δx, Δy, Δθ) from wheel increments."""
        d = np.asarray(wheel_increments, dtype=float).reshape(self.n, 2) * self.ugv.wheel_radius_m
        ds = 0.5 * (d[:, 0] + d[:, 1])
        dth = (d[:, 0] - d[:, 1]) / self.ugv.wheel_base_m
        return np.stack([ds * np.cos(0.5 * dth), ds * np.sin(0.5 * dth), dth], axis=1)

    def update(self, wheel_increments) -> np.ndarray:
        """Integrate one frame of increments; returns the robot-frame increments."""
        inc = self.increments(wheel_increments)
        th = self.poses[:, 2]
        c, s = np.cos(th), np.sin(th)
        self.poses[:, 0] += c * inc[:, 0] - s * inc[:, 1]
        self.poses[:, 1] += s * inc[:, 0] + c * inc[:, 1]
        self.poses[:, 2] = wrap_angle(th + inc[:, 2])
        return inc
