"""A copy or pickle made at any point continues bit-identically, in every API and backend.

The worlds are crowded on purpose (six UGVs started 2 cm apart), so the robots are in
contact within a few steps: contacts are where pymunk's solver keeps state that a
naive copy of its space loses (``uavugv_env.sim.ground``, *Copies*). Episodes are short,
so the runs cross resets (and the vector env's autoresets) after the copy.
"""

import copy
import pickle

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import uavugv_env
from uavugv_env.sim.config import SimConfig
from uavugv_env.sim.ground import ANCHOR_EVERY_STEPS, GroundWorld

BACKENDS = ["pymunk", "kinematic"]
CROWDED = dict(num_ugvs=6, max_cycles=20, lost_timeout_s=1e6)
_GRID = [(x, y) for x in (-0.32, 0.0, 0.32) for y in (-0.16, 0.16)]
START = {"ugv_poses": np.array([(x, y, 1.3 * i) for i, (x, y) in enumerate(_GRID)])}


def _copy(obj, how: str):
    return pickle.loads(pickle.dumps(obj)) if how == "pickle" else copy.deepcopy(obj)


def _same(a, b) -> bool:
    """Bit-identical comparison of nested dicts/tuples/lists of arrays and scalars."""
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, (tuple, list)):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, np.ndarray) and a.dtype == object:  # e.g. the vector env's final_obs
        return b.dtype == object and a.shape == b.shape and all(map(_same, a.flat, b.flat))
    if isinstance(a, (np.ndarray, np.generic, float, int, bool)) or a is None:
        if a is None or b is None:
            return a is b
        a, b = np.asarray(a), np.asarray(b)
        return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()
    return a == b


def _act(space, rng):
    return rng.uniform(-1.0, 1.0, space.shape).astype(np.float32)


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("how", ["pickle", "deepcopy"])
def test_parallel_copy_continues_identically(backend, how):
    for seed, copy_at in ((5, 3), (9, 17)):
        env = uavugv_env.parallel_env(ground_backend=backend, **CROWDED)
        env.reset(seed=seed, options=START)
        rng = np.random.default_rng(seed)

        def actions(e=env, r=rng):
            return {a: _act(e.action_space(a), r) for a in e.agents}

        for _ in range(copy_at):
            *_, term, trunc, _ = env.step(actions())
            if any(term.values()) or any(trunc.values()):
                env.reset(options=START)
        twin = _copy(env, how)
        resets = 0
        for _ in range(30):
            a = actions()
            out, twin_out = env.step(a), twin.step(a)
            assert _same(out, twin_out), (seed, copy_at)
            if any(out[2].values()) or any(out[3].values()):
                # unseeded: the generators continue
                assert _same(env.reset(options=START), twin.reset(options=START))
                resets += 1
        assert resets >= 1


@pytest.mark.parametrize("backend", BACKENDS)
def test_aec_copy_mid_cycle_continues_identically(backend):
    """Copied between two agents' turns (the UAV has acted, the UGVs have not)."""
    env = uavugv_env.env(ground_backend=backend, **CROWDED)
    env.reset(seed=3, options=START)
    rng = np.random.default_rng(3)
    for agent in env.agent_iter(max_iter=6 * 7 + 1):
        *_, term, trunc, _ = env.last()
        env.step(None if term or trunc else _act(env.action_space(agent), rng))
    assert env.agent_selection != "uav"
    twin = _copy(env, "pickle")
    for _ in range(7 * 12):
        agent = env.agent_selection
        assert twin.agent_selection == agent
        last = env.last()
        assert _same(last, twin.last())
        a = None if last[2] or last[3] else _act(env.action_space(agent), rng)
        env.step(a)
        twin.step(a)
    assert _same(env.state(), twin.state())


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("how", ["pickle", "deepcopy"])
def test_gym_copy_continues_identically(backend, how):
    env = gym.make("UavUgv-v0", ground_backend=backend, **CROWDED)
    for seed, copy_at in ((0, 6), (4, 15)):
        env.reset(seed=seed, options=START)
        env.action_space.seed(seed)
        for _ in range(copy_at):
            *_, term, trunc, _ = env.step(env.action_space.sample())
            if term or trunc:
                env.reset(options=START)
        twin = _copy(env, how)
        for _ in range(30):
            a = env.action_space.sample()
            out, twin_out = env.step(a), twin.step(a)
            assert _same(out, twin_out), (seed, copy_at)
            if out[2] or out[3]:
                assert _same(env.reset(options=START), twin.reset(options=START))


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("mode", ["NextStep", "SameStep"])
def test_vector_copy_continues_across_autoresets(backend, mode):
    envs = gym.make_vec(
        "UavUgv-v0",
        num_envs=3,
        vectorization_mode="vector_entry_point",
        autoreset_mode=mode,
        ground_backend=backend,
        observation_mode="anonymous",
        **CROWDED,
    )
    rng = np.random.default_rng(1)
    envs.reset(seed=[7, 8, 9], options=START)
    ended = 0
    for copy_at in (4, 21, 22):  # before, at and after the first autoresets (max_cycles=20)
        while ended < copy_at:
            envs.step(_act(envs.action_space, rng))
            ended += 1
        twin = _copy(envs, "pickle")
        for _ in range(25):
            a = _act(envs.action_space, rng)
            assert _same(envs.step(a), twin.step(a)), copy_at
        envs = twin  # continue from the copy: copies of copies continue identically too
        ended += 25


@pytest.mark.parametrize("steps", [1, ANCHOR_EVERY_STEPS + 9])
def test_pymunk_ground_copy_is_exact_at_contact(steps):
    """Six robots pressed together in a 1.2 m arena, copied before and after the world's
    periodic snapshot: the copy's poses, velocities, wheels and contact counts stay
    bit-identical to the original's (before the fix: 3e-4 m apart after one step)."""
    from uavugv_env.sim.config import WorldConfig

    cfg = SimConfig(num_ugvs=6, world=WorldConfig(arena_half_size_m=1.2))
    rng = np.random.default_rng(0)
    g = GroundWorld(cfg)
    g.reset(np.c_[rng.uniform(-1.0, 1.0, (6, 2)), rng.uniform(-3, 3, 6)])
    cmds = rng.uniform(-1.0, 1.0, (steps + 60, 6, 2))
    for u in cmds[:steps]:
        g.step(u)
    twin = _copy(g, "pickle")
    contacts = 0
    for u in cmds[steps:]:
        g.step(u)
        twin.step(u)
        for name in ("poses", "velocities", "wheel_angles", "last_wheel_speeds"):
            assert getattr(g, name).tobytes() == getattr(twin, name).tobytes(), name
        assert g.step_collisions == twin.step_collisions
        contacts += sum(g.step_collisions.values())
    assert contacts > 0


def test_copying_does_not_change_the_original():
    """A run that is copied mid-way is the run that is not."""
    cfg = SimConfig(num_ugvs=6)
    rng = np.random.default_rng(2)
    start = np.c_[rng.uniform(-0.4, 0.4, (6, 2)), rng.uniform(-3, 3, 6)]
    cmds = rng.uniform(-1.0, 1.0, (80, 6, 2))
    a, b = GroundWorld(cfg), GroundWorld(cfg)
    a.reset(start)
    b.reset(start)
    for t, u in enumerate(cmds):
        if t in (10, 40):
            pickle.dumps(b)
            copy.deepcopy(b)
        a.step(u)
        b.step(u)
    assert a.poses.tobytes() == b.poses.tobytes()


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("mode", ["known_ids", "anonymous", "estimated"])
@settings(max_examples=6, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), copy_at=st.integers(0, 60))
def test_copy_at_any_step_continues_identically(backend, mode, seed, copy_at):
    """A pickle made at a step drawn by hypothesis (resets crossed before and after it)
    continues bit-identically in each observation mode, the localization filter's state
    included (estimated)."""
    env = uavugv_env.parallel_env(ground_backend=backend, observation_mode=mode, **CROWDED)
    env.reset(seed=seed, options=START)
    rng = np.random.default_rng(seed)
    for _ in range(copy_at):
        *_, term, trunc, _ = env.step({a: _act(env.action_space(a), rng) for a in env.agents})
        if any(term.values()) or any(trunc.values()):
            env.reset(options=START)
    twin = _copy(env, "pickle")
    for _ in range(25):
        a = {k: _act(env.action_space(k), rng) for k in env.agents}
        out, twin_out = env.step(a), twin.step(a)
        assert _same(out, twin_out), (seed, copy_at)
        if any(out[2].values()) or any(out[3].values()):
            assert _same(env.reset(options=START), twin.reset(options=START))
