"""Quadrotor UAV: rigid-body dynamics, rotor lag, drag, gusts, and its own inner loops.

:class:`QuadrotorUAV` is a drop-in replacement for
:class:`~uavugv_env.sim.uav.KinematicUAV` (``UAVConfig(model="quadrotor")``): it takes
the same world-frame velocity command and yaw rate, and satisfies the same
:class:`~uavugv_env.sim.uav.UAVModel` interface, but realizes the command through the
control hierarchy of the paper's Sect. VII — high-level inputs thrust + attitude obtained
by inverting the translational dynamics, a low-level altitude loop on the quantized sonar
and an attitude loop on the noisy IMU. Its attitude motion is therefore a consequence of
the commanded translation, and the body rate it reports, ``omega_c``, is the drift that
the visual controller compensates with ``J^ω ω_c`` (measured by the simulator's IMU).

Frames and units
----------------
World W: x east, y north, z up (m, s, rad, N, kg); ground z = 0. Body B: forward-left-up
(FLU) at the centre of mass, attitude ``R`` (body-to-world). Camera C (design.md §2):
``R_c = R · D`` with ``D = diag(1, -1, -1)`` (camera z = optical axis = body down), so a
body rate ``ω`` (FLU) is ``ω_c = D ω`` in the camera frame. ``attitude`` is the Z-Y-X
Euler triple (roll, pitch, yaw) of ``R`` (that of :func:`~.geometry.camera_angles`).

Plant (integrated ``n = inner_rate_multiple`` times per :meth:`QuadrotorUAV.step`)
-------------------------------------------------------------------------------------
::

    ṗ = v
    m v̇ = -m g e3 + T R e3 + F_d,    F_d = -R C_l Rᵀ v_a - c_q |v_a| v_a,   v_a = v - w
    Ṙ = R S(ω)
    J ω̇ = τ - ω × J ω
    ḟ_i = (f_i,cmd - f_i) / τ_m,    f_i ∈ [f_min, f_max]          (i = 1..4, rotor thrusts)
    T = Σ f_i,   τ = (l (f2 - f4),  l (f3 - f1),  c (f1 - f2 + f3 - f4))

'+' layout: rotor 1 on +x, 2 on +y, 3 on -x, 4 on -y; rotors 1 and 3 spin so that their
reaction torque is +z (``c`` = ``rotor_drag_ratio_m``). ``C_l = diag(drag_linear_nspm)``
(rotor/induced drag along the body axes), ``c_q`` = ``drag_quadratic_ns2pm2``. The wind
``w = mean_wind_mps + g(t)`` has a gust ``g`` made of independent Ornstein–Uhlenbeck
processes per world axis (stationary std ``gust_std_xy_mps`` / ``gust_std_z_mps``,
correlation time ``gust_time_constant_s``, exact discretization, drawn at reset from the
stationary law); it acts only through the drag. Integration: exact exponential for the
rotor lag, the OU gusts and the attitude (``R ← R exp(S(ω h))``), semi-implicit Euler for
``v, p`` and ``ω``, with ``h = dt / n``.

Altitude envelope: a virtual floor at ``min_height_m`` and ceiling at ``max_height_m``
(an inelastic contact): if an inner step ends beyond one, the height is put back on it and
the vertical velocity into it is zeroed. The altitude reference never leaves the envelope
either (it brakes to a stop on them), so the contact only catches the small overshoot of
the tracking error. :attr:`at_altitude_limit` is true after a frame in which the contact
acted or the envelope cut the vertical command (``v_cmd,z`` beyond the braking speed).

Onboard estimation (all noise from the ``rng`` given to :meth:`QuadrotorUAV.step`)
---------------------------------------------------------------------------------
- IMU (every inner step): attitude = true Euler angles + white noise of variance
  ``SensorConfig.imu_attitude_noise_var_deg2``; gyro = true body rate + white noise
  ``gyro_noise_std_radps``; accelerometer = specific force ``(T e3 + Rᵀ F_d)/m`` + white
  noise ``accel_noise_std_mps2``.
- Attitude estimate ``R̂``: complementary filter, ``R̂ ← R̂ exp(S(ω_gyro h))`` then
  ``R̂ ← R̂ exp(k_a h · log(R̂ᵀ R_imu))`` (``k_a`` = ``attitude_filter_gain_ps``); it cuts
  the 2.2° IMU noise to ≈ 0.13° rms per axis while following the attitude through the
  gyro.
- Height ``ĥ`` and vertical velocity ``v̂_z``: predicted every inner step with the
  vertical acceleration ``e3ᵀ R̂ f_acc - g``; corrected once per step (the sonar runs at
  the camera rate) with the sonar height ``r cos(tilt)`` from the quantized, noisy slant
  range of :class:`~.sensors.Sonar` (the ``SensorConfig`` noise, 2.56 cm quantum) and
  ``R̂``: ``ĥ += 2 ω_f Δt ν``, ``v̂_z += ω_f² Δt ν``, ``ν = h_sonar - ĥ``
  (``ω_f`` = ``altitude_filter_omega_radps``, ``Δt`` = frame period). Invalid readings
  are skipped.
- Horizontal velocity: assumed from an onboard estimator (e.g. optical flow + IMU),
  modelled as the true velocity + white noise ``velocity_noise_std_mps``.

Control hierarchy (every inner step)
------------------------------------
1. References. The command is saturated like the kinematic model's
   (:func:`~.uav.saturate_uav_velocity`, yaw rate clipped) and passed through a
   first-order reference model, ``v̇_r = (v_cmd - v_r)/τ_r`` (``τ_r`` =
   ``reference_time_constant_s``) with ``|v̇_r,xy|`` limited to 70 % of ``g tan θ_max``
   and ``|v̇_r,z|`` to 70 % of the thrust margin; ``v̇_r`` is fed forward. The altitude
   reference integrates it, ``ż_r = v_r,z``; near the floor / ceiling ``v_r,z`` is
   limited to the braking speed ``√(2 a_z d)`` (``d`` = distance of ``z_r`` to the bound)
   so the reference stops on the bound, and ``z_r`` is kept within
   ``max_altitude_error_m`` of ``ĥ``. ``ψ_r += ψ̇ h``.
2. Outer loops → desired acceleration ``a_d``:
   horizontal PI on the velocity, ``a_xy = v̇_r,xy + K_v e_v + K_vi ∫e_v``,
   ``e_v = v_r,xy - v̂_xy``; altitude PID on the sonar filter,
   ``a_z = v̇_r,z + K_z (z_r - ĥ) + K_zd (v_r,z - v̂_z) + K_zi ∫(z_r - ĥ)``.
   Integrators are frozen while the corresponding axis is saturated (anti-windup).
3. Inversion of the translational dynamics (the high-level inputs):
   ``F = m (a_d + g e3) - F̂_d`` with the drag feed-forward ``F̂_d``
   (``drag_feedforward``): ``"accelerometer"`` (default) measures it. The thrust is along
   body z, so the accelerometer's body x and y readings are the drag's body components
   over m, gusts included; ``F̂_d = R̂ (d_x, d_y, F̂_b,z(v̂))`` with ``d`` the reading
   ``m f_acc,xy`` through a first-order low-pass filter (time constant
   ``drag_filter_time_constant_s``, 50 ms; started at the true drag at reset) and the
   body-z part from the drag model at zero wind. This is a disturbance observer: a gust
   is cancelled within the filter, rotor and attitude lags (≈ 0.1–0.2 s) instead of by
   the velocity integrator (the rotor-drag accelerometer effect, Martin & Salaün, "The
   true role of accelerometer feedback in quadrotor control", ICRA 2010). ``"model"``
   uses the drag model at zero wind, ``F̂_d = F_d(v̂)``, and leaves the gusts to the
   velocity PI. Limits, vertical
   first: ``F_z ∈ [T_min, T_max]``, then ``|F_xy| ≤ min(F_z tan θ_max, √(T_max² - F_z²))``,
   so the tilt of the thrust axis reference is at most ``max_tilt_rad`` and ``|F| ≤ T_max``.
   Attitude reference ``R_d = [b1 b2 b3]``, ``b3 = F/|F|``,
   ``b2 = b3 × (cos ψ_r, sin ψ_r, 0) / |·|``, ``b1 = b2 × b3``; thrust command
   ``T_cmd = clip(F · R̂ e3, T_min, T_max)``.
4. Attitude loop, PD on SO(3) on ``R̂`` and the gyro:
   ``e_R = ½ (R_dᵀ R̂ - R̂ᵀ R_d)^∨``, ``e_ω = ω_gyro - R̂ᵀ e3 ψ̇``,
   ``τ = J (-K_R e_R - K_ω e_ω) + ω_gyro × J ω_gyro`` (``K_R = diag(k, k, k_ψ)`` etc.).
5. Mixer: rotor thrusts for ``(T_cmd, τ)``; at saturation torque has priority over
   thrust (yaw torque is reduced first, then roll/pitch, then the collective is shifted
   into ``[f_min, f_max]``).

Outputs of a step (one camera frame, ``dt``)
--------------------------------------------
``position``/``rotation``/``attitude`` at the frame end; ``velocity`` = mean velocity
over the frame ``(p(t+dt) - p(t))/dt`` (m/s, W); ``omega_c`` = the constant camera-frame
body rate that carries ``R_c(t)`` to ``R_c(t+dt)``, ``log(R_c(t)ᵀ R_c(t+dt))/dt`` — the
frame average of ``D ω`` to second order, and exact for ``R_c(t+dt) = R_c(t)
exp(S(ω_c dt))``.

Default parameters (:class:`~.config.QuadrotorConfig`)
------------------------------------------------------
A 1 kg, '+' quadrotor of the AscTec Hummingbird / F450 class: J = diag(0.0075, 0.0075,
0.013) kg m², l = 0.17 m, τ_m = 30 ms, c = 0.016 m, 0 ≤ f_i ≤ 5 N (thrust/weight 2.0),
T ∈ [2, 17] N, θ_max = 0.35 rad (20°), C_l = diag(0.35, 0.35, 0.25) N s/m,
c_q = 0.03 N s²/m², gusts 1.0 m/s (horizontal) / 0.3 m/s (vertical) std with a 2 s
correlation time, inner loops at 10 × the camera rate (300 Hz). Gains: K_v = 3 /s,
K_vi = 1 /s²; K_z = 6 /s², K_zd = 4.5 /s, K_zi = 2 /s³ (closed-loop poles -2, -2, -0.5);
roll/pitch ω_n = 12 rad/s, ζ = 0.9 (K_R = 144, K_ω = 21.6); yaw K = 16, 8 (ω_n = 4,
ζ = 1); k_a = 2 /s; ω_f = 4 rad/s; drag feed-forward from the accelerometer, 50 ms.

Measured responses (defaults, gusts off, the paper's sensor noise, seeds 0–5;
``tests/sim/test_quadrotor.py``): a 0.5 m/s velocity step has a 10–90 % rise time of
0.40–0.43 s in x and y (overshoot ≤ 7 %) and 0.53–0.63 s in z (overshoot ≤ 5 %), at the
frame resolution of 33 ms; the mean error 4–7 s after the step is below 0.006 m/s
(x, y) and 0.002 m/s (z). Hovering 30 s: within 3 cm horizontally and 1 cm vertically,
tilt under 0.45°. With gusts of std σ (0.3–1.5 m/s) the horizontal velocity error has a
std of 0.033–0.043 σ and zero mean (0.09–0.13 σ with ``drag_feedforward="model"``; the
rise times and hover figures are the same in both modes); a constant wind leaves no
steady-state error (integral action). Cost: ≈ 0.4 ms per 30 Hz frame (pure-Python inner
loop, 10 inner steps).
"""

from __future__ import annotations

import math

import numpy as np

from .config import GRAVITY_MPS2, SensorConfig, UAVConfig
from .geometry import CAMERA_FROM_LEVEL, log_so3, rot_z
from .sensors import Sonar
from .uav import check_uav_reset, saturate_uav_velocity

__all__ = ["QuadrotorUAV", "quadrotor_allocation", "quadrotor_mixer"]

#: Noise draws per inner step: IMU attitude 3, gyro 3, accelerometer 3, velocity 2, gusts 3.
_NOISE_PER_STEP = 14

# The inner loop runs on plain Python floats (3×3 matrices as row-major 9-tuples): for
# 3-vectors this is several times faster than NumPy's per-call overhead.


def _mul(a, b):
    """Product of two row-major 3×3 matrices (9-tuples)."""
    a0, a1, a2, a3, a4, a5, a6, a7, a8 = a
    b0, b1, b2, b3, b4, b5, b6, b7, b8 = b
    return (
        a0 * b0 + a1 * b3 + a2 * b6,
        a0 * b1 + a1 * b4 + a2 * b7,
        a0 * b2 + a1 * b5 + a2 * b8,
        a3 * b0 + a4 * b3 + a5 * b6,
        a3 * b1 + a4 * b4 + a5 * b7,
        a3 * b2 + a4 * b5 + a5 * b8,
        a6 * b0 + a7 * b3 + a8 * b6,
        a6 * b1 + a7 * b4 + a8 * b7,
        a6 * b2 + a7 * b5 + a8 * b8,
    )


def _mul_tn(a, b):
    """``aᵀ b`` for row-major 3×3 matrices (9-tuples)."""
    a0, a1, a2, a3, a4, a5, a6, a7, a8 = a
    b0, b1, b2, b3, b4, b5, b6, b7, b8 = b
    return (
        a0 * b0 + a3 * b3 + a6 * b6,
        a0 * b1 + a3 * b4 + a6 * b7,
        a0 * b2 + a3 * b5 + a6 * b8,
        a1 * b0 + a4 * b3 + a7 * b6,
        a1 * b1 + a4 * b4 + a7 * b7,
        a1 * b2 + a4 * b5 + a7 * b8,
        a2 * b0 + a5 * b3 + a8 * b6,
        a2 * b1 + a5 * b4 + a8 * b7,
        a2 * b2 + a5 * b5 + a8 * b8,
    )


def _exp(x, y, z):
    """Rodrigues: ``exp(S(w))`` as a 9-tuple."""
    t2 = x * x + y * y + z * z
    if t2 < 1e-12:
        a, b = 1.0 - t2 / 6.0, 0.5 - t2 / 24.0
    else:
        t = math.sqrt(t2)
        a, b = math.sin(t) / t, (1.0 - math.cos(t)) / t2
    return (
        1.0 - b * (y * y + z * z),
        -a * z + b * x * y,
        a * y + b * x * z,
        a * z + b * x * y,
        1.0 - b * (x * x + z * z),
        -a * x + b * y * z,
        -a * y + b * x * z,
        a * x + b * y * z,
        1.0 - b * (x * x + y * y),
    )


def _log(r):
    """Rotation vector of a 9-tuple rotation (general case via :func:`log_so3`)."""
    sx, sy, sz = 0.5 * (r[7] - r[5]), 0.5 * (r[2] - r[6]), 0.5 * (r[3] - r[1])
    cos_t = 0.5 * (r[0] + r[4] + r[8] - 1.0)
    if cos_t < 0.0:  # large angle: rare here, use the robust general routine
        w = log_so3(np.array(r).reshape(3, 3))
        return float(w[0]), float(w[1]), float(w[2])
    sin_t = math.sqrt(sx * sx + sy * sy + sz * sz)
    k = 1.0 if sin_t < 1e-12 else math.atan2(sin_t, cos_t) / sin_t
    return k * sx, k * sy, k * sz


def _rpy(r):
    """Z-Y-X Euler angles (roll, pitch, yaw) of a 9-tuple rotation."""
    return (
        math.atan2(r[7], r[8]),
        math.asin(min(max(-r[6], -1.0), 1.0)),
        math.atan2(r[3], r[0]),
    )


def _from_rpy(roll, pitch, yaw):
    """``Rz(yaw) Ry(pitch) Rx(roll)`` as a 9-tuple."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return (
        cy * cp,
        cy * sp * sr - sy * cr,
        cy * sp * cr + sy * sr,
        sy * cp,
        sy * sp * sr + cy * cr,
        sy * sp * cr - cy * sr,
        -sp,
        cp * sr,
        cp * cr,
    )


def _orthonormalize(r) -> np.ndarray:
    """Nearest rotation (polar factor) to a nearly orthonormal 3×3 matrix."""
    u, _, vt = np.linalg.svd(np.asarray(r, dtype=float).reshape(3, 3))
    return u @ vt


def quadrotor_allocation(arm_length_m: float, drag_ratio_m: float) -> np.ndarray:
    """The 4×4 map from rotor thrusts (f1..f4) to (T, τx, τy, τz) of the '+' layout."""
    arm, c = float(arm_length_m), float(drag_ratio_m)
    return np.array(
        [
            [1.0, 1.0, 1.0, 1.0],
            [0.0, arm, 0.0, -arm],
            [-arm, 0.0, arm, 0.0],
            [c, -c, c, -c],
        ]
    )


def quadrotor_mixer(
    thrust_n: float,
    torque_nm,
    arm_length_m: float,
    drag_ratio_m: float,
    min_rotor_n: float,
    max_rotor_n: float,
) -> tuple[float, float, float, float]:
    """Rotor thrusts (f1..f4) realizing ``(thrust_n, torque_nm)`` within the rotor limits.

    Exact when feasible (the inverse of :func:`quadrotor_allocation`). Otherwise torque
    has priority over thrust: the yaw torque is scaled down first, then the roll/pitch
    torque, until the spread of the rotor thrusts fits ``[min_rotor_n, max_rotor_n]``;
    the collective is then shifted into that range.
    """
    arm, c = float(arm_length_m), float(drag_ratio_m)
    tx, ty, tz = float(torque_nm[0]), float(torque_nm[1]), float(torque_nm[2])
    px, py, yz = tx / (2.0 * arm), ty / (2.0 * arm), tz / (4.0 * c)
    d_rp = (-py, px, py, -px)
    d_y = (yz, -yz, yz, -yz)
    span = max_rotor_n - min_rotor_n
    sp_rp = 2.0 * max(abs(px), abs(py))  # max(d_rp) - min(d_rp)
    if sp_rp > span:
        k = span / sp_rp
        d = tuple(k * x for x in d_rp)
    else:
        d = tuple(a + b for a, b in zip(d_rp, d_y, strict=True))
        sp = max(d) - min(d)
        if sp > span:
            # The spread is convex in the yaw scale s, so interpolating its end values
            # gives an s whose spread fits the span.
            s = (span - sp_rp) / (sp - sp_rp)
            d = tuple(a + s * b for a, b in zip(d_rp, d_y, strict=True))
    base = 0.25 * float(thrust_n)
    f = [base + x for x in d]
    hi = max(f)
    if hi > max_rotor_n:
        f = [x - (hi - max_rotor_n) for x in f]
    lo = min(f)
    if lo < min_rotor_n:
        f = [x + (min_rotor_n - lo) for x in f]
    return tuple(min(max(x, min_rotor_n), max_rotor_n) for x in f)


class QuadrotorUAV:
    """Quadrotor with thrust + attitude inner loops (module docstring).

    Args:
        config: UAV limits (velocity, yaw rate, altitude envelope) and, in
            ``config.quadrotor``, the airframe, air and loop parameters.
        sensors: the noise of the onboard sonar and IMU that the low-level loops use
            (the simulator passes its own ``SimConfig.sensors``).

    Diagnostics (read-only): :attr:`body_rate_radps` (FLU), :attr:`velocity_end`,
    :attr:`rotor_thrusts_n`, :attr:`thrust_cmd_n`, :attr:`attitude_ref` (R_d, body FLU),
    :attr:`wind_mps`, :attr:`estimates` and :attr:`frame_extremes` (over the last step).
    """

    def __init__(
        self, config: UAVConfig | None = None, sensors: SensorConfig | None = None
    ) -> None:
        self.config = config if config is not None else UAVConfig(model="quadrotor")
        self.sensors = sensors if sensors is not None else SensorConfig()
        if not isinstance(self.config, UAVConfig):
            raise ValueError(f"config={self.config!r} must be a UAVConfig")
        if not isinstance(self.sensors, SensorConfig):
            raise ValueError(f"sensors={self.sensors!r} must be a SensorConfig")
        q = self.config.quadrotor
        self._q = q
        self._sonar = Sonar(self.sensors)
        # Limits of the reference model's acceleration (70 % of what the tilt and thrust
        # limits allow, leaving margin for the feedback).
        self._a_ref_xy = 0.7 * GRAVITY_MPS2 * math.tan(q.max_tilt_rad)
        self._a_ref_z = 0.7 * min(
            q.max_thrust_n / q.mass_kg - GRAVITY_MPS2, GRAVITY_MPS2 - q.min_thrust_n / q.mass_kg
        )
        # Anti-windup bounds on the integrators (their contribution to a_d, m/s²).
        ki_v, ki_z = q.velocity_ki_ps2, q.altitude_ki_ps3
        self._vint_max = GRAVITY_MPS2 * math.tan(q.max_tilt_rad) / ki_v if ki_v > 0 else 0.0
        self._zint_max = 0.5 * GRAVITY_MPS2 / ki_z if ki_z > 0 else 0.0
        self._drag_from_accel = q.drag_feedforward == "accelerometer"
        self.reset(np.array([0.0, 0.0, self.config.min_height_m]), 0.0, np.random.default_rng(0))

    # --- UAVModel state -------------------------------------------------------------
    @property
    def position(self) -> np.ndarray:
        """Centre-of-mass (= camera focus) position in W (m), shape (3,)."""
        return np.array(self._p)

    @property
    def rotation(self) -> np.ndarray:
        """Camera-to-world rotation ``R_c = R · diag(1, -1, -1)``, shape (3, 3)."""
        return np.array(self._R).reshape(3, 3) @ CAMERA_FROM_LEVEL

    @property
    def omega_c(self) -> np.ndarray:
        """Body rate over the last step in the camera frame (rad/s): ``log(R_c0ᵀ R_c1)/dt``."""
        return self._omega_c.copy()

    @property
    def velocity(self) -> np.ndarray:
        """Mean velocity over the last step, ``(p1 - p0)/dt``, in W (m/s)."""
        return self._v_mean.copy()

    @property
    def attitude(self) -> np.ndarray:
        """(roll, pitch, yaw) in rad of the body FLU frame."""
        return np.array(_rpy(self._R))

    @property
    def height_m(self) -> float:
        return float(self._p[2])

    # --- diagnostics ----------------------------------------------------------------
    @property
    def body_rate_radps(self) -> np.ndarray:
        """Instantaneous body rate ω (FLU, rad/s) at the end of the last step."""
        return np.array(self._w)

    @property
    def velocity_end(self) -> np.ndarray:
        """Instantaneous velocity (W, m/s) at the end of the last step."""
        return np.array(self._v)

    @property
    def rotor_thrusts_n(self) -> np.ndarray:
        """Rotor thrusts f1..f4 (N)."""
        return np.array(self._f)

    @property
    def thrust_cmd_n(self) -> float:
        """Collective thrust command T_cmd of the last inner step (N)."""
        return self._t_cmd

    @property
    def attitude_ref(self) -> np.ndarray:
        """Attitude reference R_d (body FLU to W) of the last inner step."""
        return np.array(self._R_d).reshape(3, 3)

    @property
    def wind_mps(self) -> np.ndarray:
        """Wind (mean + gust) in W at the end of the last step (m/s)."""
        return np.array(self._q.mean_wind_mps) + np.array(self._gust)

    @property
    def estimates(self) -> dict:
        """Onboard estimates: ``rotation`` (R̂, FLU to W), ``height_m``, ``vz_mps``."""
        return {
            "rotation": np.array(self._R_hat).reshape(3, 3),
            "height_m": self._h_hat,
            "vz_mps": self._vz_hat,
        }

    @property
    def frame_extremes(self) -> dict:
        """Extremes over the inner steps of the last step: ``max_tilt_ref_rad``,
        ``max_tilt_rad`` (true), ``min/max_thrust_cmd_n``, ``min/max_rotor_thrust_n``."""
        return dict(self._ext)

    def get_state(self) -> dict:
        """A copy of the full state (plant, estimators, references, integrators)."""
        return {
            "position": np.array(self._p),
            "attitude": self.attitude,
            "velocity": np.array(self._v),
            "rotation_body": np.array(self._R).reshape(3, 3),
            "body_rate": np.array(self._w),
            "rotor_thrusts": np.array(self._f),
            "gust": np.array(self._gust),
            "rotation_est": np.array(self._R_hat).reshape(3, 3),
            "height_est": self._h_hat,
            "vz_est": self._vz_hat,
            "velocity_ref": np.array(self._v_ref),
            "z_ref": self._z_ref,
            "yaw_ref": self._psi_ref,
            "velocity_integral": np.array(self._v_int),
            "altitude_integral": self._z_int,
            "omega_c": self._omega_c.copy(),
            "velocity_mean": self._v_mean.copy(),
            "at_altitude_limit": self.at_altitude_limit,
        }

    # --- reset ----------------------------------------------------------------------
    def check_reset(self, position, yaw: float) -> np.ndarray:
        """Validate :meth:`reset`'s arguments without changing anything; returns the position."""
        return check_uav_reset(self.config, position, yaw)

    def reset(self, position, yaw: float, rng: np.random.Generator) -> None:
        """Hover at ``position`` (m, W) with ``yaw`` (rad), level and at rest.

        Rotors at the hover thrust, estimators at the truth, references at the current
        state, integrators zero; the gust is drawn from its stationary distribution
        (3 normals from ``rng``, drawn also when the gusts are off).
        """
        pos = self.check_reset(position, yaw)
        q = self._q
        self._p = tuple(float(x) for x in pos)
        self._v = (0.0, 0.0, 0.0)
        self._R = tuple(float(x) for x in rot_z(float(yaw)).ravel())
        self._w = (0.0, 0.0, 0.0)
        self._f = (q.hover_thrust_n / 4.0,) * 4
        xi = rng.standard_normal(3)
        self._gust = (
            float(xi[0]) * q.gust_std_xy_mps,
            float(xi[1]) * q.gust_std_xy_mps,
            float(xi[2]) * q.gust_std_z_mps,
        )
        self._R_hat = self._R
        # The drag measurement's filter starts at the true drag (at rest, in the gust).
        _, _, _, dbx, dby, _ = _drag(
            self._R,
            -q.mean_wind_mps[0] - self._gust[0],
            -q.mean_wind_mps[1] - self._gust[1],
            -q.mean_wind_mps[2] - self._gust[2],
            *q.drag_linear_nspm,
            q.drag_quadratic_ns2pm2,
        )
        self._drag_b = (dbx, dby)
        self._h_hat = float(pos[2])
        self._vz_hat = 0.0
        self._v_ref = (0.0, 0.0, 0.0)
        self._z_ref = float(pos[2])
        self._psi_ref = float(yaw)
        self._v_int = (0.0, 0.0)
        self._z_int = 0.0
        self._sat_xy = False
        self._sat_z = False
        self._t_cmd = q.hover_thrust_n
        self._R_d = self._R
        self._omega_c = np.zeros(3)
        self._v_mean = np.zeros(3)
        self._ext: dict = {}
        self.at_altitude_limit = False

    # --- dynamics -------------------------------------------------------------------
    def step(self, velocity_cmd, yaw_rate_cmd: float, dt: float, rng: np.random.Generator) -> None:
        """Advance by ``dt`` seconds (one camera frame) holding the command.

        ``dt`` is split into ``inner_rate_multiple`` equal inner steps.

        Args:
            velocity_cmd: (3,) world-frame velocity (m/s); saturated like the kinematic
                model's.
            yaw_rate_cmd: yaw rate (rad/s, CCW about world z), clipped.
            dt: step (s), > 0.
            rng: the simulation's generator: one sonar draw, then an (n, 14) block for
                the IMU attitude, gyro, accelerometer, velocity estimate and gusts.
        """
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"dt={dt!r} must be a positive finite number (s)")
        cfg, q = self.config, self._q
        v_cmd = saturate_uav_velocity(velocity_cmd, cfg)
        yaw_rate = min(max(float(yaw_rate_cmd), -cfg.max_yaw_rate_radps), cfg.max_yaw_rate_radps)
        n = q.inner_rate_multiple
        h = dt / n

        rot_c0 = self.rotation
        p0 = np.array(self._p)
        reading = self._sonar.read(p0, rot_c0, rng)  # the sonar runs at the frame rate
        noise = rng.standard_normal((n, _NOISE_PER_STEP)).tolist()

        self.at_altitude_limit = False
        self._ext = {
            "max_tilt_ref_rad": 0.0,
            "max_tilt_rad": 0.0,
            "min_thrust_cmd_n": math.inf,
            "max_thrust_cmd_n": -math.inf,
            "min_rotor_thrust_n": math.inf,
            "max_rotor_thrust_n": -math.inf,
        }
        cmd = (float(v_cmd[0]), float(v_cmd[1]), float(v_cmd[2]))
        for i in range(n):
            self._inner_step(cmd, yaw_rate, h, dt, noise[i], reading if i == 0 else None)

        # Remove the rounding drift of the products of rotations once per frame.
        self._R = tuple(_orthonormalize(self._R).ravel().tolist())
        self._R_hat = tuple(_orthonormalize(self._R_hat).ravel().tolist())
        self._v_mean = (np.array(self._p) - p0) / dt
        self._omega_c = log_so3(rot_c0.T @ self.rotation) / dt

    def _inner_step(self, cmd, yaw_rate, h, frame_dt, xi, reading) -> None:
        cfg, q, sens = self.config, self._q, self.sensors
        g, m = GRAVITY_MPS2, q.mass_kg
        jx, jy, jz = q.inertia_kgm2
        cl0, cl1, cl2 = q.drag_linear_nspm
        cq = q.drag_quadratic_ns2pm2
        R = self._R
        px, py, pz = self._p
        vx, vy, vz = self._v
        wx, wy, wz = self._w
        ext = self._ext

        # --- gusts (exact Ornstein–Uhlenbeck step) and drag on the air-relative velocity
        a_g = math.exp(-h / q.gust_time_constant_s)
        b_g = math.sqrt(1.0 - a_g * a_g)
        gx, gy, gz = self._gust
        gx = a_g * gx + b_g * q.gust_std_xy_mps * xi[11]
        gy = a_g * gy + b_g * q.gust_std_xy_mps * xi[12]
        gz = a_g * gz + b_g * q.gust_std_z_mps * xi[13]
        self._gust = (gx, gy, gz)
        mw = q.mean_wind_mps
        fdx, fdy, fdz, fbx, fby, fbz = _drag(
            R, vx - mw[0] - gx, vy - mw[1] - gy, vz - mw[2] - gz, cl0, cl1, cl2, cq
        )

        # --- onboard sensors
        f1, f2, f3, f4 = self._f
        thrust = f1 + f2 + f3 + f4
        sa = sens.imu_attitude_noise_std_rad
        roll, pitch, yaw = _rpy(R)
        r_imu = _from_rpy(roll + sa * xi[0], pitch + sa * xi[1], yaw + sa * xi[2])
        sg = sens.gyro_noise_std_radps
        ox, oy, oz = wx + sg * xi[3], wy + sg * xi[4], wz + sg * xi[5]  # gyro
        sacc = q.accel_noise_std_mps2
        acx = fbx / m + sacc * xi[6]
        acy = fby / m + sacc * xi[7]
        acz = (thrust + fbz) / m + sacc * xi[8]
        sv = q.velocity_noise_std_mps
        vex, vey = vx + sv * xi[9], vy + sv * xi[10]

        # --- attitude filter: gyro prediction, correction toward the IMU attitude
        rh = _mul(self._R_hat, _exp(ox * h, oy * h, oz * h))
        ex, ey, ez = _log(_mul_tn(rh, r_imu))
        k = q.attitude_filter_gain_ps * h
        rh = _mul(rh, _exp(k * ex, k * ey, k * ez))
        self._R_hat = rh

        # --- vertical filter: accelerometer prediction, sonar correction
        a_z = rh[6] * acx + rh[7] * acy + rh[8] * acz - g
        h_hat = self._h_hat + self._vz_hat * h + 0.5 * a_z * h * h
        vz_hat = self._vz_hat + a_z * h
        if reading is not None and reading.valid:
            h_sonar = reading.range_m * max(rh[8], 0.0)  # r cos(tilt), with R̂
            nu = h_sonar - h_hat
            wf = q.altitude_filter_omega_radps
            h_hat += min(2.0 * wf * frame_dt, 1.0) * nu
            vz_hat += wf * wf * frame_dt * nu
        self._h_hat, self._vz_hat = h_hat, vz_hat

        # --- references: rate-limited first-order model of the command
        tau_r = q.reference_time_constant_s
        vrx, vry, vrz = self._v_ref
        dvx, dvy = (cmd[0] - vrx) / tau_r, (cmd[1] - vry) / tau_r
        dn = math.hypot(dvx, dvy)
        if dn > self._a_ref_xy:
            dvx, dvy = dvx * self._a_ref_xy / dn, dvy * self._a_ref_xy / dn
        vrx, vry = vrx + dvx * h, vry + dvy * h
        # Vertical: brake so that the reference stops at the floor / ceiling.
        a_z_ref, z_ref = self._a_ref_z, self._z_ref
        v_lo = -math.sqrt(2.0 * a_z_ref * max(z_ref - cfg.min_height_m, 0.0))
        v_hi = math.sqrt(2.0 * a_z_ref * max(cfg.max_height_m - z_ref, 0.0))
        if cmd[2] < v_lo or cmd[2] > v_hi:
            self.at_altitude_limit = True  # the envelope cuts the vertical command
        cmd_z = min(max(cmd[2], v_lo), v_hi)
        vrz_new = vrz + min(max((cmd_z - vrz) / tau_r, -a_z_ref), a_z_ref) * h
        vrz_new = min(max(vrz_new, v_lo), v_hi)
        dvz, vrz = (vrz_new - vrz) / h, vrz_new
        z_ref = min(max(z_ref + vrz * h, cfg.min_height_m), cfg.max_height_m)
        err = q.max_altitude_error_m
        z_ref = min(max(z_ref, h_hat - err), h_hat + err)
        self._v_ref, self._z_ref = (vrx, vry, vrz), z_ref
        self._psi_ref = math.remainder(self._psi_ref + yaw_rate * h, 2.0 * math.pi)

        # --- outer loops: desired acceleration (feed-forward + PI / PID)
        evx, evy = vrx - vex, vry - vey
        ez_ = z_ref - h_hat
        ix, iy = self._v_int
        if not self._sat_xy:
            lim = self._vint_max
            ix = min(max(ix + evx * h, -lim), lim)
            iy = min(max(iy + evy * h, -lim), lim)
            self._v_int = (ix, iy)
        if not self._sat_z:
            lim = self._zint_max
            self._z_int = min(max(self._z_int + ez_ * h, -lim), lim)
        adx = dvx + q.velocity_kp_ps * evx + q.velocity_ki_ps2 * ix
        ady = dvy + q.velocity_kp_ps * evy + q.velocity_ki_ps2 * iy
        adz = (
            dvz
            + q.altitude_kp_ps2 * ez_
            + q.altitude_kd_ps * (vrz - vz_hat)
            + q.altitude_ki_ps3 * self._z_int
        )

        # --- inversion of the translational dynamics (drag feed-forward)
        dhx, dhy, dhz, mbx, mby, mbz = _drag(rh, vex, vey, vz_hat, cl0, cl1, cl2, cq)
        if self._drag_from_accel:
            # Thrust is along body z: the accelerometer's body x, y readings are F_d,b / m.
            dbx, dby = self._drag_b
            a_d = 1.0 - math.exp(-h / q.drag_filter_time_constant_s)
            dbx += a_d * (m * acx - dbx)
            dby += a_d * (m * acy - dby)
            self._drag_b = (dbx, dby)
            dhx = rh[0] * dbx + rh[1] * dby + rh[2] * mbz
            dhy = rh[3] * dbx + rh[4] * dby + rh[5] * mbz
            dhz = rh[6] * dbx + rh[7] * dby + rh[8] * mbz
        fx, fy, fz = m * adx - dhx, m * ady - dhy, m * (adz + g) - dhz
        fz_lim = min(max(fz, q.min_thrust_n), q.max_thrust_n)
        self._sat_z = fz_lim != fz
        fh_max = min(
            fz_lim * math.tan(q.max_tilt_rad),
            math.sqrt(max(q.max_thrust_n**2 - fz_lim * fz_lim, 0.0)),
        )
        fh = math.hypot(fx, fy)
        self._sat_xy = fh > fh_max
        if self._sat_xy:
            fx, fy = fx * fh_max / fh, fy * fh_max / fh
        fz = fz_lim
        fn = math.sqrt(fx * fx + fy * fy + fz * fz)
        b3x, b3y, b3z = fx / fn, fy / fn, fz / fn
        c1x, c1y = math.cos(self._psi_ref), math.sin(self._psi_ref)
        b2x, b2y, b2z = -b3z * c1y, b3z * c1x, b3x * c1y - b3y * c1x  # b3 × c1
        n2 = math.sqrt(b2x * b2x + b2y * b2y + b2z * b2z)
        b2x, b2y, b2z = b2x / n2, b2y / n2, b2z / n2
        b1x, b1y, b1z = b2y * b3z - b2z * b3y, b2z * b3x - b2x * b3z, b2x * b3y - b2y * b3x
        r_d = (b1x, b2x, b3x, b1y, b2y, b3y, b1z, b2z, b3z)
        self._R_d = r_d
        t_cmd = min(max(fx * rh[2] + fy * rh[5] + fz * rh[8], q.min_thrust_n), q.max_thrust_n)
        self._t_cmd = t_cmd

        # --- attitude loop: PD on SO(3) with R̂ and the gyro
        e = _mul_tn(r_d, rh)
        erx, ery, erz = 0.5 * (e[7] - e[5]), 0.5 * (e[2] - e[6]), 0.5 * (e[3] - e[1])
        ewx, ewy, ewz = ox - rh[6] * yaw_rate, oy - rh[7] * yaw_rate, oz - rh[8] * yaw_rate
        kp, kd = q.attitude_kp_ps2, q.attitude_kd_ps
        tx = jx * (-kp * erx - kd * ewx) + (jz - jy) * oy * oz
        ty = jy * (-kp * ery - kd * ewy) + (jx - jz) * oz * ox
        tz = jz * (-q.yaw_kp_ps2 * erz - q.yaw_kd_ps * ewz) + (jy - jx) * ox * oy
        f_cmd = quadrotor_mixer(
            t_cmd,
            (tx, ty, tz),
            q.arm_length_m,
            q.rotor_drag_ratio_m,
            q.min_rotor_thrust_n,
            q.max_rotor_thrust_n,
        )

        # --- plant: rotor lag (exact), rigid body (semi-implicit Euler, exact SO(3) step)
        a_m = 1.0 - math.exp(-h / q.rotor_time_constant_s)
        f1 += (f_cmd[0] - f1) * a_m
        f2 += (f_cmd[1] - f2) * a_m
        f3 += (f_cmd[2] - f3) * a_m
        f4 += (f_cmd[3] - f4) * a_m
        self._f = (f1, f2, f3, f4)
        arm, c = q.arm_length_m, q.rotor_drag_ratio_m
        thrust = f1 + f2 + f3 + f4
        mx, my, mz = arm * (f2 - f4), arm * (f3 - f1), c * (f1 - f2 + f3 - f4)
        vx += ((thrust * R[2] + fdx) / m) * h
        vy += ((thrust * R[5] + fdy) / m) * h
        vz += ((thrust * R[8] + fdz) / m - g) * h
        px, py, pz = px + vx * h, py + vy * h, pz + vz * h
        wx += (mx - (jz - jy) * wy * wz) / jx * h
        wy += (my - (jx - jz) * wz * wx) / jy * h
        wz += (mz - (jy - jx) * wx * wy) / jz * h
        R = _mul(R, _exp(wx * h, wy * h, wz * h))
        # Virtual floor / ceiling: an inelastic contact.
        if pz < cfg.min_height_m:
            pz, vz = cfg.min_height_m, max(vz, 0.0)
            self.at_altitude_limit = True
        elif pz > cfg.max_height_m:
            pz, vz = cfg.max_height_m, min(vz, 0.0)
            self.at_altitude_limit = True
        self._p, self._v, self._w, self._R = (px, py, pz), (vx, vy, vz), (wx, wy, wz), R

        ext["max_tilt_ref_rad"] = max(ext["max_tilt_ref_rad"], math.acos(min(b3z, 1.0)))
        ext["max_tilt_rad"] = max(ext["max_tilt_rad"], math.acos(min(max(R[8], -1.0), 1.0)))
        ext["min_thrust_cmd_n"] = min(ext["min_thrust_cmd_n"], t_cmd)
        ext["max_thrust_cmd_n"] = max(ext["max_thrust_cmd_n"], t_cmd)
        ext["min_rotor_thrust_n"] = min(ext["min_rotor_thrust_n"], f1, f2, f3, f4)
        ext["max_rotor_thrust_n"] = max(ext["max_rotor_thrust_n"], f1, f2, f3, f4)


def _drag(r, vax, vay, vaz, cl0, cl1, cl2, cq):
    """Drag for the air-relative velocity ``v_a`` (W): force in W and in the body frame.

    ``F_d = -R C_l Rᵀ v_a - c_q |v_a| v_a``; ``r`` is the body-to-world 9-tuple.
    """
    bx = r[0] * vax + r[3] * vay + r[6] * vaz  # Rᵀ v_a
    by = r[1] * vax + r[4] * vay + r[7] * vaz
    bz = r[2] * vax + r[5] * vay + r[8] * vaz
    k = cq * math.sqrt(vax * vax + vay * vay + vaz * vaz)
    fbx, fby, fbz = -cl0 * bx - k * bx, -cl1 * by - k * by, -cl2 * bz - k * bz
    return (
        r[0] * fbx + r[1] * fby + r[2] * fbz,
        r[3] * fbx + r[4] * fby + r[5] * fbz,
        r[6] * fbx + r[7] * fby + r[8] * fbz,
        fbx,
        fby,
        fbz,
    )
