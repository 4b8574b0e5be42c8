"""Batched UAV models (uavugv_env.sim.uav.BatchKinematicUAV, .quadrotor.BatchQuadrotorUAV).

The single classes are their B = 1 views. Checked here: the single classes reproduce the
pre-batch implementations bit for bit (trajectory hashes recorded from that code), world
i of a batch with per-world generators is bit-identical to a batch of one, stepping a
subset leaves the others exactly as they were, the one-generator mode, validation naming
the world, copies, deepcopy/pickle mid-run, and the kernel's float helpers against
Python's ``math``.
"""

from __future__ import annotations

import copy
import hashlib
import math
import pickle

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from uavugv_env.sim.config import QuadrotorConfig, SensorConfig, UAVConfig
from uavugv_env.sim.geometry import exp_so3, log_so3
from uavugv_env.sim.quadrotor import (
    EXTREMES,
    BatchQuadrotorUAV,
    QuadrotorUAV,
    _hypot,
    _log,
    _remainder,
)
from uavugv_env.sim.uav import BatchKinematicUAV, KinematicUAV, log_so3_rows

DT = 1.0 / 30.0
DRIFT = UAVConfig(drift_tilt_std_rad=0.05, drift_time_constant_s=0.3)
QUAD = UAVConfig(model="quadrotor")
QUAD_MODEL_FF = UAVConfig(
    model="quadrotor",
    min_height_m=0.8,
    quadrotor=QuadrotorConfig(drag_feedforward="model", mean_wind_mps=(1.0, -0.5, 0.2)),
)
QX = (
    "body_rate_radps",
    "velocity_end",
    "rotor_thrusts_n",
    "wind_mps",
    "thrust_cmd_n",
    "attitude_ref",
)
FIELDS = ("position", "rotation", "attitude", "omega_c", "velocity")


def digest(uav, seed: int, steps: int, dt: float = DT, extra=()) -> str:
    """sha256 (24 hex digits) of a single model's trajectory: a reset, then ``steps``
    random commands from a separate stream (every 17th one 8× larger), hashing the
    state properties, the extra diagnostics and get_state after every step."""
    rng = np.random.default_rng(seed)
    cmds = np.random.default_rng(seed + 1000)
    uav.reset([0.3, -0.2, 1.0 + 4.0 * cmds.random()], float(cmds.uniform(-3, 3)), rng)
    h = hashlib.sha256()
    for k in range(steps):
        scale = 8.0 if k % 17 == 16 else 1.0
        uav.step(cmds.uniform(-1.5, 1.5, 3) * scale, float(cmds.uniform(-1, 1)), dt, rng)
        for name in FIELDS + tuple(extra):
            h.update(np.ascontiguousarray(getattr(uav, name), dtype=float).tobytes())
        h.update(bytes([bool(uav.at_altitude_limit)]))
        state = uav.get_state()
        for key in sorted(state):
            h.update(np.ascontiguousarray(state[key], dtype=float).tobytes())
    return h.hexdigest()[:24]


# The hashes of the pre-batch implementations (the per-world Python classes of
# uav.py and quadrotor.py before issue 13), recorded on x86-64 Linux, CPython 3.11,
# numpy 2.4: the last bits of the transcendental functions come from the platform's C
# library and numpy's loops, so another platform may need them recorded again.
@pytest.mark.parametrize(
    ("make", "seed", "steps", "dt", "extra", "want"),
    [
        (lambda: KinematicUAV(UAVConfig()), 1, 120, DT, (), "72050e7adce94e85402cd0c2"),
        (lambda: KinematicUAV(DRIFT), 2, 120, DT, (), "5462e44b1f19104474347355"),
        (lambda: QuadrotorUAV(QUAD), 3, 60, DT, QX, "0939fb74508dabeeb5358e93"),
        (lambda: QuadrotorUAV(QUAD_MODEL_FF), 4, 60, DT, QX, "e05fc1d5d8d0a846143d2523"),
        (
            lambda: QuadrotorUAV(QUAD, SensorConfig(sonar_quantum_m=0.0)),
            5,
            40,
            0.05,
            QX,
            "eec005b623c0748ee9575eee",
        ),
    ],
    ids=["kinematic", "kinematic-drift", "quadrotor", "quadrotor-model-ff", "quadrotor-dt"],
)
def test_single_classes_reproduce_the_pre_batch_code(make, seed, steps, dt, extra, want):
    assert digest(make(), seed, steps, dt, extra) == want


# --- world i of a batch == a batch of one -------------------------------------------------
def batch_state(b, i: int) -> dict:
    """World i's full state, diagnostics included, as arrays."""
    out = {k: v[i] for k, v in b.get_state().items()}
    for name in FIELDS + ("at_altitude_limit",):
        out["p_" + name] = getattr(b, name)[i]
    if isinstance(b, BatchQuadrotorUAV):
        for name in QX:
            out["p_" + name] = getattr(b, name)[i]
        for key, value in b.frame_extremes.items():
            out["x_" + key] = value[i]
        for key, value in b.estimates.items():
            out["e_" + key] = value[i]
    return out


def assert_same(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    for key in a:
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)


def make_batch(config, batch_size: int):
    if config.model == "quadrotor":
        return BatchQuadrotorUAV(config, SensorConfig(), batch_size)
    return BatchKinematicUAV(config, batch_size)


def run_worlds(config, seeds, steps: int = 25, subset_every: int = 4):
    """Run a batch of len(seeds) worlds (per-world generators) with per-world command
    streams; every ``subset_every`` steps only the even worlds step, and world 1 is
    reset mid-run. Returns the final batch."""
    b_count = len(seeds)
    b = make_batch(config, b_count)
    gens = [np.random.default_rng(s) for s in seeds]
    cmds = [np.random.default_rng(s + 77) for s in seeds]
    starts = np.array([[0.1 * s, -0.2, 2.0 + 0.3 * s] for s in seeds])
    b.reset(np.arange(b_count), starts, np.array([0.2 * s for s in seeds]), gens)
    for k in range(steps):
        v = np.array([c.uniform(-2.5, 2.5, 3) for c in cmds])
        r = np.array([c.uniform(-1.5, 1.5) for c in cmds])
        if k == steps // 2 and b_count > 1:
            b.reset(np.array([1]), np.array([[1.0, 1.0, 3.0]]), np.array([-0.5]), gens)
        index = np.arange(0, b_count, 2) if k % subset_every == subset_every - 1 else None
        b.step(v, r, DT, gens, index=index)
    return b


@pytest.mark.parametrize(
    "config", [UAVConfig(), DRIFT, QUAD, QUAD_MODEL_FF], ids=["kin", "drift", "quad", "quad-ff"]
)
def test_world_i_of_a_batch_is_bit_identical_to_a_batch_of_one(config):
    seeds = [11, 12, 13, 14]
    full = run_worlds(config, seeds)
    for i, s in enumerate(seeds):
        # A batch of one, fed world i's commands and generator, with world i's subset
        # pattern and reset: built by running the same schedule with B = 1 and mapping.
        one = make_batch(config, 1)
        g = np.random.default_rng(s)
        c = np.random.default_rng(s + 77)
        one.reset(np.array([0]), np.array([[0.1 * s, -0.2, 2.0 + 0.3 * s]]), [0.2 * s], [g])
        for k in range(25):
            v, r = c.uniform(-2.5, 2.5, (1, 3)), np.array([c.uniform(-1.5, 1.5)])
            if k == 12 and i == 1:
                one.reset(np.array([0]), np.array([[1.0, 1.0, 3.0]]), np.array([-0.5]), [g])
            if k % 4 == 3 and i % 2 == 1:
                continue  # world i was not stepped
            one.step(v, r, DT, [g])
        assert_same(batch_state(full, i), batch_state(one, 0))


@pytest.mark.parametrize("config", [DRIFT, QUAD], ids=["drift", "quad"])
def test_single_class_is_world_zero_of_a_batch_of_one(config):
    single = QuadrotorUAV(config) if config.model == "quadrotor" else KinematicUAV(config)
    one = make_batch(config, 1)
    g1, g2 = np.random.default_rng(3), np.random.default_rng(3)
    single.reset([0.0, 1.0, 4.0], 0.7, g1)
    one.reset(np.array([0]), np.array([[0.0, 1.0, 4.0]]), np.array([0.7]), [g2])
    for k in range(15):
        v = np.array([math.sin(k), math.cos(k), 0.3])
        single.step(v, 0.4, DT, g1)
        one.step(v[None], np.array([0.4]), DT, [g2])
    state = {k: v[0] for k, v in one.get_state().items()}
    for key, value in single.get_state().items():
        np.testing.assert_array_equal(value, state[key], err_msg=key)
    assert g1.bit_generator.state == g2.bit_generator.state


@pytest.mark.parametrize("config", [UAVConfig(), DRIFT, QUAD], ids=["kin", "drift", "quad"])
def test_unstepped_worlds_keep_their_state_exactly(config):
    b = make_batch(config, 5)
    gens = [np.random.default_rng(i) for i in range(5)]
    b.reset(np.arange(5), np.tile([0.0, 0.0, 3.0], (5, 1)), np.zeros(5), gens)
    b.step(np.full((5, 3), 0.5), np.full(5, 0.2), DT, gens)
    before = [batch_state(b, i) for i in range(5)]
    states = [g.bit_generator.state for g in gens]
    b.step(np.full((5, 3), -1.0), np.full(5, 0.7), DT, gens, index=np.array([3, 1]))
    for i in (0, 2, 4):
        assert_same(batch_state(b, i), before[i])
        assert gens[i].bit_generator.state == states[i]  # their generators are not drawn
    for i in (1, 3):
        assert not np.array_equal(b.position[i], before[i]["position"])


# --- one generator: the batched-noise mode ------------------------------------------------
@pytest.mark.parametrize("config", [DRIFT, QUAD], ids=["drift", "quad"])
def test_one_generator_mode(config):
    def run(rng_factory, b_count=3):
        b = make_batch(config, b_count)
        rng = rng_factory()
        b.reset(np.arange(b_count), np.tile([0.0, 0.0, 3.0], (b_count, 1)), np.zeros(b_count), rng)
        for k in range(10):
            b.step(np.full((b_count, 3), 0.3 * math.sin(k)), np.full(b_count, 0.1), DT, rng)
        return b

    a = run(lambda: np.random.default_rng(8))
    again = run(lambda: np.random.default_rng(8))
    for i in range(3):
        assert_same(batch_state(a, i), batch_state(again, i))  # deterministic
    # Same inputs, but each world its own noise.
    assert not np.array_equal(a.attitude[0], a.attitude[1])
    # With B = 1 the block draws are the per-world draws: same stream, same result.
    one = run(lambda: np.random.default_rng(8), 1)
    listed = run(lambda: [np.random.default_rng(8)], 1)
    assert_same(batch_state(one, 0), batch_state(listed, 0))


# --- validation -------------------------------------------------------------------------
@pytest.mark.parametrize("cls", [BatchKinematicUAV, BatchQuadrotorUAV])
def test_bad_resets_name_the_world_and_change_nothing(cls):
    cfg = UAVConfig(model="quadrotor") if cls is BatchQuadrotorUAV else UAVConfig()
    b = cls(cfg, batch_size=4)
    gens = [np.random.default_rng(i) for i in range(4)]
    b.reset(np.arange(4), np.tile([0.0, 0.0, 2.0], (4, 1)), np.zeros(4), gens)
    before = [batch_state(b, i) for i in range(4)]
    states = [g.bit_generator.state for g in gens]
    good = np.tile([0.0, 0.0, 2.0], (2, 1))
    cases = [
        (np.array([0, 3]), np.array([[0, 0, 2.0], [0, 0, 99.0]]), [0.0, 0.0], "world 3: position"),
        (
            np.array([2, 1]),
            np.array([[np.nan, 0, 2.0], [0, 0, 2]]),
            [0.0, 0.0],
            "world 2: position",
        ),
        (np.array([0, 1]), good, [0.0, np.inf], "world 1: yaw"),
        (np.array([0, 1]), good[:, :2], [0.0, 0.0], r"positions has shape \(2, 2\)"),
        (np.array([0, 1]), good, [0.0], r"yaws has shape \(1,\)"),
        (np.array([0, 4]), good, [0.0, 0.0], "outside"),
        (np.array([1, 1]), good, [0.0, 0.0], "repeats"),
        (np.array([0]), good, [0.0, 0.0], "2 rows for 1 worlds"),
    ]
    for index, pos, yaw, match in cases:
        with pytest.raises(ValueError, match=match):
            b.reset(index, pos, np.array(yaw), gens)
    with pytest.raises(ValueError, match="world 3: position"):
        b.check_reset(np.array([[0, 0, 2.0], [0, 0, -1.0]]), [0.0, 0.0], index=[1, 3])
    with pytest.raises(ValueError, match="rng"):
        b.reset(np.array([0]), good[:1], [0.0], gens[:3])
    with pytest.raises(ValueError, match=r"rng\[2\]"):
        b.reset(np.array([0]), good[:1], [0.0], [gens[0], gens[1], None, gens[3]])
    steps = [
        (np.zeros((4, 3)), np.zeros(4), 0.0, None, "dt=0.0"),
        (np.zeros((4, 3)), np.zeros(4), math.nan, None, "dt=nan"),
        (np.zeros((3, 3)), np.zeros(4), DT, None, r"velocity_cmd has shape \(3, 3\)"),
        (np.zeros((4, 3)), np.zeros(3), DT, None, r"yaw_rate_cmd has shape \(3,\)"),
        (np.array([[0, 0, 0]] * 3 + [[0, np.nan, 0]]), np.zeros(4), DT, None, "world 3"),
        (np.zeros((4, 3)), np.array([0, np.inf, 0, 0]), DT, [1, 2], "world 1"),
        (np.zeros((4, 3)), np.zeros(4), DT, [[0, 1]], "1-D"),
    ]
    for v, r, dt, index, match in steps:
        with pytest.raises(ValueError, match=match):
            b.step(v, r, dt, gens, index=index)
    # A NaN in a world that is not stepped is not read.
    b.step(np.array([[0, 0, 0]] * 3 + [[0, np.nan, 0]]), np.zeros(4), DT, gens, index=[0])
    for i in (1, 2, 3):
        assert_same(batch_state(b, i), before[i])
        assert gens[i].bit_generator.state == states[i]
    with pytest.raises(ValueError, match="batch_size"):
        cls(cfg, batch_size=0)


def test_single_views_validate_their_commands():
    for uav in (KinematicUAV(), QuadrotorUAV()):
        rng = np.random.default_rng(0)
        with pytest.raises(ValueError, match="velocity_cmd"):
            uav.step([0.0, 1.0], 0.0, DT, rng)
        with pytest.raises(ValueError, match="must be finite"):
            uav.step([0.0, np.nan, 0.0], 0.0, DT, rng)
        with pytest.raises(ValueError, match="dt="):
            uav.step([0.0, 0.0, 0.0], 0.0, -DT, rng)
        assert np.all(np.isfinite(uav.position))


# --- copies and snapshots ---------------------------------------------------------------
@pytest.mark.parametrize("config", [DRIFT, QUAD], ids=["drift", "quad"])
def test_returned_arrays_are_copies(config):
    b = make_batch(config, 2)
    gens = [np.random.default_rng(i) for i in range(2)]
    b.reset(np.arange(2), np.tile([0.0, 0.0, 2.0], (2, 1)), np.zeros(2), gens)
    names = FIELDS + ("at_altitude_limit", "height_m")
    if config.model == "quadrotor":
        names += QX
    kept = {name: getattr(b, name) for name in names}
    frozen = {name: value.copy() for name, value in kept.items()}
    for value in kept.values():
        value[...] = 7  # writing to a returned array does not change the model
    b.step(np.ones((2, 3)), np.ones(2), DT, gens)
    for name in names:
        assert not np.array_equal(getattr(b, name), kept[name]) or name == "at_altitude_limit"
    kept = {name: getattr(b, name) for name in names}
    frozen = {name: value.copy() for name, value in kept.items()}
    b.step(-np.ones((2, 3)), np.ones(2), DT, gens)
    for name in names:  # an array a caller keeps never changes under it
        np.testing.assert_array_equal(kept[name], frozen[name], err_msg=name)


@pytest.mark.parametrize("config", [DRIFT, QUAD], ids=["drift", "quad"])
@pytest.mark.parametrize("how", ["deepcopy", "pickle"])
def test_snapshot_mid_run_continues_bit_identically(config, how):
    b = make_batch(config, 3)
    gens = [np.random.default_rng(i) for i in range(3)]
    b.reset(np.arange(3), np.tile([0.0, 0.0, 2.0], (3, 1)), np.zeros(3), gens)
    single = QuadrotorUAV(config) if config.model == "quadrotor" else KinematicUAV(config)
    g1 = np.random.default_rng(9)
    single.reset([0.0, 0.0, 3.0], 0.1, g1)
    for k in range(5):
        b.step(np.full((3, 3), 0.2 * k), np.full(3, 0.3), DT, gens)
        single.step([0.2 * k, 0.0, 0.1], 0.3, DT, g1)
    snap = copy.deepcopy if how == "deepcopy" else lambda x: pickle.loads(pickle.dumps(x))
    b2, gens2, single2, g2 = snap(b), snap(gens), snap(single), snap(g1)
    for k in range(6):
        for bb, gg in ((b, gens), (b2, gens2)):
            bb.step(np.full((3, 3), -0.1 * k), np.full(3, -0.2), DT, gg, index=[0, 2])
        single.step([0.1, -0.1 * k, 0.0], -0.2, DT, g1)
        single2.step([0.1, -0.1 * k, 0.0], -0.2, DT, g2)
    for i in range(3):
        assert_same(batch_state(b, i), batch_state(b2, i))
    for key, value in single.get_state().items():
        np.testing.assert_array_equal(value, single2.get_state()[key], err_msg=key)


def test_quadrotor_batch_diagnostics_have_the_batch_axis():
    b = BatchQuadrotorUAV(QUAD, SensorConfig(), 3)
    gens = [np.random.default_rng(i) for i in range(3)]
    b.step(np.zeros((3, 3)), np.zeros(3), DT, gens)
    shapes = {
        "position": (3, 3),
        "rotation": (3, 3, 3),
        "attitude": (3, 3),
        "omega_c": (3, 3),
        "velocity": (3, 3),
        "at_altitude_limit": (3,),
        "body_rate_radps": (3, 3),
        "velocity_end": (3, 3),
        "rotor_thrusts_n": (3, 4),
        "thrust_cmd_n": (3,),
        "attitude_ref": (3, 3, 3),
        "wind_mps": (3, 3),
    }
    for name, shape in shapes.items():
        assert getattr(b, name).shape == shape, name
    assert set(b.frame_extremes) == set(EXTREMES)
    assert all(v.shape == (3,) for v in b.frame_extremes.values())
    assert b.estimates["rotation"].shape == (3, 3, 3)
    assert b.at_altitude_limit.dtype == bool
    # Each world hovers near its start (0, 0, min height) after one frame.
    np.testing.assert_allclose(b.position[:, 2], QUAD.min_height_m, atol=0.02)


# --- the kernel's float helpers against Python's math -------------------------------------
finite = st.floats(-1e300, 1e300, allow_nan=False, allow_infinity=False)


@settings(max_examples=300, deadline=None)
@given(x=finite | st.floats(-10.0, 10.0), y=finite | st.floats(-10.0, 10.0) | st.just(0.0))
def test_hypot_is_pythons(x, y):
    assert _hypot(x, y) == math.hypot(x, y)


@settings(max_examples=300, deadline=None)
@given(
    x=st.floats(-1e6, 1e6, allow_nan=False)
    | st.integers(-1000, 1000).map(lambda n: n * math.pi)
    | st.integers(-1000, 1000).map(lambda n: (n + 0.5) * 2.0 * math.pi)
)
def test_remainder_is_pythons(x):
    got, want = _remainder(x, 2.0 * math.pi), math.remainder(x, 2.0 * math.pi)
    assert got == want and math.copysign(1.0, got) == math.copysign(1.0, want)


@settings(max_examples=200, deadline=None)
@given(
    axis=st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(-1, 1)).filter(
        lambda a: np.linalg.norm(a) > 1e-3
    ),
    angle=st.floats(0.0, math.pi - 1e-6),
)
def test_kernel_log_is_log_so3(axis, angle):
    w = np.array(axis) / np.linalg.norm(axis) * angle
    r = exp_so3(w)
    got = np.array(_log(tuple(r.ravel().tolist())))
    np.testing.assert_allclose(got, log_so3(r), atol=1e-9)
    np.testing.assert_allclose(exp_so3(got), r, atol=1e-9)


def test_log_so3_rows_is_log_so3_row_by_row():
    rng = np.random.default_rng(0)
    w = rng.standard_normal((200, 3))
    w *= (rng.uniform(0, math.pi, 200) / np.linalg.norm(w, axis=1))[:, None]
    w[:5] *= 1e-9  # below the small-angle threshold
    w[5:10] *= (math.pi - 1e-3) / np.linalg.norm(w[5:10], axis=1)[:, None]  # near π
    rots = np.array([exp_so3(x) for x in w])
    got = log_so3_rows(rots)
    for r, g in zip(rots, got, strict=True):
        np.testing.assert_array_equal(g, log_so3(r))
