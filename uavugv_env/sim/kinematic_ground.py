"""A compiled kinematic ground backend: B worlds × N diff-drive UGVs as arrays.

``WorldConfig(ground_backend="kinematic")`` selects it; :class:`BatchKinematicGround`
steps B worlds at once (the batched vector env), :class:`KinematicGroundWorld` is one world
behind the interface of :class:`~uavugv_env.sim.ground.GroundWorld` (the Simulator and the
envs use it unchanged). Units are metres, seconds and radians; headings θ are CCW from +x.

Model
-----
Each UGV is a disc of radius ``r = radius_m`` centred on its wheel axle ``p``, heading θ,
with the representative point ``p_B = p + b h(θ)``, ``h(θ) = (cos θ, sin θ)``. A point
velocity command ``u`` is held over the control period ``T = substeps · physics_dt_s``
and realised by feedback linearization (design.md §2) at every instant:

    v = cos θ u1 + sin θ u2,      ω = (-sin θ u1 + cos θ u2) / b,

then the wheel speeds ``(v ± ω L/2) / r_w`` are limited to ``max_wheel_speed_radps`` by one
common factor (the curvature is kept; the same law as ``feedback_linearization`` and
``limit_wheel_speeds``). The unicycle ``ṗ = v h(θ), θ̇ = ω`` is integrated as follows:

- ``|u| <= max_point_speed_mps`` (no heading can saturate, see
  :attr:`UGVConfig.max_point_speed_mps`): the exact solution of the closed loop. B moves
  at exactly ``u``; with ψ the angle from the heading to ``u``, ``tan(ψ/2)`` decays as
  ``exp(-|u| t / b)`` (the tractrix), so ``p_B(T) = p_B + u T`` and the heading is closed
  form, whatever T. No substeps, no trigonometric function.
- ``|u| > max_point_speed_mps``: ``substeps`` explicit-midpoint steps of ``physics_dt_s``:
  the law at the heading predicted for the middle of the substep (from the limited law at
  its start), limited, then an exact arc with that constant ``(v, ω)``. Every substep
  respects the wheel-speed limit. (Commands beyond the speed at which every heading
  saturates are first scaled down to it, which leaves this law unchanged.)

Contacts
--------
Contacts are resolved by *position projection*, not forces: after the motion of a
contact interval (the whole control period by default; see below), overlaps are removed
by Jacobi iterations that push two overlapping UGVs apart by half the overlap each along
the line of centres, push a UGV out of a circle or convex polygon obstacle (nearest
boundary point, point-to-convex-polygon distance) by the whole overlap, and clip the
centre to the arena ``[-(a - r), a - r]²`` (pymunk's walls are segments of radius
``ground.WALL_RADIUS_M`` just outside ``[-a, a]²``, so centres stay within ``a - r``
there too). Iterations stop when the largest overlap is below 1e-9 m (at most
:data:`MAX_PROJECTION_ITERATIONS`); obstacles and walls are projected last in each
iteration. Contacts are frictionless and through the centre, so they never change a
heading (as with pymunk's zero-friction circles). Nothing is moved further than its
overlap: there is no teleporting.

A *broad phase* first marks each world contact-free when every UGV is farther from every
other UGV, obstacle (polygons by their bounding circle) and wall than the largest distance
two bodies can close in one control period (``max_speed_mps · T`` per UGV) plus the
contact slop; those worlds skip the contact code entirely, which is what makes large
batches cheap. The others are resolved as above. The contact interval is the whole
control period when the largest travel in it, ``max_speed_mps · T``, is at most ``r/4``
(3.3 cm against r = 15 cm with the defaults, so an overlap is always far shallower than a
body and its normal is unambiguous); otherwise the period is split into the fewest equal
runs of substeps that satisfy it (every substep, at worst).

Collision counts
----------------
:attr:`BatchKinematicGround.step_collisions` counts the contacts that *began* in the
step, per world and type (``ugv_ugv``, ``ugv_obstacle``, ``ugv_wall``; one per pair of
bodies, a UGV in a corner touches two walls). A pair is *in contact* at the end of a
contact interval when it overlapped after the interval's motion (before projection), or
when it was in contact before and its gap after projection is at most
``collision_slop_m`` (hysteresis, so a robot pressed against a wall is one contact, not
one per step). A contact begins when a pair is in contact and was not at the end of the
previous interval; after a reset nothing is in contact, so bodies that start
overlapping count in the first step (as with pymunk's ``begin``).

Precisely, the gaps are float64 values: ``|D| - 2r`` for two UGVs, ``|D| - (r + ρ)``
for a circle of radius ρ (D from the other centre), the distance to the nearest
boundary point minus r for a polygon (the largest edge-normal distance, <= 0, minus r
inside it) and ``h - x``, ``x + h``, ``h - y``, ``y + h`` (``h = a - r``) for the walls,
every length ``|D|`` computed as ``sqrt(dx² + dy²)`` (each operation rounded).
"Overlapped" is ``gap < 0`` and "within the slop" is ``gap <= collision_slop_m``, with
no further tolerance. A projection leaves a pushed pair touching to within rounding (or
overlapping by less than its 1e-9 m tolerance), so a pair the projection pressed
together without an overlap after the motion (a UGV pushed out of a circle against a
polygon's vertex) is not in contact at that interval's end, and at the next one the
sign of a gap of a few 1e-17 m decides whether it begins: it is that float64 gap,
computed as above, that counts.

What differs from pymunk
------------------------
No masses, forces or traction limits: the commanded ``(v, ω)`` is reached instantly
(pymunk's robot accelerates at ``max_traction_n / mass_kg`` and its velocity acts one
substep late), pushes are projections (a robot driven into another pushes it at full
speed, with no slipping against its wheels), and contacts are detected at interval ends,
so a contact that begins and ends inside one control period is not counted. On
contact-free motion the two backends agree closely (the test bounds the difference):
both integrate the same continuous-time law, pymunk to second order in the substep.

Implementation
--------------
:meth:`BatchKinematicGround.step` runs numba kernels (:mod:`._ground_kernels`): one task
per run of worlds, each world's robots in plain float64 ``(x, y)``/``(cos θ, sin θ)``
pairs, fastmath off. ``tests/sim/_kinematic_reference.py`` holds the same model in
numpy (complex numbers, whole-batch array operations), the readable reference and the
test oracle: on contact-free motion the two agree to ~1e-15 (``exp``, ``atan2`` and
the norms round differently in numpy and the C library), with contacts to ~1e-12 and
with the same contact counts. Large batches may run over several threads
(:mod:`uavugv_env.sim.threads`: ``set_num_threads``, ``UAVUGV_NUM_THREADS``; default 1);
every world is computed alone, so results are bit-identical for any thread count and
world i of a batch equals a batch of one. A world whose projection runs to the iteration
cap (a row of robots pressed into a corner) costs ~0.07 ms per step compiled against ~5
ms in numpy.

The kernels are compiled at the first step of a process and cached (``cache=True``, in
``__pycache__`` next to the module, or ``NUMBA_CACHE_DIR``): measured as CPU time on a
loaded 2-core machine, a cold compile takes ~15 s for the serial kernel and ~9 s more
for the parallel one at the first multi-threaded step; with a warm cache the first step
costs ~0.7 s (1.4-2.5 s of wall time on that machine), the first parallel step ~0.05 s
more.
Every call uses one signature per kernel (C-contiguous, writeable float64/int64/bool
arrays; commands are copied into that form), so nothing recompiles per batch size, UGV
count or obstacle set.

Outputs
-------
Every state array is float64 and read-only; each step and reset publishes new arrays and
never writes to those already returned, so a caller can keep them (no copy needed) but
cannot modify them. ``poses`` wraps θ to [-π, π). ``velocities`` are the wheel-driven body
velocities at the end of the step (the limited law at the final heading), with, for a
robot that a contact pushed in the last interval, the component into the contact removed
(a robot pressed against a wall reports no velocity into it). The wheel encoders follow
:class:`GroundWorld`: the rotation implied by the actual motion over the frame (travel
along the mid-frame heading, and the turn), clipped to the wheel-speed limit.
"""

from __future__ import annotations

import numpy as np

from . import threads
from .batching import as_index
from .config import CircleObstacle, PolygonObstacle, SimConfig
from .ground import (
    BatchGroundOutputs,
    _readonly,
    check_batch_command,
    check_batch_reset,
    check_ground_command,
    check_ground_reset,
    stepped_worlds,
)

__all__ = [
    "COLLISION_KEYS",
    "MAX_PROJECTION_ITERATIONS",
    "PARALLEL_MIN_WORLDS",
    "BatchKinematicGround",
    "GroundWorldView",
    "KinematicGroundWorld",
]

#: Columns of :attr:`BatchKinematicGround.step_collisions`.
COLLISION_KEYS = ("ugv_ugv", "ugv_obstacle", "ugv_wall")
#: Cap on the Jacobi projection iterations per contact interval.
MAX_PROJECTION_ITERATIONS = 40
#: Smallest batch the compiled step spreads over numba's threads (:mod:`.threads`).
PARALLEL_MIN_WORLDS = 16
_FAR = 1e100  # centre of the empty obstacle slots (no arena is larger than 1e4 m)


_KERNELS = []


def _kernels():
    """The compiled kernels (numba is imported at the first compiled step)."""
    if not _KERNELS:
        from . import _ground_kernels

        _KERNELS.append(_ground_kernels)
    return _KERNELS[0]


class BatchKinematicGround(BatchGroundOutputs):
    """B kinematic ground worlds of N UGVs each, stepped as arrays (module docstring).

    Args:
        config: the simulator config (N, UGV, world and the substep rate are used; the
            config's obstacles are the default of :class:`KinematicGroundWorld` only, the
            batch takes every world's obstacles at :meth:`reset`).
        batch_size: B >= 1.

    All worlds start with their UGVs at the origin, heading 0, and no obstacles; call
    :meth:`reset` first.
    """

    def __init__(self, config: SimConfig, batch_size: int) -> None:
        if not isinstance(config, SimConfig):
            raise ValueError(f"config={config!r} must be a SimConfig")
        if isinstance(batch_size, bool) or not isinstance(batch_size, (int, np.integer)):
            raise ValueError(f"batch_size={batch_size!r} must be an int >= 1")
        if batch_size < 1:
            raise ValueError(f"batch_size={batch_size!r} must be >= 1")
        self.config = config
        self.batch_size = int(batch_size)
        self.n = config.num_ugvs
        self.substeps = config.substeps
        self.dt_physics = config.physics_dt_s
        ugv = config.ugv
        self._r = ugv.radius_m
        self._b = ugv.offset_b_m
        self._half_base = 0.5 * ugv.wheel_base_m
        self._inv_rw = 1.0 / ugv.wheel_radius_m
        self._w_max = ugv.max_wheel_speed_radps
        self._v_top = ugv.max_speed_mps  # axle speed with both wheels at the limit
        self._c = ugv.wheel_base_m / (2.0 * ugv.offset_b_m)  # |v| + c |b ω| <= v_top
        self._u_free = ugv.max_point_speed_mps  # never saturated below this
        # above this every heading saturates: the law's direction no longer depends on |u|
        self._u_cap = 4.0 * self._v_top / min(1.0, self._c)
        self._frame_dt = self.substeps * self.dt_physics
        self._half = config.world.arena_half_size_m - self._r  # centre limit
        self._slop = config.world.collision_slop_m
        alpha_max = self._v_top * self.dt_physics / ugv.wheel_base_m  # |ω| dt / 2
        travel = self._v_top * self._frame_dt
        self._intervals = next(
            (
                k
                for k in range(1, self.substeps + 1)
                if self.substeps % k == 0 and travel / k <= 0.25 * self._r
            ),
            self.substeps,
        )
        self._reach = travel + self._slop + 1e-9  # broad phase margin per body
        b, n = self.batch_size, self.n
        iu, ju = (a.astype(np.int64) for a in np.triu_indices(n, 1))
        self._pair_i, self._pair_j = iu, ju  # D = P[:, j] - P[:, i] for every pair i < j
        # the compiled kernel's parameters (_ground_kernels module docstring)
        self._fp = np.array(
            [
                self._r,
                self._b,
                self._c,
                self._v_top,
                self._u_free,
                self._u_cap,
                self._half,
                self._slop,
                self._reach,
                self.dt_physics,
                self._frame_dt,
                self._half_base,
                self._inv_rw,
                self._w_max,
            ]
        )
        self._ip = np.array(
            [
                self.substeps,
                self._intervals,
                int(alpha_max <= 0.05),  # arcs by Taylor series (else cos/sin)
                MAX_PROJECTION_ITERATIONS,
            ],
            dtype=np.int64,
        )
        self._views = None
        self._spare = None  # the step's second set of private state arrays (_state_set)
        self._sv = None  # the current set (_state_views)
        # state (complex: x + i y)
        self._P = np.zeros((b, n), dtype=complex)
        self._z = np.ones((b, n), dtype=complex)
        self._Vp = np.zeros((b, n), dtype=complex)
        self._V = np.zeros((b, n), dtype=complex)
        self._omega = np.zeros((b, n))
        self._wheel = np.zeros((b, n, 2))
        self._wheel_speeds = np.zeros((b, n, 2))
        self._collisions = np.zeros((b, 3), dtype=np.int64)
        self._in_pair = np.zeros((b, iu.size), dtype=bool)
        self._in_wall = np.zeros((b, n, 4), dtype=bool)
        self.obstacles: list[tuple] = [() for _ in range(b)]
        self._set_slots(0, 0, 3)
        self._cache: dict[str, np.ndarray] = {}
        self._publish()

    # --- obstacles ------------------------------------------------------------------
    def _set_slots(self, kc: int, kp: int, nv: int) -> None:
        """(Re)allocate the padded obstacle arrays (kc circle slots, kp polygon slots of nv
        edges) and pack every world into them; contact states of kept slots survive."""
        b, n = self.batch_size, self.n
        old = (self._in_circ, self._in_poly) if hasattr(self, "_in_circ") else None
        self._circ_c = np.full((b, kc), _FAR + 0j)
        self._circ_r = np.zeros((b, kc))
        self._poly_a = np.zeros((b, kp, nv), dtype=complex)
        self._poly_e = np.zeros((b, kp, nv), dtype=complex)
        self._poly_n = np.zeros((b, kp, nv), dtype=complex)
        self._poly_len2 = np.ones((b, kp, nv))
        self._poly_c = np.full((b, kp), _FAR + 0j)
        self._poly_rad = np.ones((b, kp))
        self._in_circ = np.zeros((b, n, kc), dtype=bool)
        self._in_poly = np.zeros((b, n, kp), dtype=bool)
        if old is not None:
            self._in_circ[:, :, : old[0].shape[2]] = old[0]
            self._in_poly[:, :, : old[1].shape[2]] = old[1]
        for w in range(b):
            self._pack(w, self.obstacles[w])

    def _pack(self, w: int, obstacles: tuple) -> None:
        """Write world w's obstacles into its slots; empty slots hold far-away shapes."""
        circles = [ob for ob in obstacles if isinstance(ob, CircleObstacle)]
        polys = [ob for ob in obstacles if isinstance(ob, PolygonObstacle)]
        self._circ_c[w] = _FAR
        self._circ_r[w] = 0.0
        for k, ob in enumerate(circles):
            self._circ_c[w, k] = complex(*ob.center)
            self._circ_r[w, k] = ob.radius
        nv = self._poly_a.shape[2]
        for k in range(self._poly_a.shape[1]):
            if k < len(polys):
                v = np.array([complex(x, y) for x, y in polys[k].vertices])  # CCW
            else:
                # far away and not degenerate (_FAR + 1 == _FAR: relative offsets)
                v = _FAR * np.array([1.0, 1.0 + 1e-6, 1.0 + 1e-6j])
            e = np.roll(v, -1) - v
            pad = nv - v.size  # shorter polygons repeat their last edge (same distances)
            a = np.concatenate([v, np.full(pad, v[-1])])
            e = np.concatenate([e, np.full(pad, e[-1])])
            length = np.abs(e)
            self._poly_a[w, k] = a
            self._poly_e[w, k] = e
            self._poly_n[w, k] = -1j * e / length  # outward for a CCW polygon
            self._poly_len2[w, k] = length * length
            centre = v.mean()
            self._poly_c[w, k] = centre
            self._poly_rad[w, k] = float(np.abs(v - centre).max())

    # --- reset ----------------------------------------------------------------------
    def reset(self, index, poses, obstacles) -> None:
        """Reset the worlds ``index`` (int array or bool mask of length B).

        Args:
            index: the worlds to reset (k of them).
            poses: (k, N, 3) axle poses (x, y, θ), finite.
            obstacles: k tuples of :class:`CircleObstacle` / :class:`PolygonObstacle`
                (each world's complete set).

        Wheel angles, wheel speeds, velocities, contact states and collision counters of
        the reset worlds go to zero. Raises ``ValueError`` naming the bad argument.
        """
        idx = as_index(index, self.batch_size)
        k = idx.size
        p, obs = check_batch_reset(self.config, k, poses, obstacles)
        for name in ("_wheel", "_wheel_speeds", "_collisions"):  # published arrays stay
            setattr(self, name, getattr(self, name).copy())  # unchanged (the private
        # state, P z V Vp omega, is written in place: it is handed out only as the
        # transient view `positions`, documented as overwritten by a reset)
        for j, w in enumerate(idx):
            self.obstacles[w] = obs[j]
        kc = max(
            [self._circ_c.shape[1]] + [sum(isinstance(o, CircleObstacle) for o in t) for t in obs]
        )
        kp = max(
            [self._poly_a.shape[1]] + [sum(isinstance(o, PolygonObstacle) for o in t) for t in obs]
        )
        nv = max(
            [self._poly_a.shape[2]]
            + [len(o.vertices) for t in obs for o in t if isinstance(o, PolygonObstacle)]
        )
        if (kc, kp, nv) != (self._circ_c.shape[1], *self._poly_a.shape[1:]):
            self._set_slots(kc, kp, nv)
        elif kc or kp:  # (no slots: nothing to pack)
            for j, w in enumerate(idx):
                self._pack(int(w), obs[j])
        self._P[idx] = p[..., 0] + 1j * p[..., 1]
        self._z[idx] = np.cos(p[..., 2]) + 1j * np.sin(p[..., 2])
        for name in ("_Vp", "_V", "_omega", "_wheel", "_wheel_speeds", "_collisions"):
            getattr(self, name)[idx] = 0
        self._in_pair[idx] = False
        self._in_wall[idx] = False
        self._in_circ[idx] = False
        self._in_poly[idx] = False
        cached = self._cache
        self._publish()
        # The other worlds' poses and points are unchanged: new arrays with the reset
        # rows recomputed (elementwise, so the same bits as recomputing every row).
        n = self.n
        if "poses" in cached:
            P, z = (a[idx].view(np.float64).reshape(k, n, 2) for a in (self._P, self._z))
            poses = cached["poses"].copy()
            poses[idx] = _kernels().poses_of(P, z, np.empty((k, n, 3)))
            self._cache["poses"] = _readonly(poses)
        if "points" in cached:
            points = cached["points"].copy()
            pb = self._P[idx] + self._b * self._z[idx]
            points[idx] = pb.view(np.float64).reshape(k, n, 2)
            self._cache["points"] = _readonly(points)

    # --- step -----------------------------------------------------------------------
    def _kernel_views(self) -> tuple:
        """The obstacle arrays as float64 (..., 2) views for the kernels (cached while
        they are views of the current arrays; a copy of the object rebuilds them)."""
        v = self._views
        if v is None or v[0].base is not self._circ_c or v[4].base is not self._poly_a:
            v = self._views = (
                self._circ_c.view(np.float64).reshape(self._circ_c.shape + (2,)),
                self._circ_r,
                self._poly_c.view(np.float64).reshape(self._poly_c.shape + (2,)),
                self._poly_rad,
                self._poly_a.view(np.float64).reshape(self._poly_a.shape + (2,)),
                self._poly_e.view(np.float64).reshape(self._poly_e.shape + (2,)),
                self._poly_n.view(np.float64).reshape(self._poly_n.shape + (2,)),
                self._poly_len2,
            )
        return v

    def step(self, u, index=None) -> None:
        """Advance the worlds ``index`` (None: every world) one control period holding
        the commands ``u`` (B, N, 2); the other worlds keep their state exactly (their
        rows of ``u`` are not read).

        ``u`` are the point-B velocities in W (m/s); raises ``ValueError`` for a wrong
        shape or non-finite values. Compiled: each world is one task of the numba kernel
        :func:`~uavugv_env.sim._ground_kernels._step_world` (the model of the module
        docstring, the same operations as the numpy reference of the tests); batches of at least
        :data:`PARALLEL_MIN_WORLDS` worlds run over numba's threads when more than one is
        asked for (:mod:`uavugv_env.sim.threads`), bit-identically for any count.
        """
        b, n = self.batch_size, self.n
        idx = stepped_worlds(index, b)
        self.advance(check_batch_command(u, b, n, idx), idx)

    def advance(self, U, idx=None) -> None:
        """:meth:`step` of checked commands (the simulator's call, which has validated
        them): ``U`` a float64 (B, N, 2) array whose rows of the stepped worlds are
        finite, ``idx`` None (every world) or an int array of distinct worlds in range."""
        b = self.batch_size
        if idx is not None and idx.size == b:
            idx = None
        if idx is None:
            points = self._run_kernel(U)
            for a in (self._wheel, self._wheel_speeds, self._collisions, points):
                a.setflags(write=False)
            # the kernel's points (the bits of _make_points), which every step reads; the
            # poses' headings (an atan2 a robot) only when read
            self._cache = {"points": points}
            return
        keep = np.ones(b, dtype=bool)
        keep[idx] = False
        U = U.copy()
        U[keep] = 0.0  # not read: the kept worlds are restored below
        saved = [a[keep].copy() for a in self._contact_arrays()]
        old = [a[keep].copy() for a in (self._P, self._z, self._V, self._Vp, self._omega,
                                         self._wheel, self._wheel_speeds, self._collisions)]  # fmt: skip
        self._run_kernel(U)
        for a, v in zip(self._contact_arrays(), saved, strict=True):
            a[keep] = v
        for a, v in zip((self._P, self._z, self._V, self._Vp, self._omega, self._wheel,
                         self._wheel_speeds, self._collisions), old, strict=True):  # fmt: skip
            a[keep] = v
        self._publish()

    def _run_kernel(self, U) -> tuple:
        """Step every world with the checked commands ``U``: the new state, wheel angles,
        wheel speeds and counts (new arrays, writeable); returns the new points."""
        b, n = self.batch_size, self.n
        flags = U.flags
        if not (flags.c_contiguous and flags.writeable):  # one kernel signature
            U = np.array(U, order="C")
        # the private state is double-buffered (its arrays are never handed out, and
        # each set keeps its float64 (B, N, 2) views); the published wheel angles, wheel
        # speeds, counts, points and poses are new arrays every step
        cur = self._state_views()
        spare = self._spare
        if spare is None or spare[0].shape[0] != b:
            spare = _state_set(
                *(np.empty((b, n), dtype=complex) for _ in range(4)), np.empty((b, n))
            )
        wheel = np.empty((b, n, 2))
        speeds = np.empty((b, n, 2))
        collisions = np.empty((b, 3), dtype=np.int64)
        points = np.empty((b, n, 2))
        wheel0 = self._wheel.view()  # read-only whatever a copy did to the flags (one
        wheel0.setflags(write=False)  # kernel signature)
        k = _kernels()
        t = threads.get_num_threads() if b >= PARALLEL_MIN_WORLDS else 1
        if t > 1:
            threads.apply_to_numba()
            kernel, lead = k.step_parallel, (min(b // 8, 4 * t),)
        else:
            kernel, lead = k.step_range, (0, b)
        kernel(
            *lead, cur[5], cur[6], self._omega, U, *self._kernel_views(),
            self._pair_i, self._pair_j, self._fp, self._ip,
            self._in_pair, self._in_circ, self._in_poly, self._in_wall, wheel0,
            spare[5], spare[6], spare[7], spare[8], spare[4], wheel, speeds, collisions,
            points,
        )  # fmt: skip
        self._spare = cur
        self._P, self._z, self._V, self._Vp, self._omega = spare[:5]
        self._sv = spare
        self._wheel, self._wheel_speeds, self._collisions = wheel, speeds, collisions
        return points

    def _state_views(self) -> tuple:
        """The current private state ``(P, z, V, Vp, omega, P (B, N, 2), z, V, Vp)`` (float64
        views of the complex arrays; rebuilt when a reset or a copy replaced an array)."""
        sv = self._sv
        if (
            sv is None
            or sv[0] is not self._P
            or sv[1] is not self._z
            or sv[2] is not self._V
            or sv[3] is not self._Vp
            or sv[4] is not self._omega
            or sv[5].base is not self._P
        ):
            sv = self._sv = _state_set(self._P, self._z, self._V, self._Vp, self._omega)
        return sv

    def __getstate__(self) -> dict:
        """The state without the cached views and the spare buffers (a copy or an
        unpickled object rebuilds them: a copied view would no longer alias its array)."""
        state = dict(self.__dict__)
        state.update(_views=None, _spare=None, _sv=None)
        return state

    def __setstate__(self, state: dict) -> None:
        """Restore, with the published arrays read-only again (a copy or an unpickling
        gives writeable arrays)."""
        self.__dict__.update(state)
        for name in ("_wheel", "_wheel_speeds", "_collisions"):
            _readonly(getattr(self, name))
        for a in self._cache.values():
            _readonly(a)

    def _contact_arrays(self) -> tuple:
        """The contact states the kernel updates in place."""
        return (self._in_pair, self._in_circ, self._in_poly, self._in_wall)

    # --- outputs ----------------------------------------------------------------------
    def _publish(self) -> None:
        self._cache = {}
        for name in ("_wheel", "_wheel_speeds", "_collisions"):
            _readonly(getattr(self, name))

    @property
    def positions(self) -> np.ndarray:
        """(B, N, 2) axle positions: a read-only view of the state (double-buffered: the
        step after next, or a reset, overwrites it; :attr:`BatchGroundOutputs.positions`)."""
        v = self._state_views()[5].view()
        v.setflags(write=False)
        return v

    def pose_rows(self, idx) -> np.ndarray:
        """(k, N, 3) the poses of the worlds ``idx`` (an int array), computed for those
        rows only (a new array)."""
        cached = self._cache.get("poses")
        if cached is not None:
            return cached[idx]
        P, z = (a[idx].view(np.float64).reshape(-1, self.n, 2) for a in (self._P, self._z))
        return _kernels().poses_of(P, z, np.empty((P.shape[0], self.n, 3)))

    def _make_poses(self) -> np.ndarray:
        sv = self._state_views()
        return _kernels().poses_of(sv[5], sv[6], np.empty((self.batch_size, self.n, 3)))

    def _make_points(self) -> np.ndarray:
        pb = self._P + self._b * self._z
        return pb.view(np.float64).reshape(self.batch_size, self.n, 2)  # (x, y) pairs

    def _make_velocities(self) -> np.ndarray:
        return np.stack([self._V.real, self._V.imag, self._omega], axis=-1)

    def _make_point_vel(self) -> np.ndarray:
        return np.stack([self._Vp.real, self._Vp.imag], -1)

    def _output(self, key: str) -> np.ndarray:
        """The published array ``key``, made (``_make_<key>``, read-only) on first read
        after a step or a reset."""
        a = self._cache.get(key)
        if a is None:
            a = self._cache[key] = _readonly(getattr(self, "_make_" + key)())
        return a


def _state_set(P, z, V, Vp, omega) -> tuple:
    """``(P, z, V, Vp, omega)`` and the float64 (B, N, 2) views of the four complex arrays."""
    b, n = P.shape
    return (P, z, V, Vp, omega) + tuple(a.view(np.float64).reshape(b, n, 2) for a in (P, z, V, Vp))


class GroundWorldView:
    """World 0 of a batched ground (``batch``: :class:`BatchKinematicGround` or
    :class:`~uavugv_env.sim.ground.PymunkGrounds`) with the read-only state of one
    :class:`~uavugv_env.sim.ground.GroundWorld` (new arrays, never the batch's)."""

    def __init__(self, batch) -> None:
        self.batch = batch
        self.config = batch.config
        self.n = batch.n

    @property
    def obstacles(self) -> tuple:
        """The obstacles of the current run."""
        return self.batch.obstacles[0]

    @property
    def poses(self) -> np.ndarray:
        """(N, 3) axle-midpoint poses (x, y, θ) with θ wrapped to [-π, π)."""
        return self.batch.poses[0].copy()

    @property
    def point_positions(self) -> np.ndarray:
        """(N, 2) positions of the representative points B."""
        return self.batch.point_positions[0].copy()

    @property
    def velocities(self) -> np.ndarray:
        """(N, 3) body velocities (vx, vy, θ̇) in W."""
        return self.batch.velocities[0].copy()

    @property
    def point_velocities(self) -> np.ndarray:
        """(N, 2) velocities of the points B in W."""
        return self.batch.point_velocities[0].copy()

    @property
    def wheel_angles(self) -> np.ndarray:
        """(N, 2) accumulated (right, left) wheel angles (rad)."""
        return self.batch.wheel_angles[0].copy()

    @property
    def last_wheel_speeds(self) -> np.ndarray:
        """(N, 2) (right, left) wheel rates over the last step (rad/s)."""
        return self.batch.last_wheel_speeds[0].copy()

    @property
    def step_collisions(self) -> dict[str, int]:
        """Contacts that began during the last step, per pair type."""
        c = self.batch.step_collisions[0]
        return {k: int(v) for k, v in zip(COLLISION_KEYS, c, strict=True)}


class KinematicGroundWorld(GroundWorldView):
    """One kinematic ground world with the public interface of ``GroundWorld``: the
    B = 1 view of :class:`BatchKinematicGround`.

    Args:
        config: the full simulator config.
    """

    def __init__(self, config: SimConfig) -> None:
        super().__init__(BatchKinematicGround(config, 1))
        self.substeps = config.substeps
        self.dt_physics = config.physics_dt_s
        self.time_s = 0.0
        self.reset(np.zeros((self.n, 3)))

    def reset(self, poses, obstacles=None) -> None:
        """Place the UGVs at ``poses`` (N, 3) = (x, y, θ); ``obstacles`` as GroundWorld."""
        p, obstacles = check_ground_reset(self.config, poses, obstacles)
        self.batch.reset(np.array([0]), p[None], [obstacles])
        self.time_s = 0.0

    def step(self, point_velocity_cmd) -> None:
        """Advance one control period holding the point-velocity commands (N, 2), m/s."""
        u = check_ground_command(self.n, point_velocity_cmd)
        self.batch.step(u[None])
        self.time_s += self.dt_physics * self.substeps
