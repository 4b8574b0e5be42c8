r"""Compiled draws from numpy ``Generator``\ s: a frame of sensor noise from each world's
own generator (the same numbers as the Python loop of
:func:`~uavugv_env.sim.batch.draw_noise_per_world`) and the scalar draws of a start
(:mod:`uavugv_env.envs.start`), in one call for K worlds.

numpy's ``Generator`` methods are thin wrappers over C functions of its random module
(``random_standard_uniform``, ``random_standard_normal``, ``random_poisson``,
``random_interval``, ``random_bounded_uint64``, ``random_uniform``, each taking the
generator's ``bitgen_t *``), which its extension module exports. The kernels here call
them through their addresses (numba code calls a C function pointer given as an
integer: :func:`call_double` and its siblings), so their draws are the methods' own:

- ``g.random(n)`` is n ``random_standard_uniform`` calls; ``g.standard_normal(n)`` n
  ``random_standard_normal`` calls; ``g.poisson(lam)`` one ``random_poisson``;
- ``g.permutation(m)`` shuffles ``arange(m)``: for i = m - 1 down to 1, swap entries i
  and ``random_interval(i)`` (Fisher–Yates, numpy's ``shuffle``);
- ``g.integers(2**63)`` is ``random_bounded_uint64(0, 2**63 - 1)`` (Lemire's method);
  ``g.uniform(lo, hi)`` is ``random_uniform(lo, hi - lo)``.

The functions are found once per process (:func:`distributions`), and only used after a
check against the ``Generator`` methods on a scratch generator; a numpy without these
exports (they are not a documented ABI) leaves :func:`distributions` ``None`` and the
callers draw in Python. The callers hold the generators' locks (:func:`held`), as
numpy's methods do. The tests compare draws and generator states with the Python loops
over random seeds, visibilities, clutter rates and shared generators.
"""

from __future__ import annotations

import ctypes

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic

__all__ = [
    "bitgen_addresses",
    "call_double",
    "emit_c_call",
    "distributions",
    "draw_frames",
    "draw_start_scalars",
    "held",
]

_NAMES = (
    "random_standard_uniform",
    "random_standard_normal",
    "random_poisson",
    "random_interval",
    "random_bounded_uint64",
    "random_uniform",
)
_UNIFORM, _NORMAL, _POISSON, _INTERVAL, _BOUNDED, _UNIFORM_AB = range(6)


_VP = ir.IntType(8).as_pointer()
_I32, _I64, _F64 = ir.IntType(32), ir.IntType(64), ir.DoubleType()


def emit_c_call(context, builder, ret, params, values):
    """The code of an intrinsic that calls a C function by address: ``values[0]`` the
    function's address, the others its arguments (``uintp`` addresses where ``params``
    has a pointer); ``ret`` and ``params`` its llvmlite types (``None``: void)."""
    fnty = ir.FunctionType(ir.VoidType() if ret is None else ret, params)
    f = builder.inttoptr(values[0], fnty.as_pointer())
    args = [
        builder.inttoptr(v, t) if isinstance(t, ir.PointerType) else v
        for v, t in zip(values[1:], params, strict=True)
    ]
    out = builder.call(f, args)
    return context.get_dummy_value() if ret is None else out


@intrinsic
def call_double(typingctx, fn, arg):
    """``fn(arg)`` for a C function ``double (*)(void *)`` at the address ``fn``."""

    def codegen(context, builder, signature, args):
        return emit_c_call(context, builder, _F64, [_VP], args)

    return types.float64(types.uintp, types.uintp), codegen


@intrinsic
def _call_poisson(typingctx, fn, arg, lam):
    """``fn(arg, lam)`` for ``int64_t (*)(void *, double)`` (numpy's ``random_poisson``)."""

    def codegen(context, builder, signature, args):
        return emit_c_call(context, builder, _I64, [_VP, _F64], args)

    return types.int64(types.uintp, types.uintp, types.float64), codegen


@intrinsic
def _call_interval(typingctx, fn, arg, top):
    """``fn(arg, top)`` for ``uint64_t (*)(void *, uint64_t)`` (``random_interval``)."""

    def codegen(context, builder, signature, args):
        return emit_c_call(context, builder, _I64, [_VP, _I64], args)

    return types.uint64(types.uintp, types.uintp, types.uint64), codegen


@intrinsic
def _call_bounded(typingctx, fn, arg, top):
    """``fn(arg, 0, top, 0, false)`` for numpy's ``random_bounded_uint64(bitgen_t *,
    uint64_t off, uint64_t rng, uint64_t mask, bool use_masked)``: an integer in [0,
    top] by Lemire's method, ``Generator.integers``' draw (the bool passed in a full
    zeroed register)."""

    def codegen(context, builder, signature, args):
        zero = ir.Constant(_I64, 0)
        values = [args[0], args[1], zero, args[2], zero, ir.Constant(_I32, 0)]
        return emit_c_call(context, builder, _I64, [_VP, _I64, _I64, _I64, _I32], values)

    return types.uint64(types.uintp, types.uintp, types.uint64), codegen


@intrinsic
def _call_uniform(typingctx, fn, arg, low, width):
    """``fn(arg, low, width)`` for ``double (*)(void *, double, double)`` (numpy's
    ``random_uniform``: ``low + width · next_double``)."""

    def codegen(context, builder, signature, args):
        return emit_c_call(context, builder, _F64, [_VP, _F64, _F64], args)

    return types.float64(types.uintp, types.uintp, types.float64, types.float64), codegen


@njit(cache=True)
def draw_start_scalars(fns, bitgens, lo_h, hi_h, random_yaw, seeds, heights, yaws):
    """Each world's first start draws, world after world (``envs.start``'s order):
    ``integers(2**63)`` (the start's seed), ``uniform(lo_h, hi_h)`` (the UAV's height)
    and, with ``random_yaw``, ``uniform(-π, π)`` (its yaw; else 0). ``seeds`` (K,)
    int64, ``heights`` and ``yaws`` (K,) float64 are written."""
    top = np.uint64(2**63 - 1)
    for j in range(bitgens.shape[0]):
        g = bitgens[j]
        seeds[j] = np.int64(_call_bounded(fns[_BOUNDED], g, top))
        heights[j] = _call_uniform(fns[_UNIFORM_AB], g, lo_h, hi_h - lo_h)
        yaws[j] = _call_uniform(fns[_UNIFORM_AB], g, -np.pi, np.pi - -np.pi) if random_yaw else 0.0


class held:
    """A context holding the locks of the distinct generators of ``gens`` (taken in a
    fixed order, released in the reverse one), as numpy's own draws hold them."""

    def __init__(self, gens) -> None:
        # (by bit generator: the lock is its, and two Generators may share one)
        distinct = {id(g.bit_generator): g.bit_generator for g in gens}
        self._locks = [distinct[key].lock for key in sorted(distinct)]

    def __enter__(self) -> None:
        taken = []
        try:
            for lock in self._locks:
                lock.acquire()
                taken.append(lock)
        except BaseException:
            for lock in reversed(taken):
                lock.release()
            raise

    def __exit__(self, *exc) -> None:
        for lock in reversed(self._locks):
            lock.release()


@njit(cache=True)
def draw_frames(fns, bitgens, n, vis_c, p_d, lam, hit, pixel, counts, sonar, imu, gyro, enc):
    """One frame of noise for each of K worlds in ``draw_noise_per_world``'s order: the
    detector's draws world after world, then the other sensors' normals world after
    world (two worlds may share a generator).

    Args:
        fns: :func:`distributions`' (6,) uintp addresses of numpy's draws.
        bitgens: (K,) uintp each world's ``bitgen_t *``.
        n: N; vis_c: (K, N) bool the points in view, canonical order.
        p_d: the detection probability; lam: the clutter rate (0: no clutter draws).
        hit (K, N), pixel (K, N, 2), counts (K,) int64, sonar (K,), imu (K, 3), gyro
            (K, 3), enc (K, N, 2): written (:class:`~uavugv_env.sim.batch.FrameNoise`).

    Returns ``(clutter (K, C, 2), keys (K, N + C))``, C the largest clutter count:
    :func:`~uavugv_env.sim.batch.draw_detector_noise`'s (keys inf where no detection).
    """
    k = bitgens.shape[0]
    f_u, f_n, f_p, f_i = fns[0], fns[1], fns[2], fns[3]
    clutter_flat = np.empty(max(16, 4 * k))
    used = 0
    perms = np.empty(max(16, k * (n + 4)), np.int64)
    starts = np.empty(k + 1, np.int64)
    starts[0] = 0
    for b in range(k):
        g = bitgens[b]
        detected = 0
        for i in range(n):
            hit[b, i] = call_double(f_u, g)
        for i in range(n):
            pixel[b, i, 0] = call_double(f_n, g)
            pixel[b, i, 1] = call_double(f_n, g)
            if vis_c[b, i] and hit[b, i] < p_d:
                detected += 1
        nc = 0
        if lam > 0:
            nc = _call_poisson(f_p, g, lam)
            if used + 2 * nc > clutter_flat.shape[0]:
                grown = np.empty(2 * (used + 2 * nc))
                grown[:used] = clutter_flat[:used]
                clutter_flat = grown
            for i in range(2 * nc):
                clutter_flat[used + i] = call_double(f_u, g)
            used += 2 * nc
        counts[b] = nc
        m = detected + nc
        s = starts[b]
        if s + m > perms.shape[0]:
            grown_p = np.empty(2 * (s + m), np.int64)
            grown_p[:s] = perms[:s]
            perms = grown_p
        for i in range(m):
            perms[s + i] = i
        for i in range(m - 1, 0, -1):  # numpy's shuffle of arange(m)
            j = s + np.int64(_call_interval(f_i, g, np.uint64(i)))
            t = perms[s + i]
            perms[s + i] = perms[j]
            perms[j] = t
        starts[b + 1] = s + m
    for b in range(k):  # then the other sensors' normals, world after world
        g = bitgens[b]
        sonar[b] = call_double(f_n, g)
        for i in range(3):
            imu[b, i] = call_double(f_n, g)
        for i in range(3):
            gyro[b, i] = call_double(f_n, g)
        for i in range(n):
            enc[b, i, 0] = call_double(f_n, g)
            enc[b, i, 1] = call_double(f_n, g)
    c_max = 0
    for b in range(k):
        c_max = max(c_max, counts[b])
    clutter = np.zeros((k, c_max, 2))
    keys = np.full((k, n + c_max), np.inf)
    where = np.empty(n + c_max, np.int64)
    pos = 0
    for b in range(k):
        nc = counts[b]
        for i in range(nc):
            clutter[b, i, 0] = clutter_flat[pos + 2 * i]
            clutter[b, i, 1] = clutter_flat[pos + 2 * i + 1]
        pos += 2 * nc
        m = 0  # the candidates that are detections: points in view and hit, then clutter
        for i in range(n):
            if vis_c[b, i] and hit[b, i] < p_d:
                where[m] = i
                m += 1
        for i in range(nc):
            where[m] = n + i
            m += 1
        s = starts[b]
        for i in range(m):  # entry perm[i] of the detection list lands at place i
            keys[b, where[perms[s + i]]] = i
    return clutter, keys


def _find() -> np.ndarray | None:
    """The addresses of numpy's draws, or None when its random module does not export
    them."""
    try:
        from numpy.random import _generator

        lib = ctypes.CDLL(_generator.__file__)
        return np.array(
            [ctypes.cast(getattr(lib, name), ctypes.c_void_p).value for name in _NAMES],
            dtype=np.uintp,
        )
    except (OSError, AttributeError, TypeError, ImportError):
        return None


def bitgen_addresses(gens) -> np.ndarray:
    """(K,) uintp: the ``bitgen_t *`` of each generator's bit generator."""
    return np.array([g.bit_generator.ctypes.bit_generator.value for g in gens], dtype=np.uintp)


def _agrees(fns: np.ndarray) -> bool:
    """Whether :func:`draw_frames` draws what the ``Generator`` methods draw (a scratch
    generator, with clutter and a partial view)."""
    n, lam, p_d = 5, 3.0, 0.8
    vis = np.array([[True, False, True, True, True]])
    mine, ref = np.random.default_rng(12345), np.random.default_rng(12345)
    hit, pixel, counts = np.empty((1, n)), np.empty((1, n, 2)), np.empty(1, np.int64)
    normals = np.empty((1, 7 + 2 * n))
    sonar, imu, gyro = normals[:, 0], normals[:, 1:4], normals[:, 4:7]
    enc = normals[:, 7:].reshape(1, n, 2)
    clutter, keys = draw_frames(
        fns, bitgen_addresses([mine]), n, vis, p_d, lam, hit, pixel, counts, sonar, imu,
        gyro, enc,
    )  # fmt: skip
    r_hit, r_pixel = ref.random(n), ref.standard_normal((n, 2))
    nc = int(ref.poisson(lam))
    r_clutter = ref.random((nc, 2))
    detected = int(np.count_nonzero(vis[0] & (r_hit < p_d)))
    perm = ref.permutation(detected + nc)
    r_normals = ref.standard_normal(7 + 2 * n)
    where = np.concatenate([np.flatnonzero(vis[0] & (r_hit < p_d)), n + np.arange(nc)])
    r_keys = np.full(n + nc, np.inf)
    r_keys[where[perm]] = np.arange(perm.shape[0])
    seeds, heights, yaws = np.empty(2, np.int64), np.empty(2), np.empty(2)
    draw_start_scalars(fns, bitgen_addresses([mine, mine]), 2.5, 4.5, True, seeds, heights, yaws)
    r_start = [(int(ref.integers(2**63)), ref.uniform(2.5, 4.5), ref.uniform(-np.pi, np.pi))
               for _ in range(2)]  # fmt: skip
    return (
        list(zip(seeds.tolist(), heights.tolist(), yaws.tolist(), strict=True)) == r_start
        and np.array_equal(hit[0], r_hit)
        and np.array_equal(pixel[0], r_pixel)
        and int(counts[0]) == nc
        and np.array_equal(clutter[0], r_clutter)
        and np.array_equal(keys[0], r_keys)
        and np.array_equal(normals[0], r_normals)
        and mine.random() == ref.random()
    )


_FOUND: list = []


def distributions() -> np.ndarray | None:
    """(6,) uintp addresses of numpy's draws (:data:`_NAMES`), once checked against the
    ``Generator`` methods; None when they are not available, disagree or fail to run
    (another numpy or numba), and the callers draw in Python."""
    if not _FOUND:
        fns = _find()
        try:
            ok = fns is not None and _agrees(fns)
        except Exception:  # noqa: BLE001 (any failure of the check: draw in Python)
            ok = False
        _FOUND.append(fns if ok else None)
    return _FOUND[0]
