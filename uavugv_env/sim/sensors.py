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

from dataclasses import dataclass

import numpy as np

from .config import SensorConfig, UGVConfig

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
        """One reading (one normal drawn from ``rng``): the one-world view of
        :func:`~uavugv_env.sim.batch.sonar_ranges`, which the simulator runs."""
        from .batch import sonar_ranges

        cos_tilt = -float(np.asarray(rot_c)[2, 2])
        noise = np.array([rng.standard_normal()])
        h = np.array([float(np.asarray(position)[2])])
        r, valid = sonar_ranges(h, np.array([cos_tilt]), noise, self.config)
        return SonarReading(range_m=float(r[0]), valid=bool(valid[0]))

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
        """One reading (3 attitude then 3 gyro normals from ``rng``): the one-world view of
        :func:`~uavugv_env.sim.batch.imu_readings`, which the simulator runs."""
        from .batch import imu_readings

        n_att = rng.standard_normal(3)
        n_gyro = rng.standard_normal(3)
        att, gyro = imu_readings(
            np.asarray(attitude_rpy, dtype=float)[None],
            np.asarray(omega_c, dtype=float)[None],
            n_att[None],
            n_gyro[None],
            self.config,
        )
        return IMUReading(attitude_rpy=att[0], gyro_radps=gyro[0])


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
        from . import kernels

        wheel = np.asarray(wheel_increments, dtype=float).reshape(1, self.n, 2)
        poses = np.zeros((1, self.n, 3))  # the increments do not depend on the pose
        ugv = self.ugv
        return kernels.odometry_step(poses, wheel, ugv.wheel_radius_m, ugv.wheel_base_m)[0]

    def update(self, wheel_increments) -> np.ndarray:
        """Integrate one frame of increments; returns the robot-frame increments (the
        one-world view of :func:`~uavugv_env.sim.kernels.odometry_step`, which the
        simulator runs)."""
        from . import kernels

        wheel = np.asarray(wheel_increments, dtype=float).reshape(1, self.n, 2)
        poses = self.poses.reshape(1, self.n, 3)
        inc = kernels.odometry_step(poses, wheel, self.ugv.wheel_radius_m, self.ugv.wheel_base_m)
        self.poses = poses[0]
        inc = inc[0]
        return inc
