"""One frame of sensing + evaluation of the batched env: the numpy path against the kernels.

The numpy path is the vector env's own ``_sense`` + ``_evaluate`` over the whole batch, in
chunks of 1024 worlds as ``UavUgvVectorEnv.step`` runs them (batched noise, the kinematic
ground's default). The kernel path (:class:`KernelFrame`) computes the same outputs
(observations, metrics, reward terms, rewards, odometry, out-of-view counters) with the
kernels of :mod:`uavugv_env.sim.kernels` for the projection, the detector, the task
errors, the encoders and odometry, the obstacle sensing, the relative positions and the
metrics + reward, and the same numpy code as ``_sense`` for the rest (noise draws, sonar,
IMU, packing the observation vector). Both start from copies of one env's state (same
noise stream), and the table's last column is the largest relative difference between
their observations, odometry, metrics, reward terms and rewards. The "replaced parts"
columns time only the code the kernels replace (class :class:`Parts`), on the first
chunk of at most 1024 worlds; the rest of a frame (noise draws, sonar, IMU, packing the
observation vector) is the same numpy code on both sides.

Rows: B ∈ {1, 64, 1024, 4096}, N ∈ {4, 16}, observation modes ``anonymous`` and
``known_ids``; the worlds are those of ``reset(seed=0)`` after a few random steps. Times
are CPU milliseconds per frame (the process's CPU time: steadier than the wall clock on
a shared machine), the median of 7 interleaved rounds, warm-up excluded. The kernels
run serially below ``kernels.PARALLEL_MIN_WORLDS``; the "prange" column (``--prange``)
forces their parallel variants at every B with numba's thread count (CPU time then
counts every thread). The header line gives the kernels' first calls in this process:
loading the compiled code from numba's cache when it is warm, compiling otherwise (run
the script twice to see the warm figure).

Usage::

    nice python benchmarks/sense_kernels.py            # the table (≈ 5 min on a loaded machine)
    nice python benchmarks/sense_kernels.py --quick    # B ∈ {1, 1024}, N = 4
    nice python benchmarks/sense_kernels.py --obstacles 3   # with 3 random circles
"""

from __future__ import annotations

import argparse
import copy
import os
import time

_T0 = time.perf_counter()

import gymnasium as gym  # noqa: E402
import numba  # noqa: E402
import numpy as np  # noqa: E402

import uavugv_env  # noqa: E402, F401
from uavugv_env.envs.core import relative_ground_positions  # noqa: E402
from uavugv_env.envs.reward import REWARD_TERMS  # noqa: E402
from uavugv_env.envs.vector import _CHUNK, _clip_part  # noqa: E402
from uavugv_env.sim import kernels as K  # noqa: E402
from uavugv_env.sim.batch import (  # noqa: E402
    camera_rotations,
    canonical_order,
    detect,
    draw_noise_batched,
    gather_rows,
    level_features,
    odometry_step,
    sonar_ranges,
    tagged_features,
)
from uavugv_env.sim.geometry import wrap_angle  # noqa: E402

SIZES = (1, 64, 1024, 4096)
TEAMS = (4, 16)
MODES = ("anonymous", "known_ids")


def numpy_frame(env) -> None:
    """The vector env's sensing + evaluation of every world, as its ``step`` runs them."""
    b = env.num_envs
    for lo in range(0, b, _CHUNK):
        part = slice(lo, min(lo + _CHUNK, b))
        env._sense(part, per_world=False)
        env._evaluate(part)


class KernelFrame:
    """``_sense`` + ``_evaluate`` of every world (batched noise) with the kernels."""

    def __init__(self, env) -> None:
        cfg = env.config
        cam = cfg.sim.camera
        self.params = K.reward_params(cfg)
        self.f = cam.focal_px
        self.c = tuple(cam.principal_point_px)
        self.half = (cam.width_px / 2.0, cam.height_px / 2.0)
        self.zeros = np.zeros(env.num_envs)

    def __call__(self, env) -> None:
        # In the env's chunks: the batched noise is drawn a chunk at a time.
        b = env.num_envs
        for lo in range(0, b, _CHUNK):
            self.frame(env, slice(lo, min(lo + _CHUNK, b)))

    def frame(self, env, part: slice) -> None:
        cfg = env.config
        cam = cfg.sim.camera
        sens = cfg.sim.sensors
        n = env.n
        mode = cfg.observation_mode
        pos, yaw = env.uav_pos[part], env.uav_yaw[part]
        k = pos.shape[0]
        points = env.ground.point_positions[part]
        rot = camera_rotations(self.zeros[:k], self.zeros[:k], yaw)
        s, _, pix, vis, canon, vis_c = K.project_ground(
            points, pos, rot, self.f, self.c, cam.width_px, cam.height_px
        )
        noise = draw_noise_batched(env.batch_rng, k, n, vis_c, cam, permute=mode == "anonymous")
        std = cam.pixel_noise_std_px
        if mode == "known_ids":
            feats, valid = K.detect_tagged(
                pix, vis, canon, noise.hit, noise.pixel, std, cam.detection_prob, self.f, self.c
            )
        else:
            _, feats, _, _, valid = K.detect_anonymous(
                pix, canon, noise.keys, noise.pixel, noise.clutter, std, self.f, self.c,
                cam.width_px, cam.height_px,
            )  # fmt: skip
        rng_m, _ = sonar_ranges(pos[:, 2], np.ones(k), noise.sonar, sens)
        att = noise.imu * sens.imu_attitude_noise_std_rad
        att[:, 2] += yaw
        att[:, 2] = wrap_angle(att[:, 2])
        inc, _ = K.encoder_odometry(
            env.ground.wheel_angles[part], env.enc_last[part], noise.encoders,
            sens.encoder_noise_std_rad, env.odo[part], cfg.sim.ugv.wheel_radius_m, cfg.sim.ugv.wheel_base_m,
        )  # fmt: skip
        odo = env.odo[part]
        env.out_of_view[part] = np.where(vis, 0, env.out_of_view[part] + 1)
        est_rot = camera_rotations(att[:, 0], att[:, 1], att[:, 2])
        height = rng_m * np.maximum(-est_rot[:, 2, 2], 0.0)
        uav_state = np.empty((k, 8))
        uav_state[:, 0] = height
        uav_state[:, 1:3] = att[:, :2]
        uav_state[:, 3] = np.cos(att[:, 2])
        uav_state[:, 4] = np.sin(att[:, 2])
        np.multiply(noise.gyro, sens.gyro_noise_std_radps, out=uav_state[:, 5:])
        _clip_part(uav_state, env.uav_layout.part("uav_state"))
        task = K.task_errors(feats, valid, cfg.sigma_d, cfg.gamma_d, self.f, self.half)
        _clip_part(task, env.uav_layout.part("task"))
        obs = env.obs[part]
        ul, gl = env.uav_layout.slices, env.ugv_layout.slices
        ugv = obs[:, env._du :].reshape(k, n, env._dg)
        obs[:, ul["uav_state"]] = uav_state
        obs[:, ul["task"]] = task
        ugv[:, :, gl["uav_state"]] = uav_state[:, None, :]
        ugv[:, :, gl["task"]] = task[:, None, :]
        od = np.empty((k, n, 4))
        np.divide(inc[..., 0], env.dt, out=od[..., 0])
        np.divide(inc[..., 2], env.dt, out=od[..., 1])
        np.cos(odo[..., 2], out=od[..., 2])
        np.sin(odo[..., 2], out=od[..., 3])
        ugv[:, :, gl["odometry"]] = _clip_part(od, env.ugv_layout.part("odometry"))
        kind = env._slot_kind[part]
        if env._circles.shape[1] and kind.any():
            if (kind == 2).any():
                raise ValueError("polygon obstacles: the kernel path senses circles only")
            ob = K.obstacle_sensing_circles(
                points, env._circles[part], kind, cfg.obstacle_sensing_m
            )
        else:
            ob = np.zeros((k, n, 3))
        ugv[:, :, gl["obstacle"]] = _clip_part(ob, env.ugv_layout.part("obstacle"))
        scale = self.f / np.asarray(self.half)
        if mode == "known_ids":
            norm = feats * scale * valid[..., None]
            _clip_part(norm, env.uav_layout.part("features"))
            obs[:, ul["features"]] = norm.reshape(k, 2 * n)
            obs[:, ul["visible"]] = valid
            ugv[:, :, gl["own_feature"]] = norm
            ugv[:, :, gl["own_visible"]] = valid[..., None]
            rel = K.relative_ground_positions(feats, valid, height, est_rot)
            ugv[:, :, gl["rel_position"]] = _clip_part(rel, env.ugv_layout.part("rel_position"))
        else:
            m = cfg.num_slots
            slots = np.zeros((k, m, 2))
            mask = np.zeros((k, m), np.float32)
            width = min(m, feats.shape[1])
            slots[:, :width] = feats[:, :width] * scale
            _clip_part(slots, env.uav_layout.part("detections"))
            mask[:, :width] = valid[:, :width]
            obs[:, ul["detections"]] = slots.reshape(k, 2 * m)
            obs[:, ul["mask"]] = mask
            ugv[:, :, gl["detections"]] = slots.reshape(k, 1, 2 * m)
            ugv[:, :, gl["mask"]] = mask[:, None, :]
        # _evaluate
        steps = env.steps[part]
        sc = env.ground.step_collisions[part]
        collisions = np.where(steps > 0, sc.sum(axis=1), 0)
        cen, var, form, fov, dmin, terms, rew = K.evaluate_frame(
            s,
            vis,
            points,
            env.ground.poses[part, :, :2],
            collisions,
            env.action_sq[part],
            self.params,
        )
        m = env.metrics
        m["centroid_error_px"][part] = cen
        m["variance_error_px2"][part] = var
        m["formation_error_m2"][part] = form
        m["ugvs_in_fov"][part] = fov
        m["collisions"][part] = collisions
        m["uav_height_m"][part] = pos[:, 2]
        m["ugv_contacts"][part] = np.where(steps > 0, sc[:, 0], 0)
        m["min_ugv_distance_m"][part] = dmin
        for j, name in enumerate(REWARD_TERMS):
            env.reward_terms[name][part] = terms[:, j]
        env.rewards[part] = rew


def make_env(b: int, n: int, mode: str, obstacles: int):
    env = gym.make_vec(
        "UavUgv-v0",
        num_envs=b,
        vectorization_mode="vector_entry_point",
        ground_backend="kinematic",
        observation_mode=mode,
        num_ugvs=n,
        num_random_obstacles=obstacles,
    )
    env.reset(seed=0)
    rng = np.random.default_rng(1)
    for _ in range(3):
        env.step(rng.uniform(-1, 1, env.action_space.shape).astype(np.float32))
    return env.unwrapped if hasattr(env, "unwrapped") else env


def _rel(x, y) -> float:
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    both_inf = np.isinf(x) & np.isinf(y) & (x == y)
    d = np.abs(x - y) / np.maximum(np.abs(y), 1.0)
    return float(np.max(np.where(both_inf, 0.0, d), initial=0.0))


def max_difference(a, b) -> float:
    """Largest relative difference (to max(|value|, 1)) of the two paths' outputs."""
    d = max(_rel(b.obs, a.obs), _rel(b.rewards, a.rewards), _rel(b.odo, a.odo))
    for key in a.metrics:
        d = max(d, _rel(b.metrics[key], a.metrics[key]))
    for key in a.reward_terms:
        d = max(d, _rel(b.reward_terms[key], a.reward_terms[key]))
    if not np.array_equal(a.out_of_view, b.out_of_view):
        return np.inf
    return d


def timed(fns, envs, min_s: float) -> list[float]:
    """CPU seconds per call of each ``fns[i](envs[i])``, measured side by side.

    After a warm-up call each, 7 rounds run every function for ``reps`` calls in turn
    (``reps`` such that the rounds last about ``min_s`` in all); the figure is the median
    over the rounds of the process's CPU time per call (steadier than the wall clock on
    a shared machine; the serial kernels use one thread, like numpy).
    """
    for fn, env in zip(fns, envs, strict=True):
        fn(env)
    t = time.process_time()
    for fn, env in zip(fns, envs, strict=True):
        fn(env)
    once = max(time.process_time() - t, 1e-6)
    reps = max(1, int(min_s / 7 / once))
    runs = [[] for _ in fns]
    for _ in range(7):
        for i, (fn, env) in enumerate(zip(fns, envs, strict=True)):
            t = time.process_time()
            for _ in range(reps):
                fn(env)
            runs[i].append((time.process_time() - t) / reps)
    return [float(np.median(r)) for r in runs]


class Parts:
    """The replaced parts alone (projection through canonical order, detector, task
    errors, encoders + odometry, obstacle sensing, relative positions, metrics + reward)
    on the first chunk of worlds, with one frame's noise drawn beforehand: ``numpy``
    runs the numpy functions (the env's own ``_task_errors``, ``_obstacle_sensing`` and
    ``_evaluate``), ``kernels`` the kernels."""

    def __init__(self, env) -> None:
        self.kern = KernelFrame(env)
        self.part = slice(0, min(env.num_envs, _CHUNK))
        cam = env.config.sim.camera
        k = self.part.stop
        pos = env.uav_pos[self.part]
        rot = camera_rotations(np.zeros(k), np.zeros(k), env.uav_yaw[self.part])
        pts = env.ground.point_positions[self.part]
        *_, vis_c = K.project_ground(pts, pos, rot, cam.focal_px, self.kern.c, 1, 1)
        self.noise = draw_noise_batched(
            np.random.default_rng(0), k, env.n, vis_c, cam,
            permute=env.config.observation_mode == "anonymous",
        )  # fmt: skip
        self.height = pos[:, 2].copy()
        self.rot = rot

    def numpy(self, env) -> None:
        cfg, part, noise = env.config, self.part, self.noise
        cam = cfg.sim.camera
        pos, yaw = env.uav_pos[part], env.uav_yaw[part]
        points = env.ground.point_positions[part]
        s = level_features(points, pos, np.cos(yaw), np.sin(yaw))
        pix = s * env._f
        pix += env._c
        vis = (pix[..., 0] >= 0.0) & (pix[..., 0] <= cam.width_px)
        vis &= pix[..., 1] >= 0.0
        vis &= pix[..., 1] <= cam.height_px
        canon = canonical_order(pix)
        gather_rows(vis, canon)
        if cfg.observation_mode == "known_ids":
            feats, valid = tagged_features(pix, vis, canon, noise, cam)
            relative_ground_positions(feats, valid, self.height, self.rot)
        else:
            det = detect(pix, canon, noise, cam)
            feats, valid = det.features, det.valid
        env._task_errors(feats, valid)
        angles = env.ground.wheel_angles[part]
        wheel = angles - env.enc_last[part]
        wheel += noise.encoders * cfg.sim.sensors.encoder_noise_std_rad
        env.enc_last[part] = angles
        odo = env.odo[part]
        odometry_step(odo, wheel, cfg.sim.ugv)
        env.odo[part] = odo
        env._obstacle_sensing(part, points)
        env._true = (s, vis, points)
        env._evaluate(part)

    def kernels(self, env) -> None:
        cfg, part, noise, kern = env.config, self.part, self.noise, self.kern
        cam = cfg.sim.camera
        sens = cfg.sim.sensors
        pos = env.uav_pos[part]
        points = env.ground.point_positions[part]
        s, _, pix, vis, canon, _ = K.project_ground(
            points, pos, self.rot, kern.f, kern.c, cam.width_px, cam.height_px
        )
        std = cam.pixel_noise_std_px
        if cfg.observation_mode == "known_ids":
            feats, valid = K.detect_tagged(
                pix, vis, canon, noise.hit, noise.pixel, std, cam.detection_prob, kern.f, kern.c
            )
            K.relative_ground_positions(feats, valid, self.height, self.rot)
        else:
            _, feats, _, _, valid = K.detect_anonymous(
                pix, canon, noise.keys, noise.pixel, noise.clutter, std, kern.f, kern.c,
                cam.width_px, cam.height_px,
            )  # fmt: skip
        K.task_errors(feats, valid, cfg.sigma_d, cfg.gamma_d, kern.f, kern.half)
        K.encoder_odometry(
            env.ground.wheel_angles[part], env.enc_last[part], noise.encoders,
            sens.encoder_noise_std_rad, env.odo[part], cfg.sim.ugv.wheel_radius_m,
            cfg.sim.ugv.wheel_base_m,
        )  # fmt: skip
        kind = env._slot_kind[part]
        if env._circles.shape[1] and kind.any():
            K.obstacle_sensing_circles(points, env._circles[part], kind, cfg.obstacle_sensing_m)
        steps = env.steps[part]
        sc = env.ground.step_collisions[part]
        collisions = np.where(steps > 0, sc.sum(axis=1), 0)
        cen, var, form, fov, dmin, terms, rew = K.evaluate_frame(
            s, vis, points, env.ground.poses[part, :, :2], collisions, env.action_sq[part],
            kern.params,
        )  # fmt: skip
        m = env.metrics
        m["centroid_error_px"][part] = cen
        m["variance_error_px2"][part] = var
        m["formation_error_m2"][part] = form
        m["ugvs_in_fov"][part] = fov
        m["collisions"][part] = collisions
        m["uav_height_m"][part] = pos[:, 2]
        m["ugv_contacts"][part] = np.where(steps > 0, sc[:, 0], 0)
        m["min_ugv_distance_m"][part] = dmin
        for j, name in enumerate(REWARD_TERMS):
            env.reward_terms[name][part] = terms[:, j]
        env.rewards[part] = rew


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="B in {1, 1024}, N = 4")
    ap.add_argument("--obstacles", type=int, default=0, help="random circles per world")
    ap.add_argument("--prange", action="store_true", help="also time the prange variants")
    ap.add_argument("--seconds", type=float, default=0.3, help="timed seconds per cell")
    args = ap.parse_args()
    sizes, teams = ((1, 1024), (4,)) if args.quick else (SIZES, TEAMS)
    import_s = time.perf_counter() - _T0
    # First calls: numba loads each kernel (serial and parallel) from its cache.
    first_s = 0.0
    for b in (1, K.PARALLEL_MIN_WORLDS):
        for mode in MODES:
            env = make_env(b, 2, mode, 1)
            t = time.perf_counter()
            KernelFrame(env)(env)
            first_s += time.perf_counter() - t
    print(
        f"numba {numba.__version__}, threads {numba.get_num_threads()}, "
        f"parallel from B = {K.PARALLEL_MIN_WORLDS}; load average "
        f"{os.getloadavg()[0]:.1f}; import {import_s:.2f} s; the kernels' first calls "
        f"(serial and parallel, both modes) {first_s:.2f} s"
    )
    print()
    print(
        "| mode | N | B | numpy ms/frame | kernels ms/frame | speed-up | replaced parts "
        "(first ≤ 1024 worlds): numpy ms | kernels ms | speed-up | prange ms/frame | "
        "max rel. diff |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    threshold = K.PARALLEL_MIN_WORLDS
    for mode in MODES:
        for n in teams:
            for b in sizes:
                env = make_env(b, n, mode, args.obstacles)
                kern = KernelFrame(env)
                ref, new = copy.deepcopy(env), copy.deepcopy(env)
                numpy_frame(ref)
                kern(new)
                diff = max_difference(ref, new)
                envs = [copy.deepcopy(env) for _ in range(4)]
                parts = Parts(env)
                t_np, t_k, p_np, p_k = timed(
                    [numpy_frame, kern, parts.numpy, parts.kernels], envs, args.seconds
                )
                t_p = np.nan
                if args.prange:
                    K.PARALLEL_MIN_WORLDS = 1
                    (t_p,) = timed([kern], [copy.deepcopy(env)], args.seconds / 4)
                    K.PARALLEL_MIN_WORLDS = threshold
                print(
                    f"| {mode} | {n} | {b} | {t_np * 1e3:.3f} | {t_k * 1e3:.3f} | "
                    f"{t_np / t_k:.2f}× | {p_np * 1e3:.3f} | {p_k * 1e3:.3f} | "
                    f"{p_np / p_k:.2f}× | {t_p * 1e3:.3f} | {diff:.1e} |",
                    flush=True,
                )


if __name__ == "__main__":
    main()
