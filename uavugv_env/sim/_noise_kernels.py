"""Compiled draws of the batched noise stream (:class:`~uavugv_env.sim.batch.BatchNoise`).

World w's t-th frame of noise is a pure function of the stream's key, w and t: its
numbers come from a SplitMix64 sequence (Steele, Lea & Flood 2014) started at a hash of
``(key, w, t)``, so a world's noise depends on neither the other worlds, the chunking,
the thread count nor the order in which worlds are drawn, and the rows can be filled in
parallel. Per frame and world, in this order: N uniforms (the detection draws), 4N + 7
standard normals (pixel 2N, encoders 2N, sonar 1, IMU 3, gyro 3), the clutter count
(Poisson; only with ``permute`` and a positive rate), 2C clutter uniforms and N + C sort
keys (uniforms; only with ``permute``).

- uniforms: the top 53 bits of a 64-bit output, times 2⁻⁵³ (in [0, 1));
- normals: Marsaglia and Tsang's ziggurat with 128 layers in Doornik's form (ZIGNOR,
  2005): one 64-bit output gives the layer (its low 7 bits) and a uniform in (-1, 1)
  (its top 53 bits), independent bits; the base strip's tail by Marsaglia's method;
- Poisson(λ): Knuth's product of uniforms, λ split into parts of at most 16 (a sum of
  independent Poisson counts is Poisson), so any rate of the config (≤ 1000) works.

The distributions are tested in ``tests/sim/test_noise_kernels.py`` (moments, a
Kolmogorov–Smirnov test of the normals including the tail, the Poisson frequencies) and
so are the stream's properties (per-world independence of chunking and threads).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

__all__ = ["draw_frame_rows", "draw_frame_tail", "ZIG_R", "zig_tables"]

_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_GAMMA = np.uint64(0x9E3779B97F4A7C15)
_S30, _S27, _S31 = np.uint64(30), np.uint64(27), np.uint64(31)
_S11 = np.uint64(11)
_LOW7 = np.uint64(127)
_U53 = 1.0 / 9007199254740992.0  # 2**-53

#: The ziggurat's base strip edge and the area of each of its 128 layers (ZIGNOR).
ZIG_R = 3.442619855899
_ZIG_V = 9.91256303526217e-3
_ZIG_C = 128


def zig_tables() -> tuple[np.ndarray, np.ndarray]:
    """ZIGNOR's layer edges ``x`` (129,) and the ratios ``x[i + 1] / x[i]`` (128,)."""
    x = np.empty(_ZIG_C + 1)
    f = math.exp(-0.5 * ZIG_R * ZIG_R)
    x[0] = _ZIG_V / f
    x[1] = ZIG_R
    x[_ZIG_C] = 0.0
    for i in range(2, _ZIG_C):
        x[i] = math.sqrt(-2.0 * math.log(_ZIG_V / x[i - 1] + f))
        f = math.exp(-0.5 * x[i] * x[i])
    return x, x[1:] / x[:-1]


_ZX, _ZRATIO = zig_tables()


@njit(cache=True, inline="always")
def _mix(z):
    """SplitMix64's output function (a bijection of uint64)."""
    z = (z ^ (z >> _S30)) * _M1
    z = (z ^ (z >> _S27)) * _M2
    return z ^ (z >> _S31)


@njit(cache=True, inline="always")
def _start(key, world, frame):
    """The stream state of world ``world``'s frame ``frame``."""
    return _mix(_mix(key ^ _mix(np.uint64(world) * _GAMMA)) + np.uint64(frame) * _GAMMA)


@njit(cache=True, inline="always")
def _next(s):
    """``(new state, 64-bit output)``."""
    s = s + _GAMMA
    return s, _mix(s)


@njit(cache=True, inline="always")
def _uniform(s):
    s, z = _next(s)
    return s, np.float64(np.int64(z >> _S11)) * _U53  # (int64: a faster conversion)


@njit(cache=True, inline="always")
def _normal(s, zx, zratio):
    """``(new state, standard normal)`` (module docstring: ZIGNOR)."""
    while True:
        s, z = _next(s)
        i = np.int64(z & _LOW7)
        u = 2.0 * (np.float64(np.int64(z >> _S11)) * _U53) - 1.0
        if abs(u) < zratio[i]:
            return s, u * zx[i]
        if i == 0:  # the tail beyond R (Marsaglia 1964)
            while True:
                s, a = _uniform(s)
                s, c = _uniform(s)
                x = math.log(1.0 - a) / ZIG_R  # 1 - a in (0, 1]
                y = math.log(1.0 - c)
                if -2.0 * y >= x * x:
                    return s, (x - ZIG_R) if u < 0.0 else (ZIG_R - x)
        x = u * zx[i]
        f0 = math.exp(-0.5 * (zx[i] * zx[i] - x * x))
        f1 = math.exp(-0.5 * (zx[i + 1] * zx[i + 1] - x * x))
        s, a = _uniform(s)
        if f1 + a * (f0 - f1) < 1.0:
            return s, x


@njit(cache=True)
def _poisson(s, lam):
    """``(new state, Poisson(lam) count)``: Knuth's method on parts of λ ≤ 16."""
    count = 0
    left = lam
    while left > 0.0:
        part = min(left, 16.0)
        left -= part
        limit = math.exp(-part)
        p = 1.0
        while True:
            s, u = _uniform(s)
            p *= u
            if p <= limit:
                break
            count += 1
    return s, count


@njit(cache=True)
def _rows(lo, hi, key, worlds, frames, clutter_rate, permute, hit, normals, counts, state):
    zx, zratio = _ZX, _ZRATIO
    n = hit.shape[1]
    for j in range(lo, hi):
        s = _start(key, worlds[j], frames[j])
        for k in range(n):
            s, hit[j, k] = _uniform(s)
        for i in range(normals.shape[1]):
            s, normals[j, i] = _normal(s, zx, zratio)
        c = 0
        if permute and clutter_rate > 0.0:
            s, c = _poisson(s, clutter_rate)
        counts[j] = c
        state[j] = s


@njit(cache=True, parallel=True)
def _rows_parallel(chunks, key, worlds, frames, clutter_rate, permute, hit, normals, counts,
                   state):  # fmt: skip
    k = worlds.shape[0]
    for c in prange(chunks):
        _rows(c * k // chunks, (c + 1) * k // chunks, key, worlds, frames, clutter_rate,
              permute, hit, normals, counts, state)  # fmt: skip


def draw_frame_rows(chunks, key, worlds, frames, clutter_rate, permute, hit, normals, counts,
                    state):  # fmt: skip
    """Fill row j of ``hit`` (K, N), ``normals`` (K, 4N + 7), ``counts`` (K,) int64 with
    world ``worlds[j]``'s frame ``frames[j]`` (module docstring), and ``state`` (K,)
    uint64 with its stream state after them (:func:`draw_frame_tail` goes on from it);
    ``chunks`` > 1 spreads the rows over numba's threads (the same numbers)."""
    if chunks > 1:
        _rows_parallel(chunks, key, worlds, frames, clutter_rate, permute, hit, normals,
                       counts, state)  # fmt: skip
    else:
        _rows(0, worlds.shape[0], key, worlds, frames, clutter_rate, permute, hit, normals,
              counts, state)  # fmt: skip


@njit(cache=True)
def _tail(lo, hi, n, state, counts, clutter, keys):
    for j in range(lo, hi):
        s = state[j]
        c = counts[j]
        for q in range(c):
            s, clutter[j, q, 0] = _uniform(s)
            s, clutter[j, q, 1] = _uniform(s)
        for q in range(c, clutter.shape[1]):
            clutter[j, q, 0] = 0.0
            clutter[j, q, 1] = 0.0
        for e in range(n + c):
            s, keys[j, e] = _uniform(s)
        for e in range(n + c, keys.shape[1]):
            keys[j, e] = np.inf
        state[j] = s


@njit(cache=True, parallel=True)
def _tail_parallel(chunks, n, state, counts, clutter, keys):
    k = state.shape[0]
    for c in prange(chunks):
        _tail(c * k // chunks, (c + 1) * k // chunks, n, state, counts, clutter, keys)


def draw_frame_tail(chunks, n, state, counts, clutter, keys) -> None:
    """Fill ``clutter`` (K, C, 2) and ``keys`` (K, N + C) from the states
    :func:`draw_frame_rows` left: row j's ``counts[j]`` clutter positions, then its
    N + counts[j] keys; the slots past them are 0 (clutter) and inf (keys, not
    detections)."""
    if chunks > 1:
        _tail_parallel(chunks, n, state, counts, clutter, keys)
    else:
        _tail(0, state.shape[0], n, state, counts, clutter, keys)


@njit(cache=True)
def draw_frames_serial(key, worlds, frames, clutter_rate, permute, hit, normals, counts):
    """:func:`draw_frame_rows` then :func:`draw_frame_tail` on one thread, in one call:
    world ``worlds[j]``'s frame ``frames[worlds[j]]`` into row j, then ``frames`` of the
    worlds + 1 (``frames`` (B,) uint64, every world's count). Returns ``(clutter (K, C,
    2), keys (K, N + C))``, C the largest count (both of width 0 without ``permute``)."""
    k, n = worlds.shape[0], hit.shape[1]
    mine = np.empty(k, np.uint64)
    for j in range(k):
        mine[j] = frames[worlds[j]]
    state = np.empty(k, np.uint64)
    _rows(0, k, key, worlds, mine, clutter_rate, permute, hit, normals, counts, state)
    for j in range(k):
        frames[worlds[j]] = mine[j] + np.uint64(1)
    if not permute:
        return np.zeros((k, 0, 2)), np.zeros((k, 0))
    c_max = 0
    for j in range(k):
        c_max = max(c_max, counts[j])
    clutter, keys = np.empty((k, c_max, 2)), np.empty((k, n + c_max))
    _tail(0, k, n, state, counts, clutter, keys)
    return clutter, keys
