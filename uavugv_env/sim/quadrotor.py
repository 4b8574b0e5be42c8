"""Quadrotor UAV: rigid-body dynamics, rotor lag, drag, gusts, and its own inner loops.

:class:`QuadrotorUAV` (:class:`BatchQuadrotorUAV` for B worlds) is a drop-in replacement
for :class:`~uavugv_env.sim.uav.KinematicUAV` (``UAVConfig(model="quadrotor")``): it
takes the same world-frame velocity command and yaw rate, and satisfies the same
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
steady-state error (integral action).

Batch and implementation
------------------------
:class:`BatchQuadrotorUAV` holds B worlds as (B, ...) arrays; :class:`QuadrotorUAV` is its
B = 1 view (one implementation). A frame is one numba kernel call over the stepped
worlds (the inner steps of each world on scalars, 3×3 matrices as 9-tuples), then the
per-frame orthonormalization (numpy SVD), mean velocity and ``omega_c`` for all of them
at once. The kernel reproduces the former pure-Python loop operation for operation
(bit-identical trajectories, ``tests/sim/test_uav_batch.py``). Cost per world and frame
(defaults; ratios measured side by side on a shared 2-core machine): the B = 1 view is
3–4× faster than the former pure-Python loop (≈ 0.4 ms per 30 Hz frame unloaded), a
batch of 256 worlds 26–33× (about half of its time in the SVDs). The kernel's first
compilation takes some seconds; numba caches it on disk.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .batch import sonar_ranges
from .config import GRAVITY_MPS2, SensorConfig, UAVConfig
from .geometry import CAMERA_FROM_LEVEL
from .uav import (
    _BatchUAV,
    _clip,
    _pmax,
    _pmin,
    _SingleUAV,
    check_batch_size,
    check_step,
    log_so3_rows,
    saturate_uav_velocities,
    world_normals,
)

__all__ = ["BatchQuadrotorUAV", "QuadrotorUAV", "quadrotor_allocation", "quadrotor_mixer"]

#: Noise draws per inner step: IMU attitude 3, gyro 3, accelerometer 3, velocity 2, gusts 3.
_NOISE_PER_STEP = 14

#: Keys of :attr:`BatchQuadrotorUAV.frame_extremes`, in the order of its (B, 6) array.
EXTREMES = (
    "max_tilt_ref_rad",
    "max_tilt_rad",
    "min_thrust_cmd_n",
    "max_thrust_cmd_n",
    "min_rotor_thrust_n",
    "max_rotor_thrust_n",
)
_EXT_START = np.array([0.0, 0.0, math.inf, -math.inf, math.inf, -math.inf])

# The inner loop is a numba kernel over worlds (one call per frame for the stepped
# worlds); each world's state is held in scalars over the inner steps, 3×3 matrices as
# row-major 9-tuples. Its arithmetic is that of the readable Python model it replaced,
# operation for operation, with Python's semantics where they matter: ``max``/``min``
# keep their first argument on ties (signed zeros), ``math.hypot`` and
# ``math.remainder`` through :func:`_hypot` / :func:`_remainder` (correctly rounded; the
# same results as CPython's), the transcendental functions from the C library (as
# CPython's ``math``).


@njit(cache=True)
def _two_prod(a, b):
    """``a b`` as ``p + e`` exactly (Dekker's product with Veltkamp's split)."""
    p = a * b
    t = 134217729.0 * a  # 2**27 + 1
    ah = t - (t - a)
    al = a - ah
    t = 134217729.0 * b
    bh = t - (t - b)
    bl = b - bh
    return p, ((ah * bh - p) + ah * bl + al * bh) + al * bl


@njit(cache=True)
def _hypot(x, y):
    """``√(x² + y²)`` correctly rounded in practice: the square sum in double-double,
    one Newton correction of its square root (agrees with ``math.hypot``)."""
    x, y = abs(x), abs(y)
    if y > x:
        x, y = y, x
    if not x < math.inf:  # inf or nan
        return x if (x == math.inf or y != y) else x + y
    if y == 0.0:
        return x
    scale = 1.0
    if x > 2.0**500:  # keep the squares finite and normal (power-of-2 scaling is exact)
        scale, x, y = 2.0**600, x * 2.0**-600, y * 2.0**-600
    elif x < 2.0**-450:
        scale, x, y = 2.0**-600, x * 2.0**600, y * 2.0**600
    p1, e1 = _two_prod(x, x)
    p2, e2 = _two_prod(y, y)
    s = p1 + p2
    lo = ((p1 - s) + p2) + (e1 + e2)
    h = math.sqrt(s + lo)
    hh, he = _two_prod(h, h)
    r = ((s - hh) - he) + lo
    return (h + r / (2.0 * h)) * scale


@njit(cache=True)
def _remainder(x, y):
    """IEEE ``remainder(x, y)`` for a finite ``y > 0`` (``math.remainder``): ``x - n y``
    with ``n`` the integer nearest ``x / y`` (ties to even), computed exactly."""
    r = np.fmod(x, 2.0 * y)  # exact; |r| < 2y, the sign of x
    a = abs(r)
    if a < y:
        if a > 0.5 * y:  # a == y/2: n even (0), keep a
            a = a - y
    else:
        b = a - y  # exact (Sterbenz)
        a = a - 2.0 * y if b >= 0.5 * y else b  # b == y/2: n even (2)
    return -a if math.copysign(1.0, r) < 0.0 else a


@njit(cache=True)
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


@njit(cache=True)
def _mul_tn(a, b):
    """``aᵀ b`` for row-major 3×3 matrices (9-tuples): :func:`_mul` of the transpose."""
    return _mul((a[0], a[3], a[6], a[1], a[4], a[7], a[2], a[5], a[8]), b)


@njit(cache=True)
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


@njit(cache=True)
def _log(r):
    """Rotation vector of a 9-tuple rotation (:func:`~.geometry.log_so3`'s rules)."""
    sx, sy, sz = 0.5 * (r[7] - r[5]), 0.5 * (r[2] - r[6]), 0.5 * (r[3] - r[1])
    cos_t = 0.5 * (r[0] + r[4] + r[8] - 1.0)
    sin_t = math.sqrt(sx * sx + sy * sy + sz * sz)
    if cos_t >= 0.0:  # the case of the filter: a small correction
        k = 1.0 if sin_t < 1e-12 else math.atan2(sin_t, cos_t) / sin_t
        return k * sx, k * sy, k * sz
    # Beyond a quarter turn (not reached in flight): log_so3's general rules.
    cos_t = (r[0] + r[4] + r[8] - 1.0) / 2.0
    theta = math.atan2(sin_t, cos_t)
    if cos_t > -0.9:
        k = theta / sin_t
        return k * sx, k * sy, k * sz
    # Near π: (R + Rᵀ)/2 - cos θ I = (1 - cos θ) a aᵀ; the column of the largest diagonal.
    d0, d1, d2 = r[0] - cos_t, r[4] - cos_t, r[8] - cos_t
    if d0 >= d1 and d0 >= d2:
        ax, ay, az = d0, 0.5 * (r[1] + r[3]), 0.5 * (r[2] + r[6])
    elif d1 >= d2:
        ax, ay, az = 0.5 * (r[1] + r[3]), d1, 0.5 * (r[5] + r[7])
    else:
        ax, ay, az = 0.5 * (r[2] + r[6]), 0.5 * (r[5] + r[7]), d2
    n = math.sqrt(ax * ax + ay * ay + az * az)
    if ax * sx + ay * sy + az * sz < 0.0:
        n = -n
    return theta * ax / n, theta * ay / n, theta * az / n


@njit(cache=True)
def _rpy(r):
    """Z-Y-X Euler angles (roll, pitch, yaw) of a 9-tuple rotation."""
    return (
        math.atan2(r[7], r[8]),
        math.asin(_clip(-r[6], -1.0, 1.0)),
        math.atan2(r[3], r[0]),
    )


@njit(cache=True)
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


@njit(cache=True)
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


@njit(cache=True)
def _mix(thrust, tx, ty, tz, arm, c, f_lo, f_hi):
    """The mixer of :func:`quadrotor_mixer` (its docstring), on floats."""
    px, py, yz = tx / (2.0 * arm), ty / (2.0 * arm), tz / (4.0 * c)
    span = f_hi - f_lo
    sp_rp = 2.0 * _pmax(abs(px), abs(py))  # max(d_rp) - min(d_rp)
    # d_rp = (-py, px, py, -px), d_y = (yz, -yz, yz, -yz)
    if sp_rp > span:
        k = span / sp_rp
        d0, d1, d2, d3 = k * -py, k * px, k * py, k * -px
    else:
        d0, d1, d2, d3 = -py + yz, px + -yz, py + yz, -px + -yz
        sp = _pmax(_pmax(_pmax(d0, d1), d2), d3) - _pmin(_pmin(_pmin(d0, d1), d2), d3)
        if sp > span:
            # The spread is convex in the yaw scale s, so interpolating its end values
            # gives an s whose spread fits the span.
            s = (span - sp_rp) / (sp - sp_rp)
            d0, d1, d2, d3 = -py + s * yz, px + s * -yz, py + s * yz, -px + s * -yz
    base = 0.25 * thrust
    f0, f1, f2, f3 = base + d0, base + d1, base + d2, base + d3
    hi = _pmax(_pmax(_pmax(f0, f1), f2), f3)
    if hi > f_hi:
        e = hi - f_hi
        f0, f1, f2, f3 = f0 - e, f1 - e, f2 - e, f3 - e
    lo = _pmin(_pmin(_pmin(f0, f1), f2), f3)
    if lo < f_lo:
        e = f_lo - lo
        f0, f1, f2, f3 = f0 + e, f1 + e, f2 + e, f3 + e
    return (
        _clip(f0, f_lo, f_hi),
        _clip(f1, f_lo, f_hi),
        _clip(f2, f_lo, f_hi),
        _clip(f3, f_lo, f_hi),
    )


# Indices of the kernel's parameter vector (BatchQuadrotorUAV._params).
(
    _G, _M, _JX, _JY, _JZ, _CL0, _CL1, _CL2, _CQ, _AG, _BG, _GSXY, _GSZ, _MW0, _MW1, _MW2,
    _SA, _SG, _SACC, _SV, _KA, _WF, _TAUR, _AREFXY, _AREFZ, _HMIN, _HMAX, _ERRZ, _VINTMAX,
    _ZINTMAX, _KV, _KVI, _KZ, _KZD, _KZI, _ACCEL, _AD, _TMIN, _TMAX, _TANTILT, _TMAX2,
    _KR, _KW, _KYP, _KYD, _ARM, _CDRAG, _FMIN, _FMAX, _AM, _NPARAMS,
) = range(51)  # fmt: skip


@njit(cache=True)
def _frames(
    idx, cmd, yaw_rate, h, frame_dt, noise, sonar_range, sonar_valid, prm,
    p, v, R, w, f, gust, R_hat, drag_b, h_hat, vz_hat, v_ref, z_ref, psi_ref, v_int,
    z_int, sat, t_cmd, R_d, limit, ext,
):  # fmt: skip
    """One frame (``noise.shape[1]`` inner steps of ``h`` s) for the worlds ``idx``.

    ``cmd`` (k, 3) saturated velocity commands and ``yaw_rate`` (k,) clipped rates,
    aligned with ``idx``; ``noise`` (k, n, 14) standard normals; ``sonar_range`` and
    ``sonar_valid`` (k,) the frame's sonar reading (used at the first inner step). The
    state arrays (B, ...) are updated in place for the worlds ``idx`` (module docstring,
    "Control hierarchy" and "Plant").
    """
    g, m = prm[_G], prm[_M]
    jx, jy, jz = prm[_JX], prm[_JY], prm[_JZ]
    cl0, cl1, cl2, cq = prm[_CL0], prm[_CL1], prm[_CL2], prm[_CQ]
    min_h, max_h = prm[_HMIN], prm[_HMAX]
    a_ref_xy, a_ref_z, tau_r = prm[_AREFXY], prm[_AREFZ], prm[_TAUR]
    two_pi = 2.0 * math.pi
    n = noise.shape[1]
    for j in range(idx.shape[0]):
        i = idx[j]
        cx, cy, cz = cmd[j, 0], cmd[j, 1], cmd[j, 2]
        yr = yaw_rate[j]
        Rw = (R[i, 0], R[i, 1], R[i, 2], R[i, 3], R[i, 4], R[i, 5], R[i, 6], R[i, 7], R[i, 8])
        rh = (
            R_hat[i, 0], R_hat[i, 1], R_hat[i, 2], R_hat[i, 3], R_hat[i, 4], R_hat[i, 5],
            R_hat[i, 6], R_hat[i, 7], R_hat[i, 8],
        )  # fmt: skip
        r_d = (
            R_d[i, 0], R_d[i, 1], R_d[i, 2], R_d[i, 3], R_d[i, 4], R_d[i, 5], R_d[i, 6],
            R_d[i, 7], R_d[i, 8],
        )  # fmt: skip
        px, py, pz = p[i, 0], p[i, 1], p[i, 2]
        vx, vy, vz = v[i, 0], v[i, 1], v[i, 2]
        wx, wy, wz = w[i, 0], w[i, 1], w[i, 2]
        f1, f2, f3, f4 = f[i, 0], f[i, 1], f[i, 2], f[i, 3]
        gx, gy, gz = gust[i, 0], gust[i, 1], gust[i, 2]
        dbx, dby = drag_b[i, 0], drag_b[i, 1]
        hh, vzh = h_hat[i], vz_hat[i]
        vrx, vry, vrz = v_ref[i, 0], v_ref[i, 1], v_ref[i, 2]
        zr, psi = z_ref[i], psi_ref[i]
        ix, iy, iz = v_int[i, 0], v_int[i, 1], z_int[i]
        sat_xy, sat_z = sat[i, 0], sat[i, 1]
        tc = t_cmd[i]
        lim = False
        e_tilt_ref, e_tilt, e_tmin, e_tmax, e_fmin, e_fmax = (
            0.0, 0.0, math.inf, -math.inf, math.inf, -math.inf
        )  # fmt: skip
        for s in range(n):
            xi = noise[j, s]
            # --- gusts (exact Ornstein–Uhlenbeck step) and drag on the air-relative velocity
            gx = prm[_AG] * gx + prm[_BG] * prm[_GSXY] * xi[11]
            gy = prm[_AG] * gy + prm[_BG] * prm[_GSXY] * xi[12]
            gz = prm[_AG] * gz + prm[_BG] * prm[_GSZ] * xi[13]
            fdx, fdy, fdz, fbx, fby, fbz = _drag(
                Rw, vx - prm[_MW0] - gx, vy - prm[_MW1] - gy, vz - prm[_MW2] - gz,
                cl0, cl1, cl2, cq,
            )  # fmt: skip

            # --- onboard sensors
            thrust = f1 + f2 + f3 + f4
            sa = prm[_SA]
            roll, pitch, yaw = _rpy(Rw)
            r_imu = _from_rpy(roll + sa * xi[0], pitch + sa * xi[1], yaw + sa * xi[2])
            sg = prm[_SG]
            ox, oy, oz = wx + sg * xi[3], wy + sg * xi[4], wz + sg * xi[5]  # gyro
            sacc = prm[_SACC]
            acx = fbx / m + sacc * xi[6]
            acy = fby / m + sacc * xi[7]
            acz = (thrust + fbz) / m + sacc * xi[8]
            sv = prm[_SV]
            vex, vey = vx + sv * xi[9], vy + sv * xi[10]

            # --- attitude filter: gyro prediction, correction toward the IMU attitude
            rh = _mul(rh, _exp(ox * h, oy * h, oz * h))
            ex, ey, ez = _log(_mul_tn(rh, r_imu))
            k = prm[_KA]
            rh = _mul(rh, _exp(k * ex, k * ey, k * ez))

            # --- vertical filter: accelerometer prediction, sonar correction
            a_z = rh[6] * acx + rh[7] * acy + rh[8] * acz - g
            h_new = hh + vzh * h + 0.5 * a_z * h * h
            vz_new = vzh + a_z * h
            if s == 0 and sonar_valid[j]:
                h_sonar = sonar_range[j] * _pmax(rh[8], 0.0)  # r cos(tilt), with R̂
                nu = h_sonar - h_new
                wf = prm[_WF]
                h_new += _pmin(2.0 * wf * frame_dt, 1.0) * nu
                vz_new += wf * wf * frame_dt * nu
            hh, vzh = h_new, vz_new

            # --- references: rate-limited first-order model of the command
            dvx, dvy = (cx - vrx) / tau_r, (cy - vry) / tau_r
            dn = _hypot(dvx, dvy)
            if dn > a_ref_xy:
                dvx, dvy = dvx * a_ref_xy / dn, dvy * a_ref_xy / dn
            vrx, vry = vrx + dvx * h, vry + dvy * h
            # Vertical: brake so that the reference stops at the floor / ceiling.
            v_lo = -math.sqrt(2.0 * a_ref_z * _pmax(zr - min_h, 0.0))
            v_hi = math.sqrt(2.0 * a_ref_z * _pmax(max_h - zr, 0.0))
            if cz < v_lo or cz > v_hi:
                lim = True  # the envelope cuts the vertical command
            cmd_z = _clip(cz, v_lo, v_hi)
            vrz_new = vrz + _clip((cmd_z - vrz) / tau_r, -a_ref_z, a_ref_z) * h
            vrz_new = _clip(vrz_new, v_lo, v_hi)
            dvz, vrz = (vrz_new - vrz) / h, vrz_new
            zr = _clip(zr + vrz * h, min_h, max_h)
            err = prm[_ERRZ]
            zr = _clip(zr, hh - err, hh + err)
            psi = _remainder(psi + yr * h, two_pi)

            # --- outer loops: desired acceleration (feed-forward + PI / PID)
            evx, evy = vrx - vex, vry - vey
            ez_ = zr - hh
            if not sat_xy:
                ix = _clip(ix + evx * h, -prm[_VINTMAX], prm[_VINTMAX])
                iy = _clip(iy + evy * h, -prm[_VINTMAX], prm[_VINTMAX])
            if not sat_z:
                iz = _clip(iz + ez_ * h, -prm[_ZINTMAX], prm[_ZINTMAX])
            adx = dvx + prm[_KV] * evx + prm[_KVI] * ix
            ady = dvy + prm[_KV] * evy + prm[_KVI] * iy
            adz = dvz + prm[_KZ] * ez_ + prm[_KZD] * (vrz - vzh) + prm[_KZI] * iz

            # --- inversion of the translational dynamics (drag feed-forward)
            dhx, dhy, dhz, mbx, mby, mbz = _drag(rh, vex, vey, vzh, cl0, cl1, cl2, cq)
            if prm[_ACCEL] != 0.0:
                # Thrust is along body z: the accelerometer's body x, y readings are F_d,b / m.
                a_d = prm[_AD]
                dbx += a_d * (m * acx - dbx)
                dby += a_d * (m * acy - dby)
                dhx = rh[0] * dbx + rh[1] * dby + rh[2] * mbz
                dhy = rh[3] * dbx + rh[4] * dby + rh[5] * mbz
                dhz = rh[6] * dbx + rh[7] * dby + rh[8] * mbz
            fx, fy, fz = m * adx - dhx, m * ady - dhy, m * (adz + g) - dhz
            fz_lim = _clip(fz, prm[_TMIN], prm[_TMAX])
            sat_z = fz_lim != fz
            fh_max = _pmin(
                fz_lim * prm[_TANTILT], math.sqrt(_pmax(prm[_TMAX2] - fz_lim * fz_lim, 0.0))
            )
            fh = _hypot(fx, fy)
            sat_xy = fh > fh_max
            if sat_xy:
                fx, fy = fx * fh_max / fh, fy * fh_max / fh
            fz = fz_lim
            fn = math.sqrt(fx * fx + fy * fy + fz * fz)
            b3x, b3y, b3z = fx / fn, fy / fn, fz / fn
            c1x, c1y = math.cos(psi), math.sin(psi)
            b2x, b2y, b2z = -b3z * c1y, b3z * c1x, b3x * c1y - b3y * c1x  # b3 × c1
            n2 = math.sqrt(b2x * b2x + b2y * b2y + b2z * b2z)
            b2x, b2y, b2z = b2x / n2, b2y / n2, b2z / n2
            b1x, b1y, b1z = b2y * b3z - b2z * b3y, b2z * b3x - b2x * b3z, b2x * b3y - b2y * b3x
            r_d = (b1x, b2x, b3x, b1y, b2y, b3y, b1z, b2z, b3z)
            tc = _clip(fx * rh[2] + fy * rh[5] + fz * rh[8], prm[_TMIN], prm[_TMAX])

            # --- attitude loop: PD on SO(3) with R̂ and the gyro
            e = _mul_tn(r_d, rh)
            erx, ery, erz = 0.5 * (e[7] - e[5]), 0.5 * (e[2] - e[6]), 0.5 * (e[3] - e[1])
            ewx, ewy, ewz = ox - rh[6] * yr, oy - rh[7] * yr, oz - rh[8] * yr
            kp, kd = prm[_KR], prm[_KW]
            tx = jx * (-kp * erx - kd * ewx) + (jz - jy) * oy * oz
            ty = jy * (-kp * ery - kd * ewy) + (jx - jz) * oz * ox
            tz = jz * (-prm[_KYP] * erz - prm[_KYD] * ewz) + (jy - jx) * ox * oy
            fc1, fc2, fc3, fc4 = _mix(
                tc, tx, ty, tz, prm[_ARM], prm[_CDRAG], prm[_FMIN], prm[_FMAX]
            )

            # --- plant: rotor lag (exact), rigid body (semi-implicit Euler, exact SO(3) step)
            a_m = prm[_AM]
            f1 += (fc1 - f1) * a_m
            f2 += (fc2 - f2) * a_m
            f3 += (fc3 - f3) * a_m
            f4 += (fc4 - f4) * a_m
            arm, c = prm[_ARM], prm[_CDRAG]
            thrust = f1 + f2 + f3 + f4
            mx, my, mz = arm * (f2 - f4), arm * (f3 - f1), c * (f1 - f2 + f3 - f4)
            vx += ((thrust * Rw[2] + fdx) / m) * h
            vy += ((thrust * Rw[5] + fdy) / m) * h
            vz += ((thrust * Rw[8] + fdz) / m - g) * h
            px, py, pz = px + vx * h, py + vy * h, pz + vz * h
            wx += (mx - (jz - jy) * wy * wz) / jx * h
            wy += (my - (jx - jz) * wz * wx) / jy * h
            wz += (mz - (jy - jx) * wx * wy) / jz * h
            Rw = _mul(Rw, _exp(wx * h, wy * h, wz * h))
            # Virtual floor / ceiling: an inelastic contact.
            if pz < min_h:
                pz, vz = min_h, _pmax(vz, 0.0)
                lim = True
            elif pz > max_h:
                pz, vz = max_h, _pmin(vz, 0.0)
                lim = True

            e_tilt_ref = _pmax(e_tilt_ref, math.acos(_pmin(b3z, 1.0)))
            e_tilt = _pmax(e_tilt, math.acos(_clip(Rw[8], -1.0, 1.0)))
            e_tmin = _pmin(e_tmin, tc)
            e_tmax = _pmax(e_tmax, tc)
            e_fmin = _pmin(_pmin(_pmin(_pmin(e_fmin, f1), f2), f3), f4)
            e_fmax = _pmax(_pmax(_pmax(_pmax(e_fmax, f1), f2), f3), f4)

        for q in range(9):
            R[i, q] = Rw[q]
            R_hat[i, q] = rh[q]
            R_d[i, q] = r_d[q]
        p[i, 0], p[i, 1], p[i, 2] = px, py, pz
        v[i, 0], v[i, 1], v[i, 2] = vx, vy, vz
        w[i, 0], w[i, 1], w[i, 2] = wx, wy, wz
        f[i, 0], f[i, 1], f[i, 2], f[i, 3] = f1, f2, f3, f4
        gust[i, 0], gust[i, 1], gust[i, 2] = gx, gy, gz
        drag_b[i, 0], drag_b[i, 1] = dbx, dby
        h_hat[i], vz_hat[i] = hh, vzh
        v_ref[i, 0], v_ref[i, 1], v_ref[i, 2] = vrx, vry, vrz
        z_ref[i], psi_ref[i] = zr, psi
        v_int[i, 0], v_int[i, 1], z_int[i] = ix, iy, iz
        sat[i, 0], sat[i, 1] = sat_xy, sat_z
        t_cmd[i] = tc
        limit[i] = lim
        ext[i, 0], ext[i, 1], ext[i, 2] = e_tilt_ref, e_tilt, e_tmin
        ext[i, 3], ext[i, 4], ext[i, 5] = e_tmax, e_fmin, e_fmax


@njit(cache=True)
def _attitudes(R, out):
    """Euler angles (roll, pitch, yaw) of each row-major rotation of ``R`` (B, 9)."""
    for i in range(R.shape[0]):
        r = (R[i, 0], R[i, 1], R[i, 2], R[i, 3], R[i, 4], R[i, 5], R[i, 6], R[i, 7], R[i, 8])
        out[i, 0], out[i, 1], out[i, 2] = _rpy(r)


@njit(cache=True)
def _rest_drag(R, v_air, cl, cq, out):
    """Body x, y drag (k, 2) of bodies at rest, air-relative velocity ``v_air`` (k, 3)."""
    for j in range(R.shape[0]):
        r = (R[j, 0], R[j, 1], R[j, 2], R[j, 3], R[j, 4], R[j, 5], R[j, 6], R[j, 7], R[j, 8])
        d = _drag(r, v_air[j, 0], v_air[j, 1], v_air[j, 2], cl[0], cl[1], cl[2], cq)
        out[j, 0], out[j, 1] = d[3], d[4]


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
    the collective is then shifted into that range. (The kernel's mixer, on floats.)
    """
    f = _mix(
        float(thrust_n),
        float(torque_nm[0]),
        float(torque_nm[1]),
        float(torque_nm[2]),
        float(arm_length_m),
        float(drag_ratio_m),
        float(min_rotor_n),
        float(max_rotor_n),
    )
    return float(f[0]), float(f[1]), float(f[2]), float(f[3])


class BatchQuadrotorUAV(_BatchUAV):
    """B worlds' quadrotors with thrust + attitude inner loops (module docstring).

    State arrays have a leading batch axis B (float64; bool for flags). Every property
    returns a new array (a copy, never a view of the state): an array a caller keeps never
    changes under it, and writing to it does not change the model.

    Args:
        uav_config: UAV limits (velocity, yaw rate, altitude envelope) and, in
            ``uav_config.quadrotor``, the airframe, air and loop parameters (shared by
            the B worlds).
        sensor_config: the noise of the onboard sonar and IMU that the low-level loops
            use (the simulator passes its own ``SimConfig.sensors``).
        batch_size: B ≥ 1. Each world starts as after ``reset`` at (0, 0,
            ``min_height_m``), yaw 0, with a generator seeded 0.

    Randomness (the batch protocol), per stepped world and frame: 1 normal for the sonar,
    then an (n, 14) block (n = ``inner_rate_multiple``) for the IMU attitude, gyro,
    accelerometer, velocity estimate and gusts; at reset 3 normals (the gust, drawn also
    when the gusts are off). With a list of B generators world i draws these from
    ``rng[i]`` (world by world in index order), so world i of a batch is bit-identical
    to a batch of one (and to :class:`QuadrotorUAV`) with that generator; with one
    generator the stepped worlds' draws are one (k, 1 + 14 n) block, a row per world in
    index order (the sonar normal, then the inner steps').

    Diagnostics (B, ...): :attr:`body_rate_radps` (FLU), :attr:`velocity_end`,
    :attr:`rotor_thrusts_n`, :attr:`thrust_cmd_n`, :attr:`attitude_ref` (R_d, body FLU),
    :attr:`wind_mps`, :attr:`estimates` and :attr:`frame_extremes` (over the last step).
    """

    def __init__(
        self,
        uav_config: UAVConfig | None = None,
        sensor_config: SensorConfig | None = None,
        batch_size: int = 1,
    ) -> None:
        self.config = uav_config if uav_config is not None else UAVConfig(model="quadrotor")
        self.sensors = sensor_config if sensor_config is not None else SensorConfig()
        if not isinstance(self.config, UAVConfig):
            raise ValueError(f"config={self.config!r} must be a UAVConfig")
        if not isinstance(self.sensors, SensorConfig):
            raise ValueError(f"sensors={self.sensors!r} must be a SensorConfig")
        b = check_batch_size(batch_size)
        self.batch_size = b
        cfg, q = self.config, self.config.quadrotor
        self._q = q
        g = GRAVITY_MPS2
        # Limits of the reference model's acceleration (70 % of what the tilt and thrust
        # limits allow, leaving margin for the feedback).
        a_ref_xy = 0.7 * g * math.tan(q.max_tilt_rad)
        a_ref_z = 0.7 * min(q.max_thrust_n / q.mass_kg - g, g - q.min_thrust_n / q.mass_kg)
        # Anti-windup bounds on the integrators (their contribution to a_d, m/s²).
        ki_v, ki_z = q.velocity_ki_ps2, q.altitude_ki_ps3
        vint_max = g * math.tan(q.max_tilt_rad) / ki_v if ki_v > 0 else 0.0
        zint_max = 0.5 * g / ki_z if ki_z > 0 else 0.0
        prm = np.zeros(_NPARAMS)
        prm[[_G, _M, _JX, _JY, _JZ]] = (g, q.mass_kg, *q.inertia_kgm2)
        prm[[_CL0, _CL1, _CL2, _CQ]] = (*q.drag_linear_nspm, q.drag_quadratic_ns2pm2)
        prm[[_GSXY, _GSZ, _MW0, _MW1, _MW2]] = (
            q.gust_std_xy_mps,
            q.gust_std_z_mps,
            *q.mean_wind_mps,
        )
        prm[[_SA, _SG, _SACC, _SV]] = (
            self.sensors.imu_attitude_noise_std_rad,
            self.sensors.gyro_noise_std_radps,
            q.accel_noise_std_mps2,
            q.velocity_noise_std_mps,
        )
        prm[[_WF, _TAUR, _AREFXY, _AREFZ, _HMIN, _HMAX, _ERRZ, _VINTMAX, _ZINTMAX]] = (
            q.altitude_filter_omega_radps,
            q.reference_time_constant_s,
            a_ref_xy,
            a_ref_z,
            cfg.min_height_m,
            cfg.max_height_m,
            q.max_altitude_error_m,
            vint_max,
            zint_max,
        )
        prm[[_KV, _KVI, _KZ, _KZD, _KZI]] = (
            q.velocity_kp_ps,
            q.velocity_ki_ps2,
            q.altitude_kp_ps2,
            q.altitude_kd_ps,
            q.altitude_ki_ps3,
        )
        prm[_ACCEL] = 1.0 if q.drag_feedforward == "accelerometer" else 0.0
        prm[[_TMIN, _TMAX, _TANTILT, _TMAX2]] = (
            q.min_thrust_n,
            q.max_thrust_n,
            math.tan(q.max_tilt_rad),
            q.max_thrust_n**2,
        )
        prm[[_KR, _KW, _KYP, _KYD]] = (
            q.attitude_kp_ps2,
            q.attitude_kd_ps,
            q.yaw_kp_ps2,
            q.yaw_kd_ps,
        )
        prm[[_ARM, _CDRAG, _FMIN, _FMAX]] = (
            q.arm_length_m,
            q.rotor_drag_ratio_m,
            q.min_rotor_thrust_n,
            q.max_rotor_thrust_n,
        )
        self._params = prm
        self._params_h = math.nan  # the inner step the h-dependent entries are for
        self._p = np.zeros((b, 3))
        self._v = np.zeros((b, 3))
        self._R = np.zeros((b, 9))  # body-to-world, row-major
        self._w = np.zeros((b, 3))
        self._f = np.zeros((b, 4))
        self._gust = np.zeros((b, 3))
        self._R_hat = np.zeros((b, 9))
        self._drag_b = np.zeros((b, 2))
        self._h_hat = np.zeros(b)
        self._vz_hat = np.zeros(b)
        self._v_ref = np.zeros((b, 3))
        self._z_ref = np.zeros(b)
        self._psi_ref = np.zeros(b)
        self._v_int = np.zeros((b, 2))
        self._z_int = np.zeros(b)
        self._sat = np.zeros((b, 2), dtype=bool)  # horizontal, vertical saturation
        self._t_cmd = np.zeros(b)
        self._R_d = np.zeros((b, 9))
        self._omega_c = np.zeros((b, 3))
        self._v_mean = np.zeros((b, 3))
        self._limit = np.zeros(b, dtype=bool)
        self._ext = np.tile(_EXT_START, (b, 1))
        self._stepped = np.zeros(b, dtype=bool)  # a step since the last reset
        start = np.zeros((b, 3))
        start[:, 2] = cfg.min_height_m
        self.reset(np.arange(b), start, np.zeros(b), [np.random.default_rng(0) for _ in range(b)])

    # --- state (copies) -------------------------------------------------------------
    @property
    def position(self) -> np.ndarray:
        """Centre-of-mass (= camera focus) positions in W (m), (B, 3)."""
        return self._p.copy()

    @property
    def rotation(self) -> np.ndarray:
        """Camera-to-world rotations ``R_c = R · diag(1, -1, -1)``, (B, 3, 3)."""
        return self._R.reshape(-1, 3, 3) @ CAMERA_FROM_LEVEL

    @property
    def omega_c(self) -> np.ndarray:
        """Body rates over the last step in the camera frame (rad/s), ``log(R_c0ᵀ R_c1)/dt``,
        (B, 3)."""
        return self._omega_c.copy()

    @property
    def velocity(self) -> np.ndarray:
        """Mean velocities over the last step, ``(p1 - p0)/dt``, in W (m/s), (B, 3)."""
        return self._v_mean.copy()

    @property
    def attitude(self) -> np.ndarray:
        """(roll, pitch, yaw) in rad of the body FLU frames, (B, 3)."""
        out = np.empty((self.batch_size, 3))
        _attitudes(self._R, out)
        return out

    @property
    def at_altitude_limit(self) -> np.ndarray:
        """(B,) bool: the altitude contact acted or the envelope cut the vertical command
        in the last step."""
        return self._limit.copy()

    @property
    def height_m(self) -> np.ndarray:
        return self._p[:, 2].copy()

    # --- diagnostics ----------------------------------------------------------------
    @property
    def body_rate_radps(self) -> np.ndarray:
        """Instantaneous body rates ω (FLU, rad/s) at the end of the last step, (B, 3)."""
        return self._w.copy()

    @property
    def velocity_end(self) -> np.ndarray:
        """Instantaneous velocities (W, m/s) at the end of the last step, (B, 3)."""
        return self._v.copy()

    @property
    def rotor_thrusts_n(self) -> np.ndarray:
        """Rotor thrusts f1..f4 (N), (B, 4)."""
        return self._f.copy()

    @property
    def thrust_cmd_n(self) -> np.ndarray:
        """Collective thrust commands T_cmd of the last inner step (N), (B,)."""
        return self._t_cmd.copy()

    @property
    def attitude_ref(self) -> np.ndarray:
        """Attitude references R_d (body FLU to W) of the last inner step, (B, 3, 3)."""
        return self._R_d.reshape(-1, 3, 3).copy()

    @property
    def wind_mps(self) -> np.ndarray:
        """Wind (mean + gust) in W at the end of the last step (m/s), (B, 3)."""
        return np.array(self._q.mean_wind_mps) + self._gust

    @property
    def estimates(self) -> dict:
        """Onboard estimates: ``rotation`` (R̂, FLU to W) (B, 3, 3), ``height_m`` (B,),
        ``vz_mps`` (B,)."""
        return {
            "rotation": self._R_hat.reshape(-1, 3, 3).copy(),
            "height_m": self._h_hat.copy(),
            "vz_mps": self._vz_hat.copy(),
        }

    @property
    def frame_extremes(self) -> dict:
        """Extremes over the inner steps of the last step, (B,) each: ``max_tilt_ref_rad``,
        ``max_tilt_rad`` (true), ``min/max_thrust_cmd_n``, ``min/max_rotor_thrust_n``
        (after a reset, before a step: 0, 0, inf, -inf, inf, -inf)."""
        return {key: self._ext[:, j].copy() for j, key in enumerate(EXTREMES)}

    def get_state(self) -> dict:
        """A copy of the full state (plant, estimators, references, integrators), (B, ...)."""
        return {
            "position": self._p.copy(),
            "attitude": self.attitude,
            "velocity": self._v.copy(),
            "rotation_body": self._R.reshape(-1, 3, 3).copy(),
            "body_rate": self._w.copy(),
            "rotor_thrusts": self._f.copy(),
            "gust": self._gust.copy(),
            "rotation_est": self._R_hat.reshape(-1, 3, 3).copy(),
            "height_est": self._h_hat.copy(),
            "vz_est": self._vz_hat.copy(),
            "velocity_ref": self._v_ref.copy(),
            "z_ref": self._z_ref.copy(),
            "yaw_ref": self._psi_ref.copy(),
            "velocity_integral": self._v_int.copy(),
            "altitude_integral": self._z_int.copy(),
            "omega_c": self._omega_c.copy(),
            "velocity_mean": self._v_mean.copy(),
            "at_altitude_limit": self._limit.copy(),
        }

    # --- reset ----------------------------------------------------------------------
    def reset(self, index, positions, yaws, rng) -> None:
        """Hover the worlds ``index`` (k,) at ``positions`` (k, 3) m, W with ``yaws`` (k,)
        rad, level and at rest; the other worlds keep their state.

        Rotors at the hover thrust, estimators at the truth, references at the current
        state, integrators zero; the gust is drawn from its stationary distribution
        (3 normals per world, drawn also when the gusts are off). Everything is
        validated before any state changes.
        """
        idx, pos, yaw, gens = self._reset_arguments(index, positions, yaws, rng)
        q = self._q
        k = idx.size
        xi = world_normals(gens, idx, 3)
        c, s = np.cos(yaw), np.sin(yaw)
        rot = np.zeros((k, 9))
        rot[:, 0], rot[:, 1], rot[:, 3], rot[:, 4], rot[:, 8] = c, -s, s, c, 1.0
        gust = xi * np.array([q.gust_std_xy_mps, q.gust_std_xy_mps, q.gust_std_z_mps])
        # The drag measurement's filter starts at the true drag (at rest, in the gust).
        drag_b = np.empty((k, 2))
        v_air = -np.array(q.mean_wind_mps)[None, :] - gust
        _rest_drag(rot, v_air, np.array(q.drag_linear_nspm), q.drag_quadratic_ns2pm2, drag_b)
        self._p[idx] = pos
        self._v[idx] = 0.0
        self._R[idx] = rot
        self._w[idx] = 0.0
        self._f[idx] = q.hover_thrust_n / 4.0
        self._gust[idx] = gust
        self._R_hat[idx] = rot
        self._drag_b[idx] = drag_b
        self._h_hat[idx] = pos[:, 2]
        self._vz_hat[idx] = 0.0
        self._v_ref[idx] = 0.0
        self._z_ref[idx] = pos[:, 2]
        self._psi_ref[idx] = yaw
        self._v_int[idx] = 0.0
        self._z_int[idx] = 0.0
        self._sat[idx] = False
        self._t_cmd[idx] = q.hover_thrust_n
        self._R_d[idx] = rot
        self._omega_c[idx] = 0.0
        self._v_mean[idx] = 0.0
        self._limit[idx] = False
        self._ext[idx] = _EXT_START
        self._stepped[idx] = False

    # --- dynamics -------------------------------------------------------------------
    def _params_for(self, h: float) -> np.ndarray:
        """The kernel's parameters with the entries that depend on the inner step ``h``."""
        if h != self._params_h:
            q, prm = self._q, self._params
            prm[_AG] = a_g = math.exp(-h / q.gust_time_constant_s)
            prm[_BG] = math.sqrt(1.0 - a_g * a_g)
            prm[_KA] = q.attitude_filter_gain_ps * h
            prm[_AD] = 1.0 - math.exp(-h / q.drag_filter_time_constant_s)
            prm[_AM] = 1.0 - math.exp(-h / q.rotor_time_constant_s)
            self._params_h = h
        return self._params

    def step(self, velocity_cmd, yaw_rate_cmd, dt: float, rng, index=None) -> None:
        """Advance the worlds ``index`` (all when None) by ``dt`` seconds (one camera
        frame) holding the commands; the other worlds keep their state exactly.

        ``dt`` is split into ``inner_rate_multiple`` equal inner steps.

        Args:
            velocity_cmd: (B, 3) world-frame velocities (m/s), saturated like the
                kinematic model's; only the stepped worlds' rows are read.
            yaw_rate_cmd: (B,) yaw rates (rad/s, CCW about world z), clipped.
            dt: step (s), > 0.
            rng: the batch protocol's generators (class docstring for the draws).
            index: (k,) worlds to step, or None for all.
        """
        idx, v_in, r_in, gens = check_step(
            self.batch_size, velocity_cmd, yaw_rate_cmd, dt, rng, index
        )
        cfg, q = self.config, self._q
        k = idx.size
        cmd = saturate_uav_velocities(v_in, cfg)
        yaw_rate = np.clip(r_in, -cfg.max_yaw_rate_radps, cfg.max_yaw_rate_radps)
        n = q.inner_rate_multiple
        h = dt / n

        rot_c0 = self._R[idx].reshape(k, 3, 3) @ CAMERA_FROM_LEVEL
        p0 = self._p[idx]
        # Per world: the sonar normal, then the (n, 14) block (one draw of the same stream).
        draws = world_normals(gens, idx, 1 + n * _NOISE_PER_STEP)
        sonar_xi = draws[:, 0]  # the sonar runs at the frame rate
        noise = draws[:, 1:].reshape(k, n, _NOISE_PER_STEP)
        sonar_r, sonar_ok = sonar_ranges(p0[:, 2], -rot_c0[:, 2, 2], sonar_xi, self.sensors)
        _frames(
            idx, cmd, yaw_rate, h, float(dt), noise, sonar_r, sonar_ok, self._params_for(h),
            self._p, self._v, self._R, self._w, self._f, self._gust, self._R_hat,
            self._drag_b, self._h_hat, self._vz_hat, self._v_ref, self._z_ref,
            self._psi_ref, self._v_int, self._z_int, self._sat, self._t_cmd, self._R_d,
            self._limit, self._ext,
        )  # fmt: skip
        # Remove the rounding drift of the products of rotations once per frame.
        for rot in (self._R, self._R_hat):
            u, _, vt = np.linalg.svd(rot[idx].reshape(k, 3, 3))
            rot[idx] = (u @ vt).reshape(k, 9)
        self._v_mean[idx] = (self._p[idx] - p0) / dt
        rot_c1 = self._R[idx].reshape(k, 3, 3) @ CAMERA_FROM_LEVEL
        self._omega_c[idx] = log_so3_rows(rot_c0.transpose(0, 2, 1) @ rot_c1) / dt
        self._stepped[idx] = True


class QuadrotorUAV(_SingleUAV):
    """Quadrotor with thrust + attitude inner loops for one world: the B = 1 view of
    :class:`BatchQuadrotorUAV` (module docstring). Its reset hovers level and at rest (3
    gust normals from ``rng``); its step is one camera frame of ``inner_rate_multiple``
    inner steps (one sonar normal, then an (n, 14) block from ``rng``).

    Args:
        config: UAV limits (velocity, yaw rate, altitude envelope) and, in
            ``config.quadrotor``, the airframe, air and loop parameters.
        sensors: the noise of the onboard sonar and IMU that the low-level loops use
            (the simulator passes its own ``SimConfig.sensors``).

    State (:class:`~.uav.UAVWorldView`): ``velocity`` is the mean over the last step,
    ``(p1 - p0)/dt``; ``omega_c`` is ``log(R_c0ᵀ R_c1)/dt``. Diagnostics (read-only
    copies): :attr:`body_rate_radps` (FLU), :attr:`velocity_end`, :attr:`rotor_thrusts_n`,
    :attr:`thrust_cmd_n`, :attr:`attitude_ref` (R_d, body FLU), :attr:`wind_mps`,
    :attr:`estimates` and :attr:`frame_extremes` (over the last step; empty after a reset).
    """

    def __init__(
        self, config: UAVConfig | None = None, sensors: SensorConfig | None = None
    ) -> None:
        super().__init__(BatchQuadrotorUAV(config, sensors, 1))

    @property
    def sensors(self) -> SensorConfig:
        return self.batch.sensors

    # --- diagnostics ----------------------------------------------------------------
    @property
    def body_rate_radps(self) -> np.ndarray:
        """Instantaneous body rate ω (FLU, rad/s) at the end of the last step."""
        return self.batch._w[0].copy()

    @property
    def velocity_end(self) -> np.ndarray:
        """Instantaneous velocity (W, m/s) at the end of the last step."""
        return self.batch._v[0].copy()

    @property
    def rotor_thrusts_n(self) -> np.ndarray:
        """Rotor thrusts f1..f4 (N)."""
        return self.batch._f[0].copy()

    @property
    def thrust_cmd_n(self) -> float:
        """Collective thrust command T_cmd of the last inner step (N)."""
        return float(self.batch._t_cmd[0])

    @property
    def attitude_ref(self) -> np.ndarray:
        """Attitude reference R_d (body FLU to W) of the last inner step."""
        return self.batch._R_d[0].reshape(3, 3).copy()

    @property
    def wind_mps(self) -> np.ndarray:
        """Wind (mean + gust) in W at the end of the last step (m/s)."""
        return self.batch.wind_mps[0]

    @property
    def estimates(self) -> dict:
        """Onboard estimates: ``rotation`` (R̂, FLU to W), ``height_m``, ``vz_mps``."""
        b = self.batch
        return {
            "rotation": b._R_hat[0].reshape(3, 3).copy(),
            "height_m": float(b._h_hat[0]),
            "vz_mps": float(b._vz_hat[0]),
        }

    @property
    def frame_extremes(self) -> dict:
        """Extremes over the inner steps of the last step: ``max_tilt_ref_rad``,
        ``max_tilt_rad`` (true), ``min/max_thrust_cmd_n``, ``min/max_rotor_thrust_n``
        (empty after a reset, before a step)."""
        if not self.batch._stepped[0]:
            return {}
        return {key: float(self.batch._ext[0, j]) for j, key in enumerate(EXTREMES)}
