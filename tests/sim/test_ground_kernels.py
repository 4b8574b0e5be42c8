"""The compiled kinematic ground step (uavugv_env.sim._ground_kernels) against its oracle.

``BatchKinematicGround.step`` runs the numba kernel; ``step_reference`` of
``_kinematic_reference.ReferenceKinematicGround`` is the readable numpy implementation of the same model (module docstring of kinematic_ground). They must
agree to rounding on contact-free motion and closely with contacts, with the same
contact counts; the compiled step must be bit-identical for any thread count and must
not recompile for new batch sizes, obstacle sets or command layouts.
"""

from __future__ import annotations

import copy
import math
import os
import time

import numba
import numpy as np
import pytest
from _kinematic_reference import ReferenceKinematicGround
from hypothesis import example, given, settings
from hypothesis import strategies as st

from uavugv_env.sim import _ground_kernels as kernels
from uavugv_env.sim import threads
from uavugv_env.sim.config import (
    CircleObstacle,
    PolygonObstacle,
    SimConfig,
    UGVConfig,
    WorldConfig,
)
from uavugv_env.sim.kinematic_ground import MAX_PROJECTION_ITERATIONS, BatchKinematicGround

SHAPES = (
    CircleObstacle((0.6, 0.6), 0.35),
    PolygonObstacle(((-1.2, -1.2), (-0.5, -1.2), (-0.5, -0.5), (-1.2, -0.7))),
    CircleObstacle((-0.8, 0.9), 0.25),
    PolygonObstacle(((0.5, -1.2), (1.2, -0.6), (0.5, -0.3))),
    PolygonObstacle(((0.0, 0.0), (0.3, 0.1), (0.2, 0.4), (-0.1, 0.45), (-0.2, 0.15))),
)
#: default (Taylor arcs, one contact interval); 60 Hz physics (cos/sin arcs); fast wheels
#: (the period split into 4 contact intervals)
VARIANTS = {"default": (240.0, 25.0), "exact_arcs": (60.0, 25.0), "split": (240.0, 60.0)}
OUTPUTS = ("poses", "point_positions", "velocities", "point_velocities", "wheel_angles")


def make_config(n: int, arena: float, variant: str = "default") -> SimConfig:
    rate, wheel = VARIANTS[variant]
    return SimConfig(
        num_ugvs=n,
        ugv=UGVConfig(max_wheel_speed_radps=wheel),
        world=WorldConfig(
            arena_half_size_m=arena, physics_rate_hz=rate, ground_backend="kinematic"
        ),
    )


def random_batch(seed: int, variant: str = "default", cls=BatchKinematicGround):
    """A crowded random batch (B <= 6 worlds of N <= 6 UGVs, 0-5 obstacles per world,
    overlapping starts allowed) of ``cls``, reset."""
    rng = np.random.default_rng(seed)
    b, n = int(rng.integers(1, 7)), int(rng.integers(1, 7))
    arena = float(rng.uniform(1.5, 3.0))
    g = cls(make_config(n, arena, variant), b)
    lim = arena - g.config.ugv.radius_m
    xy = rng.uniform(-lim, lim, (b, n, 2))
    th = rng.uniform(-np.pi, np.pi, (b, n, 1))
    obstacles = [
        tuple(SHAPES[i] for i in rng.permutation(5)[: rng.integers(0, 6)]) for _ in range(b)
    ]
    g.reset(np.arange(b), np.concatenate([xy, th], axis=2), obstacles)
    return g, rng


def commands(rng, b: int, n: int) -> np.ndarray:
    """Point velocities from still to far beyond the cap (free, saturated, capped)."""
    scale = rng.choice([0.0, 0.3, 1.0, 3.0, 1e3], size=(b, n, 1))
    return rng.normal(size=(b, n, 2)) * scale


def assert_same(fast, ref, atol: float) -> None:
    for name in OUTPUTS:
        x, y = getattr(fast, name), getattr(ref, name)
        if name == "poses":  # compare headings on the circle (θ wraps at ±π)
            np.testing.assert_allclose(x[..., :2], y[..., :2], rtol=0, atol=atol, err_msg=name)
            d = np.angle(np.exp(1j * (x[..., 2] - y[..., 2])))
            np.testing.assert_allclose(d, 0.0, rtol=0, atol=atol, err_msg=name)
        else:
            np.testing.assert_allclose(x, y, rtol=0, atol=atol, err_msg=name)
    np.testing.assert_allclose(fast.last_wheel_speeds, ref.last_wheel_speeds, atol=atol * 30)


# --- agreement with the numpy reference ----------------------------------------------
@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), variant=st.sampled_from(sorted(VARIANTS)))
def test_contact_free_motion_matches_the_reference_to_rounding(seed, variant):
    """Robots 6 m apart in a 100 m arena (the broad phase clears every world), commands
    from still to far beyond the cap, 15 steps: every output within 1e-12."""
    rng = np.random.default_rng(seed)
    b, n = int(rng.integers(1, 9)), int(rng.integers(1, 6))
    cfg = make_config(n, 100.0, variant)
    grid = np.stack(np.meshgrid(np.arange(n) * 6.0 - 12, np.zeros(1)), -1).reshape(n, 2)
    poses = np.concatenate(
        [
            np.repeat(grid[None], b, 0) + rng.uniform(-1, 1, (b, n, 2)),
            rng.uniform(-4, 4, (b, n, 1)),
        ],
        axis=2,
    )
    fast, ref = BatchKinematicGround(cfg, b), ReferenceKinematicGround(cfg, b)
    for g in (fast, ref):
        g.reset(np.arange(b), poses, [()] * b)
    for _ in range(15):
        u = commands(rng, b, n)
        fast.step(u)
        ref.step_reference(u)
        assert_same(fast, ref, 1e-12)
        assert not fast.step_collisions.any() and not ref.step_collisions.any()


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), variant=st.sampled_from(sorted(VARIANTS)))
@example(seed=181274871, variant="default")  # a touching gap rounded apart (see below)
@example(seed=11058, variant="default")
def test_one_step_with_contacts_matches_the_reference(seed, variant):
    """Crowded random worlds with circles and polygons: from the same state, one compiled
    step and one reference step agree within 1e-9 m, with the same contact counts and
    contact states (checked at every one of 12 steps of the reference's trajectory)."""
    ref, rng = random_batch(seed, variant, ReferenceKinematicGround)
    b, n = ref.batch_size, ref.n
    for _ in range(12):
        fast = copy.deepcopy(ref)
        u = commands(rng, b, n)
        fast.step(u)
        ref.step_reference(u)
        assert_same(fast, ref, 1e-9)
        np.testing.assert_array_equal(fast.step_collisions, ref.step_collisions)
        for name in ("_in_pair", "_in_circ", "_in_poly", "_in_wall"):
            np.testing.assert_array_equal(getattr(fast, name), getattr(ref, name), err_msg=name)


def test_a_ugv_resting_a_rounding_error_inside_a_vertex_begins_that_contact_in_both():
    """The case that made the contact test flaky (its examples seed=181274871, 11058):
    a still UGV that an earlier projection left in the wedge between the pentagon and the
    circle (0.6, 0.6), at a distance from the vertex (0.3, 0.1) that is r - 2.1e-17 m
    exactly. Its gap, sqrt(dx² + dy²) - r, rounds to -2.8e-17 < 0: an overlap after the
    motion, so a begin (nothing is in contact after a reset). numpy's complex ``abs``
    rounds that distance up to r (gap 0, no overlap), which the reference used to count
    as no contact; both now measure lengths alike and count two obstacle begins (the
    circle overlaps by 4.8e-10 m, within the projection tolerance)."""
    from fractions import Fraction

    x, y = 0.4481281493605392, 0.1236231108667293
    r = UGVConfig().radius_m
    d2 = (Fraction(x) - Fraction(0.3)) ** 2 + (Fraction(y) - Fraction(0.1)) ** 2
    assert d2 < Fraction(r) ** 2  # exactly: it overlaps the vertex
    assert math.sqrt((x - 0.3) ** 2 + (y - 0.1) ** 2) - r < 0.0
    ref = ReferenceKinematicGround(make_config(1, 2.0), 1)
    ref.reset(np.array([0]), np.array([[[x, y, 0.0]]]), [(SHAPES[4], SHAPES[0])])
    fast = copy.deepcopy(ref)
    u = np.zeros((1, 1, 2))
    fast.step(u)
    ref.step_reference(u)
    for g in (fast, ref):
        assert g.positions[0, 0].tolist() == [x, y]  # at rest: no motion, no push
        np.testing.assert_array_equal(g.step_collisions, [[0, 2, 0]])
        np.testing.assert_array_equal(g._in_poly, [[[True]]])
        np.testing.assert_array_equal(g._in_circ, [[[True]]])


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_long_crowded_runs_track_the_reference(seed):
    """120 steps of both implementations side by side: positions within 1e-9 m and the
    same total counts (the contact rule is discontinuous, so only a run is checked)."""
    ref, rng = random_batch(seed, cls=ReferenceKinematicGround)
    fast = copy.deepcopy(ref)
    total_fast = total_ref = 0
    for _ in range(120):
        u = commands(rng, fast.batch_size, fast.n)
        fast.step(u)
        ref.step_reference(u)
        total_fast += fast.step_collisions.sum(axis=0)
        total_ref += ref.step_collisions.sum(axis=0)
    assert_same(fast, ref, 1e-9)
    np.testing.assert_array_equal(total_fast, total_ref)


def pinned(b: int):
    """A row of 4 along the top wall driven into the corner: the Jacobi projection
    reaches its iteration cap in every step."""
    cfg = SimConfig(
        num_ugvs=4, world=WorldConfig(arena_half_size_m=2.0, ground_backend="kinematic")
    )
    g = ReferenceKinematicGround(cfg, b)
    h = 2.0 - cfg.ugv.radius_m
    poses = np.array([[h - 0.3 * i, h, 0.0] for i in range(4)])  # a row along the wall
    g.reset(np.arange(b), np.repeat(poses[None], b, 0), [()] * b)
    return g, np.full((b, 4, 2), 0.5)


def test_pinned_robot_is_cheap_and_matches_the_reference():
    """The Jacobi projection of a pinned robot does not converge within
    MAX_PROJECTION_ITERATIONS (the reference's slow case, ~4 ms/step); the compiled step
    runs the same iterations in well under a millisecond of CPU time."""
    fast, u = pinned(1)
    ref = copy.deepcopy(fast)
    for _ in range(30):
        fast.step(u)
        ref.step_reference(u)
    assert_same(fast, ref, 1e-9)
    # it is the capped case: after the motion, 40 Jacobi pushes leave an overlap
    U = fast._P * 0 + (0.5 + 0.5j)
    s = np.abs(U)
    P, _ = fast._advance(fast._P, fast._z, U, s, s > fast._u_free, fast._omega, fast.substeps)
    for _ in range(MAX_PROJECTION_ITERATIONS):
        over, delta = fast._pushes(*fast._detect(P, np.array([0])), P)
        assert over.all()
        P = fast._clip(P + delta)
    t = time.process_time()
    for _ in range(50):
        fast.step(u)
    per_step = (time.process_time() - t) / 50
    assert per_step < 2e-3, per_step
    assert np.isfinite(fast.poses).all()


# --- threads and determinism ------------------------------------------------------------
@pytest.fixture
def restore_threads():
    yield
    threads._reset()


def test_results_are_bit_identical_for_any_thread_count(restore_threads):
    """64 crowded worlds (the parallel kernel): 1 and 2 threads give the same bits, and
    world i equals a batch of one with world i's inputs."""

    def run(nthreads: int):
        threads.set_num_threads(nthreads)
        g, rng = random_batch(5)
        big = BatchKinematicGround(g.config, 64)
        poses = np.tile(g.poses, (64 // g.batch_size + 1, 1, 1))[:64]
        obs = (g.obstacles * 64)[:64]
        big.reset(np.arange(64), poses, obs)
        us = [commands(rng, 64, g.n) for _ in range(40)]
        for u in us:
            big.step(u)
        return big, poses, obs, us

    pool = numba.config.NUMBA_NUM_THREADS
    a = run(1)[0]
    b, poses, obs, us = run(min(2, pool))
    for name in OUTPUTS + ("step_collisions",):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    one = BatchKinematicGround(b.config, 1)
    one.reset(np.array([0]), poses[7:8], obs[7:8])
    for u in us:
        one.step(u[7:8])
    for name in OUTPUTS:
        np.testing.assert_array_equal(getattr(one, name)[0], getattr(b, name)[7], err_msg=name)


def test_set_num_threads_validates(restore_threads, monkeypatch):
    monkeypatch.delenv(threads.ENV_VAR, raising=False)
    threads._reset()
    assert threads.get_num_threads() == 1  # the default
    pool = numba.config.NUMBA_NUM_THREADS
    for bad in (0, -1, pool + 1, 1.0, True, "2"):
        with pytest.raises(ValueError, match="must be"):
            threads.set_num_threads(bad)
    from uavugv_env.sim import get_num_threads, set_num_threads

    set_num_threads(pool)
    assert get_num_threads() == pool
    monkeypatch.setenv(threads.ENV_VAR, "1")  # set_num_threads wins
    assert get_num_threads() == pool


def test_environment_variable(restore_threads, monkeypatch):
    pool = numba.config.NUMBA_NUM_THREADS
    monkeypatch.setenv(threads.ENV_VAR, str(pool))
    threads._reset()
    assert threads.get_num_threads() == pool
    for bad in ("zero", "0", "1.5", str(pool + 1)):
        monkeypatch.setenv(threads.ENV_VAR, bad)
        threads._reset()
        with pytest.raises(ValueError, match=threads.ENV_VAR):
            threads.get_num_threads()
    monkeypatch.setenv(threads.ENV_VAR, " ")
    threads._reset()
    assert threads.get_num_threads() == 1


def test_one_compiled_signature():
    """New batch sizes, UGV counts, obstacle sets and command layouts (ints, read-only,
    Fortran order) reuse the cached machine code: one signature per kernel."""
    for b, n, k in ((1, 1, 0), (3, 2, 5), (20, 4, 2)):
        g = BatchKinematicGround(make_config(n, 2.5), b)
        xy = np.linspace(-2, 2, b * n * 2).reshape(b, n, 2)
        g.reset(np.arange(b), np.concatenate([xy, np.zeros((b, n, 1))], 2), [SHAPES[:k]] * b)
        u = np.ones((b, n, 2), dtype=np.int32)
        g.step(u)
        ro = np.asfortranarray(np.full((b, n, 2), 0.2))
        ro.flags.writeable = False
        g.step(ro)
    assert len(kernels.step_range.signatures) == 1
    assert len(kernels.step_parallel.signatures) <= 1


def test_cache_directory_is_used():
    """cache=True: the kernels' machine code is stored next to the module (so a new
    process loads it instead of compiling)."""
    d = os.path.join(os.path.dirname(kernels.__file__), "__pycache__")
    names = os.listdir(d) if os.path.isdir(d) else []
    assert any(name.startswith("_ground_kernels.step_range") for name in names) or not os.access(
        os.path.dirname(kernels.__file__), os.W_OK
    )
    assert math.isfinite(kernels._norm(3.0, 4.0)) and kernels._norm(3.0, 4.0) == 5.0


@pytest.mark.parametrize("how", ["deepcopy", "pickle"])
def test_copies_mid_run_continue_bit_identically(how):
    """A copy taken mid-run (contact states, double-buffered state and cached kernel
    views included) continues exactly as the original, also after a new obstacle set."""
    import pickle

    g, rng = random_batch(9)
    us = [commands(rng, g.batch_size, g.n) for _ in range(30)]
    for u in us[:10]:
        g.step(u)
    c = copy.deepcopy(g) if how == "deepcopy" else pickle.loads(pickle.dumps(g))
    for u in us[10:20]:
        g.step(u)
        c.step(u)
    obs = [SHAPES[:3]] + [()] * (g.batch_size - 1)
    poses = g.poses
    for x in (g, c):
        x.reset(np.arange(g.batch_size), poses, obs)
    for u in us[20:]:
        g.step(u)
        c.step(u)
    for name in OUTPUTS + ("step_collisions", "last_wheel_speeds"):
        np.testing.assert_array_equal(getattr(c, name), getattr(g, name), err_msg=name)
