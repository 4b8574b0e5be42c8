"""The ``"image"`` observation: a grayscale picture rendered from the camera model.

Each output pixel (row i, column j of an H×W grid) samples the camera image at
``((j + 0.5) W_cam / W, (i + 0.5) H_cam / H)``; its ray is intersected with the ground and
the pixel takes the value of what lies there: a UGV disc (255), an obstacle (110), the
floor (40), or nothing (0, a ray above the horizon). Rendering is pure numpy, needs no
display and is independent of the ``render`` extra. Pixel noise, misses and clutter are
properties of the detector, not of this picture.
"""

from __future__ import annotations

import numpy as np

from ..sim.camera import PinholeCamera

__all__ = ["render_camera_image", "UGV_VALUE", "OBSTACLE_VALUE", "FLOOR_VALUE"]

UGV_VALUE = 255
OBSTACLE_VALUE = 110
FLOOR_VALUE = 40

_RAY_CACHE: dict = {}


def _grid_features(camera: PinholeCamera, shape: tuple[int, int]) -> np.ndarray:
    key = (camera.width, camera.height, camera.f, camera.cu, camera.cv, shape)
    s = _RAY_CACHE.get(key)
    if s is None:
        h, w = shape
        u = (np.arange(w) + 0.5) * camera.width / w
        v = (np.arange(h) + 0.5) * camera.height / h
        uu, vv = np.meshgrid(u, v)
        s = camera.pixels_to_features(np.stack([uu.ravel(), vv.ravel()], axis=1))
        _RAY_CACHE[key] = s
    return s


def render_camera_image(
    camera: PinholeCamera,
    cam_pos,
    rot_c,
    ugv_points,
    ugv_radius_m: float,
    obstacles,
    shape: tuple[int, int] = (84, 84),
) -> np.ndarray:
    """Render the (H, W, 1) uint8 camera picture (module docstring).

    Args:
        camera: the camera model.
        cam_pos: (3,) focus position in W (m); rot_c: (3, 3) camera rotation.
        ugv_points: (N, 2) ground positions of the UGV markers (m).
        ugv_radius_m: radius of the drawn discs (m).
        obstacles: Circle/PolygonObstacle sequence.
        shape: (H, W) of the output.
    """
    s = _grid_features(camera, tuple(shape))
    r = np.asarray(rot_c, dtype=float)
    down = s @ r[2, :2] + r[2, 2]
    hits = down < 0
    ground = camera.back_project(s[hits], cam_pos, r)
    values = np.full(ground.shape[0], FLOOR_VALUE, dtype=np.uint8)
    for ob in obstacles:
        values[ob.signed_distance(ground) <= 0.0] = OBSTACLE_VALUE
    pts = np.asarray(ugv_points, dtype=float)
    if pts.shape[0]:
        # Squared distance to the nearest marker, without an (pixels × N) temporary for
        # large N: loop over robots in chunks.
        best = np.full(ground.shape[0], np.inf)
        for start in range(0, pts.shape[0], 64):
            chunk = pts[start : start + 64]
            d2 = np.sum((ground[:, None, :] - chunk[None, :, :]) ** 2, axis=2).min(axis=1)
            np.minimum(best, d2, out=best)
        values[best <= ugv_radius_m**2] = UGV_VALUE
    img = np.zeros(s.shape[0], dtype=np.uint8)
    img[hits] = values
    return img.reshape(shape[0], shape[1], 1)
