"""UAV models: the kinematic model of the paper's eq. (1), behind a small interface.

Frames and units (design.md §2): positions and the velocity input are in the world frame
W (m, m/s, z up); ``rotation`` is the camera-to-world rotation ``R_c`` (camera and body
frames coincide); ``omega_c`` is the body rate expressed in the camera frame (rad/s),
which the controller sees as a drift (measured by the IMU, not commanded):

    ẋ_c = v_c,        Ṙ_c = R_c S(ω_c)

:class:`KinematicUAV` takes a world-frame Cartesian velocity and a yaw rate. Its roll and
pitch are zero unless ``drift_tilt_std_rad > 0``, in which case they follow independent
Ornstein–Uhlenbeck processes (stationary standard deviation ``drift_tilt_std_rad``,
correlation time ``drift_time_constant_s``), a stand-in for the attitude motion an
underactuated vehicle makes while it translates; the resulting ``ω_c`` is what the
image-Jacobian term ``J^ω ω_c`` of the controller compensates.

Limits: the horizontal velocity is scaled down to ``max_speed_xy_mps`` keeping its
direction; the vertical velocity and the yaw rate are clipped; the height stays inside
``[min_height_m, max_height_m]`` (the vertical velocity is cut at the floor and ceiling
and :attr:`KinematicUAV.at_altitude_limit` reports it).

Any model with the :class:`UAVModel` interface (the quadrotor of a later release) can
replace the kinematic one without changing the callers.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from .config import UAVConfig
from .geometry import camera_rotation, log_so3

__all__ = ["UAVModel", "KinematicUAV", "check_uav_reset", "saturate_uav_velocity"]


@runtime_checkable
class UAVModel(Protocol):
    """What the simulator needs from a UAV model."""

    config: UAVConfig

    @property
    def position(self) -> np.ndarray:
        """Focus position in W (m), shape (3,)."""

    @property
    def rotation(self) -> np.ndarray:
        """Camera-to-world rotation R_c, shape (3, 3)."""

    @property
    def omega_c(self) -> np.ndarray:
        """Mean body rate over the last step, in the camera frame (rad/s), shape (3,)."""

    @property
    def velocity(self) -> np.ndarray:
        """Velocity applied over the last step, in W (m/s), shape (3,)."""

    @property
    def attitude(self) -> np.ndarray:
        """(roll, pitch, yaw) in rad."""

    def check_reset(self, position, yaw: float) -> np.ndarray: ...

    def reset(self, position, yaw: float, rng: np.random.Generator) -> None: ...

    def step(
        self, velocity_cmd, yaw_rate_cmd: float, dt: float, rng: np.random.Generator
    ) -> None: ...


def check_uav_reset(config: UAVConfig, position, yaw: float) -> np.ndarray:
    """Validate a UAV start (3 finite coordinates inside the altitude envelope, a finite
    yaw); returns the position as an array. Shared by every :class:`UAVModel`."""
    pos = np.asarray(position, dtype=float)
    if pos.shape != (3,) or not np.all(np.isfinite(pos)):
        raise ValueError(f"position={position!r} must be 3 finite numbers (m)")
    if not np.isfinite(yaw):
        raise ValueError(f"yaw={yaw!r} must be finite (rad)")
    if not config.min_height_m <= pos[2] <= config.max_height_m:
        raise ValueError(
            f"position[2]={pos[2]!r} is outside the altitude envelope "
            f"[{config.min_height_m}, {config.max_height_m}] m"
        )
    return pos


def saturate_uav_velocity(velocity, config: UAVConfig) -> np.ndarray:
    """Apply the velocity limits of ``config`` to a world-frame command (3,)."""
    v = np.array(velocity, dtype=float, copy=True)
    speed_xy = float(np.hypot(v[0], v[1]))
    if speed_xy > config.max_speed_xy_mps:
        v[:2] *= config.max_speed_xy_mps / speed_xy
    v[2] = min(max(v[2], -config.max_speed_z_mps), config.max_speed_z_mps)
    return v


class KinematicUAV:
    """The kinematic UAV of eq. (1): world-frame velocity and yaw-rate inputs.

    Args:
        config: limits and drift settings.
    """

    def __init__(self, config: UAVConfig | None = None) -> None:
        self.config = config if config is not None else UAVConfig()
        self._pos = np.array([0.0, 0.0, self.config.min_height_m])
        self._att = np.zeros(3)  # roll, pitch, yaw (rad)
        self._rot = camera_rotation(0.0, 0.0, 0.0)
        self._omega = np.zeros(3)
        self._vel = np.zeros(3)
        self.at_altitude_limit = False

    # --- state --------------------------------------------------------------------
    @property
    def position(self) -> np.ndarray:
        return self._pos.copy()

    @property
    def rotation(self) -> np.ndarray:
        return self._rot.copy()

    @property
    def omega_c(self) -> np.ndarray:
        return self._omega.copy()

    @property
    def velocity(self) -> np.ndarray:
        return self._vel.copy()

    @property
    def attitude(self) -> np.ndarray:
        return self._att.copy()

    @property
    def height_m(self) -> float:
        return float(self._pos[2])

    def get_state(self) -> dict:
        """A copy of the full state (for save/restore)."""
        return {
            "position": self._pos.copy(),
            "attitude": self._att.copy(),
            "omega_c": self._omega.copy(),
            "velocity": self._vel.copy(),
            "at_altitude_limit": self.at_altitude_limit,
        }

    # --- dynamics -----------------------------------------------------------------
    def check_reset(self, position, yaw: float) -> np.ndarray:
        """Validate :meth:`reset`'s arguments without changing anything; returns the position."""
        return check_uav_reset(self.config, position, yaw)

    def reset(self, position, yaw: float, rng: np.random.Generator) -> None:
        """Place the UAV at ``position`` (m, W) with ``yaw`` (rad), at rest.

        With drift enabled the initial roll and pitch are drawn from the drift's
        stationary distribution.
        """
        pos = self.check_reset(position, yaw)
        cfg = self.config
        self._pos = pos.copy()
        tilt = (
            rng.standard_normal(2) * cfg.drift_tilt_std_rad
            if cfg.drift_tilt_std_rad > 0
            else np.zeros(2)
        )
        self._att = np.array([tilt[0], tilt[1], float(yaw)])
        self._rot = camera_rotation(*self._att)
        self._omega = np.zeros(3)
        self._vel = np.zeros(3)
        self.at_altitude_limit = False

    def step(self, velocity_cmd, yaw_rate_cmd: float, dt: float, rng: np.random.Generator) -> None:
        """Advance by ``dt`` seconds holding the (saturated) command.

        Args:
            velocity_cmd: (3,) world-frame velocity (m/s).
            yaw_rate_cmd: yaw rate (rad/s, CCW about world z).
            dt: step (s).
            rng: the simulation's generator (used only when drift is enabled).
        """
        cfg = self.config
        v = saturate_uav_velocity(velocity_cmd, cfg)
        # Altitude envelope: never cross the floor or the ceiling.
        z_next = self._pos[2] + v[2] * dt
        self.at_altitude_limit = False
        if z_next <= cfg.min_height_m:
            v[2] = (cfg.min_height_m - self._pos[2]) / dt
            self.at_altitude_limit = True
        elif z_next >= cfg.max_height_m:
            v[2] = (cfg.max_height_m - self._pos[2]) / dt
            self.at_altitude_limit = True
        self._pos = self._pos + v * dt
        if self.at_altitude_limit:  # land exactly on the limit (no rounding drift)
            self._pos[2] = min(max(self._pos[2], cfg.min_height_m), cfg.max_height_m)
        self._vel = v
        yaw_rate = min(max(float(yaw_rate_cmd), -cfg.max_yaw_rate_radps), cfg.max_yaw_rate_radps)
        att = self._att.copy()
        att[2] = att[2] + yaw_rate * dt
        if cfg.drift_tilt_std_rad > 0:
            a = np.exp(-dt / cfg.drift_time_constant_s)
            att[:2] = a * att[:2] + np.sqrt(
                1.0 - a * a
            ) * cfg.drift_tilt_std_rad * rng.standard_normal(2)
        rot_next = camera_rotation(*att)
        if cfg.drift_tilt_std_rad > 0:
            # Body rate (camera frame) that carries R_c to its next value in dt: Ṙ = R S(ω).
            self._omega = log_so3(self._rot.T @ rot_next) / dt
        else:
            # Level: a yaw about world z is a turn about the camera's z axis, which points
            # down, so ω_c = (0, 0, -yaw rate).
            self._omega = np.array([0.0, 0.0, -yaw_rate])
        self._rot = rot_next
        self._att = att
