"""The batched starts (envs/start.py ``draw_starts``) and the compiled placement sampler
(scenarios/_placement_kernels.py) against their readable references: the per-world
``draw_start_reference`` (tests/envs/_start_reference.py, the draw as it was) and
``sample_poses_reference``. The poses, the filter seeds, the UAV starts, the obstacles,
the errors and the generators' states afterwards must be the same bits."""

from __future__ import annotations

import math

import numpy as np
import pytest
from _start_reference import draw_start_reference
from hypothesis import given, settings
from hypothesis import strategies as st

from uavugv_env.envs import _start_kernels as start_kernels
from uavugv_env.envs import start as start_mod
from uavugv_env.envs.config import make_env_config
from uavugv_env.envs.start import draw_start, draw_starts
from uavugv_env.scenarios import _placement_kernels as kernels
from uavugv_env.scenarios.placement import sample_poses_in_polygon, sample_poses_reference
from uavugv_env.sim import PinholeCamera
from uavugv_env.sim.config import CircleObstacle, PolygonObstacle
from uavugv_env.sim.geometry import camera_rotation

SEEDS = st.integers(0, 2**63 - 1)
BOX = PolygonObstacle(((1.0, -1.0), (1.6, -1.0), (1.6, -0.4), (1.0, -0.4)))


def _outcome(f, *args, **kwargs):
    """The result of ``f`` or its error (type and message)."""
    try:
        return f(*args, **kwargs)
    except (ValueError, TypeError) as exc:
        return (type(exc), str(exc))


def _same_start(a, b) -> None:
    assert a.filter_seed == b.filter_seed
    np.testing.assert_array_equal(a.uav_position, b.uav_position)
    assert a.uav_yaw == b.uav_yaw and math.copysign(1, a.uav_yaw) == math.copysign(1, b.uav_yaw)
    np.testing.assert_array_equal(a.ugv_poses, b.ugv_poses)
    assert a.ugv_poses.shape == b.ugv_poses.shape
    assert a.obstacles == b.obstacles


def _plain(state):
    """A bit generator's state with its arrays as lists (comparable with ==)."""
    if isinstance(state, dict):
        return {k: _plain(v) for k, v in state.items()}
    return state.tolist() if isinstance(state, np.ndarray) else state


def _states(gens) -> list:
    return [_plain(g.bit_generator.state) for g in gens]


def _check_batch(cfg, seeds, options=None) -> bool:
    """Compare the batch with the reference loop; whether the batch was refused."""
    camera = PinholeCamera(cfg.sim.camera)
    gens = [np.random.default_rng(s) for s in seeds]
    refs = [np.random.default_rng(s) for s in seeds]
    before = _states(gens)
    got = _outcome(draw_starts, cfg, camera, gens, options)
    want = []
    for g in refs:
        one = _outcome(draw_start_reference, cfg, camera, g, options)
        want.append(one)
        if isinstance(one, tuple):
            break
    if isinstance(want[-1], tuple):  # the first refused world's error, nothing drawn
        assert got == want[-1]
        assert _states(gens) == before
        return True
    assert len(got) == len(want)
    for a, b in zip(got, want, strict=True):
        _same_start(a, b)
    assert _states(gens) == _states(refs)
    return False


CONFIGS = st.fixed_dictionaries(
    {
        "num_ugvs": st.integers(1, 8),
        "init_spread": st.floats(0.05, 1.0),
        "init_height_m": st.tuples(st.floats(1.0, 3.0), st.floats(3.0, 9.0)),
        "random_yaw": st.booleans(),
        "arena_half_size_m": st.sampled_from([10.0, 2.0, 1.2, 0.8]),
        "num_random_obstacles": st.sampled_from([0, 0, 2]),
        "obstacles": st.sampled_from([(), (CircleObstacle((0.3, 0.2), 0.3),), (BOX,)]),
    }
)


def _config(kw):
    kw = dict(kw)
    a = kw["arena_half_size_m"]
    if kw["num_random_obstacles"]:
        kw["obstacle_radius_m"] = (0.1, min(0.4, 0.5 * a))
    if any(abs(v) > a - 0.3 for ob in kw["obstacles"] for v in _extent(ob)):
        kw["obstacles"] = ()
    try:
        return make_env_config(**kw)
    except ValueError:  # e.g. the UGVs do not fit in the arena
        return None


def _extent(ob):
    if isinstance(ob, CircleObstacle):
        return [abs(ob.center[0]) + ob.radius, abs(ob.center[1]) + ob.radius]
    return [abs(v) for xy in ob.vertices for v in xy]


@settings(max_examples=40, deadline=None)
@given(kw=CONFIGS, seed=SEEDS, k=st.integers(1, 6))
def test_draw_starts_equals_the_per_world_reference(kw, seed, k):
    cfg = _config(kw)
    if cfg is None:
        return
    _check_batch(cfg, [seed + i for i in range(k)])


@settings(max_examples=40, deadline=None)
@given(
    seed=SEEDS,
    k=st.integers(1, 4),
    which=st.sampled_from(
        ["uav_position", "uav_yaw", "obstacles", "ugv_poses", "all", "bad", "edge", "corner"]
    ),
)
def test_draw_starts_with_options_equals_the_reference(seed, k, which):
    cfg = make_env_config(num_ugvs=3, obstacles=(CircleObstacle((2.0, 2.0), 0.4),))
    poses = np.array([[0.0, 0.0, 0.1], [0.5, 0.0, 0.2], [0.0, 0.5, -0.3]])
    options = {
        "uav_position": {"uav_position": [0.5, -0.3, 4.2]},
        "uav_yaw": {"uav_yaw": -0.0 if seed % 2 else 0.7},
        "obstacles": {"obstacles": [BOX, CircleObstacle((-1.0, 0.0), 0.3)]},
        "ugv_poses": {"ugv_poses": poses},
        "all": {"uav_position": [0.0, 1.0, 3.0], "uav_yaw": 1.0, "ugv_poses": poses},
        "bad": {"ugv_poses": poses + [[1.0, 1.0, 0.0]] * 3, "obstacles": [BOX]},  # in BOX
        "edge": {"uav_position": [9.5, 9.5, 2.0]},  # a clipped region that holds them
        "corner": {"uav_position": [10.0, 10.0, 1.0]},  # a clipped region too small
    }[which]
    _check_batch(cfg, [seed + i for i in range(k)], options)


def test_a_region_outside_the_arena_is_refused_as_the_reference():
    cfg = make_env_config(init_spread=0.05)
    assert _check_batch(cfg, [0, 1], {"uav_position": [10.0, 10.0, 1.0]})


def test_a_tight_region_is_the_reference_after_many_tries():
    # 8 UGVs in a footprint of about 1.2 m x 0.9 m: hundreds of tries per start, and
    # seed 2 gives up after 10 000 (the reference takes ~0.4 s there)
    cfg = make_env_config(num_ugvs=8, init_height_m=(0.95, 1.05), init_spread=1.0)
    assert not _check_batch(cfg, [0, 1, 3, 4])
    assert _check_batch(cfg, [5, 2, 6])


def test_a_refused_batch_leaves_every_generator_untouched():
    cfg = make_env_config(num_ugvs=8, init_height_m=(0.95, 1.05), init_spread=1.0)
    camera = PinholeCamera(cfg.sim.camera)
    gens = [np.random.default_rng(s) for s in (0, 13, 1, 2)]  # 13 and 2 give up
    before = _states(gens)
    want = _outcome(draw_start_reference, cfg, camera, np.random.default_rng(13))
    assert isinstance(want, tuple) and "no start found" in want[1]
    assert _outcome(draw_starts, cfg, camera, gens) == want
    assert _states(gens) == before
    assert _outcome(draw_start, cfg, camera, gens[1]) == want
    assert _states(gens) == before


def test_a_generator_listed_twice_draws_as_the_loop():
    cfg = make_env_config(num_ugvs=4, random_yaw=True)
    camera = PinholeCamera(cfg.sim.camera)
    g, h = np.random.default_rng(5), np.random.default_rng(6)
    got = draw_starts(cfg, camera, [g, h, g])
    rg, rh = np.random.default_rng(5), np.random.default_rng(6)
    want = [draw_start_reference(cfg, camera, x) for x in (rg, rh, rg)]
    for a, b in zip(got, want, strict=True):
        _same_start(a, b)
    assert _states([g, h]) == _states([rg, rh])


def test_draw_starts_refuses_a_non_generator():
    cfg = make_env_config()
    with pytest.raises(TypeError, match=r"gens\[1\]=.*must be a numpy Generator"):
        draw_starts(cfg, PinholeCamera(cfg.sim.camera), [np.random.default_rng(0), 3])
    assert draw_starts(cfg, PinholeCamera(cfg.sim.camera), []) == []
    with pytest.raises(TypeError, match=r"rng=.*must be a numpy Generator"):
        draw_start(cfg, PinholeCamera(cfg.sim.camera), np.random.RandomState(0))


@settings(max_examples=50, deadline=None)
@given(
    h=st.floats(0.5, 20.0),
    yaw=st.one_of(st.just(-0.0), st.just(0.0), st.floats(-math.pi, math.pi)),
    xy=st.tuples(st.floats(-5, 5), st.floats(-5, 5)),
)
def test_batched_footprints_are_the_camera_footprints(h, yaw, xy):
    camera = PinholeCamera(make_env_config().sim.camera)
    pos = np.array([[xy[0], xy[1], h], [0.0, 0.0, h * 0.5 + 1.0], [xy[0], 0.0, h]])
    yaws = np.array([yaw, yaw, 0.3])
    got = start_mod._footprints(camera, pos, yaws)
    for j in range(3):
        want = camera.footprint(pos[j], camera_rotation(0.0, 0.0, float(yaws[j])))
        assert got[j].tobytes() == want.tobytes()


@settings(max_examples=80, deadline=None)
@given(
    pts=st.lists(st.tuples(st.floats(-3, 3), st.floats(-3, 3)), min_size=4, max_size=4),
    n=st.integers(1, 40),
    spread=st.floats(0.05, 1.0),
)
def test_certain_regions_agree_with_the_exact_checks(pts, n, spread):
    # a footprint the compiled pass calls certain passes the exact checks, with the
    # region, box and counter-clockwise order of the numpy expressions
    cfg = make_env_config(num_ugvs=min(n, 8), init_spread=spread)
    fp = np.array(pts)[None]
    sums = np.add.reduce(fp[0], axis=0)[None]
    region, ccw = np.empty_like(fp), np.zeros_like(fp)
    inside, sure = np.empty(1, bool), np.empty(1, bool)
    lo, hi = np.zeros((1, 2)), np.zeros((1, 2))
    lim = start_mod._start_limit(cfg)
    dist = 2.0 * cfg.sim.ugv.radius_m + 0.05
    start_kernels.prepare_regions(
        fp, sums, 4.0, spread, lim, float(cfg.num_ugvs), dist, region, inside, sure, ccw, lo, hi
    )
    centre = fp[0].mean(axis=0)
    want = centre + spread * (fp[0] - centre)
    assert region[0].tobytes() == want.tobytes()
    assert inside[0] == bool(np.all(np.abs(want) <= lim))
    if not sure[0]:
        return
    start_mod._check_capacity(cfg, want)  # does not raise
    assert tuple(map(tuple, ccw[0])) == PolygonObstacle(tuple(map(tuple, want))).vertices
    assert lo[0].tobytes() == want.min(axis=0).tobytes()
    assert hi[0].tobytes() == want.max(axis=0).tobytes()


def _convex(n_vertices, radius, rotation, centre, clockwise):
    a = rotation + np.linspace(0.0, 2 * math.pi, n_vertices, endpoint=False)
    v = np.stack([centre[0] + radius * np.cos(a), centre[1] + radius * np.sin(a)], 1)
    return v[::-1] if clockwise else v


@settings(max_examples=70, deadline=None)
@given(
    seed=SEEDS,
    n=st.integers(0, 10),
    shape=st.tuples(
        st.integers(3, 9),
        st.floats(0.3, 3.0),
        st.floats(-math.pi, math.pi),
        st.tuples(st.floats(-2, 2), st.floats(-2, 2)),
        st.booleans(),
    ),
    radius=st.floats(0.05, 0.4),
    margin=st.sampled_from([0.0, 0.0, 0.1]),
    clearance=st.sampled_from([0.05, 0.0, 0.3]),
    obstacles=st.sampled_from(
        [(), (CircleObstacle((0.0, 0.0), 0.5),), (BOX, CircleObstacle((-0.5, 0.7), 0.3))]
    ),
    max_tries=st.sampled_from([2_000, 200, 1]),
    bitgen=st.sampled_from([np.random.PCG64, np.random.MT19937, np.random.SFC64]),
)
def test_compiled_sampler_equals_the_reference(
    seed, n, shape, radius, margin, clearance, obstacles, max_tries, bitgen
):
    poly = _convex(*shape)
    g, r = np.random.Generator(bitgen(seed)), np.random.Generator(bitgen(seed))
    args = (n, poly, radius)
    kw = dict(margin_m=margin, obstacles=obstacles, clearance_m=clearance, max_tries=max_tries)
    got = _outcome(sample_poses_in_polygon, g, *args, **kw)
    want = _outcome(sample_poses_reference, r, *args, **kw)
    if isinstance(want, tuple):
        assert got == want
    else:
        assert got.tobytes() == want.tobytes() and got.shape == want.shape
    assert _states([g]) == _states([r])


@settings(max_examples=60, deadline=None)
@given(
    shape=st.tuples(
        st.integers(3, 9),
        st.floats(0.3, 3.0),
        st.floats(-math.pi, math.pi),
        st.tuples(st.floats(-2, 2), st.floats(-2, 2)),
        st.booleans(),
    ),
    t=st.lists(st.floats(0.0, 1.0), min_size=8, max_size=8),
    offsets=st.lists(st.tuples(st.floats(-4, 4), st.floats(-4, 4)), min_size=8, max_size=8),
)
def test_compiled_signed_distance_is_the_polygon_obstacles(shape, t, offsets):
    # the same bits as PolygonObstacle.signed_distance: at the vertices, on the edges,
    # inside and outside (the sampler's accept/reject decisions are made on these values)
    ob = PolygonObstacle(tuple(map(tuple, _convex(*shape))))
    v = np.asarray(ob.vertices)
    m = v.shape[0]
    e, len2, nrm = np.empty((m, 2)), np.empty(m), np.empty((m, 2))
    kernels._edges(v, m, e, len2, nrm)
    on_edges = [v[i % m] + ti * (v[(i + 1) % m] - v[i % m]) for i, ti in enumerate(t)]
    pts = np.concatenate([v, np.array(on_edges), np.array(offsets), v.mean(axis=0)[None]])
    want = ob.signed_distance(pts)
    got = np.array([kernels._polygon_rho(p[0], p[1], v, m, e, len2, nrm) for p in pts])
    assert got.tobytes() == want.tobytes()


class _Disc(CircleObstacle):
    """An obstacle type the compiled sampler does not know (the reference runs)."""


def test_other_obstacle_types_take_the_reference():
    disc = _Disc((0.4, 0.0), 0.3)
    cfg = make_env_config(num_ugvs=4, obstacles=(disc,))
    _check_batch(cfg, [3, 4, 5])
    _check_batch(make_env_config(num_ugvs=4), [3, 4], {"obstacles": [disc, BOX]})
    g, r = np.random.default_rng(1), np.random.default_rng(1)
    a = sample_poses_in_polygon(g, 5, _convex(6, 2.0, 0.1, (0, 0), False), 0.15, obstacles=(disc,))
    b = sample_poses_reference(r, 5, _convex(6, 2.0, 0.1, (0, 0), False), 0.15, obstacles=(disc,))
    assert a.tobytes() == b.tobytes() and _states([g]) == _states([r])


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
def test_polygons_with_a_repeated_vertex_take_the_reference():
    # convex with a repeated vertex on a side: signed_distance is NaN everywhere (0/0
    # normals), so the reference keeps no draw in such a region and ignores such an
    # obstacle; the compiled kernel must not run on them
    flat = ((0.0, 0.0), (0.5, 0.0), (0.5, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0))
    square = ((-2.0, -2.0), (2.0, -2.0), (2.0, 2.0), (-2.0, 2.0))
    for polygon, obstacles in ((flat, ()), (square, (PolygonObstacle(flat),))):
        g, r = np.random.default_rng(0), np.random.default_rng(0)
        args = (3, polygon, 0.1)
        got = _outcome(sample_poses_in_polygon, g, *args, obstacles=obstacles, max_tries=50)
        want = _outcome(sample_poses_reference, r, *args, obstacles=obstacles, max_tries=50)
        if isinstance(want, tuple):
            assert got == want
        else:
            assert got.tobytes() == want.tobytes()
        assert isinstance(want, tuple) == (polygon is flat)
        assert _states([g]) == _states([r])
    _check_batch(make_env_config(num_ugvs=2), [0, 1], {"obstacles": [PolygonObstacle(flat)]})
