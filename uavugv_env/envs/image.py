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
    h, w = shape
    s = _grid_features(camera, (h, w))
    r = np.asarray(rot_c, dtype=float)
    down = s @ r[2, :2] + r[2, 2]
    hits = down < 0
    ground = np.full((s.shape[0], 2), np.nan)
    ground[hits] = camera.back_project(s[hits], cam_pos, r)
    img = np.where(hits, FLOOR_VALUE, 0).astype(np.uint8)
    for ob in obstacles:
        inside = np.zeros(s.shape[0], dtype=bool)
        inside[hits] = ob.signed_distance(ground[hits]) <= 0.0
        img[inside] = OBSTACLE_VALUE
    img = img.reshape(h, w)
    ground = ground.reshape(h, w, 2)
    pts = np.asarray(ugv_points, dtype=float).reshape(-1, 2)
    if pts.shape[0]:
        # Each disc only touches the grid cells around its projection: test those cells'
        # ground points (exact), not the whole picture.
        sc, z = camera.project(pts, cam_pos, r)
        pix = camera.features_to_pixels(sc)
        gx = pix[:, 0] * w / camera.width - 0.5
        gy = pix[:, 1] * h / camera.height - 0.5
        with np.errstate(divide="ignore", invalid="ignore"):
            reach = (
                2.0 * camera.f * ugv_radius_m / z * max(w / camera.width, h / camera.height) + 2.0
            )
        r2 = ugv_radius_m**2
        for k in np.flatnonzero((z > 0) & np.isfinite(gx) & np.isfinite(gy)):
            x0, x1 = max(int(gx[k] - reach[k]), 0), min(int(gx[k] + reach[k]) + 2, w)
            y0, y1 = max(int(gy[k] - reach[k]), 0), min(int(gy[k] + reach[k]) + 2, h)
            if x0 >= x1 or y0 >= y1:
                continue
            patch = ground[y0:y1, x0:x1]
            d2 = (patch[..., 0] - pts[k, 0]) ** 2 + (patch[..., 1] - pts[k, 1]) ** 2
            img[y0:y1, x0:x1][d2 <= r2] = UGV_VALUE
    return img.reshape(h, w, 1)
