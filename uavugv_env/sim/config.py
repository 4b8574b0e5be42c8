"""Frozen, validated configuration dataclasses for the simulator.

Every config is immutable; ``__post_init__`` checks each field and raises ``ValueError``
naming the field, the value and the allowed range. Derived quantities are properties.
Units are SI (metres, seconds, radians) except where a name says otherwise (``_px``,
``_deg2``, ``_hz``).

Use :func:`dataclasses.replace` to derive a variant::

    >>> import dataclasses
    >>> cfg = SimConfig()
    >>> cfg.camera.width_px, cfg.camera.focal_px, cfg.camera.rate_hz
    (320, 272.94, 30.0)
    >>> dataclasses.replace(cfg.camera, detection_prob=0.9).detection_prob
    0.9
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

#: Standard gravity (m/s²), used by the quadrotor model and its config checks.
GRAVITY_MPS2 = 9.81

#: Ground-world implementations (``WorldConfig.ground_backend``).
GROUND_BACKENDS = ("pymunk", "kinematic")
#: Largest travel of a robot in one physics substep, in body radii (SimConfig refuses more):
#: a robot can then neither jump over a wall nor cross a thin obstacle between substeps.
MAX_SUBSTEP_TRAVEL_RADII = 0.5

__all__ = [
    "GROUND_BACKENDS",
    "CameraConfig",
    "QuadrotorConfig",
    "UAVConfig",
    "UGVConfig",
    "CircleObstacle",
    "PolygonObstacle",
    "WorldConfig",
    "SensorConfig",
    "SimConfig",
]


def _check_finite(name: str, value: Any) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name}={value!r} is not a number")
    if not math.isfinite(float(value)):
        raise ValueError(f"{name}={value!r} must be finite")


def _check_range(
    name: str,
    value: Any,
    low: float | None = None,
    high: float | None = None,
    *,
    low_open: bool = False,
    high_open: bool = False,
) -> None:
    """Raise ``ValueError`` unless ``value`` is a finite number in the given interval."""
    _check_finite(name, value)
    v = float(value)
    bad = (low is not None and (v < low or (low_open and v == low))) or (
        high is not None and (v > high or (high_open and v == high))
    )
    if bad:
        lo = "-inf" if low is None else repr(low)
        hi = "inf" if high is None else repr(high)
        lb = "(" if (low_open or low is None) else "["
        hb = ")" if (high_open or high is None) else "]"
        raise ValueError(f"{name}={value!r} is outside the allowed range {lb}{lo}, {hi}{hb}")


def _check_int(name: str, value: Any, low: int, high: int | None = None) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"{name}={value!r} must be an integer")
    _check_range(name, value, low, high)


def _check_divides(fast_name: str, fast: float, slow_name: str, slow: float) -> int:
    """Return ``fast / slow`` if it is a whole number, else raise."""
    ratio = fast / slow
    n = round(ratio)
    if n < 1 or abs(ratio - n) > 1e-9 * max(1.0, ratio):
        raise ValueError(
            f"{fast_name}={fast!r} must be a whole multiple of {slow_name}={slow!r} "
            f"(ratio {ratio:.6g} is not an integer >= 1)"
        )
    return n


@dataclass(frozen=True)
class CameraConfig:
    """Calibrated pinhole camera and its detector (defaults: the paper's Sect. VII).

    Attributes:
        width_px, height_px: image size in pixels.
        focal_px: focal length in pixels (square pixels).
        cu_px, cv_px: principal point in pixels; ``None`` means the image centre.
        rate_hz: frame rate; it is the control rate of the environments.
        pixel_noise_var_px2: variance of the zero-mean Gaussian noise added to each pixel
            coordinate of a detection (px², at most 1e4).
        detection_prob: probability that a UGV inside the image is detected in a frame.
        clutter_rate: mean number of false positives per frame (Poisson), uniform over
            the image.
    """

    width_px: int = 320
    height_px: int = 240
    focal_px: float = 272.94
    cu_px: float | None = None
    cv_px: float | None = None
    rate_hz: float = 30.0
    pixel_noise_var_px2: float = 10.0
    detection_prob: float = 1.0
    clutter_rate: float = 0.0

    def __post_init__(self) -> None:
        _check_int("width_px", self.width_px, 8, 100_000)
        _check_int("height_px", self.height_px, 8, 100_000)
        _check_range("focal_px", self.focal_px, 0.0, low_open=True)
        if self.cu_px is not None:
            _check_range("cu_px", self.cu_px, 0.0, float(self.width_px))
        if self.cv_px is not None:
            _check_range("cv_px", self.cv_px, 0.0, float(self.height_px))
        _check_range("rate_hz", self.rate_hz, 0.0, 10_000.0, low_open=True)
        # 1e4 px² (σ = 100 px, a third of the paper's image width) is the bound of every
        # observation mode (the localization filter's too).
        _check_range("pixel_noise_var_px2", self.pixel_noise_var_px2, 0.0, 1e4)
        _check_range("detection_prob", self.detection_prob, 0.0, 1.0)
        _check_range("clutter_rate", self.clutter_rate, 0.0, 1000.0)

    @property
    def principal_point_px(self) -> tuple[float, float]:
        """(cu, cv) in pixels."""
        cu = self.width_px / 2.0 if self.cu_px is None else float(self.cu_px)
        cv = self.height_px / 2.0 if self.cv_px is None else float(self.cv_px)
        return cu, cv

    @property
    def pixel_noise_std_px(self) -> float:
        return math.sqrt(self.pixel_noise_var_px2)

    @property
    def dt_s(self) -> float:
        """Frame period in seconds."""
        return 1.0 / self.rate_hz

    @property
    def half_fov_rad(self) -> tuple[float, float]:
        """Half field of view (horizontal, vertical) about the principal point, worst side."""
        cu, cv = self.principal_point_px
        return (
            math.atan(max(cu, self.width_px - cu) / self.focal_px),
            math.atan(max(cv, self.height_px - cv) / self.focal_px),
        )


def _check_vector(
    name: str,
    value: Any,
    n: int,
    low: float | None = None,
    high: float | None = None,
    *,
    low_open: bool = False,
) -> tuple[float, ...]:
    """Return ``value`` as a tuple of ``n`` floats, each checked by :func:`_check_range`."""
    if isinstance(value, (str, bytes)):
        raise ValueError(f"{name}={value!r} must be a sequence of {n} numbers")
    try:
        raw = tuple(value)
    except TypeError as exc:
        raise ValueError(f"{name}={value!r} must be a sequence of {n} numbers") from exc
    if len(raw) != n:
        raise ValueError(f"{name}={value!r} must have {n} entries")
    for i, v in enumerate(raw):
        _check_range(f"{name}[{i}]", v, low, high, low_open=low_open)
    return tuple(float(v) for v in raw)


@dataclass(frozen=True)
class QuadrotorConfig:
    """Quadrotor UAV (``UAVConfig.model == "quadrotor"``): airframe, rotors, air, loops.

    Defaults: a ~1 kg quadrotor of the AscTec-Hummingbird / F450 class, '+' layout, thrust
    to weight ratio ≈ 2. See :mod:`uavugv_env.sim.quadrotor` for the equations, the loop
    structure and the measured responses.

    Attributes:
        mass_kg: total mass m.
        inertia_kgm2: principal moments of inertia (J_xx, J_yy, J_zz) in the body FLU frame.
        arm_length_m: distance l from the centre to each rotor axis.
        rotor_time_constant_s: first-order lag τ_m of each rotor's thrust.
        rotor_drag_ratio_m: rotor reaction torque per newton of thrust, c (N·m / N).
        max_rotor_thrust_n, min_rotor_thrust_n: per-rotor thrust limits.
        max_thrust_n, min_thrust_n: limits on the commanded collective thrust T (the
            high-level input); ``min < m g < max <= 4 max_rotor_thrust``.
        max_tilt_rad: limit on the angle between the thrust axis reference and vertical.
        drag_linear_nspm: linear (rotor/induced) drag coefficients along the body axes
            (x, y, z), N·s/m, on the air-relative velocity.
        drag_quadratic_ns2pm2: isotropic quadratic (parasitic) drag coefficient, N·s²/m².
        mean_wind_mps: constant wind in W (m/s).
        gust_std_xy_mps, gust_std_z_mps: stationary standard deviations of the gust
            velocity (an Ornstein–Uhlenbeck process per world axis); 0 disables gusts.
        gust_time_constant_s: correlation time of the gusts.
        inner_rate_multiple: inner loops and integration run this many times per step
            (per camera frame: 10 → 300 Hz at 30 Hz).
        reference_time_constant_s: time constant of the first-order reference model that
            the velocity command is passed through (its acceleration is rate limited and fed
            forward); it sets the rise time of a velocity step (≈ 2.2 × it).
        velocity_kp_ps, velocity_ki_ps2: horizontal velocity PI gains (1/s, 1/s²).
        altitude_kp_ps2, altitude_kd_ps, altitude_ki_ps3: altitude PID gains on the
            sonar-filtered height (1/s², 1/s, 1/s³).
        max_altitude_error_m: the altitude reference is kept within this distance of the
            estimated height (no wind-up of the reference when the thrust saturates).
        attitude_kp_ps2, attitude_kd_ps: roll/pitch PD gains on the SO(3) error
            (angular acceleration per rad, per rad/s).
        yaw_kp_ps2, yaw_kd_ps: the same for yaw.
        attitude_filter_gain_ps: gain of the complementary attitude filter that fuses the
            gyro with the noisy IMU attitude (1/s; time constant 1/gain).
        altitude_filter_omega_radps: bandwidth of the complementary filter that fuses the
            accelerometer with the quantized sonar.
        velocity_noise_std_mps: white noise of the onboard horizontal velocity estimate
            per inner sample.
        accel_noise_std_mps2: white accelerometer noise per inner sample.
        drag_feedforward: the drag the inversion of the translational dynamics cancels:
            ``"accelerometer"`` measures it — the thrust is along body z, so the
            accelerometer's body x and y readings are the drag force (rotor drag, gusts
            included) over m — low-pass filtered, with the body-z part from the model;
            ``"model"`` uses the drag model at zero wind (the gusts are then left to the
            velocity PI alone).
        drag_filter_time_constant_s: time constant of the low-pass filter on the
            accelerometer's drag measurement (``drag_feedforward="accelerometer"``).
    """

    mass_kg: float = 1.0
    inertia_kgm2: tuple[float, float, float] = (0.0075, 0.0075, 0.013)
    arm_length_m: float = 0.17
    rotor_time_constant_s: float = 0.03
    rotor_drag_ratio_m: float = 0.016
    max_rotor_thrust_n: float = 5.0
    min_rotor_thrust_n: float = 0.0
    max_thrust_n: float = 17.0
    min_thrust_n: float = 2.0
    max_tilt_rad: float = 0.35
    drag_linear_nspm: tuple[float, float, float] = (0.35, 0.35, 0.25)
    drag_quadratic_ns2pm2: float = 0.03
    mean_wind_mps: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gust_std_xy_mps: float = 1.0
    gust_std_z_mps: float = 0.3
    gust_time_constant_s: float = 2.0
    inner_rate_multiple: int = 10
    reference_time_constant_s: float = 0.3
    velocity_kp_ps: float = 3.0
    velocity_ki_ps2: float = 1.0
    altitude_kp_ps2: float = 6.0
    altitude_kd_ps: float = 4.5
    altitude_ki_ps3: float = 2.0
    max_altitude_error_m: float = 1.0
    attitude_kp_ps2: float = 144.0
    attitude_kd_ps: float = 21.6
    yaw_kp_ps2: float = 16.0
    yaw_kd_ps: float = 8.0
    attitude_filter_gain_ps: float = 2.0
    altitude_filter_omega_radps: float = 4.0
    velocity_noise_std_mps: float = 0.02
    accel_noise_std_mps2: float = 0.05
    drag_feedforward: str = "accelerometer"
    drag_filter_time_constant_s: float = 0.05

    def __post_init__(self) -> None:
        _check_range("mass_kg", self.mass_kg, 0.0, 1000.0, low_open=True)
        if self.drag_feedforward not in ("accelerometer", "model"):
            raise ValueError(
                f"drag_feedforward={self.drag_feedforward!r} is not one of "
                "('accelerometer', 'model')"
            )
        _check_range(
            "drag_filter_time_constant_s",
            self.drag_filter_time_constant_s,
            0.0,
            10.0,
            low_open=True,
        )
        object.__setattr__(
            self,
            "inertia_kgm2",
            _check_vector("inertia_kgm2", self.inertia_kgm2, 3, 0.0, 1e4, low_open=True),
        )
        _check_range("arm_length_m", self.arm_length_m, 0.0, 10.0, low_open=True)
        _check_range("rotor_time_constant_s", self.rotor_time_constant_s, 0.0, 10.0, low_open=True)
        _check_range("rotor_drag_ratio_m", self.rotor_drag_ratio_m, 0.0, 1.0, low_open=True)
        _check_range("max_rotor_thrust_n", self.max_rotor_thrust_n, 0.0, 1e5, low_open=True)
        _check_range("min_rotor_thrust_n", self.min_rotor_thrust_n, 0.0, 1e5)
        if self.min_rotor_thrust_n >= self.max_rotor_thrust_n:
            raise ValueError(
                f"min_rotor_thrust_n={self.min_rotor_thrust_n!r} must be less than "
                f"max_rotor_thrust_n={self.max_rotor_thrust_n!r}"
            )
        weight = self.mass_kg * GRAVITY_MPS2
        _check_range(
            "max_thrust_n", self.max_thrust_n, weight, 4.0 * self.max_rotor_thrust_n, low_open=True
        )
        _check_range(
            "min_thrust_n", self.min_thrust_n, 4.0 * self.min_rotor_thrust_n, weight, high_open=True
        )
        _check_range("max_tilt_rad", self.max_tilt_rad, 0.0, 1.2, low_open=True)
        object.__setattr__(
            self,
            "drag_linear_nspm",
            _check_vector("drag_linear_nspm", self.drag_linear_nspm, 3, 0.0, 1e3),
        )
        _check_range("drag_quadratic_ns2pm2", self.drag_quadratic_ns2pm2, 0.0, 1e3)
        object.__setattr__(
            self,
            "mean_wind_mps",
            _check_vector("mean_wind_mps", self.mean_wind_mps, 3, -50.0, 50.0),
        )
        _check_range("gust_std_xy_mps", self.gust_std_xy_mps, 0.0, 50.0)
        _check_range("gust_std_z_mps", self.gust_std_z_mps, 0.0, 50.0)
        _check_range("gust_time_constant_s", self.gust_time_constant_s, 0.0, 1e4, low_open=True)
        _check_int("inner_rate_multiple", self.inner_rate_multiple, 1, 1000)
        for name, high in (
            ("reference_time_constant_s", 100.0),
            ("velocity_kp_ps", 1e3),
            ("altitude_kp_ps2", 1e4),
            ("altitude_kd_ps", 1e3),
            ("attitude_kp_ps2", 1e6),
            ("attitude_kd_ps", 1e4),
            ("yaw_kp_ps2", 1e6),
            ("yaw_kd_ps", 1e4),
            ("attitude_filter_gain_ps", 1e3),
            ("altitude_filter_omega_radps", 1e3),
            ("max_altitude_error_m", 1e3),
        ):
            _check_range(name, getattr(self, name), 0.0, high, low_open=True)
        _check_range("velocity_ki_ps2", self.velocity_ki_ps2, 0.0, 1e3)
        _check_range("altitude_ki_ps3", self.altitude_ki_ps3, 0.0, 1e4)
        _check_range("velocity_noise_std_mps", self.velocity_noise_std_mps, 0.0, 10.0)
        _check_range("accel_noise_std_mps2", self.accel_noise_std_mps2, 0.0, 100.0)

    @property
    def hover_thrust_n(self) -> float:
        """Collective thrust m g that balances gravity (g = :data:`GRAVITY_MPS2`)."""
        return self.mass_kg * GRAVITY_MPS2


@dataclass(frozen=True)
class UAVConfig:
    """Kinematic UAV (design.md §2, eq. 1) limits and drift.

    Attributes:
        max_speed_xy_mps: limit on the horizontal speed; a larger command is scaled down
            keeping its direction.
        max_speed_z_mps: limit on the vertical speed (clipped).
        max_yaw_rate_radps: limit on the commanded yaw rate (clipped).
        min_height_m, max_height_m: altitude floor and ceiling; the kinematic model stops
            at them (vertical velocity zeroed there).
        drift_tilt_std_rad: stationary standard deviation of the roll/pitch random
            drift (an Ornstein–Uhlenbeck process); 0 disables rotational drift, so
            ω_c = (0, 0, -yaw rate) in the camera frame (its z axis points down).
        drift_time_constant_s: correlation time of that drift.
        model: ``"kinematic"`` (:class:`~uavugv_env.sim.uav.KinematicUAV`) or
            ``"quadrotor"`` (:class:`~uavugv_env.sim.quadrotor.QuadrotorUAV`, which uses the
            limits above on its velocity command, yaw rate and altitude envelope).
        quadrotor: the quadrotor's parameters (used only when ``model == "quadrotor"``).
    """

    max_speed_xy_mps: float = 2.0
    max_speed_z_mps: float = 1.0
    max_yaw_rate_radps: float = 1.0
    min_height_m: float = 0.5
    max_height_m: float = 20.0
    drift_tilt_std_rad: float = 0.0
    drift_time_constant_s: float = 0.5
    model: str = "kinematic"
    quadrotor: QuadrotorConfig = field(default_factory=QuadrotorConfig)

    def __post_init__(self) -> None:
        _check_range("max_speed_xy_mps", self.max_speed_xy_mps, 0.0, 100.0, low_open=True)
        _check_range("max_speed_z_mps", self.max_speed_z_mps, 0.0, 100.0, low_open=True)
        _check_range("max_yaw_rate_radps", self.max_yaw_rate_radps, 0.0, 100.0)
        _check_range("min_height_m", self.min_height_m, 0.0, 1000.0, low_open=True)
        _check_range("max_height_m", self.max_height_m, 0.0, 1000.0, low_open=True)
        if self.max_height_m <= self.min_height_m:
            raise ValueError(
                f"max_height_m={self.max_height_m!r} must be greater than "
                f"min_height_m={self.min_height_m!r}"
            )
        _check_range("drift_tilt_std_rad", self.drift_tilt_std_rad, 0.0, 0.5)
        _check_range("drift_time_constant_s", self.drift_time_constant_s, 0.0, 1e4, low_open=True)
        if self.model not in ("kinematic", "quadrotor"):
            raise ValueError(f"model={self.model!r} is not one of ('kinematic', 'quadrotor')")
        if not isinstance(self.quadrotor, QuadrotorConfig):
            raise ValueError(f"quadrotor={self.quadrotor!r} must be a QuadrotorConfig")


@dataclass(frozen=True)
class UGVConfig:
    """Differential-drive UGV (design.md §2).

    Attributes:
        radius_m: radius of the circular body (its collision shape).
        mass_kg: body mass.
        wheel_base_m: distance between the wheels.
        wheel_radius_m: wheel radius.
        max_wheel_speed_radps: wheel angular speed limit; commands beyond it are scaled
            down together so the path curvature is kept.
        offset_b_m: distance b of the representative point B ahead of the wheel axle
            (b ≠ 0 is what makes feedback linearization possible).
        max_traction_n: largest force the wheels' grip can exert (pymunk pivot-joint
            limit); contacts that need more make the robot slip.
        max_traction_torque_nm: largest yaw torque from the wheels' grip.
    """

    radius_m: float = 0.15
    mass_kg: float = 5.0
    wheel_base_m: float = 0.25
    wheel_radius_m: float = 0.04
    max_wheel_speed_radps: float = 25.0
    offset_b_m: float = 0.1
    max_traction_n: float = 60.0
    max_traction_torque_nm: float = 15.0

    def __post_init__(self) -> None:
        _check_range("radius_m", self.radius_m, 0.0, 10.0, low_open=True)
        _check_range("mass_kg", self.mass_kg, 0.0, 1e4, low_open=True)
        _check_range("wheel_base_m", self.wheel_base_m, 0.0, 10.0, low_open=True)
        _check_range("wheel_radius_m", self.wheel_radius_m, 0.0, 10.0, low_open=True)
        _check_range("max_wheel_speed_radps", self.max_wheel_speed_radps, 0.0, 1e4, low_open=True)
        _check_range("offset_b_m", self.offset_b_m, 0.0, 10.0, low_open=True)
        _check_range("max_traction_n", self.max_traction_n, 0.0, 1e7, low_open=True)
        _check_range("max_traction_torque_nm", self.max_traction_torque_nm, 0.0, 1e7, low_open=True)

    @property
    def max_speed_mps(self) -> float:
        """Top forward speed of the axle midpoint (both wheels at their limit)."""
        return self.max_wheel_speed_radps * self.wheel_radius_m

    @property
    def max_point_speed_mps(self) -> float:
        """Speed of B that is reachable in every direction at every heading.

        Feedback linearization maps ``u`` to wheel speeds ``(v ± ω L/2)/r`` with
        ``|v| + |ω| L/2 <= |u| (1 + L/(2b))``·(worst heading); keeping ``|u|`` under this
        bound means no command is ever saturated.
        """
        return self.max_speed_mps / math.sqrt(
            1.0 + (self.wheel_base_m / (2 * self.offset_b_m)) ** 2
        )


class _ObstacleGeometry:
    """What every obstacle derives from its ``distance_and_normal(points)``."""

    def closest_points(self, points) -> tuple[np.ndarray, np.ndarray]:
        """Closest boundary points (N, 2) to ``points`` (N, 2) and signed distances (N,)."""
        p = np.asarray(points, dtype=float).reshape(-1, 2)
        rho, n = self.distance_and_normal(p)
        return p - rho[:, None] * n, rho

    def signed_distance(self, points) -> np.ndarray:
        """Signed distance (m) from points (N, 2) to the boundary; negative inside."""
        return self.distance_and_normal(points)[0]


@dataclass(frozen=True)
class CircleObstacle(_ObstacleGeometry):
    """Static circular obstacle: centre (x, y) in metres and radius in metres."""

    center: tuple[float, float]
    radius: float

    def __post_init__(self) -> None:
        try:
            raw = tuple(self.center)
        except TypeError as exc:
            raise ValueError(f"center={self.center!r} must be a pair (x, y) of numbers") from exc
        if len(raw) != 2:
            raise ValueError(f"center={self.center!r} must have 2 coordinates")
        for i, v in enumerate(raw):
            _check_finite(f"center[{i}]", v)
        c = tuple(float(v) for v in raw)
        object.__setattr__(self, "center", c)
        _check_range("radius", self.radius, 0.0, 1e4, low_open=True)

    def distance_and_normal(self, points) -> tuple[np.ndarray, np.ndarray]:
        """Signed distance ρ (N,) from points (N, 2) to the boundary (m, negative inside)
        and the outward unit direction n (N, 2), from the centre through the point
        (``+x`` at the exact centre)."""
        p = np.asarray(points, dtype=float).reshape(-1, 2)
        diff = p - np.asarray(self.center)
        dist = np.sqrt(diff[:, 0] * diff[:, 0] + diff[:, 1] * diff[:, 1])
        at_centre = dist < 1e-12
        n = diff / np.where(at_centre, 1.0, dist)[:, None]
        if at_centre.any():
            n[at_centre] = (1.0, 0.0)
        return dist - self.radius, n


@dataclass(frozen=True)
class PolygonObstacle(_ObstacleGeometry):
    """Static convex polygon obstacle: vertices ((x, y), ...) in metres, any winding."""

    vertices: tuple[tuple[float, float], ...]

    def __post_init__(self) -> None:
        try:
            raw = tuple((x, y) for x, y in self.vertices)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"vertices={self.vertices!r} must be a sequence of (x, y)") from exc
        if len(raw) < 3:
            raise ValueError(f"vertices={self.vertices!r} must have at least 3 points")
        for i, (x, y) in enumerate(raw):
            for j, v in enumerate((x, y)):
                if isinstance(v, (str, bytes)):
                    raise ValueError(f"vertices={self.vertices!r} must be a sequence of (x, y)")
                _check_finite(f"vertices[{i}][{j}]", v)
        verts = tuple((float(x), float(y)) for x, y in raw)
        pts = np.asarray(verts)
        d = np.roll(pts, -1, axis=0) - pts
        area2 = float(
            np.sum(pts[:, 0] * np.roll(pts[:, 1], -1) - np.roll(pts[:, 0], -1) * pts[:, 1])
        )
        if abs(area2) < 1e-12:
            raise ValueError(f"vertices={self.vertices!r} enclose no area")
        cross = d[:, 0] * np.roll(d[:, 1], -1) - d[:, 1] * np.roll(d[:, 0], -1)
        # Convex: every turn has the sign of the area, and the turns add up to one full
        # revolution (a star that winds twice passes the first test, not the second).
        dot = d[:, 0] * np.roll(d[:, 0], -1) + d[:, 1] * np.roll(d[:, 1], -1)
        total_turn = float(np.sum(np.arctan2(cross, dot)))
        if not np.all(cross * np.sign(area2) >= -1e-12) or abs(abs(total_turn) - 2 * np.pi) > 1e-6:
            raise ValueError(f"vertices={self.vertices!r} must form a convex polygon")
        if area2 < 0:  # store counter-clockwise
            verts = verts[::-1]
        object.__setattr__(self, "vertices", verts)

    def distance_and_normal(self, points) -> tuple[np.ndarray, np.ndarray]:
        """Signed distance ρ (N,) from points (N, 2) to the boundary (m, negative inside)
        and the outward unit direction n (N, 2).

        Outside: the distance to the nearest edge segment, n from the nearest boundary
        point to the point. Inside (every edge-line distance ``h_i = (p - a_i)ᵀ n_i <= 0``,
        with n_i the outward edge normals): ``ρ = max_i h_i`` and n that edge's normal,
        exact for a convex polygon and well defined on the boundary. Vectorized over points
        and edges.
        """
        p = np.asarray(points, dtype=float).reshape(-1, 2)
        a = np.asarray(self.vertices)  # counter-clockwise edge starts (M, 2)
        e = np.roll(a, -1, axis=0) - a
        len2 = e[:, 0] * e[:, 0] + e[:, 1] * e[:, 1]
        normal = np.stack([e[:, 1], -e[:, 0]], axis=1) / np.sqrt(len2)[:, None]
        rel = p[:, None, :] - a[None, :, :]  # (N, M, 2)
        h = rel[..., 0] * normal[:, 0] + rel[..., 1] * normal[:, 1]
        t = np.clip((rel[..., 0] * e[:, 0] + rel[..., 1] * e[:, 1]) / len2, 0.0, 1.0)
        gap = rel - t[..., None] * e[None, :, :]  # p minus the nearest point of each edge
        seg = np.sqrt(gap[..., 0] ** 2 + gap[..., 1] ** 2)
        rows = np.arange(p.shape[0])
        i_in = np.argmax(h, axis=1)
        h_max = h[rows, i_in]
        inside = h_max <= 0.0
        i_out = np.argmin(seg, axis=1)
        d_out = seg[rows, i_out]
        use_normal = inside | (d_out < 1e-12)
        n = np.where(
            use_normal[:, None],
            normal[i_in],
            gap[rows, i_out] / np.where(use_normal, 1.0, d_out)[:, None],
        )
        return np.where(inside, h_max, d_out), n


Obstacle = CircleObstacle | PolygonObstacle


@dataclass(frozen=True)
class WorldConfig:
    """The ground world: arena, obstacles and physics rate.

    Attributes:
        arena_half_size_m: the arena is the square [-a, a]² with walls on its border.
        obstacles: static obstacles.
        physics_rate_hz: pymunk substep rate; it must be a whole multiple of the camera
            (control) rate. Checked in :class:`SimConfig`.
        solver_iterations: pymunk solver iterations per substep.
        collision_slop_m: allowed contact overlap (pymunk ``collision_slop``); the
            kinematic backend's contact hysteresis.
        ground_backend: one of :data:`GROUND_BACKENDS`: ``"pymunk"``
            (:class:`~uavugv_env.sim.ground.GroundWorld`, contacts by forces) or
            ``"kinematic"`` (:mod:`uavugv_env.sim.kinematic_ground`: vectorized
            diff-drive kinematics, contacts by position projection; for large batches).
    """

    arena_half_size_m: float = 10.0
    obstacles: tuple[Obstacle, ...] = ()
    physics_rate_hz: float = 240.0
    solver_iterations: int = 20
    collision_slop_m: float = 0.002
    ground_backend: str = "pymunk"

    def __post_init__(self) -> None:
        _check_range("arena_half_size_m", self.arena_half_size_m, 0.0, 1e4, low_open=True)
        if isinstance(self.obstacles, (str, bytes, dict)) or not hasattr(
            self.obstacles, "__iter__"
        ):
            raise TypeError(
                f"obstacles={self.obstacles!r} must be a sequence of CircleObstacle or "
                "PolygonObstacle (() for none)"
            )
        object.__setattr__(self, "obstacles", tuple(self.obstacles))
        for i, ob in enumerate(self.obstacles):
            if not isinstance(ob, (CircleObstacle, PolygonObstacle)):
                raise ValueError(
                    f"obstacles[{i}]={ob!r} must be a CircleObstacle or a PolygonObstacle"
                )
        _check_range("physics_rate_hz", self.physics_rate_hz, 0.0, 100_000.0, low_open=True)
        _check_int("solver_iterations", self.solver_iterations, 1, 1000)
        _check_range("collision_slop_m", self.collision_slop_m, 0.0, 0.1)
        if self.ground_backend not in GROUND_BACKENDS:
            raise ValueError(
                f"ground_backend={self.ground_backend!r} is not one of {GROUND_BACKENDS}"
            )


@dataclass(frozen=True)
class SensorConfig:
    """Sonar altimeter, IMU and wheel encoders (defaults: the paper's Sect. VII).

    Attributes:
        sonar_quantum_m: sonar quantization step (2.56 cm in the paper).
        sonar_noise_std_m: Gaussian noise on the slant range before quantization.
        sonar_min_range_m, sonar_max_range_m: readings are clipped to this interval and
            flagged invalid outside it.
        imu_attitude_noise_var_deg2: variance of the zero-mean noise on each attitude
            angle (roll, pitch, yaw), in deg² (5 deg² in the paper).
        gyro_noise_std_radps: Gaussian noise on each gyro rate.
        encoder_noise_std_rad: Gaussian noise on each wheel-angle increment per frame.
    """

    sonar_quantum_m: float = 0.0256
    sonar_noise_std_m: float = 0.01
    sonar_min_range_m: float = 0.2
    sonar_max_range_m: float = 30.0
    imu_attitude_noise_var_deg2: float = 5.0
    gyro_noise_std_radps: float = 0.005
    encoder_noise_std_rad: float = 0.005

    def __post_init__(self) -> None:
        _check_range("sonar_quantum_m", self.sonar_quantum_m, 0.0, 1.0)
        _check_range("sonar_noise_std_m", self.sonar_noise_std_m, 0.0, 10.0)
        _check_range("sonar_min_range_m", self.sonar_min_range_m, 0.0, 1000.0)
        _check_range("sonar_max_range_m", self.sonar_max_range_m, 0.0, 1e4, low_open=True)
        if self.sonar_max_range_m <= self.sonar_min_range_m:
            raise ValueError(
                f"sonar_max_range_m={self.sonar_max_range_m!r} must be greater than "
                f"sonar_min_range_m={self.sonar_min_range_m!r}"
            )
        _check_range("imu_attitude_noise_var_deg2", self.imu_attitude_noise_var_deg2, 0.0, 1e4)
        _check_range("gyro_noise_std_radps", self.gyro_noise_std_radps, 0.0, 100.0)
        _check_range("encoder_noise_std_rad", self.encoder_noise_std_rad, 0.0, 100.0)

    @property
    def imu_attitude_noise_std_rad(self) -> float:
        return math.radians(math.sqrt(self.imu_attitude_noise_var_deg2))


@dataclass(frozen=True)
class SimConfig:
    """Everything the simulator needs: camera, UAV, UGVs, world and sensors.

    A robot's top speed over one physics substep, ``ugv.max_speed_mps /
    world.physics_rate_hz``, must be at most ``MAX_SUBSTEP_TRAVEL_RADII · ugv.radius_m``
    (``ValueError`` otherwise).

    Attributes:
        num_ugvs: number N of identical UGVs.
        camera, uav, ugv, world, sensors: the component configs.
    """

    num_ugvs: int = 4
    camera: CameraConfig = field(default_factory=CameraConfig)
    uav: UAVConfig = field(default_factory=UAVConfig)
    ugv: UGVConfig = field(default_factory=UGVConfig)
    world: WorldConfig = field(default_factory=WorldConfig)
    sensors: SensorConfig = field(default_factory=SensorConfig)

    def __post_init__(self) -> None:
        _check_int("num_ugvs", self.num_ugvs, 1, 10_000)
        for name, cls in (
            ("camera", CameraConfig),
            ("uav", UAVConfig),
            ("ugv", UGVConfig),
            ("world", WorldConfig),
            ("sensors", SensorConfig),
        ):
            if not isinstance(getattr(self, name), cls):
                raise ValueError(f"{name}={getattr(self, name)!r} must be a {cls.__name__}")
        if self.world.arena_half_size_m <= self.ugv.radius_m:
            raise ValueError(
                f"world.arena_half_size_m={self.world.arena_half_size_m!r} must exceed "
                f"ugv.radius_m={self.ugv.radius_m!r}: a UGV must fit inside the walls"
            )
        _check_divides(
            "world.physics_rate_hz",
            self.world.physics_rate_hz,
            "camera.rate_hz",
            self.camera.rate_hz,
        )
        step_m = self.ugv.max_speed_mps / self.world.physics_rate_hz
        if step_m > MAX_SUBSTEP_TRAVEL_RADII * self.ugv.radius_m:
            raise ValueError(
                f"ugv.max_wheel_speed_radps={self.ugv.max_wheel_speed_radps!r} × "
                f"ugv.wheel_radius_m={self.ugv.wheel_radius_m!r} / "
                f"world.physics_rate_hz={self.world.physics_rate_hz!r} = {step_m:.4g} m per "
                f"physics substep; at most {MAX_SUBSTEP_TRAVEL_RADII} × "
                f"ugv.radius_m={self.ugv.radius_m!r} is allowed (a robot could cross a wall or "
                "a thin obstacle between substeps): lower the wheel speed or raise the "
                "physics rate"
            )

    @property
    def control_dt_s(self) -> float:
        """Control (camera frame) period in seconds."""
        return 1.0 / self.camera.rate_hz

    @property
    def substeps(self) -> int:
        """Physics substeps per control step."""
        return round(self.world.physics_rate_hz / self.camera.rate_hz)

    @property
    def physics_dt_s(self) -> float:
        return self.control_dt_s / self.substeps
