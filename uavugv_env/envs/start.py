"""The episode's starting state, drawn from one world's generator.

Shared by the single envs (:class:`~uavugv_env.envs.core.UavUgvCore`) and the batched
vector env (:class:`~uavugv_env.envs.vector.UavUgvVectorEnv`), so that a world of the
vector env and a single env given the same seed start from the same state. The draws
are made in a fixed order: the localization filter's seed (drawn in every observation
mode so that the world's stream does not depend on the mode), the UAV's height, its yaw,
the random obstacles, the UGVs' poses.

Validation comes first and a refused start changes nothing: :func:`check_start_options`
checks the reset options without drawing, and :func:`draw_start` saves the generator's
state and puts it back when the start is refused, so the caller's generator advances
only when the whole start is valid. :func:`draw_starts` draws the starts of k worlds at
once (the vector env's resets and autoresets), bit-identically to k calls of
:func:`draw_start`: the per-world draws are the same calls on each world's generator,
the footprints' geometry is computed for all worlds with the same elementwise operations,
and one compiled call places every world's UGVs
(:func:`~uavugv_env.scenarios.placement.sample_worlds`).

Every start is inside the arena: the UAV above it, strictly inside its altitude
envelope; each UGV's disc (centre at the axle, ``ugv.radius_m``) inside the walls,
``|x|, |y| <= arena_half_size_m - radius_m``, and clear of every obstacle (random starts
keep an extra 5 cm from walls, obstacles and each other). Random UGV starts are drawn in
the camera footprint shrunk by ``init_spread`` and clipped to the arena.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from ..scenarios.placement import (
    compiled_obstacles,
    has_zero_edge,
    placement_failure,
    sample_poses_reference,
    sample_worlds,
)
from ..sim import CircleObstacle, PinholeCamera, PolygonObstacle, _generator_kernels
from ..sim.geometry import camera_rotation
from .config import START_CLEARANCE_M, EnvConfig

__all__ = [
    "START_OPTIONS",
    "Start",
    "check_start_options",
    "draw_start",
    "draw_starts",
    "real_array",
]

#: Reset options that fix parts of the start (other keys are ignored).
START_OPTIONS = ("uav_position", "uav_yaw", "ugv_poses", "obstacles")

#: A given UGV pose may touch an obstacle but not enter it by more than this (m).
OBSTACLE_TOLERANCE_M = 1e-9


@dataclass(frozen=True)
class Start:
    """A drawn starting state.

    Attributes:
        filter_seed: seed of the localization filter's own generator.
        uav_position: (3,) m, world frame.
        uav_yaw: rad.
        ugv_poses: (N, 3) axle poses (x, y, θ).
        obstacles: the run's obstacles (the config's, then the random circles).
    """

    filter_seed: int
    uav_position: np.ndarray
    uav_yaw: float
    ugv_poses: np.ndarray
    obstacles: tuple


def real_array(name: str, value, shape: tuple[int, ...]) -> np.ndarray:
    """``value`` as a float64 array of ``shape`` with finite real entries.

    Raises ``TypeError`` naming ``name`` when the value is not an array of real numbers
    (a dict, strings, complex numbers, objects) and ``ValueError`` for a wrong shape or a
    non-finite entry.
    """
    if isinstance(value, (Mapping, str, bytes)):
        raise TypeError(
            f"{name}={value!r} must be an array of real numbers of shape {shape}, "
            f"not a {type(value).__name__}"
        )
    try:
        raw = np.asarray(value)
    except (TypeError, ValueError) as exc:  # ragged sequences
        raise ValueError(f"{name}={value!r} must be an array of shape {shape}") from exc
    if raw.dtype.kind not in "biuf":
        raise TypeError(
            f"{name}={value!r} must be an array of real numbers of shape {shape} "
            f"(got dtype {raw.dtype})"
        )
    if raw.shape != shape:
        raise ValueError(f"{name} has shape {raw.shape}; expected {shape}")
    a = raw.astype(np.float64)
    bad = ~np.isfinite(a)
    if bad.any():
        i = np.unravel_index(int(np.flatnonzero(bad.ravel())[0]), shape)
        idx = "".join(f"[{int(j)}]" for j in i)
        raise ValueError(f"{name}{idx}={float(a[i])!r} must be finite")
    return a


def _ugv_limit(cfg: EnvConfig) -> float:
    """Largest |x|, |y| of a UGV centre whose disc is inside the walls."""
    return cfg.sim.world.arena_half_size_m - cfg.sim.ugv.radius_m


def check_ugv_poses(cfg: EnvConfig, poses, obstacles: tuple, name: str = "ugv_poses") -> np.ndarray:
    """Validate UGV poses: (N, 3) finite, discs inside the walls and out of the obstacles."""
    n = cfg.num_ugvs
    p = real_array(name, poses, (n, 3))
    lim = _ugv_limit(cfg)
    outside = np.abs(p[:, :2]) > lim
    if outside.any():
        k, j = (int(v) for v in np.argwhere(outside)[0])
        raise ValueError(
            f"{name}[{k}][{j}]={float(p[k, j])!r} puts UGV {k} outside the walls: its centre must "
            f"be in [{-lim!r}, {lim!r}] (arena_half_size_m={cfg.sim.world.arena_half_size_m!r} "
            f"minus ugv.radius_m={cfg.sim.ugv.radius_m!r})"
        )
    r = cfg.sim.ugv.radius_m
    for i, ob in enumerate(obstacles):
        d = ob.signed_distance(p[:, :2])
        inside = d < r - OBSTACLE_TOLERANCE_M
        if inside.any():
            k = int(np.flatnonzero(inside)[0])
            raise ValueError(
                f"{name}[{k}]={p[k].tolist()!r} puts UGV {k} inside obstacles[{i}]={ob!r}: "
                f"its centre is {float(d[k]):.4g} m from the obstacle, at least "
                f"ugv.radius_m={r!r} is needed"
            )
    return p


def _check_obstacles(value) -> tuple:
    if isinstance(value, (str, bytes, Mapping)) or not hasattr(value, "__iter__"):
        raise TypeError(
            f"options['obstacles']={value!r} must be a sequence of CircleObstacle or "
            "PolygonObstacle"
        )
    obstacles = tuple(value)
    for i, ob in enumerate(obstacles):
        if not isinstance(ob, (CircleObstacle, PolygonObstacle)):
            raise TypeError(
                f"options['obstacles'][{i}]={ob!r} must be a CircleObstacle or PolygonObstacle"
            )
    return obstacles


def check_start_options(config: EnvConfig, options) -> dict:
    """Validate the reset options that fix parts of the start; draws nothing.

    Returns a dict of the given :data:`START_OPTIONS`, converted: ``uav_position`` a (3,)
    float array above the arena (``|x|, |y| <= arena_half_size_m``) with its height
    strictly inside the altitude envelope (at its floor or ceiling the episode would end
    at once), ``uav_yaw`` a finite float, ``obstacles`` a tuple of obstacles,
    ``ugv_poses`` an (N, 3) float array (see :func:`check_ugv_poses`; checked against
    the given or configured obstacles here, and against random ones in
    :func:`draw_start`). ``options`` must be ``None`` or a dict; other keys are ignored
    (wrappers and checkers pass options of their own: PettingZoo's API test passes
    ``{"options": 1}``). Raises ``TypeError``/``ValueError`` naming the option.
    """
    if options is None:
        return {}
    if not isinstance(options, Mapping):
        raise TypeError(f"options={options!r} must be a dict or None")
    cfg = config
    out: dict = {}
    if "uav_position" in options:
        pos = real_array("options['uav_position']", options["uav_position"], (3,))
        a = cfg.sim.world.arena_half_size_m
        for j in (0, 1):
            if abs(pos[j]) > a:
                raise ValueError(
                    f"options['uav_position'][{j}]={float(pos[j])!r} is outside the arena: it must "
                    f"be in [{-a!r}, {a!r}] (arena_half_size_m)"
                )
        uav = cfg.sim.uav
        if not uav.min_height_m < pos[2] < uav.max_height_m:
            raise ValueError(
                f"options['uav_position'][2]={float(pos[2])!r} is outside the allowed range "
                f"({uav.min_height_m!r}, {uav.max_height_m!r}) m (strictly inside the "
                "altitude envelope, where the episode runs)"
            )
        out["uav_position"] = pos
    if "uav_yaw" in options:
        out["uav_yaw"] = float(real_array("options['uav_yaw']", options["uav_yaw"], ()))
    if "obstacles" in options:
        out["obstacles"] = _check_obstacles(options["obstacles"])
    if "ugv_poses" in options:
        known = out.get("obstacles", tuple(cfg.sim.world.obstacles))
        out["ugv_poses"] = check_ugv_poses(
            cfg, options["ugv_poses"], known, name="options['ugv_poses']"
        )
    return out


def draw_start(
    config: EnvConfig, camera: PinholeCamera, rng: np.random.Generator, options: dict | None = None
) -> Start:
    """Draw a start (see the env docstring's *Starting State*).

    ``options`` may set ``"uav_position"`` (3,), ``"uav_yaw"``, ``"ugv_poses"`` (N, 3)
    and ``"obstacles"`` to fix parts of the start (:func:`check_start_options`). ``rng``
    advances only if the start is valid: a refused start (``ValueError``/``TypeError``)
    leaves it untouched (its state is put back). :func:`draw_starts` with ``[rng]``.
    """
    if not isinstance(rng, np.random.Generator):
        raise TypeError(f"rng={rng!r} must be a numpy Generator")
    return draw_starts(config, camera, [rng], options)[0]


def draw_starts(
    config: EnvConfig, camera: PinholeCamera, gens, options: dict | None = None
) -> list[Start]:
    """One start per generator: ``[draw_start(config, camera, g, options) for g in gens]``,
    bit-identical (the same starts, the generators left in the same states), batched.

    World ``j`` draws only from ``gens[j]``, in :func:`draw_start`'s order (module
    docstring); the UGV poses of every world come from one compiled call
    (:func:`~uavugv_env.scenarios.placement.sample_worlds`). A generator listed twice
    draws for its worlds in turn, as in the loop. If any start is refused, the error is
    the first refused world's (the loop's), and *every* generator is left untouched.
    """
    cfg = config
    opts = check_start_options(cfg, options)
    gens = list(gens)
    for j, g in enumerate(gens):
        if not isinstance(g, np.random.Generator):
            raise TypeError(f"gens[{j}]={g!r} must be a numpy Generator")
    saved = [g.bit_generator.state for g in gens]
    try:
        if len({id(g) for g in gens}) < len(gens):  # shared generators: one world at a time
            return [_draw_batch(cfg, camera, [g], opts)[0] for g in gens]
        return _draw_batch(cfg, camera, gens, opts)
    except BaseException:
        for g, state in zip(gens, saved, strict=True):
            g.bit_generator.state = state
        raise


def _draw_batch(cfg: EnvConfig, camera: PinholeCamera, gens: list, opts: dict) -> list[Start]:
    """The starts of distinct generators (:func:`draw_starts`); advances them, also when
    it raises (the caller puts them back)."""
    k = len(gens)
    if k == 0:
        return []
    lo_h, hi_h = cfg.init_height_m
    pos, yaws = np.zeros((k, 3)), np.zeros(k)
    fns = _generator_kernels.distributions()
    if fns is not None:  # the same draws, compiled (numpy's C draws, under the locks)
        seeds_a, heights = np.empty(k, np.int64), np.empty(k)
        with _generator_kernels.held(gens):
            _generator_kernels.draw_start_scalars(
                fns, _generator_kernels.bitgen_addresses(gens), float(lo_h), float(hi_h),
                bool(cfg.random_yaw), seeds_a, heights, yaws,
            )  # fmt: skip
        seeds = seeds_a.tolist()
        pos[:, 2] = heights
    else:
        seeds = []
        for j, g in enumerate(gens):
            seeds.append(int(g.integers(2**63)))
            pos[j, 2] = float(g.uniform(lo_h, hi_h))
            yaws[j] = float(g.uniform(-np.pi, np.pi)) if cfg.random_yaw else 0.0
    if "uav_position" in opts:
        pos[:] = opts["uav_position"]
    if "uav_yaw" in opts:
        yaws[:] = opts["uav_yaw"]
    footprints = _footprints(camera, pos, yaws)
    base = tuple(cfg.sim.world.obstacles)
    if "obstacles" in opts:
        obstacles = [opts["obstacles"]] * k
    elif cfg.num_random_obstacles:
        obstacles = [
            base + _random_obstacles(cfg, g, fp) for g, fp in zip(gens, footprints, strict=True)
        ]
    else:
        obstacles = [base] * k
    if "ugv_poses" in opts:
        poses = [
            check_ugv_poses(cfg, opts["ugv_poses"], obs, name="options['ugv_poses']")
            for obs in obstacles
        ]
    else:
        poses = _draw_poses(cfg, gens, pos, footprints, obstacles)
    return [Start(seeds[j], pos[j], float(yaws[j]), poses[j], obstacles[j]) for j in range(k)]


def _footprints(camera: PinholeCamera, pos: np.ndarray, yaws: np.ndarray) -> np.ndarray:
    """(k, 4, 2) ``camera.footprint(pos[j], camera_rotation(0, 0, yaws[j]))``, bit-identical:
    the rotation, the corner rays (a matrix product) and the ground check are computed
    once per distinct yaw with the same numpy calls as
    :meth:`~uavugv_env.sim.camera.PinholeCamera.footprint` (and kept, :func:`_corner_rays`),
    and the depths and ground points (elementwise operations, rounded alike at any
    shape) for every world at once."""
    k = pos.shape[0]
    out = np.empty((k, 4, 2))
    groups: dict[str, list[int]] = {}
    for j in range(k):
        groups.setdefault(float(yaws[j]).hex(), []).append(j)  # -0.0 apart from 0.0
    for js in groups.values():
        down, rays = _corner_rays(camera, float(yaws[js[0]]))
        cam = pos[js] if len(js) < k else pos
        with np.errstate(divide="ignore"):
            z = np.where(down[None] < 0, -cam[:, 2:3] / down[None], np.inf)
        out[js] = cam[:, None, :2] + z[:, :, None] * rays[None, :, :2]
    return out


_RAYS: dict = {}  # (camera config, yaw.hex()) -> (down (4,), rays (4, 3))


def _corner_rays(camera: PinholeCamera, yaw: float) -> tuple[np.ndarray, np.ndarray]:
    """The image corners' ground depths (``ground_depths``) and rays (``back_project``)
    for a level camera at ``yaw``; ``ValueError`` when a corner ray misses the ground.
    Kept per camera config and yaw (a few hundred at most): a reset then needs no matrix
    product, whose threaded BLAS contends with the compiled kernels' threads."""
    key = (camera.config, yaw.hex())
    hit = _RAYS.get(key)
    if hit is None:
        corners = np.array(
            [[0.0, 0.0], [camera.width, 0.0], [camera.width, camera.height],
             [0.0, camera.height]]
        )  # fmt: skip
        s = camera.pixels_to_features(corners)
        r = np.asarray(camera_rotation(0.0, 0.0, yaw), dtype=float)
        if np.any(s @ r[2, :2] + r[2, 2] >= 0):
            raise ValueError("footprint: an image corner ray does not meet the ground")
        down = r[2, 0] * s[:, 0] + r[2, 1] * s[:, 1] + r[2, 2]  # ground_depths
        rays = np.concatenate([s, np.ones((s.shape[0], 1))], axis=1) @ r.T  # back_project
        down.flags.writeable = rays.flags.writeable = False  # (shared by every call)
        if len(_RAYS) >= 512:
            _RAYS.clear()
        hit = _RAYS[key] = (down, rays)
    return hit


def _no_start(cfg: EnvConfig, height: float, n_obstacles: int, exc: Exception) -> ValueError:
    return ValueError(
        f"no start found for num_ugvs={cfg.num_ugvs} at the UAV height "
        f"{height:.3g} m (init_height_m={cfg.init_height_m!r}, "
        f"init_spread={cfg.init_spread!r}, {n_obstacles} obstacles): {exc}; "
        "start higher, spread wider or use fewer robots"
    )


def _draw_poses(cfg: EnvConfig, gens: list, pos, footprints, obstacles: list) -> list:
    """Random UGV poses of every world in its shrunk, clipped footprint (module
    docstring); raises the first refused world's error.

    The footprints' regions that need no clipping (the common case) are built and checked
    in one compiled pass (:func:`~uavugv_env.envs._start_kernels.prepare_regions`); the
    others, and any whose checks come near a threshold,
    take the per-world path of :func:`_clip_to_square`, :func:`_check_capacity` and
    :class:`~uavugv_env.sim.PolygonObstacle`. Then one compiled call places the UGVs of
    every valid world (the worlds' order in it does not matter: each draws from its own
    generator)."""
    from ._start_kernels import prepare_regions

    k = len(gens)
    n, radius = cfg.num_ugvs, cfg.sim.ugv.radius_m
    nv = footprints.shape[1]
    # the centres as ndarray.mean computes them: numpy's add.reduce of each (K, 2)
    # footprint over its corners, divided by their count
    sums = np.stack([np.add.reduce(fp, axis=0) for fp in footprints])
    region = np.empty_like(footprints)
    inside, sure = np.empty(k, dtype=bool), np.empty(k, dtype=bool)
    ccw = np.zeros_like(footprints)
    lo, hi = np.zeros((k, 2)), np.zeros((k, 2))
    lim = _start_limit(cfg)
    prepare_regions(
        footprints, sums, float(nv), float(cfg.init_spread), float(lim), float(n),
        2.0 * radius + START_CLEARANCE_M, region, inside, sure, ccw, lo, hi,
    )  # fmt: skip
    errors: dict[int, Exception] = {}
    slow: dict[int, tuple] = {}  # world -> (its region as given, its CCW vertices)
    for j in np.flatnonzero(~sure).tolist():
        poly = region[j] if inside[j] else _clip_to_square(region[j], lim)
        if poly is None:
            errors[j] = ValueError(
                f"the starting region (camera footprint at {pos[j].tolist()!r} shrunk by "
                f"init_spread={cfg.init_spread!r}) does not meet the arena "
                f"(arena_half_size_m={cfg.sim.world.arena_half_size_m!r})"
            )
            continue
        try:
            _check_capacity(cfg, poly)
            p = np.asarray(poly, dtype=float)
            slow[j] = (p, np.asarray(PolygonObstacle(tuple(map(tuple, p))).vertices))
        except ValueError as exc:
            errors[j] = _no_start(cfg, float(pos[j, 2]), len(obstacles[j]), exc)
    if all(obs is obstacles[0] for obs in obstacles):
        typed = [compiled_obstacles(obstacles[0])] * k
    else:
        typed = [compiled_obstacles(obs) for obs in obstacles]
    fast = [j for j in np.flatnonzero(sure).tolist() if typed[j]]
    rest = [j for j in slow if typed[j] and not has_zero_edge(slow[j][1])]
    worlds = fast + rest
    poses: list = [None] * k
    if worlds:
        if rest:
            m = max([nv] + [slow[j][1].shape[0] for j in rest])
            verts = np.zeros((len(worlds), m, 2))
            verts[: len(fast), :nv] = ccw[fast]
            box_lo, box_hi = lo[worlds], hi[worlds]  # copies; the rest's rows set below
            counts = np.full(len(worlds), nv)
            for i, j in enumerate(rest, start=len(fast)):
                given, vertices = slow[j]
                verts[i, : vertices.shape[0]] = vertices
                counts[i] = vertices.shape[0]
                box_lo[i], box_hi[i] = given.min(axis=0), given.max(axis=0)
        else:
            verts, box_lo, box_hi, counts = ccw[fast], lo[fast], hi[fast], np.full(len(fast), nv)
        out, placed = sample_worlds(
            [gens[j] for j in worlds], n, verts, counts, box_lo, box_hi, radius,
            [obstacles[j] for j in worlds],
        )  # fmt: skip
        for i in np.flatnonzero(placed < n).tolist():
            j = worlds[i]
            given = region[j] if sure[j] else slow[j][0]
            msg = placement_failure(n, radius, given, int(placed[i]))
            errors[j] = _no_start(cfg, float(pos[j, 2]), len(obstacles[j]), msg)
        for i, j in enumerate(worlds):
            poses[j] = out[i]
    done = set(worlds)
    for j in range(k):
        if j not in done and j not in errors:  # what the compiled sampler does not take
            given = region[j] if sure[j] else slow[j][0]
            try:
                poses[j] = sample_poses_reference(gens[j], n, given, radius, obstacles=obstacles[j])
            except ValueError as exc:
                errors[j] = _no_start(cfg, float(pos[j, 2]), len(obstacles[j]), exc)
    if errors:
        raise errors[min(errors)]
    return poses


def _check_capacity(cfg: EnvConfig, region: np.ndarray) -> None:
    """Refuse at once a region that cannot hold the N UGV centres (without sampling).

    Random starts keep their centres ``d = 2 r + START_CLEARANCE_M`` apart; in a convex
    region of area A and perimeter P at most ``2 A / (√3 d²) + P / (2 d) + 1`` points
    are pairwise ``d`` apart (Oler's inequality), so more UGVs than that cannot fit.
    """
    d = 2.0 * cfg.sim.ugv.radius_m + START_CLEARANCE_M
    x, y = region[:, 0], region[:, 1]
    area = 0.5 * abs(float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y)))
    perimeter = float(np.sum(np.linalg.norm(np.roll(region, -1, axis=0) - region, axis=1)))
    most = 2.0 * area / (np.sqrt(3.0) * d * d) + perimeter / (2.0 * d) + 1.0
    if cfg.num_ugvs > most:
        raise ValueError(
            f"the starting region (area {area:.3g} m²) holds at most {int(most)} UGVs "
            f"{d:.3g} m apart"
        )


def _start_limit(cfg: EnvConfig) -> float:
    """|x|, |y| bound of random UGV centres: inside the walls with the start clearance."""
    lim = _ugv_limit(cfg)
    return lim - min(START_CLEARANCE_M, 0.5 * lim)


def _clip_to_square(poly: np.ndarray, lim: float) -> np.ndarray | None:
    """The convex polygon ``poly`` (K, 2) clipped to ``[-lim, lim]²`` (Sutherland–Hodgman);
    the polygon itself when it is inside, ``None`` when nothing of area is left."""
    if np.all(np.abs(poly) <= lim):
        return poly
    pts = [tuple(p) for p in poly]
    for axis in (0, 1):
        for sign in (1.0, -1.0):
            out = []
            for i, cur in enumerate(pts):
                prev = pts[i - 1]
                cin, pin = sign * cur[axis] <= lim, sign * prev[axis] <= lim
                if cin != pin:
                    t = (sign * lim - prev[axis]) / (cur[axis] - prev[axis])
                    out.append(tuple(prev[j] + t * (cur[j] - prev[j]) for j in (0, 1)))
                if cin:
                    out.append(cur)
            pts = [p for i, p in enumerate(out) if np.hypot(*np.subtract(p, out[i - 1])) > 1e-9]
            if len(pts) < 3:
                return None
    res = np.asarray(pts)
    area2 = np.sum(res[:, 0] * np.roll(res[:, 1], -1) - np.roll(res[:, 0], -1) * res[:, 1])
    return res if abs(area2) > 1e-9 else None


def _random_obstacles(cfg: EnvConfig, rng: np.random.Generator, footprint) -> tuple:
    """``cfg.num_random_obstacles`` circles, each outside the starting footprint's reach."""
    a = cfg.sim.world.arena_half_size_m
    reach = float(np.max(np.linalg.norm(footprint, axis=1)))
    out = []
    for _ in range(cfg.num_random_obstacles):
        r = float(rng.uniform(*cfg.obstacle_radius_m))
        for _try in range(100):
            c = rng.uniform(-a + r, a - r, size=2)
            if np.linalg.norm(c) > reach + r + 0.3:
                break
        out.append(CircleObstacle(center=(float(c[0]), float(c[1])), radius=r))
    return tuple(out)
