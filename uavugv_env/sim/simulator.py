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

from .camera import Detections
from .config import SimConfig
from .ground import check_ground_command, check_ground_reset
from .kinematic_ground import GroundWorldView
from .sensors import IMUReading, Sonar, SonarReading
from .uav import UAVWorldView, check_uav_reset
from .world import World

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


class _UAVView(UAVWorldView):
    """World 0 of the world's batched UAV model, with the single model's read-only state
    and, through attribute access, the model's other diagnostics of world 0."""

    def __getattr__(self, name):
        # The model's other per-world diagnostics (e.g. the quadrotor's rotor thrusts).
        if name.startswith("_") or name == "batch":
            raise AttributeError(name)
        value = getattr(self.batch, name)
        return np.array(value[0]) if isinstance(value, np.ndarray) else value


class _GroundView(GroundWorldView):
    """World 0 of the world's batched ground, with the single ground's read-only state
    and, through attribute access, the pymunk world's own members (its space, bodies)."""

    def __getattr__(self, name):
        # Backend-specific members (the pymunk world's space, its bodies...).
        if name.startswith("_") or name == "batch":
            raise AttributeError(name)
        worlds = getattr(self.batch, "worlds", None)
        if worlds is None:
            raise AttributeError(name)
        return getattr(worlds[0], name)


class Simulator:
    """UAV + ground world + sensors of one world: the B = 1 view of :class:`World`
    (module docstring).

    Args:
        config: the simulator configuration.
        world: an existing one-world :class:`World` to view (default: a new one).
    """

    def __init__(self, config: SimConfig | None = None, world: World | None = None) -> None:
        if world is None:
            world = World(config if config is not None else SimConfig(), 1)
        elif world.batch_size != 1:
            raise ValueError(f"world has {world.batch_size} worlds; a Simulator views one")
        if world.gens[0] is None:
            world.gens[0] = np.random.default_rng(0)  # until reset() gives the run's own
        self.world = world
        self.config = world.config
        self.n = world.n
        self.dt = world.dt
        self.camera = world.camera
        self.uav = _UAVView(world.uav)
        self.ground = _GroundView(world.ground)
        self.sonar = Sonar(self.config.sensors)

    @property
    def rng(self) -> np.random.Generator:
        """The run's generator (from :meth:`reset`)."""
        return self.world.gens[0]

    @property
    def steps(self) -> int:
        return int(self.world.steps[0])

    @property
    def time_s(self) -> float:
        return self.steps * self.dt

    def reset(
        self, rng: np.random.Generator, uav_position, uav_yaw: float, ugv_poses, obstacles=None
    ) -> None:
        """Start a run: place the UAV and the UGVs, take ``rng`` as the noise source.

        ``obstacles`` replaces ``config.world.obstacles`` for this run (``None`` keeps them).
        """
        if not isinstance(rng, np.random.Generator):
            raise ValueError(f"rng={rng!r} must be a numpy.random.Generator")
        pos = check_uav_reset(self.config.uav, uav_position, uav_yaw)
        poses, obstacles = check_ground_reset(self.config, ugv_poses, obstacles)
        self.world.reset(
            np.array([0]), [rng], pos[None], [float(uav_yaw)], poses[None], [obstacles]
        )

    def step(self, uav_velocity, uav_yaw_rate: float, ugv_point_velocities) -> None:
        """Advance one frame. Commands are in W: UAV (3,) m/s and rad/s; UGVs (N, 2) m/s."""
        v = np.asarray(uav_velocity, dtype=float)
        if v.shape != (3,) or not np.all(np.isfinite(v)):
            raise ValueError(f"uav_velocity={uav_velocity!r} must be 3 finite numbers (m/s)")
        if not np.isfinite(uav_yaw_rate):
            raise ValueError(f"uav_yaw_rate={uav_yaw_rate!r} must be finite (rad/s)")
        u = check_ground_command(self.n, ugv_point_velocities)
        self.world.step(v[None], np.array([float(uav_yaw_rate)]), u[None])

    def sense(self) -> SensorFrame:
        """Read every sensor at the current state (draws from the run's generator)."""
        return self.world.sense().world(0)

    # --- ground truth -------------------------------------------------------------
    def true_features(self):
        """Noise-free features (N, 2), depths (N,) and in-view mask (N,) of the points B."""
        p = self.world.project()
        return p.features[0].copy(), p.depths[0].copy(), p.visible[0].copy()
