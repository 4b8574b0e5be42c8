"""The ``"image"`` rasterizer: cost per world of the compiled batch against the old numpy one.

Worlds: the default camera and the env's default picture (``EnvConfig().image_shape``),
the UAV 3.5-4.5 m up with small random tilts, N UGVs around the point under it (most in
view) and one circular obstacle in view. Rows at N ∈ {4, 16}:

- ``old numpy``: the pre-batch ``render_camera_image`` (numpy over every pixel, restated
  below as the baseline), one world per call;
- ``B = 1``: :func:`~uavugv_env.envs.image.render_camera_image`, one world per call (the
  compiled kernel behind the validation of one call);
- ``B = 256``: one :func:`~uavugv_env.envs.image.render_camera_images` call into a
  reused ``out``, with numba's default threads and with one thread.

Each figure is the median over repeats of the time per world (µs), warm-up excluded; the
ratio column is old / new from the same run. The warm-up is then measured in fresh
processes: importing ``uavugv_env.envs.image`` and the first call, with the on-disk numba
cache warm (its normal state) and with an empty cache (the compile).

Usage::

    nice python benchmarks/image_raster.py          # ≈ 30 s
    nice python benchmarks/image_raster.py --quick  # fewer repeats, no cold compile
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

from uavugv_env.envs.config import EnvConfig
from uavugv_env.envs.image import (
    FLOOR_VALUE,
    OBSTACLE_VALUE,
    UGV_VALUE,
    render_camera_image,
    render_camera_images,
)
from uavugv_env.sim.camera import PinholeCamera
from uavugv_env.sim.config import CircleObstacle
from uavugv_env.sim.geometry import camera_rotation


def old_render(camera, cam_pos, r, ugv_points, radius, obstacles, shape):
    """The pre-batch numpy rasterizer (every pixel's ground point, every obstacle tested on
    every pixel, discs in windows), kept here as the baseline."""
    h, w = shape
    u = (np.arange(w) + 0.5) * camera.width / w
    v = (np.arange(h) + 0.5) * camera.height / h
    uu, vv = np.meshgrid(u, v)
    s = camera.pixels_to_features(np.stack([uu.ravel(), vv.ravel()], axis=1))
    hits = s @ r[2, :2] + r[2, 2] < 0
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
    sc, z = camera.project(pts, cam_pos, r)
    pix = camera.features_to_pixels(sc)
    gx = pix[:, 0] * w / camera.width - 0.5
    gy = pix[:, 1] * h / camera.height - 0.5
    with np.errstate(divide="ignore", invalid="ignore"):
        reach = 2.0 * camera.f * radius / z * max(w / camera.width, h / camera.height) + 2.0
    for k in np.flatnonzero((z > 0) & np.isfinite(gx) & np.isfinite(gy)):
        x0, x1 = max(int(gx[k] - reach[k]), 0), min(int(gx[k] + reach[k]) + 2, w)
        y0, y1 = max(int(gy[k] - reach[k]), 0), min(int(gy[k] + reach[k]) + 2, h)
        if x0 < x1 and y0 < y1:
            patch = ground[y0:y1, x0:x1]
            d2 = (patch[..., 0] - pts[k, 0]) ** 2 + (patch[..., 1] - pts[k, 1]) ** 2
            img[y0:y1, x0:x1][d2 <= radius**2] = UGV_VALUE
    return img.reshape(h, w, 1)


def worlds(batch: int, n: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    pos = np.column_stack([rng.uniform(-5, 5, (batch, 2)), rng.uniform(3.5, 4.5, batch)])
    rot = np.stack(
        [
            camera_rotation(*rng.uniform(-0.1, 0.1, 2), rng.uniform(-np.pi, np.pi))
            for _ in range(batch)
        ]
    )
    pts = pos[:, None, :2] + rng.uniform(-2.0, 2.0, (batch, n, 2))
    obs = [
        (CircleObstacle(center=tuple(pos[b, :2] + rng.uniform(-1.5, 1.5, 2)), radius=0.6),)
        for b in range(batch)
    ]
    return pos, rot, pts, obs


def per_world_us(fn, per_call_worlds: int, repeats: int, min_time: float) -> float:
    fn()  # warm-up
    t = time.perf_counter()
    loops = 0
    while time.perf_counter() - t < min_time / 4:
        fn()
        loops += 1
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(loops):
            fn()
        times.append((time.perf_counter() - t0) / loops)
    return 1e6 * float(np.median(times)) / per_call_worlds


WARMUP_SNIPPET = """
import time
t0 = time.perf_counter()
import numpy as np
from uavugv_env.envs.image import render_camera_images
from uavugv_env.sim.camera import PinholeCamera
from uavugv_env.sim.config import CircleObstacle, PolygonObstacle
from uavugv_env.sim.geometry import camera_rotation
t1 = time.perf_counter()
render_camera_images(PinholeCamera(), np.array([[0, 0, 4.0]]), camera_rotation()[None],
                     np.zeros((1, 2, 2)), 0.15,
                     [(CircleObstacle(center=(1, 0), radius=0.5),
                       PolygonObstacle(vertices=((0, 1), (1, 1), (0, 2))))], (84, 84))
t2 = time.perf_counter()
print(t1 - t0, t2 - t1)
"""


def warmup(cache_dir: str | None) -> tuple[float, float]:
    env = dict(os.environ)
    if cache_dir is not None:
        env["NUMBA_CACHE_DIR"] = cache_dir
    out = subprocess.run(
        [sys.executable, "-c", WARMUP_SNIPPET], capture_output=True, text=True, env=env, check=True
    )
    a, b = out.stdout.split()
    return float(a), float(b)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    args = parser.parse_args()
    import numba

    repeats, min_time = (3, 0.3) if args.quick else (5, 1.0)
    camera = PinholeCamera()
    shape = EnvConfig().image_shape
    radius = 0.15
    threads = numba.get_num_threads()
    print(
        f"picture {shape}, camera {camera.width}x{camera.height}, numba threads {threads}, "
        f"load average {os.getloadavg()[0]:.2f}"
    )
    print()
    print(
        "| N | old numpy (µs/world) | B = 1 (µs/world) | B = 256 (µs/world) | "
        "B = 256, 1 thread (µs/world) | old / B = 1 | old / B = 256 | pixels differing "
        "from old (32 worlds) |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for n in (4, 16):
        pos, rot, pts, obs = worlds(256, n)
        differing = sum(  # the old one's BLAS products may round differently
            int(
                np.sum(
                    old_render(camera, pos[b], rot[b], pts[b], radius, obs[b], shape)
                    != render_camera_image(camera, pos[b], rot[b], pts[b], radius, obs[b], shape)
                )
            )
            for b in range(32)
        )
        out = np.empty((256, *shape, 1), dtype=np.uint8)
        t_old = per_world_us(
            lambda: old_render(camera, pos[0], rot[0], pts[0], radius, obs[0], shape),
            1,
            repeats,
            min_time,
        )
        t_one = per_world_us(
            lambda: render_camera_image(camera, pos[0], rot[0], pts[0], radius, obs[0], shape),
            1,
            repeats,
            min_time,
        )
        t_batch = per_world_us(
            lambda: render_camera_images(camera, pos, rot, pts, radius, obs, shape, out=out),
            256,
            repeats,
            min_time,
        )
        numba.set_num_threads(1)
        t_batch1 = per_world_us(
            lambda: render_camera_images(camera, pos, rot, pts, radius, obs, shape, out=out),
            256,
            repeats,
            min_time,
        )
        numba.set_num_threads(threads)
        print(
            f"| {n} | {t_old:.1f} | {t_one:.1f} | {t_batch:.2f} | {t_batch1:.2f} | "
            f"{t_old / t_one:.0f}× | {t_old / t_batch:.0f}× | {differing} |"
        )
    print()
    warm = warmup(None)
    print(f"warm-up, warm cache: import {warm[0]:.2f} s, first call {warm[1]:.3f} s")
    if not args.quick:
        with tempfile.TemporaryDirectory() as tmp:
            cold = warmup(tmp)
        print(f"warm-up, empty cache (compile): import {cold[0]:.2f} s, first call {cold[1]:.2f} s")


if __name__ == "__main__":
    main()
