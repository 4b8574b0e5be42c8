"""The batched noise stream (sim/batch.py BatchNoise, sim/_noise_kernels.py): its
distributions and its per-world independence of grouping, order, chunks and threads."""

from __future__ import annotations

import copy
import math
import pickle

import numba
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats

from uavugv_env.sim import batch as B
from uavugv_env.sim import threads
from uavugv_env.sim._noise_kernels import ZIG_R, zig_tables
from uavugv_env.sim.config import CameraConfig

N = 4


def _draw(stream, worlds, cam=None, permute=True):
    cam = cam or CameraConfig(clutter_rate=1.5)
    return B.draw_noise_batched_raw(stream, np.asarray(worlds), N, cam, permute)


@pytest.fixture
def restore_threads():
    yield
    threads._reset()


def test_zignor_tables():
    x, ratio = zig_tables()
    assert x[1] == ZIG_R and x[-1] == 0.0
    assert np.all(np.diff(x[1:]) < 0)  # layer edges decrease to 0
    # every layer has the area V of the base strip (rectangle + tail)
    f = np.exp(-0.5 * x**2)
    areas = x[1:-1] * (f[2:] - f[1:-1])
    v = 9.91256303526217e-3
    np.testing.assert_allclose(areas, v, rtol=1e-6)
    np.testing.assert_allclose(ratio, x[1:] / x[:-1])


def test_normals_are_standard_normal():
    stream = B.BatchNoise(4096, [1])
    normals = np.concatenate([_draw(stream, np.arange(4096))[1].ravel() for _ in range(12)])
    m = normals.size  # 1.1M
    assert abs(normals.mean()) < 5 / math.sqrt(m)
    assert abs(normals.var() - 1) < 5 * math.sqrt(2 / m)
    assert abs(stats.skew(normals)) < 0.02 and abs(stats.kurtosis(normals)) < 0.03
    assert stats.kstest(normals, "norm").pvalue > 1e-3
    # the tail beyond the base strip and far out, against Poisson bounds of the count
    for edge in (ZIG_R, 4.0):
        expect = m * 2 * stats.norm.sf(edge)
        seen = int(np.sum(np.abs(normals) > edge))
        assert abs(seen - expect) < 5 * math.sqrt(expect) + 1, (edge, seen, expect)
    tail = normals[np.abs(normals) > ZIG_R]
    ref = stats.truncnorm(ZIG_R, np.inf)
    assert stats.kstest(np.abs(tail), ref.cdf).pvalue > 1e-3
    # no correlation between consecutive normals of a row
    rows = _draw(stream, np.arange(4096))[1]
    r = np.corrcoef(rows[:, :-1].ravel(), rows[:, 1:].ravel())[0, 1]
    assert abs(r) < 5 / math.sqrt(rows.size)


def test_uniforms_and_keys():
    stream = B.BatchNoise(4096, [2])
    hit, _, counts, clutter, keys = _draw(stream, np.arange(4096))
    assert hit.min() >= 0 and hit.max() < 1
    assert stats.kstest(hit.ravel(), "uniform").pvalue > 1e-3
    for j in range(0, 4096, 97):  # clutter and keys past the count: 0 and inf
        c = counts[j]
        assert np.all(clutter[j, c:] == 0) and np.all(np.isinf(keys[j, N + c :]))
        assert np.all((keys[j, : N + c] >= 0) & (keys[j, : N + c] < 1))
        assert np.all((clutter[j, :c] >= 0) & (clutter[j, :c] < 1))
    assert keys.shape[1] == N + counts.max()


@pytest.mark.parametrize("lam", [0.3, 1.5, 16.0, 40.0])
def test_clutter_counts_are_poisson(lam):
    stream = B.BatchNoise(20000, [3])
    counts = _draw(stream, np.arange(20000), CameraConfig(clutter_rate=lam))[2]
    m = counts.size
    assert abs(counts.mean() - lam) < 5 * math.sqrt(lam / m)
    assert abs(counts.var() - lam) < 6 * lam * math.sqrt(2 / m) + 0.02
    # frequencies of the central values against the Poisson pmf
    for k in range(max(0, int(lam - 2 * math.sqrt(lam))), int(lam + 2 * math.sqrt(lam)) + 1):
        p = stats.poisson.pmf(k, lam)
        assert abs(np.mean(counts == k) - p) < 5 * math.sqrt(p * (1 - p) / m), k


def test_no_clutter_without_permute_or_rate():
    stream = B.BatchNoise(8, [4])
    _, _, counts, clutter, keys = _draw(stream, np.arange(8), permute=False)
    assert counts.sum() == 0 and clutter.shape == (8, 0, 2) and keys.shape == (8, 0)
    _, _, counts, clutter, keys = _draw(stream, np.arange(8), CameraConfig(clutter_rate=0.0))
    assert counts.sum() == 0 and clutter.shape == (8, 0, 2) and keys.shape == (8, N)


@settings(max_examples=25, deadline=None)
@given(
    seed=st.integers(0, 2**32),
    groups=st.lists(st.lists(st.integers(0, 11), min_size=1, max_size=12, unique=True),
                    min_size=1, max_size=4),
)  # fmt: skip
def test_a_worlds_frames_do_not_depend_on_the_grouping(seed, groups):
    """World w's t-th frame is the same whichever worlds are drawn with it, in any order."""
    whole = B.BatchNoise(12, [seed])
    parts = B.BatchNoise(12, [seed])
    frames = {w: [] for w in range(12)}  # world -> its frames drawn in groups
    for g in groups:
        hit, normals, counts, clutter, keys = _draw(parts, g)
        for j, w in enumerate(g):
            c = counts[j]
            frames[w].append((hit[j], normals[j], c, clutter[j, :c], keys[j, : N + c]))
    depth = max(len(f) for f in frames.values())
    for _ in range(depth):  # every world's frames, all worlds at once
        hit, normals, counts, clutter, keys = _draw(whole, np.arange(12))
        for w in range(12):
            if frames[w]:
                h, nm, c, cl, ks = frames[w].pop(0)
                assert counts[w] == c
                np.testing.assert_array_equal(hit[w], h)
                np.testing.assert_array_equal(normals[w], nm)
                np.testing.assert_array_equal(clutter[w, :c], cl)
                np.testing.assert_array_equal(keys[w, : N + c], ks)


def test_threads_and_chunks_give_the_same_numbers(monkeypatch, restore_threads):
    monkeypatch.setattr(B, "PARALLEL_MIN_WORLDS", 2)
    monkeypatch.setattr(B, "MIN_CHUNK_WORLDS", 3)
    results = []
    for t in (1, min(2, numba.config.NUMBA_NUM_THREADS)):
        threads.set_num_threads(t)
        stream = B.BatchNoise(50, [5])
        results.append([_draw(stream, np.arange(50)) for _ in range(3)])
    for a, b in zip(*results, strict=True):
        for x, y in zip(a, b, strict=True):
            np.testing.assert_array_equal(x, y)


def test_seeding_copies_and_pickles():
    a, b = B.BatchNoise(6, [7, 8]), B.BatchNoise(6, [7, 8])
    np.testing.assert_array_equal(_draw(a, range(6))[1], _draw(b, range(6))[1])
    other = B.BatchNoise(6, [7, 9])
    assert not np.array_equal(_draw(a, range(6))[1], _draw(other, range(6))[1])
    copies = [copy.deepcopy(a), pickle.loads(pickle.dumps(a))]
    ref = _draw(a, range(6))
    for c in copies:
        for x, y in zip(ref, _draw(c, range(6)), strict=True):
            np.testing.assert_array_equal(x, y)
    a.seed([7, 8])  # reseeding starts every world over
    np.testing.assert_array_equal(
        _draw(a, range(6))[1], _draw(B.BatchNoise(6, [7, 8]), range(6))[1]
    )
    # the worlds' rows differ (distinct streams), and a world's frames differ
    n1 = _draw(b, range(6))[1]
    assert len({row.tobytes() for row in n1}) == 6
    assert not np.array_equal(n1, _draw(b, range(6))[1])
