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

Each figure is the median over repeats of the time per world (µs), warm-up excluded, on
the wall clock and in the process's CPU time (all threads: on a loaded machine the steadier
figure); the ratio columns are old / new from the same run. On a machine with more runnable
threads than cores, the ``omp`` threading layer's spin-waits make the parallel row slower
than the one-thread row; ``NUMBA_THREADING_LAYER=workqueue`` avoids them. The warm-up is then measured in fresh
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


def per_world_us(fn, per_call_worlds: int, repeats: int, min_time: float, clock=time.perf_counter):
    """Median over repeats of the time per world (µs) on ``clock``, warm-up excluded."""
    fn()  # warm-up
    t = time.perf_counter()
    loops = 0
    while time.perf_counter() - t < min_time / 4:
        fn()
        loops += 1
    times = []
    for _ in range(repeats):
        t0 = clock()
        for _ in range(loops):
            fn()
        times.append((clock() - t0) / loops)
    return 1e6 * float(np.median(times)) / per_call_worlds


WARMUP_SNIPPET = """
import time
t0 = time.perf_counter()
import numpy as np
from uavugv_env.envs.image import render_camera_images
t1 = time.perf_counter()
import numba
from uavugv_env.envs import _image_kernels
t1b = time.perf_counter()
print(t1b - t1)
from uavugv_env.sim.camera import PinholeCamera
from uavugv_env.sim.config import CircleObstacle, PolygonObstacle
from uavugv_env.sim.geometry import camera_rotation
t2 = time.perf_counter()
obs = (CircleObstacle(center=(1, 0), radius=0.5), PolygonObstacle(vertices=((0, 1), (1, 1), (0, 2))))
for b in (1, 256):  # the serial kernel (B < PARALLEL_MIN_WORLDS), then the parallel one
    render_camera_images(PinholeCamera(), np.tile([[0, 0, 4.0]], (b, 1)),
                         np.tile(camera_rotation(), (b, 1, 1)), np.zeros((b, 2, 2)), 0.15,
                         [obs] * b, (84, 84))
    t3 = time.perf_counter()
    print(t3 - t2)
    t2 = t3
print(t1 - t0)
"""


def warmup(cache_dir: str | None) -> tuple[float, float, float, float]:
    """In a fresh process: (import of envs.image, import of numba and the kernels, first
    B = 1 call, first B = 256 call), seconds."""
    env = dict(os.environ)
    if cache_dir is not None:
        env["NUMBA_CACHE_DIR"] = cache_dir
    out = subprocess.run(
        [sys.executable, "-c", WARMUP_SNIPPET], capture_output=True, text=True, env=env, check=True
    )
    numba_s, serial_s, parallel_s, image_s = (float(x) for x in out.stdout.split())
    return image_s, numba_s, serial_s, parallel_s


def measure(camera, shape, radius, n, threads, repeats, min_time) -> dict:
    """One table row: the figures at N UGVs (µs per world)."""
    import numba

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

    def old():
        old_render(camera, pos[0], rot[0], pts[0], radius, obs[0], shape)

    def one():
        render_camera_image(camera, pos[0], rot[0], pts[0], radius, obs[0], shape)

    def batch():
        render_camera_images(camera, pos, rot, pts, radius, obs, shape, out=out)

    res = dict(differing=differing)
    res["old"] = per_world_us(old, 1, repeats, min_time)
    res["one"] = per_world_us(one, 1, repeats, min_time)
    res["batch"] = per_world_us(batch, 256, repeats, min_time)
    res["cpu_old"] = per_world_us(old, 1, repeats, min_time, clock=time.process_time)
    res["cpu_one"] = per_world_us(one, 1, repeats, min_time, clock=time.process_time)
    numba.set_num_threads(1)
    res["batch1"] = per_world_us(batch, 256, repeats, min_time)
    res["cpu_batch1"] = per_world_us(batch, 256, repeats, min_time, clock=time.process_time)
    numba.set_num_threads(threads)
    return res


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
    render_camera_images(camera, *worlds(8, 1)[:3], radius, [()] * 8, shape)  # load a layer
    print(
        f"picture {shape}, camera {camera.width}x{camera.height}, numba threads {threads}, "
        f"threading layer {numba.threading_layer()}, load average {os.getloadavg()[0]:.2f}"
    )
    print()
    print(
        f"| N | old numpy | B = 1 | B = 256, {threads} threads | B = 256, 1 thread | "
        "CPU: old numpy | CPU: B = 1 | CPU: B = 256, 1 thread | old / B = 1 (CPU) | "
        "old / B = 256 (CPU, 1 thread) | pixels ≠ old (32 worlds) |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for n in (4, 16):
        r = measure(camera, shape, radius, n, threads, repeats, min_time)
        print(
            f"| {n} | {r['old']:.0f} | {r['one']:.1f} | {r['batch']:.2f} | {r['batch1']:.2f} | "
            f"{r['cpu_old']:.0f} | {r['cpu_one']:.1f} | {r['cpu_batch1']:.2f} | "
            f"{r['cpu_old'] / r['cpu_one']:.0f}× | "
            f"{r['cpu_old'] / r['cpu_batch1']:.0f}× | {r['differing']} |"
        )
    print()
    print("(µs per world; medians of repeats; CPU = the process's CPU time, all threads)")
    print()
    warm = warmup(None)
    print(
        f"warm-up, warm cache: import of envs.image {warm[0]:.2f} s, of numba and the kernels "
        f"{warm[1]:.2f} s; first call (loading the cached kernel) B = 1 {warm[2]:.2f} s, "
        f"then B = 256 {warm[3]:.2f} s"
    )
    if not args.quick:
        with tempfile.TemporaryDirectory() as tmp:
            cold = warmup(tmp)
        print(
            f"warm-up, empty cache (the compile): first call B = 1 {cold[2]:.1f} s, "
            f"then B = 256 {cold[3]:.1f} s"
        )


if __name__ == "__main__":
    main()
