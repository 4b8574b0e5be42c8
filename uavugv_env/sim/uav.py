"""UAV models: the kinematic model of the paper's eq. (1), behind a small interface.

Frames and units (design.md §2): positions and the velocity input are in the world frame
W (m, m/s, z up); ``rotation`` is the camera-to-world rotation ``R_c`` (camera and body
frames coincide); ``omega_c`` is the body rate expressed in the camera frame (rad/s),
which the controller sees as a drift (measured by the IMU, not commanded):

    ẋ_c = v_c,        Ṙ_c = R_c S(ω_c)

:class:`BatchKinematicUAV` holds B worlds' kinematic UAVs as arrays with a leading batch
axis; :class:`KinematicUAV` is its B = 1 view (one implementation of the model). Each
takes a world-frame Cartesian velocity and a yaw rate. Roll and pitch are zero unless
``drift_tilt_std_rad > 0``, in which case they follow independent Ornstein–Uhlenbeck
processes (stationary standard deviation ``drift_tilt_std_rad``, correlation time
``drift_time_constant_s``), a stand-in for the attitude motion an underactuated vehicle
makes while it translates; the resulting ``ω_c`` is what the image-Jacobian term
``J^ω ω_c`` of the controller compensates.

Limits: the horizontal velocity is scaled down to ``max_speed_xy_mps`` keeping its
direction; the vertical velocity and the yaw rate are clipped; the height stays inside
``[min_height_m, max_height_m]`` (the vertical velocity is cut at the floor and ceiling
and ``at_altitude_limit`` reports it).

Randomness (the batch protocol): ``rng`` is a list of B generators (world i draws only
from ``rng[i]``: with drift, 2 normals (roll, pitch) at each reset and each step, none
without drift), so world i of a batch is bit-identical to a batch of one given the same
generator and inputs; or one generator, from which all the stepped (reset) worlds' normals
are drawn at once, a (k, 2) block.

Implementation: a step is one numba kernel call over the stepped worlds (saturation,
envelope, integration, drift, rotation), and with drift ``ω_c`` from
:func:`log_so3_rows`; the arithmetic is the former per-world class's, so
:class:`KinematicUAV` reproduces it bit for bit (``tests/sim/test_uav_batch.py``).

Any model with the :class:`UAVModel` interface (:class:`~.quadrotor.QuadrotorUAV`) can
replace the kinematic one without changing the callers.
"""

from __future__ import annotations

import math
from typing import Protocol, runtime_checkable

import numpy as np
from numba import njit

from .batch import camera_rotations
from .batching import as_index, check_batch_size
from .config import UAVConfig
from .geometry import log_so3

__all__ = [
    "BatchKinematicUAV",
    "KinematicUAV",
    "UAVModel",
    "UAVWorldView",
    "check_uav_reset",
    "check_uav_resets",
    "log_so3_rows",
    "saturate_uav_velocities",
    "saturate_uav_velocity",
]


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


@njit(cache=True)
def _pmax(a, b):
    """Python's ``max(a, b)``: ``a`` unless ``b > a`` (ties keep the first, signed zeros)."""
    return b if b > a else a


@njit(cache=True)
def _pmin(a, b):
    """Python's ``min(a, b)``: ``a`` unless ``b < a``."""
    return b if b < a else a


@njit(cache=True)
def _clip(x, lo, hi):
    """``min(max(x, lo), hi)`` with Python's semantics."""
    return _pmin(_pmax(x, lo), hi)


@njit(cache=True)
def _saturate(vx, vy, vz, vmax_xy, vmax_z):
    """The velocity limits: the horizontal part scaled down to ``vmax_xy`` keeping its
    direction, the vertical part clipped to ``±vmax_z``."""
    speed_xy = math.hypot(vx, vy)  # the C library's (as numpy's)
    if speed_xy > vmax_xy:
        s = vmax_xy / speed_xy
        vx, vy = vx * s, vy * s
    return vx, vy, _clip(vz, -vmax_z, vmax_z)


@njit(cache=True)
def _saturate_rows(v, vmax_xy, vmax_z, out):
    for j in range(v.shape[0]):
        out[j, 0], out[j, 1], out[j, 2] = _saturate(v[j, 0], v[j, 1], v[j, 2], vmax_xy, vmax_z)


@njit(cache=True)
def _kinematic_step(
    idx, v_cmd, yaw_rate_cmd, tilt_noise, dt, a, c, vmax_xy, vmax_z, rmax, lo, hi,
    pos, vel, att, rot, omega, limit,
):  # fmt: skip
    """:meth:`BatchKinematicUAV.step` for the worlds ``idx``, in place (its docstring).

    ``v_cmd`` (k, 3), ``yaw_rate_cmd`` (k,) aligned with ``idx``; with drift
    (``tilt_noise`` (k, 2) normals) roll and pitch become ``a x + c ξ`` and ``omega`` is
    left to the caller; without (``tilt_noise`` of width 0) ``ω_c = (0, 0, -yaw rate)``.
    """
    drift = tilt_noise.shape[1] > 0
    for j in range(idx.shape[0]):
        i = idx[j]
        vx, vy, vz = _saturate(v_cmd[j, 0], v_cmd[j, 1], v_cmd[j, 2], vmax_xy, vmax_z)
        # Altitude envelope: never cross the floor or the ceiling.
        z = pos[i, 2]
        z_next = z + vz * dt
        at_limit = True
        if z_next <= lo:
            vz = (lo - z) / dt
        elif z_next >= hi:
            vz = (hi - z) / dt
        else:
            at_limit = False
        px, py, pz = pos[i, 0] + vx * dt, pos[i, 1] + vy * dt, z + vz * dt
        if at_limit:  # land exactly on the limit (no rounding drift)
            pz = _clip(pz, lo, hi)
        pos[i, 0], pos[i, 1], pos[i, 2] = px, py, pz
        vel[i, 0], vel[i, 1], vel[i, 2] = vx, vy, vz
        limit[i] = at_limit
        yaw_rate = _clip(yaw_rate_cmd[j], -rmax, rmax)
        roll, pitch, yaw = att[i, 0], att[i, 1], att[i, 2] + yaw_rate * dt
        if drift:
            roll = a * roll + c * tilt_noise[j, 0]
            pitch = a * pitch + c * tilt_noise[j, 1]
        else:
            omega[i, 0], omega[i, 1], omega[i, 2] = 0.0, 0.0, -yaw_rate
        att[i, 0], att[i, 1], att[i, 2] = roll, pitch, yaw
        # R_c = Rz(yaw) Ry(pitch) Rx(roll) diag(1, -1, -1) (geometry.camera_rotation).
        cr, sr = math.cos(roll), math.sin(roll)
        cp, sp = math.cos(pitch), math.sin(pitch)
        cy, sy = math.cos(yaw), math.sin(yaw)
        rot[i, 0, 0] = cy * cp
        rot[i, 0, 1] = -(cy * sp * sr - sy * cr)
        rot[i, 0, 2] = -(cy * sp * cr + sy * sr)
        rot[i, 1, 0] = sy * cp
        rot[i, 1, 1] = -(sy * sp * sr + cy * cr)
        rot[i, 1, 2] = -(sy * sp * cr - cy * sr)
        rot[i, 2, 0] = -sp
        rot[i, 2, 1] = -(cp * sr)
        rot[i, 2, 2] = -(cp * cr)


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


def check_uav_resets(config: UAVConfig, positions, yaws, index=None):
    """:func:`check_uav_reset` for k worlds: ``positions`` (k, 3), ``yaws`` (k,).

    Returns ``(positions, yaws)`` as float arrays (copies). A ValueError names the world
    (``index[j]`` when ``index`` is given, else the row j) and the rule it breaks.
    """
    try:
        pos = np.array(positions, dtype=float)
        yaw = np.array(yaws, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(
            f"positions={positions!r}, yaws={yaws!r} must be a (k, 3) and a (k,) array of numbers"
        ) from None
    if pos.ndim != 2 or pos.shape[1] != 3:
        raise ValueError(f"positions has shape {pos.shape}; a (k, 3) array is needed (m)")
    if yaw.shape != (pos.shape[0],):
        raise ValueError(f"yaws has shape {yaw.shape}; ({pos.shape[0]},) is needed (rad)")
    names = np.arange(pos.shape[0]) if index is None else np.asarray(index)
    bad = ~(
        np.isfinite(pos).all(axis=1)
        & np.isfinite(yaw)
        & (pos[:, 2] >= config.min_height_m)
        & (pos[:, 2] <= config.max_height_m)
    )
    if bad.any():
        j = int(np.flatnonzero(bad)[0])
        try:
            check_uav_reset(config, pos[j], float(yaw[j]))
        except ValueError as err:
            raise ValueError(f"world {int(names[j])}: {err}") from None
    return pos, yaw


def saturate_uav_velocities(velocity, config: UAVConfig) -> np.ndarray:
    """Apply the velocity limits of ``config`` to world-frame commands (k, 3) (a new
    array): the horizontal part is scaled down to ``max_speed_xy_mps`` keeping its
    direction, the vertical part clipped to ``±max_speed_z_mps``."""
    v = np.asarray(velocity, dtype=float)
    out = np.empty(v.shape)
    _saturate_rows(v, config.max_speed_xy_mps, config.max_speed_z_mps, out)
    return out


def saturate_uav_velocity(velocity, config: UAVConfig) -> np.ndarray:
    """Apply the velocity limits of ``config`` to a world-frame command (3,) (a copy)."""
    v = np.asarray(velocity, dtype=float)
    if v.shape != (3,):
        raise ValueError(f"velocity={velocity!r} must be 3 numbers (m/s)")
    return saturate_uav_velocities(v[None], config)[0]


def log_so3_rows(rot) -> np.ndarray:
    """:func:`~.geometry.log_so3` of each of k rotations (k, 3, 3): (k, 3).

    The same arithmetic as the single routine, row for row (bit-identical); the rare
    rows near a half turn (``cos θ ≤ -0.9``) go through :func:`~.geometry.log_so3` itself.
    """
    r = np.asarray(rot, dtype=float)
    w_sin = np.empty(r.shape[:-1])  # sin(θ) · axis: geometry.unskew
    np.subtract(r[:, 2, 1], r[:, 1, 2], out=w_sin[:, 0])
    np.subtract(r[:, 0, 2], r[:, 2, 0], out=w_sin[:, 1])
    np.subtract(r[:, 1, 0], r[:, 0, 1], out=w_sin[:, 2])
    w_sin *= 0.5
    sq = w_sin * w_sin
    sin_t = np.sqrt(sq[:, 0] + sq[:, 1] + sq[:, 2])  # np.linalg.norm's sum, in its order
    cos_t = (r[:, 0, 0] + r[:, 1, 1] + r[:, 2, 2] - 1.0) / 2.0  # np.trace's
    theta = np.arctan2(sin_t, cos_t)
    turned = theta >= 1e-8
    mid = turned & (cos_t > -0.9)
    scale = np.ones(theta.shape)
    np.divide(theta, sin_t, out=scale, where=mid)
    out = scale[:, None] * w_sin
    if not mid.all():
        for j in np.flatnonzero(turned & ~mid):
            out[j] = log_so3(r[j])
    return out


def world_generators(rng, batch_size: int):
    """Validate a batch protocol ``rng``: one Generator (returned as is) or a list/tuple of
    ``batch_size`` Generators (returned as a list)."""
    if isinstance(rng, np.random.Generator):
        return rng
    if isinstance(rng, (list, tuple)) and len(rng) == batch_size:
        for i, g in enumerate(rng):
            if not isinstance(g, np.random.Generator):
                raise ValueError(f"rng[{i}]={g!r} must be a numpy.random.Generator")
        return list(rng)
    raise ValueError(
        f"rng={rng!r} must be a numpy.random.Generator or a list of {batch_size} of them"
    )


def world_normals(gens, idx, width: int) -> np.ndarray:
    """(k, width) standard normals for the worlds ``idx`` (the batch protocol): ``width``
    from each world's generator ``gens[i]``, world by world in index order, or one (k,
    width) block from one generator."""
    if isinstance(gens, np.random.Generator):
        return gens.standard_normal((idx.size, width))
    out = np.empty((idx.size, width))
    for j, i in enumerate(idx):
        out[j] = gens[i].standard_normal(width)
    return out


class _AllWorlds(dict):
    """``np.arange(b)`` per batch size, made once (internal: never written to)."""

    def __missing__(self, b: int) -> np.ndarray:
        idx = self[b] = np.arange(b)
        return idx


_ALL = _AllWorlds()


def check_step(batch_size: int, velocity_cmd, yaw_rate_cmd, dt: float, rng, index):
    """Validate a batch ``step``'s arguments; returns ``(idx, v (k, 3), yaw rate (k,), rng)``.

    Commands are (B, 3) and (B,); only the rows of the stepped worlds are read (and must
    be finite); ``dt`` is a positive finite number.
    """
    number = isinstance(dt, (int, float, np.floating, np.integer)) and not isinstance(dt, bool)
    if not (number and np.isfinite(dt) and dt > 0):
        raise ValueError(f"dt={dt!r} must be a positive finite number (s)")
    idx = _ALL[batch_size] if index is None else as_index(index, batch_size)
    try:
        v = np.asarray(velocity_cmd, dtype=float)
        r = np.asarray(yaw_rate_cmd, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(
            f"velocity_cmd={velocity_cmd!r}, yaw_rate_cmd={yaw_rate_cmd!r} must be numbers"
        ) from None
    if v.shape != (batch_size, 3):
        raise ValueError(f"velocity_cmd has shape {v.shape}; ({batch_size}, 3) is needed (m/s)")
    if r.shape != (batch_size,):
        raise ValueError(f"yaw_rate_cmd has shape {r.shape}; ({batch_size},) is needed (rad/s)")
    if index is not None:
        v, r = v[idx], r[idx]
    if not (np.isfinite(v).all() and np.isfinite(r).all()):
        bad = ~(np.isfinite(v).all(axis=1) & np.isfinite(r))
        j = int(np.flatnonzero(bad)[0])
        raise ValueError(
            f"world {int(idx[j])}: velocity_cmd={v[j].tolist()!r}, "
            f"yaw_rate_cmd={float(r[j])!r} must be finite"
        )
    return idx, v, r, world_generators(rng, batch_size)


class _BatchUAV:
    """The reset validation both batched UAV models share (the batch protocol)."""

    def check_reset(self, positions, yaws, index=None):
        """Validate :meth:`reset`'s ``positions`` (k, 3) and ``yaws`` (k,) without changing
        anything (ValueError naming the world); returns them as float arrays."""
        return check_uav_resets(self.config, positions, yaws, index)

    def _reset_arguments(self, index, positions, yaws, rng):
        """:meth:`reset`'s arguments validated: ``(idx (k,), positions (k, 3), yaws (k,),
        rng)`` (ValueError naming the argument or the world, before any state change)."""
        idx = as_index(index, self.batch_size)
        pos, yaw = self.check_reset(positions, yaws, idx)
        if pos.shape[0] != idx.size:
            raise ValueError(f"positions has {pos.shape[0]} rows for {idx.size} worlds in index")
        return idx, pos, yaw, world_generators(rng, self.batch_size)


class BatchKinematicUAV(_BatchUAV):
    """B worlds' kinematic UAVs of eq. (1): world-frame velocity and yaw-rate inputs.

    State arrays (float64 unless said): ``position`` (B, 3) m, W; ``rotation`` (B, 3, 3)
    camera-to-world R_c; ``attitude`` (B, 3) roll, pitch, yaw (rad; the yaw is not
    wrapped); ``omega_c`` (B, 3) body rate over the last step, camera frame (rad/s);
    ``velocity`` (B, 3) applied over the last step (m/s, W); ``at_altitude_limit`` (B,)
    bool. Every property returns a new array (a copy): an array a caller keeps never
    changes under it, and writing to it does not change the model.

    Args:
        config: limits and drift settings (shared by the B worlds).
        batch_size: B ≥ 1. Worlds start at rest, level, at (0, 0, ``min_height_m``).
    """

    def __init__(self, config: UAVConfig | None = None, batch_size: int = 1) -> None:
        self.config = config if config is not None else UAVConfig()
        if not isinstance(self.config, UAVConfig):
            raise ValueError(f"config={self.config!r} must be a UAVConfig")
        b = check_batch_size(batch_size)
        self.batch_size = b
        self._pos = np.zeros((b, 3))
        self._pos[:, 2] = self.config.min_height_m
        self._att = np.zeros((b, 3))  # roll, pitch, yaw (rad)
        self._rot = camera_rotations(self._att[:, 0], self._att[:, 1], self._att[:, 2])
        self._omega = np.zeros((b, 3))
        self._vel = np.zeros((b, 3))
        self._limit = np.zeros(b, dtype=bool)

    # --- state (copies) -------------------------------------------------------------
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
    def at_altitude_limit(self) -> np.ndarray:
        """(B,) bool: the envelope cut the vertical velocity in the last step."""
        return self._limit.copy()

    @property
    def height_m(self) -> np.ndarray:
        return self._pos[:, 2].copy()

    def get_state(self) -> dict:
        """A copy of the full state, (B, ...) arrays (for save/restore)."""
        return {
            "position": self._pos.copy(),
            "attitude": self._att.copy(),
            "omega_c": self._omega.copy(),
            "velocity": self._vel.copy(),
            "at_altitude_limit": self._limit.copy(),
        }

    # --- dynamics -----------------------------------------------------------------
    def reset(self, index, positions, yaws, rng) -> None:
        """Place the worlds ``index`` (k,) at ``positions`` (k, 3) m, W with ``yaws`` (k,)
        rad, at rest; the other worlds keep their state.

        With drift enabled the initial roll and pitch are drawn from the drift's
        stationary distribution (2 normals per world, module docstring). Everything is
        validated before any state changes.
        """
        idx, pos, yaw, gens = self._reset_arguments(index, positions, yaws, rng)
        cfg = self.config
        k = idx.size
        tilt = np.zeros((k, 2))
        if cfg.drift_tilt_std_rad > 0:
            tilt = world_normals(gens, idx, 2) * cfg.drift_tilt_std_rad
        att = np.empty((k, 3))
        att[:, :2] = tilt
        att[:, 2] = yaw
        self._pos[idx] = pos
        self._att[idx] = att
        self._rot[idx] = camera_rotations(att[:, 0], att[:, 1], att[:, 2])
        self._omega[idx] = 0.0
        self._vel[idx] = 0.0
        self._limit[idx] = False

    def step(self, velocity_cmd, yaw_rate_cmd, dt: float, rng, index=None) -> None:
        """Advance the worlds ``index`` (all when None) by ``dt`` seconds holding the
        (saturated) commands; the other worlds keep their state exactly.

        Args:
            velocity_cmd: (B, 3) world-frame velocities (m/s); only the stepped worlds'
                rows are read.
            yaw_rate_cmd: (B,) yaw rates (rad/s, CCW about world z).
            dt: step (s), > 0.
            rng: the batch protocol's generators (used only when drift is enabled).
            index: (k,) worlds to step, or None for all.
        """
        idx, v_in, yaw_rate_in, gens = check_step(
            self.batch_size, velocity_cmd, yaw_rate_cmd, dt, rng, index
        )
        self.advance(idx, v_in, yaw_rate_in, float(dt), gens)

    def advance(self, idx, v_in, yaw_rate_in, dt: float, gens) -> None:
        """:meth:`step` of checked arguments (the simulator's call, which has validated
        them): ``idx`` (k,) int array of distinct worlds, ``v_in`` (k, 3) and
        ``yaw_rate_in`` (k,) finite float64 commands of those worlds, ``dt`` > 0 a float,
        ``gens`` the batch protocol's generators (a list of B, or one Generator)."""
        cfg = self.config
        drift = cfg.drift_tilt_std_rad > 0
        a = c = 0.0
        noise = _NO_NOISE.get(idx.size)
        if noise is None:  # (k, 0): no data, only the kernel's signature
            noise = _NO_NOISE.setdefault(idx.size, np.empty((idx.size, 0)))
        if drift:
            a = np.exp(-dt / cfg.drift_time_constant_s)
            c = float(np.sqrt(1.0 - a * a) * cfg.drift_tilt_std_rad)
            a = float(a)
            noise = world_normals(gens, idx, 2)
            rot0 = self._rot[idx]
        _kinematic_step(
            idx, v_in, yaw_rate_in, noise, dt, a, c, cfg.max_speed_xy_mps,
            cfg.max_speed_z_mps, cfg.max_yaw_rate_radps, cfg.min_height_m, cfg.max_height_m,
            self._pos, self._vel, self._att, self._rot, self._omega, self._limit,
        )  # fmt: skip
        if drift:
            # Body rate (camera frame) that carries R_c to its next value in dt: Ṙ = R S(ω).
            self._omega[idx] = log_so3_rows(rot0.transpose(0, 2, 1) @ self._rot[idx]) / dt
        # Level: a yaw about world z is a turn about the camera's z axis, which points
        # down, so ω_c = (0, 0, -yaw rate) (set by the kernel).


_WORLD0 = np.zeros(1, dtype=np.int64)
_NO_NOISE: dict = {}  # (k, 0) float64 arrays, by k: the tilt noise without drift


class UAVWorldView:
    """World 0 of a batched UAV model (``batch``: :class:`BatchKinematicUAV` or
    :class:`~.quadrotor.BatchQuadrotorUAV`) with the single model's read-only state of
    :class:`UAVModel`: new arrays (never views of the model's state), Python scalars."""

    def __init__(self, batch) -> None:
        self.batch = batch

    @property
    def config(self) -> UAVConfig:
        return self.batch.config

    @property
    def position(self) -> np.ndarray:
        """Focus position in W (m), (3,)."""
        return self.batch.position[0]

    @property
    def rotation(self) -> np.ndarray:
        """Camera-to-world rotation R_c, (3, 3)."""
        return self.batch.rotation[0]

    @property
    def omega_c(self) -> np.ndarray:
        """Body rate over the last step in the camera frame (rad/s), (3,)."""
        return self.batch.omega_c[0]

    @property
    def velocity(self) -> np.ndarray:
        """Velocity over the last step in W (m/s), (3,)."""
        return self.batch.velocity[0]

    @property
    def attitude(self) -> np.ndarray:
        """(roll, pitch, yaw) in rad."""
        return self.batch.attitude[0]

    @property
    def at_altitude_limit(self) -> bool:
        """The altitude envelope cut the vertical motion in the last step."""
        return bool(self.batch.at_altitude_limit[0])

    @property
    def height_m(self) -> float:
        return float(self.batch.height_m[0])

    def get_state(self) -> dict:
        """A copy of the full state (for save/restore): world 0's rows, scalars as Python
        numbers."""
        return {k: v[0].item() if v.ndim == 1 else v[0] for k, v in self.batch.get_state().items()}


class _SingleUAV(UAVWorldView):
    """A single UAV model: :class:`UAVWorldView` of its own batch of one, with
    :class:`UAVModel`'s reset and step."""

    def check_reset(self, position, yaw: float) -> np.ndarray:
        """Validate :meth:`reset`'s arguments without changing anything; returns the position."""
        return check_uav_reset(self.config, position, yaw)

    def reset(self, position, yaw: float, rng: np.random.Generator) -> None:
        """Place the UAV at ``position`` (m, W) with ``yaw`` (rad), at rest: the batch's
        ``reset`` of world 0, drawing its normals from ``rng``."""
        pos = self.check_reset(position, yaw)
        self.batch.reset(_WORLD0, pos[None], np.array([float(yaw)]), [rng])

    def step(self, velocity_cmd, yaw_rate_cmd: float, dt: float, rng: np.random.Generator) -> None:
        """Advance by ``dt`` seconds holding the command: the batch's ``step`` of world 0.

        Args:
            velocity_cmd: (3,) world-frame velocity (m/s).
            yaw_rate_cmd: yaw rate (rad/s, CCW about world z).
            dt: step (s), > 0.
            rng: the simulation's generator (the batch class says what it draws).
        """
        v = single_command(velocity_cmd)
        self.batch.step(v[None], np.array([float(yaw_rate_cmd)]), dt, [rng])


class KinematicUAV(_SingleUAV):
    """The kinematic UAV of eq. (1) for one world: the B = 1 view of
    :class:`BatchKinematicUAV` (world-frame velocity and yaw-rate inputs; with drift
    enabled, 2 normals from ``rng`` at each reset and step).

    Args:
        config: limits and drift settings.
    """

    def __init__(self, config: UAVConfig | None = None) -> None:
        super().__init__(BatchKinematicUAV(config, 1))


def single_command(velocity_cmd) -> np.ndarray:
    """A single model's velocity command as a (3,) float array (ValueError otherwise)."""
    try:
        v = np.asarray(velocity_cmd, dtype=float)
    except (TypeError, ValueError):
        v = None
    if v is None or v.shape != (3,):
        raise ValueError(f"velocity_cmd={velocity_cmd!r} must be 3 numbers (m/s)")
    return v
