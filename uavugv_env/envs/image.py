"""The ``"image"`` observation: a grayscale picture rendered from the camera model.

Each output pixel (row i, column j of an H×W grid) samples the camera image at
``((j + 0.5) W_cam / W, (i + 0.5) H_cam / H)``, i.e. the normalized feature
``s = ((u - cu) / f, (v - cv) / f)``. With ``R_c`` the camera rotation and ``x_c`` the focus:

    down = (R20 s1 + R21 s2) + R22                 the ray's world-z component
    z    = -x_c,z / down                           the depth where it meets the ground
    g    = x_c,xy + z ((R00 s1 + R01 s2) + R02, (R10 s1 + R11 s2) + R12)

A pixel with ``down >= 0`` (a ray at or above the horizon) is 0 (nothing). Otherwise it
shows what lies at its ground point ``g``: a UGV disc (255) when
``(g - p_k)ᵀ(g - p_k) <= radius²`` for some UGV point ``p_k``, else an obstacle (110) when
``g`` is in an obstacle (signed distance <= 0, as
:meth:`~uavugv_env.sim.config.CircleObstacle.signed_distance` computes it), else the floor
(40), inside or outside the arena.

A disc is tested only on the pixels of a window around its projection: with the disc's
centre in C, ``x = R_cᵀ (p_k - x_c)`` (depth ``x_z``), its grid position
``g_x = (f x_x / x_z + cu) W / W_cam - 0.5`` (``g_y`` alike) and
``reach = 2 f radius / x_z · max(W / W_cam, H / H_cam) + 2``, the columns
``max(int(g_x - reach), 0) <= j < min(int(g_x + reach) + 2, W)`` and the rows alike
(``int`` truncates toward zero): twice the disc's radius at its centre's depth, plus two
pixels. A disc whose centre is not in front of the camera (``x_z <= 0``) is not drawn,
even when part of it lies in the view.

The formulas fix the order of every floating-point operation (no fused multiply-add, no
BLAS), so the picture is the same on every machine. The rasterizer is compiled (numba,
parallel over worlds); obstacles are tested only on the pixels of a conservative window
(their projected, depth-clipped outline plus one pixel), which does not change the
picture. Rendering needs no display and is independent of the ``render`` extra. Pixel
noise, misses and clutter are properties of the detector, not of this picture.
"""

from __future__ import annotations

import operator

import numpy as np

from ..sim.camera import PinholeCamera
from ..sim.config import CircleObstacle, PolygonObstacle

__all__ = [
    "render_camera_image",
    "render_camera_images",
    "UGV_VALUE",
    "OBSTACLE_VALUE",
    "FLOOR_VALUE",
]

UGV_VALUE = 255
OBSTACLE_VALUE = 110
FLOOR_VALUE = 40

#: Largest allowed deviation of a rotation from orthonormal, max |R^T R - I|.
ROTATION_TOLERANCE = 1e-6

#: Batches of at least this many worlds are rendered in parallel threads (numba's); smaller
#: ones in the calling thread, where waking the thread pool would cost more than it gives.
PARALLEL_MIN_WORLDS = 8

_VALUES = np.array([0, FLOOR_VALUE, OBSTACLE_VALUE, UGV_VALUE], dtype=np.uint8)
_AXES_CACHE: dict = {}
_OBSTACLE_CACHE: dict = {}
_OBSTACLE_CACHE_SIZE = 16
_KERNELS = None


def _kernels():
    global _KERNELS
    if _KERNELS is None:
        try:
            from . import _image_kernels
        except ImportError as exc:  # pragma: no cover - numba is a dependency
            raise ImportError(
                "the 'image' observation is rasterized with numba; install it with "
                "`pip install numba`"
            ) from exc
        _KERNELS = _image_kernels
    return _KERNELS


def _grid_axes(camera: PinholeCamera, shape: tuple[int, int]):
    """Normalized features of the output columns (W,) and rows (H,) (module docstring),
    and the camera as the kernel's vector ``(f, cu, cv, width, height)``."""
    key = (camera.width, camera.height, camera.f, camera.cu, camera.cv, shape)
    axes = _AXES_CACHE.get(key)
    if axes is None:
        h, w = shape
        u = (np.arange(w) + 0.5) * camera.width / w
        v = (np.arange(h) + 0.5) * camera.height / h
        su = np.ascontiguousarray(camera.pixels_to_features(np.stack([u, u], axis=1))[:, 0])
        sv = np.ascontiguousarray(camera.pixels_to_features(np.stack([v, v], axis=1))[:, 1])
        cam = np.array(
            [camera.f, camera.cu, camera.cv, camera.width, camera.height], dtype=np.float64
        )
        axes = (su, sv, cam)
        _AXES_CACHE[key] = axes
    return axes


def _pack_world_obstacles(b: int, world, kinds, circles, polygons) -> None:
    try:
        items = tuple(world)
    except TypeError as exc:
        raise ValueError(
            f"obstacles[{b}]={world!r} must be a sequence of CircleObstacle/PolygonObstacle"
        ) from exc
    for ob in items:
        if isinstance(ob, CircleObstacle):
            kinds.append(0)
            circles.append((ob.center[0], ob.center[1], ob.radius))
            polygons.append(None)
        elif isinstance(ob, PolygonObstacle):
            # The outward unit edge normals, computed as PolygonObstacle.distance_and_normal
            # computes them (same operations, same bits).
            a = np.asarray(ob.vertices)
            e = np.roll(a, -1, axis=0) - a
            len2 = e[:, 0] * e[:, 0] + e[:, 1] * e[:, 1]
            normal = np.stack([e[:, 1], -e[:, 0]], axis=1) / np.sqrt(len2)[:, None]
            kinds.append(1)
            circles.append((0.0, 0.0, 0.0))
            polygons.append((a, normal))
        else:
            raise ValueError(
                f"obstacles[{b}] holds {ob!r}; allowed: CircleObstacle or PolygonObstacle"
            )


def _packed_obstacles(obstacles, batch: int):
    """The obstacles of B worlds as flat arrays for the kernel, cached by the identity of
    the per-world tuples (tuples and the frozen obstacles in them cannot change)."""
    if len(obstacles) != batch:
        raise ValueError(
            f"obstacles has {len(obstacles)} entries; expected one sequence per world ({batch})"
        )
    key = tuple(map(id, obstacles))
    hit = _OBSTACLE_CACHE.get(key)
    if hit is not None and all(map(operator.is_, hit[0], obstacles)):
        return hit[1]
    kinds: list = []
    circles: list = []
    polygons: list = []
    world_start = np.zeros(batch + 1, dtype=np.int64)
    for b, world in enumerate(obstacles):
        _pack_world_obstacles(b, world, kinds, circles, polygons)
        world_start[b + 1] = len(kinds)
    n_shapes = len(kinds)
    vstart = np.zeros(n_shapes + 1, dtype=np.int64)
    for s, poly in enumerate(polygons):
        vstart[s + 1] = vstart[s] + (0 if poly is None else poly[0].shape[0])
    verts = np.zeros((int(vstart[-1]), 2))
    normals = np.zeros((int(vstart[-1]), 2))
    for s, poly in enumerate(polygons):
        if poly is not None:
            verts[vstart[s] : vstart[s + 1]] = poly[0]
            normals[vstart[s] : vstart[s + 1]] = poly[1]
    packed = (
        world_start,
        np.asarray(kinds, dtype=np.int64).reshape(n_shapes),
        np.asarray(circles, dtype=np.float64).reshape(n_shapes, 3),
        vstart,
        verts,
        normals,
    )
    if all(type(world) is tuple for world in obstacles):
        if len(_OBSTACLE_CACHE) >= _OBSTACLE_CACHE_SIZE:
            _OBSTACLE_CACHE.clear()
        _OBSTACLE_CACHE[key] = (tuple(obstacles), packed)
    return packed


def _raise_input_error(pos: np.ndarray, rot: np.ndarray, pts: np.ndarray) -> None:
    """Raise the ValueError for the first bad entry (kernels.input_error found one)."""
    for name, a in (("positions", pos), ("rotations", rot), ("points", pts)):
        bad = np.argwhere(~np.isfinite(a))
        if bad.size:
            idx = tuple(int(i) for i in bad[0])
            raise ValueError(
                f"{name}[{', '.join(map(str, idx))}]={a[idx]} is not finite (world {idx[0]})"
            )
    gram = np.einsum("bji,bjk->bik", rot, rot) - np.eye(3)
    dev = np.abs(gram).reshape(-1, 9).max(axis=1)
    b = int(np.argmax(dev))
    raise ValueError(
        f"rotations[{b}] is not orthonormal (max |R^T R - I| = {dev[b]:.3g}); "
        f"allowed: <= {ROTATION_TOLERANCE}"
    )


def render_camera_images(
    camera: PinholeCamera,
    positions,
    rotations,
    points,
    radius: float,
    obstacles,
    shape: tuple[int, int] = (84, 84),
    out: np.ndarray | None = None,
) -> np.ndarray:
    """Render the (B, H, W, 1) uint8 camera pictures of B worlds (module docstring).

    Args:
        camera: the camera model (shared by the worlds).
        positions: (B, 3) focus positions ``x_c`` in W (m), finite.
        rotations: (B, 3, 3) camera-to-world rotations ``R_c``, orthonormal within
            :data:`ROTATION_TOLERANCE`.
        points: (B, N, 2) ground positions of the UGV markers (m), finite; N >= 0.
        radius: radius of the drawn discs (m), finite and >= 0.
        obstacles: B sequences (one per world) of
            :class:`~uavugv_env.sim.config.CircleObstacle` /
            :class:`~uavugv_env.sim.config.PolygonObstacle`. Tuples are packed once and
            reused while the same tuple objects are passed again.
        shape: (H, W) of each picture, positive ints.
        out: optional C-contiguous, writable (B, H, W, 1) uint8 array to paint into (no
            per-call allocation of the pictures); it is returned.

    Returns:
        ``out`` or a new (B, H, W, 1) uint8 array; world b's picture does not depend on
        the other worlds.

    Raises:
        ValueError: on a bad shape, a non-finite entry (naming it and its world), a
            rotation that is not orthonormal, a negative radius, an unknown obstacle or a
            bad ``out``.
    """
    try:
        h, w = (operator.index(x) for x in shape)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"shape={shape!r} must be a pair (H, W) of ints") from exc
    if h < 1 or w < 1:
        raise ValueError(f"shape={shape!r} must be positive")
    pos = np.ascontiguousarray(positions, dtype=np.float64)
    if pos.ndim != 2 or pos.shape[1] != 3:
        raise ValueError(f"positions has shape {np.shape(positions)}; expected (B, 3)")
    batch = pos.shape[0]
    rot = np.ascontiguousarray(rotations, dtype=np.float64)
    if rot.shape != (batch, 3, 3):
        raise ValueError(f"rotations has shape {np.shape(rotations)}; expected ({batch}, 3, 3)")
    pts = np.ascontiguousarray(points, dtype=np.float64)
    if pts.ndim != 3 or pts.shape[0] != batch or pts.shape[2] != 2:
        raise ValueError(f"points has shape {np.shape(points)}; expected (B={batch}, N, 2)")
    kernels = _kernels()
    if kernels.input_error(pos, rot, pts, ROTATION_TOLERANCE):
        _raise_input_error(pos, rot, pts)
    radius = float(radius)
    if not (np.isfinite(radius) and radius >= 0.0):
        raise ValueError(f"radius={radius} must be finite and >= 0")
    packed = _packed_obstacles(obstacles, batch)
    if out is None:
        out = np.empty((batch, h, w, 1), dtype=np.uint8)
    elif not (
        isinstance(out, np.ndarray)
        and out.dtype == np.uint8
        and out.shape == (batch, h, w, 1)
        and out.flags.c_contiguous
        and out.flags.writeable
    ):
        raise ValueError(
            f"out must be a C-contiguous writable uint8 array of shape {(batch, h, w, 1)}; "
            f"got {type(out).__name__} {getattr(out, 'dtype', None)} {np.shape(out)}"
        )
    su, sv, cam = _grid_axes(camera, (h, w))
    render = kernels.render_batch if batch >= PARALLEL_MIN_WORLDS else kernels.render_serial
    render(su, sv, cam, _VALUES, pos, rot, pts, radius, radius**2, packed, out.reshape(batch, h, w))
    return out


def render_camera_image(
    camera: PinholeCamera,
    cam_pos,
    rot_c,
    ugv_points,
    ugv_radius_m: float,
    obstacles,
    shape: tuple[int, int] = (84, 84),
) -> np.ndarray:
    """Render the (H, W, 1) uint8 camera picture of one world: the B = 1 view of
    :func:`render_camera_images` (module docstring).

    Args:
        camera: the camera model.
        cam_pos: (3,) focus position in W (m); rot_c: (3, 3) camera rotation.
        ugv_points: (N, 2) ground positions of the UGV markers (m).
        ugv_radius_m: radius of the drawn discs (m).
        obstacles: Circle/PolygonObstacle sequence.
        shape: (H, W) of the output.
    """
    pts = np.asarray(ugv_points, dtype=np.float64).reshape(1, -1, 2)
    world = obstacles if type(obstacles) is tuple else tuple(obstacles)
    return render_camera_images(
        camera,
        np.asarray(cam_pos, dtype=np.float64).reshape(1, 3),
        np.asarray(rot_c, dtype=np.float64).reshape(1, 3, 3),
        pts,
        ugv_radius_m,
        [world],
        shape,
    )[0]
