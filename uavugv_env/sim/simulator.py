"""The simulator: UAV, ground world, camera and sensors stepped together.

One :meth:`Simulator.step` is one camera frame (``1 / camera.rate_hz`` seconds): the UAV
integrates its (saturated) velocity command, the ground world runs its physics substeps
with the UGV point-velocity commands, and :meth:`Simulator.sense` then reads every sensor
at the new state. All randomness comes from the generator given to :meth:`reset`, drawn in
a fixed order, so a seed and a command sequence fix the whole run bit for bit.

Ground truth (poses, the UAV's position and rotation) is available for evaluation and
rendering; observations that a robot could really have are those of :class:`SensorFrame`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .camera import Detections, PinholeCamera
from .config import SimConfig
from .ground import GroundWorld
from .kinematic_ground import KinematicGroundWorld
from .quadrotor import QuadrotorUAV
from .sensors import IMU, IMUReading, Odometry, Sonar, SonarReading, WheelEncoders
from .uav import KinematicUAV, UAVModel

__all__ = ["SensorFrame", "Simulator"]


@dataclass(frozen=True)
class SensorFrame:
    """Everything the robots sense in one frame.

    Attributes:
        detections: anonymous camera detections.
        sonar: slant range reading.
        imu: attitude and gyro.
        wheel_increments: (N, 2) noisy (right, left) wheel-angle increments (rad).
        odometry_increments: (N, 3) robot-frame pose increments (Δx, Δy, Δθ) from them.
        odometry_poses: (N, 3) dead-reckoned axle poses in W.
    """

    detections: Detections
    sonar: SonarReading
    imu: IMUReading
    wheel_increments: np.ndarray
    odometry_increments: np.ndarray
    odometry_poses: np.ndarray


def _make_uav(config: SimConfig) -> UAVModel:
    if config.uav.model == "kinematic":
        return KinematicUAV(config.uav)
    if config.uav.model == "quadrotor":
        # Its altitude and attitude loops read their own sonar and IMU (same noise model).
        return QuadrotorUAV(config.uav, config.sensors)
    raise ValueError(f"uav.model={config.uav.model!r} is not one of ('kinematic', 'quadrotor')")


class Simulator:
    """UAV + ground world + sensors (module docstring).

    Args:
        config: the simulator configuration.
    """

    def __init__(self, config: SimConfig | None = None) -> None:
        self.config = config if config is not None else SimConfig()
        cfg = self.config
        self.n = cfg.num_ugvs
        self.dt = cfg.control_dt_s
        self.camera = PinholeCamera(cfg.camera)
        self.uav = _make_uav(cfg)
        self.ground = (
            KinematicGroundWorld(cfg)
            if cfg.world.ground_backend == "kinematic"
            else GroundWorld(cfg)
        )
        self.sonar = Sonar(cfg.sensors)
        self.imu = IMU(cfg.sensors)
        self.encoders = WheelEncoders(self.n, cfg.sensors)
        self.odometry = Odometry(self.n, cfg.ugv)
        self.rng = np.random.default_rng(0)
        self.time_s = 0.0
        self.steps = 0
        self._projection = None

    def reset(
        self, rng: np.random.Generator, uav_position, uav_yaw: float, ugv_poses, obstacles=None
    ) -> None:
        """Start a run: place the UAV and the UGVs, take ``rng`` as the noise source.

        ``obstacles`` replaces ``config.world.obstacles`` for this run (``None`` keeps them).
        """
        if not isinstance(rng, np.random.Generator):
            raise ValueError(f"rng={rng!r} must be a numpy.random.Generator")
        self.uav.check_reset(uav_position, uav_yaw)  # validate before changing anything
        self.ground.reset(ugv_poses, obstacles)
        self.rng = rng
        self.uav.reset(uav_position, uav_yaw, rng)
        self.encoders.reset(self.ground.wheel_angles)
        self.odometry.reset(self.ground.poses)
        self.time_s = 0.0
        self.steps = 0
        self._projection = None

    def step(self, uav_velocity, uav_yaw_rate: float, ugv_point_velocities) -> None:
        """Advance one frame. Commands are in W: UAV (3,) m/s and rad/s; UGVs (N, 2) m/s."""
        v = np.asarray(uav_velocity, dtype=float)
        if v.shape != (3,) or not np.all(np.isfinite(v)):
            raise ValueError(f"uav_velocity={uav_velocity!r} must be 3 finite numbers (m/s)")
        if not np.isfinite(uav_yaw_rate):
            raise ValueError(f"uav_yaw_rate={uav_yaw_rate!r} must be finite (rad/s)")
        self.ground.step(ugv_point_velocities)  # validates the UGV commands first
        self.uav.step(v, uav_yaw_rate, self.dt, self.rng)
        self.time_s += self.dt
        self.steps += 1
        self._projection = None

    def sense(self) -> SensorFrame:
        """Read every sensor at the current state (draws from the run's generator)."""
        rng = self.rng
        pos, rot = self.uav.position, self.uav.rotation
        _, z, _, pix = self._project()
        det = self.camera.detect_projected(pix, z, rng)
        sonar = self.sonar.read(pos, rot, rng)
        imu = self.imu.read(self.uav.attitude, self.uav.omega_c, rng)
        wheel = self.encoders.read(self.ground.wheel_angles, rng)
        inc = self.odometry.update(wheel)
        return SensorFrame(
            detections=det,
            sonar=sonar,
            imu=imu,
            wheel_increments=wheel,
            odometry_increments=inc,
            odometry_poses=self.odometry.poses.copy(),
        )

    # --- ground truth -------------------------------------------------------------
    def _project(self):
        """(features, depths, in-view mask, pixels) of the points B, cached per state."""
        if self._projection is None:
            cam = self.camera
            s, z = cam.project(self.ground.point_positions, self.uav.position, self.uav.rotation)
            pix = cam.features_to_pixels(s)
            self._projection = (s, z, (z > 0) & cam.pixels_in_image(pix), pix)
        return self._projection

    def true_features(self):
        """Noise-free features (N, 2), depths (N,) and in-view mask (N,) of the points B."""
        s, z, vis, _ = self._project()
        return s.copy(), z.copy(), vis.copy()
