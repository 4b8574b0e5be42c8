"""The frame's randomness for B worlds, and the numpy sensing the simulator runs.

:class:`~uavugv_env.sim.world.World` draws every random number of a frame here and
hands it to the compiled kernels (:mod:`uavugv_env.sim.kernels`). :class:`FrameNoise`
holds the draws of B worlds; they are drawn either

- per world, from each world's own generator in one fixed order
  (:func:`draw_noise_per_world`: the detector's draws of :func:`draw_detector_noise`, then
  the sonar, the IMU and the encoders): world b then gives the same detections and
  readings as a one-world simulator with that generator, or
- from the batch's counter-based stream (:class:`BatchNoise`, :func:`draw_noise_batched`):
  world w's t-th frame of noise is a function of the stream's key, w and t, drawn by
  compiled kernels (:mod:`uavugv_env.sim._noise_kernels`), in parallel over numba's
  threads for large batches; the fast choice at large B.

Also here: camera rotations, the canonical order of the draws and the gather of rows in
it, the sonar (:func:`sonar_ranges`) and the IMU (:func:`imu_readings`). The readable
numpy definitions of the detector, its tagged variant, the level camera's projection and
the odometry, which the compiled kernels (:mod:`uavugv_env.sim.kernels`) replace, are the
oracles of ``tests/sim/test_kernels.py`` (``tests/sim/_batch_reference.py``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import _generator_kernels, kernels, threads
from . import _noise_kernels as NK
from .config import CameraConfig, SensorConfig
from .geometry import wrap_angle

__all__ = [
    "BatchDetections",
    "BatchNoise",
    "FrameNoise",
    "camera_rotations",
    "canonical_order",
    "draw_detector_noise",
    "draw_noise_batched",
    "draw_noise_batched_raw",
    "draw_noise_per_world",
    "draw_noise_per_world_reference",
    "imu_readings",
    "gather_rows",
    "sonar_ranges",
    "split_normals",
]


def camera_rotations(roll, pitch, yaw) -> np.ndarray:
    """Camera-to-world rotations (..., 3, 3) of :func:`~uavugv_env.sim.geometry.camera_rotation`."""
    cr, sr = kernels.cos(roll), kernels.sin(roll)
    cp, sp = kernels.cos(pitch), kernels.sin(pitch)
    cy, sy = kernels.cos(yaw), kernels.sin(yaw)
    r = np.empty(np.shape(yaw) + (3, 3))
    # Rz(yaw) Ry(pitch) Rx(roll), then the camera's y and z columns negated.
    r[..., 0, 0] = cy * cp
    r[..., 0, 1] = -(cy * sp * sr - sy * cr)
    r[..., 0, 2] = -(cy * sp * cr + sy * sr)
    r[..., 1, 0] = sy * cp
    r[..., 1, 1] = -(sy * sp * sr + cy * cr)
    r[..., 1, 2] = -(sy * sp * cr - cy * sr)
    r[..., 2, 0] = -sp
    r[..., 2, 1] = -(cp * sr)
    r[..., 2, 2] = -(cp * cr)
    return r


@dataclass
class FrameNoise:
    """Every random number one frame of sensing needs, for B worlds (module docstring).

    Attributes:
        hit: (B, N) uniforms for the detection draws, in each world's canonical order.
        pixel: (B, N, 2) standard normals for the pixel noise, canonical order.
        clutter: (B, C, 2) uniforms for the clutter positions (C the batch's maximum).
        clutter_count: (B,) clutter detections per world.
        keys: (B, N + C) sort keys of the candidate detections (the N points in
            canonical order, then the C clutter slots): sorted by key, the detections
            come out in the frame's random order; entries that are not detections get
            a key above every real one. Width 0 when drawn without the order
            (``draw_noise_batched(permute=False)``, for the tagged detector).
        sonar: (B,) standard normals; imu: (B, 3); gyro: (B, 3); encoders: (B, N, 2).
    """

    hit: np.ndarray
    pixel: np.ndarray
    clutter: np.ndarray
    clutter_count: np.ndarray
    keys: np.ndarray
    sonar: np.ndarray
    imu: np.ndarray
    gyro: np.ndarray
    encoders: np.ndarray


def draw_detector_noise(gens, num_ugvs: int, visible_canonical, camera: CameraConfig):
    """The detector's draws of one frame from each world's generator, in the detector's
    order: hit uniforms (N,), pixel normals (N, 2), the clutter count and positions, the
    permutation of the detections.

    ``gens`` holds K generators; ``visible_canonical`` (K, N) says which points are in the
    image, in each world's canonical order (the permutation's length depends on it).
    Returns ``(hit (K, N), pixel (K, N, 2), clutter (K, C, 2), clutter_count (K,),
    keys (K, N + C))`` as in :class:`FrameNoise`.
    """
    b_count, n = len(gens), num_ugvs
    hit = np.empty((b_count, n))
    pixel = np.empty((b_count, n, 2))
    counts = np.zeros(b_count, dtype=np.int64)
    clutter_lists = []
    perms = []
    lam, p_d = camera.clutter_rate, camera.detection_prob
    for b, g in enumerate(gens):
        hit[b] = g.random(n)
        pixel[b] = g.standard_normal((n, 2))
        detected = int(np.count_nonzero(visible_canonical[b] & (hit[b] < p_d)))
        if lam > 0:
            nc = int(g.poisson(lam))
            clutter_lists.append(g.random((nc, 2)))
            counts[b] = nc
        else:
            clutter_lists.append(None)
        perms.append(g.permutation(detected + int(counts[b])))
    c_max = int(counts.max()) if b_count else 0
    clutter = np.zeros((b_count, c_max, 2))
    valid = _candidates(visible_canonical, hit, p_d, counts, c_max)
    # The detector permutes the list of detections (points, then clutter): entry j of
    # that list lands at position inv[j], inv the inverse permutation.
    keys = np.full((b_count, n + c_max), np.inf)
    for b in range(b_count):
        if counts[b]:
            clutter[b, : counts[b]] = clutter_lists[b]
        inv = np.empty_like(perms[b])
        inv[perms[b]] = np.arange(perms[b].shape[0])
        keys[b, valid[b]] = inv
    return hit, pixel, clutter, counts, keys


def draw_noise_per_world(
    gens, num_ugvs: int, visible_canonical, camera: CameraConfig
) -> FrameNoise:
    """One frame's noise drawn from each world's generator, in the frame's order: the
    detector's draws (:func:`draw_detector_noise`) world after world, then world after
    world the sonar normal, the IMU's attitude (3) and gyro (3) normals, the encoder
    normals (N, 2).

    ``gens`` holds K generators; ``visible_canonical`` (K, N) as for the detector.
    Compiled (:func:`~uavugv_env.sim._generator_kernels.draw_frames`: numpy's own draws,
    holding each generator's lock) where numpy allows it, else
    :func:`draw_noise_per_world_reference`; the same numbers either way.
    """
    fns = _generator_kernels.distributions()
    if fns is None:
        return draw_noise_per_world_reference(gens, num_ugvs, visible_canonical, camera)
    k, n = len(gens), num_ugvs
    hit, pixel = np.empty((k, n)), np.empty((k, n, 2))
    counts, sonar = np.empty(k, np.int64), np.empty(k)
    imu, gyro, enc = np.empty((k, 3)), np.empty((k, 3)), np.empty((k, n, 2))
    vis = np.ascontiguousarray(visible_canonical, dtype=np.bool_)
    args = (
        fns, _generator_kernels.bitgen_addresses(gens), n, vis, float(camera.detection_prob),
        float(camera.clutter_rate), hit, pixel, counts, sonar, imu, gyro, enc,
    )  # fmt: skip
    with _generator_kernels.held(gens):
        clutter, keys = _generator_kernels.draw_frames(*args)
    return FrameNoise(hit, pixel, clutter, counts, keys, sonar, imu, gyro, enc)


def draw_noise_per_world_reference(
    gens, num_ugvs: int, visible_canonical, camera: CameraConfig
) -> FrameNoise:
    """:func:`draw_noise_per_world` through the ``Generator`` methods (the readable
    reference, and the path of a numpy whose draws cannot be called from compiled code)."""
    hit, pixel, clutter, counts, keys = draw_detector_noise(
        gens, num_ugvs, visible_canonical, camera
    )
    b_count, n = len(gens), num_ugvs
    sonar = np.empty(b_count)
    imu = np.empty((b_count, 3))
    gyro = np.empty((b_count, 3))
    enc = np.empty((b_count, n, 2))
    for b, g in enumerate(gens):  # each world's own stream: its order is what counts
        sonar[b] = g.standard_normal()
        imu[b] = g.standard_normal(3)
        gyro[b] = g.standard_normal(3)
        enc[b] = g.standard_normal((n, 2))
    return FrameNoise(hit, pixel, clutter, counts, keys, sonar, imu, gyro, enc)


def imu_readings(attitude, omega_c, attitude_noise, gyro_noise, sensors: SensorConfig):
    """Noisy IMU readings of K worlds: ``(attitude + n_a σ_a (yaw wrapped), ω_c + n_g σ_g)``.

    Args:
        attitude: (K, 3) true roll, pitch, yaw (rad); omega_c: (K, 3) body rates (rad/s).
        attitude_noise, gyro_noise: (K, 3) standard normals.
    """
    att = attitude + attitude_noise * sensors.imu_attitude_noise_std_rad
    att[:, 2] = wrap_angle(att[:, 2])
    return att, omega_c + gyro_noise * sensors.gyro_noise_std_radps


def _candidates(visible_canonical, hit, detection_prob, clutter_count, c_max: int):
    """(B, N + C): which candidate entries are detections (points, then clutter slots)."""
    b_count, n = hit.shape
    valid = np.empty((b_count, n + c_max), dtype=bool)
    np.less(hit, detection_prob, out=valid[:, :n])
    valid[:, :n] &= visible_canonical
    if c_max:
        valid[:, n:] = np.arange(c_max)[None, :] < clutter_count[:, None]
    return valid


#: Worlds from which the batched draws run over numba's threads (when more than one is
#: set: :mod:`uavugv_env.sim.threads`), and the fewest worlds of one parallel task.
PARALLEL_MIN_WORLDS = 256
MIN_CHUNK_WORLDS = 64


class BatchNoise:
    """The batched noise stream of B worlds (``noise="batched"``).

    World w's t-th frame of noise (t counts the frames drawn for w since the stream was
    seeded) is a pure function of ``(key, w, t)`` (:mod:`uavugv_env.sim._noise_kernels`):
    it depends on neither the other worlds, nor how the worlds are chunked or ordered,
    nor the thread count. A copy or a pickle goes on with the same numbers.

    Args:
        batch_size: B.
        seeds: the worlds' seeds (the key is drawn from them), or ``None`` for fresh
            entropy.
    """

    def __init__(self, batch_size: int, seeds=None) -> None:
        self.frames = np.zeros(batch_size, dtype=np.uint64)
        self.seed(seeds)

    def seed(self, seeds=None) -> None:
        """A new key from ``seeds`` (ints; ``None``: fresh entropy); every world's frame
        count back to 0."""
        entropy = None if seeds is None else [int(x) for x in seeds]
        # spawn key (1,): not the SeedSequence the batch's Generator takes from the seeds
        seq = np.random.SeedSequence(entropy, spawn_key=(1,))
        self.key = seq.generate_state(1, np.uint64)[0]
        self.frames[:] = 0


def _chunks(k: int) -> int:
    t = threads.get_num_threads()
    if t > 1 and k >= PARALLEL_MIN_WORLDS:
        threads.apply_to_numba()
        return max(1, min(k // MIN_CHUNK_WORLDS, 4 * t))
    return 1


def draw_noise_batched_raw(
    stream: BatchNoise,
    worlds,
    num_ugvs: int,
    camera: CameraConfig,
    permute: bool = True,
    out=None,
):
    """The draws of :func:`draw_noise_batched` for the worlds ``worlds`` (K,) of the
    stream (each world's next frame), before the detection mask.

    Returns ``(hit (K, N), normals (K, 4N + 7), clutter_count (K,), clutter (K, C, 2),
    keys (K, N + C))``, C the largest count: ``normals`` holds the pixel noise (2N), the
    encoders' (2N), the sonar's (1), the IMU's (3) and the gyro's (3) normals; the keys
    of the clutter slots past a world's count are inf (width 0 with ``permute=False``,
    which draws no clutter and no keys). ``out``: ``None`` or C-contiguous ``(hit,
    normals)`` float64 arrays to draw into.
    """
    w = np.ascontiguousarray(worlds, dtype=np.int64)
    k, n = w.shape[0], num_ugvs
    if out is None:
        hit, normals = np.empty((k, n)), np.empty((k, 4 * n + 7))
    else:
        hit, normals = out
    counts = np.empty(k, dtype=np.int64)
    chunks = _chunks(k)
    lam = float(camera.clutter_rate)
    if chunks == 1:
        clutter, keys = NK.draw_frames_serial(
            stream.key, w, stream.frames, lam, permute, hit, normals, counts
        )
        return hit, normals, counts, clutter, keys
    state = np.empty(k, dtype=np.uint64)
    frames = stream.frames[w]
    NK.draw_frame_rows(chunks, stream.key, w, frames, lam, permute, hit, normals, counts, state)
    stream.frames[w] = frames + np.uint64(1)
    if not permute:
        return hit, normals, counts, np.zeros((k, 0, 2)), np.zeros((k, 0))
    c_max = int(counts.max()) if k else 0
    clutter, keys = np.empty((k, c_max, 2)), np.empty((k, n + c_max))
    NK.draw_frame_tail(chunks, n, state, counts, clutter, keys)
    return hit, normals, counts, clutter, keys


def split_normals(normals: np.ndarray, num_ugvs: int) -> tuple:
    """Views of a (K, 4N + 7) row of normals (:func:`draw_noise_batched_raw`): ``(pixel
    (K, N, 2), encoders (K, N, 2), sonar (K,), imu (K, 3), gyro (K, 3))``."""
    n, k = num_ugvs, normals.shape[0]
    return (
        normals[:, : 2 * n].reshape(k, n, 2),
        normals[:, 2 * n : 4 * n].reshape(k, n, 2),
        normals[:, 4 * n],
        normals[:, 4 * n + 1 : 4 * n + 4],
        normals[:, 4 * n + 4 :],
    )


def draw_noise_batched(
    stream: BatchNoise,
    worlds,
    num_ugvs: int,
    visible_canonical,
    camera: CameraConfig,
    permute: bool = True,
) -> FrameNoise:
    """One frame's noise for the worlds ``worlds`` from the batch's stream
    (:func:`draw_noise_batched_raw`, then the keys of non-detections set to inf).

    ``permute=False`` skips the clutter and the random order (observations that keep
    only tagged detections, in identity order, do not depend on them).
    """
    n = num_ugvs
    hit, normals, counts, clutter, keys = draw_noise_batched_raw(stream, worlds, n, camera, permute)
    pixel, enc, sonar, imu, gyro = split_normals(normals, n)
    if permute:
        valid = _candidates(visible_canonical, hit, camera.detection_prob, counts, clutter.shape[1])
        keys[~valid] = np.inf
    return FrameNoise(hit, pixel, clutter, counts, keys, sonar, imu, gyro, enc)


@dataclass
class BatchDetections:
    """The batch's anonymous detections, padded.

    Attributes:
        pixels: (B, L, 2) pixel coordinates; entries past ``count`` are padding (zeros).
        features: (B, L, 2) normalized features of the pixels (padding zeros).
        source: (B, L) the index of the UGV a detection comes from, -1 for clutter and
            padding (ground truth: observations must not use it in untagged modes).
        count: (B,) number of detections per world.
        valid: (B, L) ``index < count``.
    """

    pixels: np.ndarray
    features: np.ndarray
    source: np.ndarray
    count: np.ndarray
    valid: np.ndarray


def canonical_order(pixels) -> np.ndarray:
    """(B, N) each world's points sorted by true pixel (u, then v): the draws' order."""
    return np.lexsort((pixels[..., 1], pixels[..., 0]), axis=-1)


def gather_rows(values, index) -> np.ndarray:
    """``values[b, index[b, j]]`` for (B, N, ...) values and a (B, J) index (one gather)."""
    b_count, n = values.shape[:2]
    flat = index + (np.arange(b_count) * n)[:, None]
    return values.reshape((b_count * n,) + values.shape[2:])[flat]


def sonar_ranges(height, cos_tilt, noise, sensors: SensorConfig):
    """Quantized noisy slant ranges (B,) and validity, as :meth:`Sonar.read` per world."""
    with np.errstate(divide="ignore"):
        r = np.where(cos_tilt > 1e-6, height / np.where(cos_tilt > 1e-6, cos_tilt, 1.0), np.inf)
    finite = np.isfinite(r)
    lo, hi = sensors.sonar_min_range_m, sensors.sonar_max_range_m
    valid = finite & (lo <= r) & (r <= hi)
    r = np.where(finite, r, hi) + noise * sensors.sonar_noise_std_m
    q = sensors.sonar_quantum_m
    if q > 0:
        r = np.round(r / q) * q
        lo, hi = np.ceil(lo / q - 1e-9) * q, np.floor(hi / q + 1e-9) * q
    return np.minimum(np.maximum(r, lo), hi), valid
