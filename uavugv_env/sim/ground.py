"""The ground world: N differential-drive UGVs, static obstacles and arena walls in pymunk.

Units are metres, kilograms, seconds and radians; the plane is the world frame's (x, y)
(x east, y north); headings θ are CCW from +x.

Each UGV is a dynamic pymunk circle of radius ``radius_m`` whose centre is the midpoint of
its wheel axle. Its wheels are modelled the way pymunk's top-down examples model grip: a
kinematic *control body* carries the wheel-driven velocity (forward speed ``v`` along the
heading, yaw rate ``ω``) and a pivot joint and a gear joint, both without position bias,
transmit it to the robot with at most ``max_traction_n`` of force and
``max_traction_torque_nm`` of torque. Unobstructed, the robot moves as the unicycle
``ẋ = v cos θ, ẏ = v sin θ, θ̇ = ω`` (to second order in the physics step); in contact,
pymunk's solver resolves the collision and the robot is stopped or slides.

Containment: pymunk's contacts are soft (an overlap is removed over several substeps)
and its solver applies the traction joints after the contacts, so a robot with a large
``max_traction_n`` can be driven deep into a wall or an obstacle, and through it. After
every physics substep, a robot whose body overlaps a wall or an obstacle by more than
:data:`PENETRATION_TOLERANCE_RADII` · ``radius_m`` is moved back to that depth along the
contact normal and loses its velocity into the contact (a position clamp, as the
kinematic backend's projection; obstacles first, walls last). With the default traction
a pressed robot overlaps by millimetres and the clamp never acts. The robot centres
therefore stay within ``a - (1 - PENETRATION_TOLERANCE_RADII) r`` of the arena centre on
each axis, and no robot overlaps an obstacle by more than the tolerance. (UGV-UGV
overlaps are left to pymunk.) :class:`~uavugv_env.sim.config.SimConfig` also bounds the
travel per substep (``MAX_SUBSTEP_TRAVEL_RADII``), so no robot jumps a thin obstacle
between two checks.

Copies: a pymunk space carries solver state that neither its pickle nor any copy of it
reproduces exactly (the joints' accumulated impulses used for warm starting, and
contact-solver state that pymunk does not expose), so a naive copy drifts from the
original (round-off at first, up to 3e-4 m in one step among deep contacts). :class:`GroundWorld` therefore pickles and copies as
an *anchor* plus the commands applied since: the anchor is the reset (poses and
obstacles, rebuilt by the same code) or a pymunk snapshot that the world itself took and
restored from after every :data:`ANCHOR_EVERY_STEPS` steps; a copy rebuilds the anchor
and replays the commands, and so continues bit-identically. Copying never changes the
original, and the periodic snapshot happens whether or not anything is copied, so a run
is a function of its reset and commands only. A copy costs at most
``ANCHOR_EVERY_STEPS`` steps of replay.

The representative point B sits ``b = offset_b_m`` ahead of the axle,
``p_B = p + b (cos θ, sin θ)``. A commanded point velocity ``u ∈ R²`` is realised by static
feedback linearization (design.md §2), evaluated at every physics substep with the current
heading:

    v = cos θ u1 + sin θ u2,      ω = (-sin θ u1 + cos θ u2) / b

and the wheel speeds ``ω_R,L = (v ± ω L/2) / r`` are limited to ``max_wheel_speed_radps``
by scaling both by one factor (the curvature of the path is kept). The wheel angles
advance by the rotation that the robot's actual motion over each frame implies (travel
along the mid-frame heading and turn), clipped to the wheel-speed limit, so encoders see
a blocked robot stand still, a robot pushed sideways turns no wheel, and no impossible
wheel speed is reported.

The physics runs at ``physics_rate_hz``, a whole multiple of the camera rate; one call to
:meth:`GroundWorld.step` advances one control period. Contacts that begin during a step are
counted per pair type in :attr:`GroundWorld.step_collisions`.

Bulk state: each substep writes the velocity of every body of the space in one call and
reads every body's pose and velocity in one call (``pymunk.batch``; the robots' own
velocities are written back unchanged), and evaluates the drive law for all robots in
one numba-compiled function (:func:`_drive_py`); the per-frame outputs (poses, points,
velocities, encoder travel) come from one more (:func:`_frame_kernel_py`, through
:func:`_frame_outputs`). These give the same bits as applying the law body by body
through pymunk's ``Body`` properties and numpy (the tests check both against their
readable references), so runs are unchanged.

Batches: :class:`PymunkGrounds` holds B GroundWorlds behind the interface of
:class:`~uavugv_env.sim.kinematic_ground.BatchKinematicGround` (the batched vector env's
ground); world i evolves exactly as a GroundWorld alone, and the per-frame outputs of all
the stepped worlds are computed in one call.
"""

from __future__ import annotations

import math
import pickle

import numpy as np
import pymunk
import pymunk.batch as _pb
from numba import njit

from .batching import as_index, check_batch_size
from .config import CircleObstacle, PolygonObstacle, SimConfig

__all__ = [
    "ANCHOR_EVERY_STEPS",
    "PENETRATION_TOLERANCE_RADII",
    "GroundWorld",
    "PymunkGrounds",
    "check_ground_command",
    "check_ground_reset",
    "check_inside_walls",
    "feedback_linearization",
    "limit_wheel_speeds",
]

# pymunk collision types
UGV_TYPE = 1
OBSTACLE_TYPE = 2
WALL_TYPE = 3
WALL_RADIUS_M = 0.05
#: Deepest overlap of a robot with a wall or obstacle, in body radii (module docstring).
PENETRATION_TOLERANCE_RADII = 0.25
#: Control steps between the pymunk snapshots that copies replay from (module docstring).
ANCHOR_EVERY_STEPS = 512
_CLAMP_PASSES = 16


class _BeginCounter:
    """pymunk ``begin`` callback counting new contacts per pair type (picklable)."""

    def __init__(self) -> None:
        self.counts = {"ugv_ugv": 0, "ugv_obstacle": 0, "ugv_wall": 0}

    def __call__(self, arbiter, space, key) -> None:
        self.counts[key] += 1


def _bounding_circle(ob) -> tuple[float, float, float]:
    """``(x, y, radius)`` of a circle that contains the obstacle."""
    if isinstance(ob, CircleObstacle):
        return float(ob.center[0]), float(ob.center[1]), float(ob.radius)
    v = np.asarray(ob.vertices, dtype=float)
    c = v.mean(axis=0)
    return float(c[0]), float(c[1]), float(np.max(np.hypot(*(v - c).T)))


def _distance_bound(ob) -> tuple[tuple[float, float, float], ...]:
    """Lines ``(nx, ny, c)`` whose largest ``nx x + ny y - c`` is a lower bound of the
    obstacle's signed distance at (x, y) (:meth:`GroundWorld._contain` skips an obstacle
    that is surely farther than the clamp acts): for a circle, the bound is the distance
    to the centre minus the radius, marked ``(nan, cx, cy)`` and ``c`` the radius; for a
    convex polygon, the edge lines with outward unit normals (the polygon lies on their
    inner side, so the distance is at least the largest of them)."""
    if isinstance(ob, CircleObstacle):
        return ((math.nan, float(ob.center[0]), float(ob.center[1]), float(ob.radius)),)
    v = ob.vertices  # counter-clockwise
    out = []
    for (ax, ay), (bx, by) in zip(v, v[1:] + v[:1], strict=True):
        ex, ey = bx - ax, by - ay
        length = math.hypot(ex, ey)
        nx, ny = ey / length, -ex / length
        out.append((nx, ny, nx * ax + ny * ay))
    return tuple(out)


def _surely_farther(bound, x: float, y: float, keep: float) -> bool:
    """True when the obstacle of ``bound`` (:func:`_distance_bound`) is farther than
    ``keep`` from (x, y), with a margin far above the rounding of either computation."""
    margin = keep + 1e-9
    first = bound[0]
    if first[0] != first[0]:  # circle
        return math.hypot(x - first[1], y - first[2]) - first[3] > margin
    return any(nx * x + ny * y - c > margin for nx, ny, c in bound)


def feedback_linearization(u, heading, offset_b: float):
    """Unicycle inputs ``(v, ω)`` that drive point B at velocity ``u``; vectorized.

    Args:
        u: (..., 2) point velocity in W (m/s).
        heading: (...) headings θ (rad).
        offset_b: b (m), nonzero.
    Returns:
        ``(v, ω)`` in m/s and rad/s, each of shape (...).
    """
    u = np.asarray(u, dtype=float)
    c, s = np.cos(heading), np.sin(heading)
    v = c * u[..., 0] + s * u[..., 1]
    w = (-s * u[..., 0] + c * u[..., 1]) / offset_b
    return v, w


def limit_wheel_speeds(v, w, wheel_base: float, wheel_radius: float, max_wheel_speed: float):
    """Scale ``(v, ω)`` so that both wheel speeds respect the limit; vectorized.

    Returns ``(v, ω, wheel_speeds)`` with ``wheel_speeds[..., 0]`` the right wheel and
    ``[..., 1]`` the left (rad/s). Commands inside the limit are returned unchanged.
    """
    v = np.asarray(v, dtype=float)
    w = np.asarray(w, dtype=float)
    right = (v + 0.5 * wheel_base * w) / wheel_radius
    left = (v - 0.5 * wheel_base * w) / wheel_radius
    peak = np.maximum(np.abs(right), np.abs(left))
    scale = np.where(peak > max_wheel_speed, max_wheel_speed / np.maximum(peak, 1e-300), 1.0)
    return v * scale, w * scale, np.stack([right * scale, left * scale], axis=-1)


def check_ground_reset(config: SimConfig, poses, obstacles=None):
    """Validate a ground reset: ``(poses (N, 3) float array, obstacles tuple)``.

    ``obstacles`` ``None`` means ``config.world.obstacles``. Raises ``ValueError`` for a
    wrong shape, non-finite poses, a UGV whose disc is not inside the walls (its centre
    beyond ``arena_half_size_m - radius_m`` in x or y: no backend moves it back) or an
    object that is not an obstacle. Shared by every ground backend.
    """
    n = config.num_ugvs
    p = np.asarray(poses, dtype=float)
    if p.shape != (n, 3):
        raise ValueError(f"poses has shape {p.shape}; expected ({n}, 3)")
    if not np.all(np.isfinite(p)):
        raise ValueError("poses must be finite")
    check_inside_walls(config, p)
    if obstacles is None:
        obstacles = config.world.obstacles
    obstacles = tuple(obstacles)
    for i, ob in enumerate(obstacles):
        if not isinstance(ob, (CircleObstacle, PolygonObstacle)):
            raise ValueError(f"obstacles[{i}]={ob!r} must be a CircleObstacle or PolygonObstacle")
    return p, obstacles


def check_inside_walls(config: SimConfig, poses) -> None:
    """Raise ``ValueError`` unless every UGV centre of ``poses`` (..., N, 3) keeps its
    disc inside the walls: ``|x|, |y| <= arena_half_size_m - ugv.radius_m``."""
    lim = config.world.arena_half_size_m - config.ugv.radius_m
    p = np.asarray(poses, dtype=float)
    outside = np.abs(p[..., :2]) > lim + 1e-9 * max(1.0, lim)
    if outside.any():
        where = tuple(int(v) for v in np.argwhere(outside)[0])
        raise ValueError(
            f"poses{''.join(f'[{i}]' for i in where)}={float(p[..., :2][where])!r} puts a UGV "
            f"outside the walls: centres must be in [{-lim!r}, {lim!r}] "
            f"(arena_half_size_m={config.world.arena_half_size_m!r} minus "
            f"ugv.radius_m={config.ugv.radius_m!r})"
        )


def check_batch_reset(config: SimConfig, k: int, poses, obstacles) -> tuple[np.ndarray, list]:
    """Validate a batched ground reset of k worlds (both backends): ``poses`` (k, N, 3)
    finite and inside the walls, ``obstacles`` k tuples of obstacles. Returns the poses as
    an array and the obstacles as a list of tuples; ``ValueError`` naming the argument."""
    n = config.num_ugvs
    p = np.asarray(poses, dtype=float)
    if p.shape != (k, n, 3):
        raise ValueError(f"poses has shape {p.shape}; expected ({k}, {n}, 3)")
    if not np.all(np.isfinite(p)):
        raise ValueError("poses must be finite")
    check_inside_walls(config, p)
    if isinstance(obstacles, (str, bytes)):
        raise ValueError("obstacles must be a sequence of tuples of obstacles")
    obs = [tuple(o) for o in obstacles]
    if len(obs) != k:
        raise ValueError(f"obstacles has {len(obs)} entries; expected one per world ({k})")
    for j, world_obs in enumerate(obs):
        for i, ob in enumerate(world_obs):
            if not isinstance(ob, (CircleObstacle, PolygonObstacle)):
                raise ValueError(
                    f"obstacles[{j}][{i}]={ob!r} must be a CircleObstacle or PolygonObstacle"
                )
    return p, obs


def check_ground_command(n: int, point_velocity_cmd) -> np.ndarray:
    """Validate one world's point-velocity commands: a finite (N, 2) float array."""
    u = np.asarray(point_velocity_cmd, dtype=float)
    if u.shape != (n, 2):
        raise ValueError(f"point_velocity_cmd has shape {u.shape}; expected ({n}, 2)")
    if not np.all(np.isfinite(u)):
        raise ValueError("point_velocity_cmd must be finite")
    return u


def stepped_worlds(index, batch: int):
    """A batched ground step's ``index`` (None: every world) as an int array, or None
    when it selects every world (:func:`~uavugv_env.sim.batching.as_index`: no repeats)."""
    if index is None:
        return None
    idx = as_index(index, batch)
    return None if idx.size == batch else idx


def check_batch_command(u, batch: int, n: int, idx) -> np.ndarray:
    """Validate a batched ground step's commands: ``u`` as a float64 (B, N, 2) array
    whose rows of the stepped worlds ``idx`` (None: all) are finite; the other rows are
    not read. ``ValueError`` names the wrong shape or the first non-finite entry."""
    u = np.asarray(u, dtype=np.float64)
    if u.shape != (batch, n, 2):
        raise ValueError(f"u has shape {u.shape}; expected {(batch, n, 2)}")
    sub = u if idx is None else u[idx]
    if sub.size > 4096:  # two reductions (NaN propagates) beat a boolean temporary
        finite = bool(np.isfinite(sub.min()) and np.isfinite(sub.max()))
    else:
        finite = bool(np.isfinite(sub).all())
    if not finite:
        j, i, c = np.argwhere(~np.isfinite(sub))[0].tolist()
        w = j if idx is None else int(idx[j])
        raise ValueError(f"u must be finite; u[{w}, {i}, {c}]={u[w, i, c]!r}")
    return u


#: Body fields read from pymunk in one call after every substep (``pymunk.batch``): per
#: body ``(θ, x, y, vx, vy, θ̇)``; and those written in one call before it ``(vx, vy, θ̇)``.
_GET_FIELDS = (
    _pb.BodyFields.ANGLE
    | _pb.BodyFields.POSITION
    | _pb.BodyFields.VELOCITY
    | _pb.BodyFields.ANGULAR_VELOCITY
)
_SET_FIELDS = _pb.BodyFields.VELOCITY | _pb.BodyFields.ANGULAR_VELOCITY
_BODY_ID = _pb.BodyFields.BODY_ID


def _check_batch_layout() -> None:
    """Raise ImportError unless pymunk.batch packs the records as this module reads them."""
    get = _pb.get_body_layout(_GET_FIELDS)
    put = _pb.get_body_layout(_SET_FIELDS)
    fields = _pb.BodyFields
    got = (
        [get[f][0] for f in (fields.ANGLE, fields.POSITION, fields.VELOCITY)]
        + [get[fields.ANGULAR_VELOCITY][0], get.float_stride]
        + [put[fields.VELOCITY][0], put[fields.ANGULAR_VELOCITY][0], put.float_stride]
    )
    if got != [0, 1, 3, 5, 6, 0, 2, 3]:
        raise ImportError(
            f"pymunk {pymunk.version}: pymunk.batch packs body records as {got} (offsets and "
            "strides); uavugv_env.sim.ground expects [0, 1, 3, 5, 6, 0, 2, 3]"
        )


_check_batch_layout()


class _BulkSpace:
    """One space's substep calls bound once: :func:`pymunk.batch.set_space_bodies` of
    ``put``, ``Space.step`` and :func:`pymunk.batch.get_space_bodies` of ``get``, as
    the chipmunk calls those functions make (``cpSpaceEachBody`` with the set iterator
    and ``_set_data``, the put array's count at 0 during the call; ``cpSpaceStep``; the
    get buffer's counts to 0, then ``cpSpaceEachBody`` with the get iterator and
    ``_get_data``: :meth:`GroundWorld._physics` inlines them), with their argument
    records built once (each public call allocates one and looks its iterator up: ~40 %
    of a substep's Python at N = 4). The same native calls with the same data, so the
    same bits.

    ``Space.step``'s Python bookkeeping is not run: the space of a :class:`GroundWorld`
    never adds or removes anything during a step, has no post-step callback and has
    valid bodies (:meth:`GroundWorld._bind` clears the check list of pymunk's first
    public ``step``). With pymunk releases that lack these internals, the public calls
    run (:data:`_FAST_BULK`)."""

    def __init__(self, space, get, put) -> None:
        ffi, lib = _pb.ffi, _pb.lib
        self._space = space
        self._cp = space._space
        self._step = lib.cpSpaceStep
        self._each = lib.cpSpaceEachBody
        self._get_fn = ffi.addressof(lib, "pmSpaceBodyGetIteratorFuncBatched")
        self._set_fn = ffi.addressof(lib, "pmSpaceBodySetIteratorFuncBatched")
        self._get_arr, self._put_arr = get._float_arr, put._float_arr
        self._get_int = get._int_arr
        self._get_data = ffi.new("pmBatchedData *")
        self._get_data.fields = _GET_FIELDS.value
        self._get_data.floatArray = get._float_arr
        self._get_data.intArray = get._int_arr
        self._set_data = ffi.new("pmBatchedData *")
        self._set_data.fields = _SET_FIELDS.value
        self._set_data.floatArray = put._float_arr
        self._set_data.intArray = put._int_arr

        # the same calls from compiled code (_pymunk_kernels.substeps): their addresses,
        # and int32 views of the records' counts (a record's first field)
        def address(p) -> int:
            return int(ffi.cast("uintptr_t", p))

        self.addresses = np.array(
            [address(ffi.addressof(lib, "cpSpaceEachBody")),
             address(ffi.addressof(lib, "cpSpaceStep")), address(self._cp),
             address(self._get_fn), address(self._get_data), address(self._set_fn),
             address(self._set_data)], dtype=np.uintp,
        )  # fmt: skip
        self.counts = tuple(
            np.frombuffer(ffi.buffer(a, 4), dtype=np.int32)
            for a in (put._float_arr, get._float_arr, get._int_arr)
        )


def _has_fast_bulk() -> bool:
    """pymunk exposes the internals :class:`_BulkSpace` binds."""
    try:
        space = pymunk.Space()
        buf = _pb.Buffer()
        _BulkSpace(space, buf, buf)
        return all(hasattr(space, a) for a in ("_bodies_to_check", "_add_later", "_remove_later"))
    except (AttributeError, TypeError):
        return False


#: Substeps through :class:`_BulkSpace` (else through pymunk's public calls).
_FAST_BULK = _has_fast_bulk()
_SUBSTEPS: list = []


def _substeps():
    """:func:`uavugv_env.sim._pymunk_kernels.substeps` (imported at the first use: that
    module compiles this one's drive law)."""
    if not _SUBSTEPS:
        from ._pymunk_kernels import substeps

        _SUBSTEPS.append(substeps)
    return _SUBSTEPS[0]


def _drive_py(state, body_rows, control_rows, u, lead, offset_b, half_base, inv_r, w_max, out):
    """The drive law of one substep for every robot of a world (readable reference).

    Args:
        state: (M, 6) pymunk's bodies ``(θ, x, y, vx, vy, θ̇)`` in its iteration order.
        body_rows, control_rows: (N,) row of robot k's body and of its control body.
        u: (N, 2) commanded point velocities (m/s).
        lead: the heading prediction time (s): the law is evaluated at ``θ + lead θ̇``.
        offset_b, half_base, inv_r, w_max: b (m), L/2 (m), 1/r_w (1/m), the wheel limit.
        out: (M, 3) written: every row its body's ``(vx, vy, θ̇)`` from ``state``, except
            the control bodies, which get the limited law ``(v cos θ, v sin θ, ω)``.

    The scalar form of :func:`feedback_linearization` and :func:`limit_wheel_speeds`,
    operation by operation (numba compiles this function; the compiled and the plain
    function give the same bits, which the tests check).
    """
    for i in range(out.shape[0]):
        out[i, 0] = state[i, 3]
        out[i, 1] = state[i, 4]
        out[i, 2] = state[i, 5]
    for k in range(u.shape[0]):
        i = body_rows[k]
        th = state[i, 0] + lead * state[i, 5]
        c = math.cos(th)
        sn = math.sin(th)
        u1 = u[k, 0]
        u2 = u[k, 1]
        v = c * u1 + sn * u2
        w = (c * u2 - sn * u1) / offset_b
        peak = max(abs(v + half_base * w), abs(v - half_base * w)) * inv_r
        if peak > w_max:
            scale = w_max / peak
            v *= scale
            w *= scale
        j = control_rows[k]
        out[j, 0] = v * c
        out[j, 1] = v * sn
        out[j, 2] = w


_drive = njit(cache=True)(_drive_py)


def _clear_of_walls(poses: np.ndarray, velocities: np.ndarray, consts: tuple) -> bool:
    """No robot of one world (``poses`` (N, 3), ``velocities`` (N, 3)) is one that
    :func:`_broad_phase` would mark as near a wall: a conservative test in Python floats
    (``|vx| + |vy|`` bounds the speed, with 1e-9 m to spare; ``False`` leaves the
    decision to :func:`_broad_phase`). ``consts``: :func:`_ground_constants`."""
    return _clear_kernel(poses, velocities, consts[0], consts[1], consts[2])


@njit(cache=True)
def _clear_kernel(poses, velocities, inner, travel, max_speed):
    """:func:`_clear_of_walls`' test, compiled (the same float64 operations)."""
    for k in range(poses.shape[0]):
        x, y = poses[k, 0], poses[k, 1]
        speed = max(abs(velocities[k, 0]) + abs(velocities[k, 1]), max_speed)
        if max(abs(x), abs(y)) > inner - travel * speed - 1e-9:
            return False
    return True


def _ground_constants(config: SimConfig) -> tuple:
    """``(inner, travel, max_speed, limit, frame_dt)`` of :func:`_broad_phase` and
    :func:`_frame_outputs`, derived from ``config`` once (its properties cost a call
    each). ``limit`` is what a wheel can turn in a frame (rad)."""
    cfg_u = config.ugv
    frame_dt = config.physics_dt_s * config.substeps
    return (
        config.world.arena_half_size_m - cfg_u.radius_m - 1e-3,
        2.0 * config.physics_dt_s * config.substeps,
        cfg_u.max_speed_mps,
        cfg_u.max_wheel_speed_radps * frame_dt,
        frame_dt,
    )


def _broad_phase(config: SimConfig, poses: np.ndarray, velocities: np.ndarray, consts=None):
    """``(wall, reach)`` (..., N): robots that may reach a wall within a step, and how
    far any robot may travel in one (twice the step at the larger of its speed and
    ``max_speed_mps``, for safety). The broad phase of the containment clamp; a robot the
    clamp could move is always far inside these margins. ``consts``:
    :func:`_ground_constants` of ``config`` (computed when None)."""
    inner, travel, max_speed = (consts or _ground_constants(config))[:3]
    speed = np.hypot(velocities[..., 0], velocities[..., 1])
    reach = travel * np.maximum(speed, max_speed)
    wall = np.maximum(np.abs(poses[..., 0]), np.abs(poses[..., 1])) > inner - reach
    return wall, reach


def _frame_kernel_py(rows, before, offset_b, half_base, inv_r, limit, out):
    """:func:`_frame_outputs` as one loop over robots (numba compiles it).

    ``rows`` (R, 6) and ``before`` (R, 3) (or (0, 3): no travel) flattened over the
    leading axes; writes ``out`` (R, 12): pose (x, y, θ), velocity (vx, vy, θ̇), point
    (x, y), point velocity (x, y), travel (right, left). The same operations in the same
    order as the numpy reference of the tests (element-wise numpy), so the same bits.
    """
    pi = math.pi
    two_pi = 2 * math.pi
    travel = before.shape[0] > 0
    for i in range(rows.shape[0]):
        th = (rows[i, 0] + pi) % two_pi - pi
        c = math.cos(th)
        s = math.sin(th)
        x = rows[i, 1]
        y = rows[i, 2]
        vx = rows[i, 3]
        vy = rows[i, 4]
        bw = offset_b * rows[i, 5]
        o = out[i]
        o[0] = x
        o[1] = y
        o[2] = th
        o[3] = vx
        o[4] = vy
        o[5] = rows[i, 5]
        o[6] = x + offset_b * c
        o[7] = y + offset_b * s
        o[8] = vx + bw * -s
        o[9] = vy + bw * c
        if travel:
            th0 = before[i, 2]
            dth = (th - th0 + pi) % two_pi - pi
            mid = th0 + 0.5 * dth
            ds = (x - before[i, 0]) * math.cos(mid) + (y - before[i, 1]) * math.sin(mid)
            o[10] = min(max((ds + half_base * dth) * inv_r, -limit), limit)
            o[11] = min(max((ds - half_base * dth) * inv_r, -limit), limit)


_frame_kernel = njit(cache=True)(_frame_kernel_py)
_NO_TRAVEL = np.zeros((0, 3))


def _frame_outputs(config: SimConfig, rows: np.ndarray, before, consts=None):
    """``(poses, velocities, points, point_velocities, travel)`` from the bodies, as views
    of one array (:func:`_frame_kernel_py`).

    Args:
        config: the simulator config.
        rows: (..., N, 6) robots' bodies ``(θ, x, y, vx, vy, θ̇)`` (pymunk's, θ unwrapped).
        before: (..., N, 3) the poses at the start of the frame, or None (no travel).
        consts: :func:`_ground_constants` of ``config`` (computed when None).

    ``poses`` wrap θ to [-π, π). ``travel`` (..., N, 2) is the (right, left) wheel
    rotation that the robot's actual motion over the frame implies (forward travel along
    the mid-frame heading, and the turn), clipped to what a wheel can turn in a frame;
    lateral motion (the robot pushed sideways) turns no wheel. Robot by robot, so a world
    of a stack gets the bits it gets alone.
    """
    lead = rows.shape[:-1]
    flat = np.ascontiguousarray(rows).reshape(-1, 6)
    prev = _NO_TRAVEL if before is None else np.ascontiguousarray(before).reshape(-1, 3)
    cfg_u = config.ugv
    limit = (consts or _ground_constants(config))[3]
    out = np.empty((flat.shape[0], 12))
    _frame_kernel(
        flat,
        prev,
        cfg_u.offset_b_m,
        0.5 * cfg_u.wheel_base_m,
        1.0 / cfg_u.wheel_radius_m,
        limit,
        out,
    )
    out = out.reshape(lead + (12,))
    travel = None if before is None else out[..., 10:12]
    return out[..., 0:3], out[..., 3:6], out[..., 6:8], out[..., 8:10], travel


#: Attributes of a GroundWorld bound to its pymunk space (rebuilt by ``_bind``, never
#: pickled).
_BOUND = (
    "_bulk",
    "_drive_consts",
    "_body_rows",
    "_control_rows",
    "_state",
    "_get_buf",
    "_set_out",
    "_set_buf",
    "_ids_buf",
)


class GroundWorld:
    """pymunk world of N diff-drive UGVs, obstacles and arena walls (module docstring).

    Args:
        config: the full simulator config (N, UGV, world and camera rate are used).
    """

    def __init__(self, config: SimConfig) -> None:
        self.config = config
        self.n = config.num_ugvs
        self.substeps = config.substeps
        self.dt_physics = config.physics_dt_s
        self.obstacles = tuple(config.world.obstacles)
        self._build(np.zeros((self.n, 3)))
        self._anchor = ("build", np.zeros((self.n, 3)), self.obstacles)
        self._log: list[np.ndarray] = []

    # --- construction ------------------------------------------------------------
    def _build(self, poses: np.ndarray) -> None:
        cfg_u = self.config.ugv
        cfg_w = self.config.world
        space = pymunk.Space()
        space.iterations = cfg_w.solver_iterations
        space.collision_slop = cfg_w.collision_slop_m
        space.gravity = (0.0, 0.0)
        static = space.static_body
        a = cfg_w.arena_half_size_m + WALL_RADIUS_M
        corners = [(-a, -a), (a, -a), (a, a), (-a, a)]
        for i in range(4):
            wall = pymunk.Segment(static, corners[i], corners[(i + 1) % 4], WALL_RADIUS_M)
            wall.collision_type = WALL_TYPE
            wall.friction = 0.0
            wall.elasticity = 0.0
            space.add(wall)
        for ob in self.obstacles:
            if isinstance(ob, CircleObstacle):
                shape = pymunk.Circle(static, ob.radius, ob.center)
            else:
                assert isinstance(ob, PolygonObstacle)
                shape = pymunk.Poly(static, ob.vertices)
            shape.collision_type = OBSTACLE_TYPE
            shape.friction = 0.0
            shape.elasticity = 0.0
            space.add(shape)
        moment = pymunk.moment_for_circle(cfg_u.mass_kg, 0.0, cfg_u.radius_m)
        self.bodies: list[pymunk.Body] = []
        self.controls: list[pymunk.Body] = []
        for k in range(self.n):
            body = pymunk.Body(cfg_u.mass_kg, moment)
            body.position = (float(poses[k, 0]), float(poses[k, 1]))
            body.angle = float(poses[k, 2])
            shape = pymunk.Circle(body, cfg_u.radius_m)
            shape.collision_type = UGV_TYPE
            shape.friction = 0.0
            shape.elasticity = 0.0
            control = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
            control.position = body.position
            pivot = pymunk.PivotJoint(control, body, (0.0, 0.0), (0.0, 0.0))
            pivot.max_bias = 0.0
            pivot.max_force = cfg_u.max_traction_n
            gear = pymunk.GearJoint(control, body, 0.0, 1.0)
            gear.max_bias = 0.0
            gear.max_force = cfg_u.max_traction_torque_nm
            space.add(body, shape, control, pivot, gear)
            self.bodies.append(body)
            self.controls.append(control)
        self._counter = _BeginCounter()
        self._collision_counts = self._counter.counts
        for other, key in (
            (UGV_TYPE, "ugv_ugv"),
            (OBSTACLE_TYPE, "ugv_obstacle"),
            (WALL_TYPE, "ugv_wall"),
        ):
            space.on_collision(UGV_TYPE, other, begin=self._counter, data=key)
        self._circles = [_bounding_circle(ob) for ob in self.obstacles]
        self._circle_arr = np.array(self._circles, dtype=float).reshape(-1, 3)
        self._bounds = [_distance_bound(ob) for ob in self.obstacles]
        self.space = space
        self.wheel_angles = np.zeros((self.n, 2))  # (right, left), rad
        self.last_wheel_speeds = np.zeros((self.n, 2))
        self.step_collisions = dict(self._collision_counts)
        self.time_s = 0.0
        self._bind()
        self._read_bodies()
        self._refresh_state()

    def reset(self, poses, obstacles=None) -> None:
        """Rebuild the world with the UGVs at ``poses`` (N, 3) = (x, y, θ) of the axles.

        ``obstacles`` (a sequence of Circle/PolygonObstacle) replaces the config's
        obstacles for this run; ``None`` keeps ``config.world.obstacles``. Raises
        ``ValueError`` for a wrong shape, non-finite values or a UGV outside the walls
        (:func:`check_ground_reset`).
        """
        p, obstacles = check_ground_reset(self.config, poses, obstacles)
        self.obstacles = obstacles
        self._build(p)
        self._anchor = ("build", p.copy(), obstacles)
        self._log = []

    # --- copying (module docstring) ------------------------------------------------
    def __getstate__(self):
        return {"config": self.config, "anchor": self._anchor, "log": list(self._log)}

    def __setstate__(self, state) -> None:
        config, anchor = state["config"], state["anchor"]
        if anchor[0] == "build":
            self.config = config
            self.n = config.num_ugvs
            self.substeps = config.substeps
            self.dt_physics = config.physics_dt_s
            self.obstacles = anchor[2]
            self._build(anchor[1])
        else:
            self.__dict__.update(pickle.loads(anchor[1]))
            self._bind()
        self._anchor = anchor
        self._log = []
        for u in state["log"]:
            self.step(u)

    def _reanchor(self) -> None:
        """Snapshot the world with pymunk's pickle and continue from the snapshot."""
        skip = ("_anchor", "_log") + _BOUND
        core = {k: v for k, v in self.__dict__.items() if k not in skip}
        blob = pickle.dumps(core, protocol=pickle.HIGHEST_PROTOCOL)
        self.__dict__.update(pickle.loads(blob))
        self._bind()
        self._anchor = ("snapshot", blob)
        self._log = []

    # --- bulk body state (pymunk.batch) ----------------------------------------------
    def _bind(self) -> None:
        """Bind the bulk state buffers to ``self.space`` (after a build or a restore).

        pymunk.batch reads and writes every body of the space in its own iteration order
        (robots, control bodies and the static body, in an order that a restore from a
        pickle may change), so each robot's body and control body are located by id.
        The buffers are numpy arrays with one spare record: pymunk fills them in place
        and never needs to grow them. They are kept across builds (pymunk never frees
        a ``pymunk.batch.Buffer``'s native arrays, so new ones per reset would leak).
        ``self._state`` (M, 6) holds ``(θ, x, y, vx, vy, θ̇)`` per body as of the last
        :meth:`_read_bodies`.
        """
        if getattr(self, "_ids_buf", None) is None:
            self._ids_buf = _pb.Buffer()
        ids = self._ids_buf
        ids.clear()
        _pb.get_space_bodies(self.space, _BODY_ID, ids)
        order = np.frombuffer(ids.int_buf(), dtype=np.uintp).tolist()
        row = {body_id: i for i, body_id in enumerate(order)}
        m = len(order)
        self._body_rows = np.array([row[b.id] for b in self.bodies], dtype=np.intp)
        self._control_rows = np.array([row[c.id] for c in self.controls], dtype=np.intp)
        if getattr(self, "_state", None) is None or self._state.shape[0] != m:
            # (else the buffers of the last build fit: reuse them, pymunk never frees one)
            state = np.zeros((m + 1, 6))
            self._state = state[:m]
            self._get_buf = _pb.Buffer()
            self._get_buf.set_float_buf(state.reshape(-1))
            out = np.zeros((m + 1, 3))
            self._set_out = out[:m]
            self._set_buf = _pb.Buffer()
            self._set_buf.set_float_buf(out.reshape(-1))
        cfg_u = self.config.ugv
        # the drive law's constants (_drive_py): pymunk moves a body with the velocity
        # solved in the previous step, so the velocity set now acts over the next
        # substep: linearize at the heading predicted for the middle of it (θ + 1.5 ω
        # dt), not at the current one.
        self._drive_consts = (
            1.5 * self.dt_physics,
            cfg_u.offset_b_m,
            0.5 * cfg_u.wheel_base_m,
            1.0 / cfg_u.wheel_radius_m,
            cfg_u.max_wheel_speed_radps,
        )
        self._bulk = _BulkSpace(self.space, self._get_buf, self._set_buf) if _FAST_BULK else None
        if self._bulk is not None:
            self.space._bodies_to_check.clear()  # (valid bodies: the check of the first
            # public step, which _BulkSpace.step does not run)

    def _read_bodies(self) -> None:
        """Read every body of the space into ``self._state`` (one pymunk.batch call)."""
        self._get_buf.clear()
        _pb.get_space_bodies(self.space, _GET_FIELDS, self._get_buf)

    # --- state --------------------------------------------------------------------
    def _refresh_state(self) -> None:
        """Cache poses and velocities from ``self._state`` (after a build)."""
        out = _frame_outputs(self.config, self._state[self._body_rows], None)
        self._poses, self._velocities, self._points, self._point_vel = out[:4]

    @property
    def poses(self) -> np.ndarray:
        """(N, 3) axle-midpoint poses (x, y, θ) with θ wrapped to [-π, π)."""
        return self._poses.copy()

    @property
    def point_positions(self) -> np.ndarray:
        """(N, 2) positions of the representative points B."""
        return self._points.copy()

    @property
    def velocities(self) -> np.ndarray:
        """(N, 3) body velocities (vx, vy, θ̇) in W."""
        return self._velocities.copy()

    @property
    def point_velocities(self) -> np.ndarray:
        """(N, 2) velocities of the points B in W."""
        return self._point_vel.copy()

    # --- dynamics -----------------------------------------------------------------
    def step(self, point_velocity_cmd) -> None:
        """Advance one control period holding the point-velocity commands (N, 2), m/s."""
        u = check_ground_command(self.n, point_velocity_cmd)
        wall, reach = _broad_phase(self.config, self._poses, self._velocities)
        before = self._poses
        self._physics(u, self._near_contacts(wall, reach))
        self._finish(*_frame_outputs(self.config, self._state[self._body_rows], before))

    def _physics(self, u: np.ndarray, near: list) -> None:
        """The physics of one control period for validated commands ``u`` (N, 2) (copied
        into the log); ``near`` from :meth:`_near_contacts`. :meth:`_finish` completes
        the step.

        Each substep is one bulk write of every body's velocity (the control bodies get
        the drive law, :func:`_drive_py`), one pymunk step and one bulk read.
        """
        u = np.array(u, dtype=np.float64, order="C")  # owned: the log keeps it
        self._log.append(u)
        for key in self._collision_counts:
            self._collision_counts[key] = 0
        dt = self.dt_physics
        lead, b, half_base, inv_r, w_max = self._drive_consts
        space, state, out, put = self.space, self._state, self._set_out, self._set_buf
        rows, controls = self._body_rows, self._control_rows
        bulk = self._bulk
        if bulk is not None and not near:  # the common case: no robot near a wall/obstacle
            # _BulkSpace's calls (its docstring), every substep in one compiled call
            _substeps()(
                bulk.addresses, *bulk.counts, self.substeps, dt, state, rows, controls, u,
                lead, b, half_base, inv_r, w_max, out,
            )  # fmt: skip
            return
        self._read_bodies()
        for _ in range(self.substeps):
            _drive(state, rows, controls, u, lead, b, half_base, inv_r, w_max, out)
            _pb.set_space_bodies(space, _SET_FIELDS, put)
            if near:
                prev = {k: (float(state[rows[k], 1]), float(state[rows[k], 2])) for k, _, _ in near}
            space.step(dt)
            self._read_bodies()
            if near:
                self._contain(near, prev)

    def _finish(self, poses, velocities, points, point_vel, travel) -> None:
        """Complete a step with the outputs of :func:`_frame_outputs` (kept, not copied)."""
        self._poses, self._velocities, self._points, self._point_vel = (
            poses,
            velocities,
            points,
            point_vel,
        )
        self.wheel_angles += travel
        self.last_wheel_speeds = travel / (self.dt_physics * self.substeps)
        self.step_collisions = dict(self._collision_counts)
        self.time_s += self.dt_physics * self.substeps
        if len(self._log) >= ANCHOR_EVERY_STEPS:
            self._reanchor()

    def _near_contacts(self, wall: np.ndarray, reach: np.ndarray) -> list[tuple[int, bool, list]]:
        """Robots that may reach a wall or an obstacle within this step: ``(k, wall,
        obstacle indices)`` for each (a broad phase for :meth:`_contain`); ``wall`` and ``reach``
        (N,) from :func:`_broad_phase`. Obstacles are tested by their bounding circles."""
        circ = self._circle_arr
        if not circ.shape[0]:
            return [(k, True, []) for k in np.flatnonzero(wall).tolist()]
        p = self._poses
        dist = np.hypot(p[:, 0:1] - circ[:, 0], p[:, 1:2] - circ[:, 1])
        hit = dist < circ[:, 2] + (self.config.ugv.radius_m + 1e-3) + reach[:, None]
        out = []
        for k in np.flatnonzero(wall | hit.any(axis=1)).tolist():
            out.append((k, bool(wall[k]), np.flatnonzero(hit[k]).tolist()))
        return out

    def _contain(self, near, prev) -> None:
        """Clamp the robots in ``near`` to the penetration tolerance (module docstring);
        ``prev`` holds their positions before the substep. Reads and updates
        ``self._state`` as well as the bodies."""
        r = self.config.ugv.radius_m
        keep = r * (1.0 - PENETRATION_TOLERANCE_RADII)  # least centre-to-surface distance
        lim = self.config.world.arena_half_size_m - keep
        state, bounds = self._state, self._bounds
        for k, wall, obstacles in near:
            row = state[self._body_rows[k]]
            x, y, vx, vy = (float(v) for v in row[1:5])
            moved = False
            for _ in range(_CLAMP_PASSES):  # alternating projections (a robot in a notch)
                again = False
                for j in obstacles:
                    if _surely_farther(bounds[j], x, y, keep):
                        continue  # (the clamp would not act: saves the exact distance)
                    rho, nrm = self.obstacles[j].distance_and_normal(((x, y),))
                    if rho[0] < keep - 1e-12:
                        nx, ny = float(nrm[0, 0]), float(nrm[0, 1])
                        depth = keep - float(rho[0])
                        x, y = x + depth * nx, y + depth * ny
                        vn = vx * nx + vy * ny
                        if vn < 0.0:
                            vx, vy = vx - vn * nx, vy - vn * ny
                        moved = again = True
                if wall:
                    if abs(x) > lim:
                        x = math.copysign(lim, x)
                        vx = 0.0 if vx * x > 0.0 else vx
                        moved = again = True
                    if abs(y) > lim:
                        y = math.copysign(lim, y)
                        vy = 0.0 if vy * y > 0.0 else vy
                        moved = again = True
                if not again or len(obstacles) + wall <= 1:
                    break
            else:  # no convergence (a notch narrower than the body): back to the last
                x, y = prev[k]  # position that satisfied every constraint, stopped
                vx = vy = 0.0
            if moved:
                body = self.bodies[k]
                body.position = (x, y)
                body.velocity = (vx, vy)
                row[1:5] = (x, y, vx, vy)


_KINEMATIC = []


def _kinematic():
    """The kinematic backend module (imported late: it imports this module)."""
    if not _KINEMATIC:
        from . import kinematic_ground

        _KINEMATIC.append(kinematic_ground)
    return _KINEMATIC[0]


def _readonly(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


_PUBLISHED = (
    "_poses",
    "_points",
    "_velocities",
    "_point_vel",
    "_wheel",
    "_wheel_speeds",
    "_collisions",
)


class BatchGroundOutputs:
    """The outputs of a batched ground (both backends): read-only float64 arrays (the
    counts int64); each reset and step publishes new arrays and never writes to those
    already returned. ``_output(key)`` gives ``poses``, ``points``, ``velocities`` and
    ``point_vel``; ``_wheel``, ``_wheel_speeds`` and ``_collisions`` hold the rest."""

    @property
    def poses(self) -> np.ndarray:
        """(B, N, 3) axle poses (x, y, θ), θ in [-π, π); read-only."""
        return self._output("poses")

    @property
    def positions(self) -> np.ndarray:
        """(B, N, 2) axle positions (x, y), the poses' first two columns; read-only, and
        possibly a view of the ground's state that its next step or reset overwrites
        (for readers within a step; keep :attr:`poses`)."""
        return self._output("poses")[..., :2]

    def pose_rows(self, idx) -> np.ndarray:
        """(k, N, 3) the poses of the worlds ``idx`` (an int array; a new array)."""
        return self.poses[idx]

    @property
    def point_positions(self) -> np.ndarray:
        """(B, N, 2) positions of the points B = axle + b (cos θ, sin θ); read-only."""
        return self._output("points")

    @property
    def velocities(self) -> np.ndarray:
        """(B, N, 3) body velocities (vx, vy, θ̇) at the end of the step; read-only."""
        return self._output("velocities")

    @property
    def point_velocities(self) -> np.ndarray:
        """(B, N, 2) velocities of the points B; read-only."""
        return self._output("point_vel")

    @property
    def wheel_angles(self) -> np.ndarray:
        """(B, N, 2) accumulated (right, left) wheel angles (rad); read-only."""
        return self._wheel

    @property
    def last_wheel_speeds(self) -> np.ndarray:
        """(B, N, 2) (right, left) wheel rates of the last step (rad/s); read-only."""
        return self._wheel_speeds

    @property
    def step_collisions(self) -> np.ndarray:
        """(B, 3) int64 contacts that began in the last step, columns
        :data:`~uavugv_env.sim.kinematic_ground.COLLISION_KEYS`."""
        return self._collisions


class PymunkGrounds(BatchGroundOutputs):
    """B pymunk ground worlds behind the interface of
    :class:`~uavugv_env.sim.kinematic_ground.BatchKinematicGround`.

    Args:
        config: the simulator config (N, UGV, world and the substep rate; the config's
            obstacles are not used: every world takes its obstacles at :meth:`reset`).
        batch_size: B >= 1.

    World i is a :class:`GroundWorld` (``worlds[i]``) and evolves exactly as a
    GroundWorld given the same resets and commands: the same bits, whatever the other
    worlds do and whichever worlds a step selects. The physics runs world by world (one
    pymunk space each); the per-frame outputs (poses, points, velocities, encoder travel)
    and the containment broad phase are computed for all stepped worlds at once.

    All worlds start with their UGVs at the origin, heading 0, and no obstacles; call
    :meth:`reset` first. The state arrays are float64 (``step_collisions`` int64) and
    read-only; every reset and step publishes new arrays and never writes to those
    already returned. ``copy.deepcopy`` and pickle continue bit-identically (each world
    copies as its anchor and the commands since, see the module docstring).
    """

    def __init__(self, config: SimConfig, batch_size: int) -> None:
        if not isinstance(config, SimConfig):
            raise ValueError(f"config={config!r} must be a SimConfig")
        self.config = config
        self.batch_size = check_batch_size(batch_size)
        self.n = config.num_ugvs
        self.substeps = config.substeps
        self.dt_physics = config.physics_dt_s
        self._consts = _ground_constants(config)
        b, n = self.batch_size, self.n
        zeros = np.zeros((n, 3))
        self.worlds: list[GroundWorld] = []
        for _ in range(b):
            world = GroundWorld(config)  # at the origin, with the config's obstacles
            if world.obstacles:
                world.reset(zeros, ())
            self.worlds.append(world)
        self._poses = np.stack([w._poses for w in self.worlds])
        self._points = np.stack([w._points for w in self.worlds])
        self._velocities = np.stack([w._velocities for w in self.worlds])
        self._point_vel = np.stack([w._point_vel for w in self.worlds])
        self._wheel = np.zeros((b, n, 2))
        self._wheel_speeds = np.zeros((b, n, 2))
        self._collisions = np.zeros((b, 3), dtype=np.int64)
        self._publish()

    def _publish(self) -> None:
        for name in _PUBLISHED:
            getattr(self, name).flags.writeable = False

    def __setstate__(self, state) -> None:
        self.__dict__.update(state)
        self._publish()  # (unpickled arrays come back writeable)

    # --- reset ------------------------------------------------------------------------
    def reset(self, index, poses, obstacles) -> None:
        """Reset the worlds ``index`` (int array or bool mask of length B).

        Args:
            index: the worlds to reset (k of them).
            poses: (k, N, 3) axle poses (x, y, θ), finite, each UGV's disc inside the walls.
            obstacles: k tuples of :class:`CircleObstacle` / :class:`PolygonObstacle`
                (each world's complete set).

        Each reset world is rebuilt (:meth:`GroundWorld.reset`): wheel angles, wheel
        speeds, velocities and collision counts go to zero. Everything is validated
        before any world changes; raises ``ValueError`` naming the bad argument.
        """
        idx = as_index(index, self.batch_size)
        p, obs = check_batch_reset(self.config, idx.size, poses, obstacles)
        for j, w in enumerate(idx.tolist()):
            self.worlds[w].reset(p[j], obs[j])
        new = {name: getattr(self, name).copy() for name in _PUBLISHED}
        for w in idx.tolist():
            world = self.worlds[w]
            new["_poses"][w] = world._poses
            new["_points"][w] = world._points
            new["_velocities"][w] = world._velocities
            new["_point_vel"][w] = world._point_vel
        for name in ("_wheel", "_wheel_speeds", "_collisions"):
            new[name][idx] = 0
        self.__dict__.update(new)
        self._publish()

    # --- step -------------------------------------------------------------------------
    def step(self, u, index=None) -> None:
        """Advance worlds one control period holding the commands ``u`` (B, N, 2).

        ``u`` are the point-B velocities in W (m/s). ``index`` (int array or bool mask)
        selects the worlds to step; None steps all. Worlds not stepped keep their whole
        state, including ``last_wheel_speeds`` and ``step_collisions``, and their rows of
        ``u`` are ignored (not validated). Raises ``ValueError`` for a wrong shape, a bad
        index or non-finite commands of a stepped world.
        """
        b, n = self.batch_size, self.n
        idx = stepped_worlds(index, b)
        self.advance(check_batch_command(u, b, n, idx), idx)

    def advance(self, u, idx=None) -> None:
        """:meth:`step` of checked commands (the simulator's call, which has validated
        them): ``u`` a float64 (B, N, 2) array whose rows of the stepped worlds are
        finite, ``idx`` None (every world) or an int array of distinct worlds in range."""
        kin = _kinematic()
        b = self.batch_size
        if idx is not None and idx.size == b:
            idx = None
        sub = u if idx is None else u[idx]
        ws = list(range(b)) if idx is None else idx.tolist()
        if not ws:
            return
        before = self._poses if idx is None else self._poses[idx]
        vel = self._velocities if idx is None else self._velocities[idx]
        consts = self._consts
        worlds = self.worlds
        if (
            len(ws) == 1
            and not worlds[ws[0]].obstacles
            and _clear_of_walls(before[0], vel[0], consts)
        ):
            worlds[ws[0]]._physics(sub[0], [])  # (the broad phase below finds nothing near)
        else:
            wall, reach = _broad_phase(self.config, before, vel, consts)
            busy = wall.any(axis=1).tolist()
            for j, w in enumerate(ws):
                world = worlds[w]
                near = world._near_contacts(wall[j], reach[j]) if busy[j] or world.obstacles else []
                world._physics(sub[j], near)
        if len(ws) == 1:
            world = worlds[ws[0]]
            rows = world._state[world._body_rows][None]
        else:
            rows = np.stack([worlds[w]._state[worlds[w]._body_rows] for w in ws])
        poses, velocities, points, point_vel, travel = _frame_outputs(
            self.config, rows, before, consts
        )
        keys = kin.COLLISION_KEYS
        counts = np.empty((len(ws), 3), dtype=np.int64)
        for j, w in enumerate(ws):
            world = worlds[w]
            world._finish(poses[j], velocities[j], points[j], point_vel[j], travel[j])
            c = world.step_collisions
            counts[j] = [c[key] for key in keys]
        speeds = travel / consts[4]
        if idx is None:
            self._poses, self._velocities = poses, velocities
            self._points, self._point_vel = points, point_vel
            self._wheel = self._wheel + travel
            self._wheel_speeds = speeds
            self._collisions = counts
        else:
            new = {name: getattr(self, name).copy() for name in _PUBLISHED}
            new["_poses"][idx] = poses
            new["_velocities"][idx] = velocities
            new["_points"][idx] = points
            new["_point_vel"][idx] = point_vel
            new["_wheel"][idx] += travel
            new["_wheel_speeds"][idx] = speeds
            new["_collisions"][idx] = counts
            self.__dict__.update(new)
        self._publish()

    # --- outputs ------------------------------------------------------------------------
    def _output(self, key: str) -> np.ndarray:
        return getattr(self, "_" + key)

    @property
    def obstacles(self) -> list[tuple]:
        """Each world's obstacles (a new list of B tuples)."""
        return [w.obstacles for w in self.worlds]
