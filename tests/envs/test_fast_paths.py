"""The single envs' fast paths against their readable references, bit for bit.

- the parallel env's one-pass action check (``_actions``) against the per-agent
  reference (``_actions_checked``): same flat action, same errors;
- a whole rollout of the default single envs (the fused B = 1 core, the one-pass action
  check, the observation views, the gym env's direct step) against envs built on the
  generic core (``core.FUSED = False``), stepped through the per-agent check and the
  dict round trip: observations, rewards, terminations, truncations, infos, over
  random actions, several modes and configs, episode ends and resets.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import uavugv_env
from uavugv_env.envs import core as core_mod


def _env(**kw):
    return uavugv_env.parallel_env(num_ugvs=3, **kw)


def _same_error(env, actions):
    with pytest.raises((ValueError, TypeError)) as fast:
        env._actions(actions)
    with pytest.raises((ValueError, TypeError)) as ref:
        env._actions_checked(actions)
    assert type(fast.value) is type(ref.value)
    assert str(fast.value) == str(ref.value)


def test_one_pass_action_check_equals_the_per_agent_check():
    env = _env()
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    for t in range(200):
        acts = {}
        for a in env.possible_agents:
            if rng.random() < 0.15:
                continue  # a missing agent stands still
            shape = env.action_space(a).shape
            x = rng.uniform(-2, 2, shape)  # out of range: clipped
            kind = t % 5
            if kind == 0:
                x = x.astype(np.float32)
            elif kind == 1:
                x = x.tolist()  # not an array: the reference path
            elif kind == 2:
                x = np.round(x).astype(np.int64)
            elif kind == 3:
                x[0] = -0.0
            acts[a] = x
        fast, ref = env._actions(acts), env._actions_checked(acts)
        np.testing.assert_array_equal(fast.view(np.uint64), ref.view(np.uint64))
    nan = np.array([0.1, np.nan, 0.0], np.float32)
    _same_error(env, {"uav": nan})
    _same_error(env, {"ugv_0": np.zeros(2), "uav": nan, "ugv_1": "left"})
    _same_error(env, {"ugv_1": "left", "uav": nan})
    _same_error(env, {"uav": np.zeros(3), "ugv_9": np.zeros(2)})
    _same_error(env, {"uav": np.zeros(2, np.float32)})
    _same_error(env, {"uav": np.zeros((1, 3))})
    _same_error(env, {"ugv_2": np.array([np.inf, 0.0])})
    _same_error(env, {"uav": np.zeros(3, complex)})
    _same_error(env, [np.zeros(3)])
    # every agent in order (the one-concatenation path), one bad entry
    full = {a: np.zeros(env.action_space(a).shape, np.float32) for a in env.possible_agents}
    _same_error(env, {**full, "ugv_2": np.array([0.0, np.nan], np.float32)})
    _same_error(env, {**full, "ugv_1": np.zeros((1, 2), np.float32)})
    _same_error(env, {**full, "ugv_0": np.zeros(2, complex)})
    # a refused action changes nothing: the next step is the same as without it
    other = _env()
    other.reset(seed=0)
    with pytest.raises(ValueError):
        env.step({"uav": nan})
    zero = {a: np.zeros(env.action_space(a).shape, np.float32) for a in env.agents}
    np.testing.assert_array_equal(env.step(zero)[0]["uav"], other.step(zero)[0]["uav"])


def _generic(make, **kw):
    """An env built on the generic core (no fused kernel), checking per agent."""
    old = core_mod.FUSED
    core_mod.FUSED = False
    try:
        env = make(**kw)
    finally:
        core_mod.FUSED = old
    return env


def _check_generic(env) -> None:
    par = getattr(env, "par", env)
    assert not par.core.batch.fused
    par._actions = par._actions_checked


def _equal(x, y, when):
    if isinstance(y, dict):
        assert list(x) == list(y), when
        for k in y:
            _equal(x[k], y[k], f"{when}/{k}")
    elif isinstance(y, tuple):
        assert isinstance(x, tuple) and len(x) == len(y), when
        for i, (a, b) in enumerate(zip(x, y, strict=True)):
            _equal(a, b, f"{when}[{i}]")
    else:
        assert type(x) is type(y), when
        if isinstance(y, np.ndarray):
            assert x.dtype == y.dtype and x.shape == y.shape, when
            np.testing.assert_array_equal(x, y, err_msg=when)
        else:
            assert x == y or (x != x and y != y), when


CASES = {
    "known_ids": dict(observation_mode="known_ids"),
    "anonymous_clutter": dict(observation_mode="anonymous", clutter_rate=1.5),
    "anonymous_kinematic": dict(
        observation_mode="anonymous",
        ground_backend="kinematic",
        num_random_obstacles=4,
        obstacle_sensing_m=5.0,
    ),
    "known_ids_kinematic_yaw": dict(
        observation_mode="known_ids", ground_backend="kinematic", random_yaw=True
    ),
    "estimated": dict(observation_mode="estimated"),
    "image": dict(observation_mode="image", image_shape=(40, 48)),
}


@pytest.mark.parametrize("case", list(CASES))
def test_parallel_rollout_equals_the_generic_core(case):
    kw = dict(CASES[case], max_cycles=30)
    fast, ref = _env(**kw), _generic(_env, **kw)
    _check_generic(ref)
    assert fast.core.batch.fused == (kw["observation_mode"] in core_mod.FUSED_MODES)
    rng = np.random.default_rng(1)
    steps = 70 if case in ("estimated", "image") else 130
    ends = 0
    _equal(fast.reset(seed=4), ref.reset(seed=4), "reset")
    for t in range(steps):
        if not fast.agents:
            assert not ref.agents
            seed = int(rng.integers(1000))
            _equal(fast.reset(seed=seed), ref.reset(seed=seed), f"reset {t}")
        acts = {
            a: rng.uniform(-1.2, 1.2, fast.action_space(a).shape).astype(np.float32)
            for a in fast.agents
        }
        acts["uav"] *= 0.5
        r1, r2 = fast.step(acts), ref.step(acts)
        _equal(r1, r2, f"step {t}")
        # world 0's end in Python numbers is the batch's (arrays), truncation unmasked
        term, trunc = fast.core.batch.terminal()
        steps = fast.core.batch.steps[0]
        assert fast.core.terminal() == (bool(term[0]), bool(steps >= fast.max_cycles))
        assert bool(trunc[0]) == (steps >= fast.max_cycles and not term[0])
        ends += not fast.agents
        if t % 7 == 0:
            np.testing.assert_array_equal(fast.state(), ref.state())
    assert ends >= 2  # the comparison went through episode ends


@pytest.mark.parametrize("case", ["known_ids", "anonymous_kinematic", "image"])
def test_gym_rollout_equals_the_parallel_env_round_trip(case):
    """The gym env's direct step is the old split → parallel step → flatten."""
    kw = dict(CASES[case], max_cycles=25, num_ugvs=3)
    fast = gym.make("UavUgv-v0", **kw).unwrapped
    ref = _generic(lambda **k: gym.make("UavUgv-v0", **k).unwrapped, **kw)
    _check_generic(ref)
    rng = np.random.default_rng(2)
    _equal(fast.reset(seed=5), ref.reset(seed=5), "reset")
    ends = 0
    for t in range(60):
        a = rng.uniform(-1.2, 1.2, fast.action_space.shape).astype(np.float32)
        a[:3] *= 0.5
        obs, rew, term, trunc, info = fast.step(a)
        o2, r2, te2, tr2, i2 = ref.par.step(ref.split_action(a))
        _equal((obs, rew, term, trunc, info), (ref._flatten(o2), float(r2["uav"]),
               bool(te2["uav"]), bool(tr2["uav"]), i2["uav"]), f"step {t}")  # fmt: skip
        if term or trunc:
            ends += 1
            with pytest.raises(RuntimeError, match="finished episode"):
                fast.step(a)
            seed = int(rng.integers(1000))
            _equal(fast.reset(seed=seed), ref.reset(seed=seed), f"reset {t}")
    assert ends >= 1
    with pytest.raises(ValueError, match="'team'"):
        fast.step(np.full(fast.action_space.shape, np.nan))


@settings(max_examples=200, deadline=None)
@given(st.integers(1, 3000), st.integers(0, 2**32 - 1))
def test_pairwise_sum_is_numpys_add_reduce(n, seed):
    """numpy's pairwise summation, bit for bit, at every length (the blocks of 8 and 128
    and the halving above), on terms of mixed magnitudes."""
    from uavugv_env.sim.kernels import pairwise_sum

    rng = np.random.default_rng(seed)
    x = rng.uniform(-1, 1, n) * 10.0 ** rng.integers(-12, 12, n)
    assert np.float64(pairwise_sum(x)).view(np.uint64) == np.add.reduce(x).view(np.uint64)


def test_count_step_is_the_cores_counters():
    """steps + 1, the mean squared action (np.mean(a ** 2, axis=1)'s bits) and the
    contacts added, for the worlds given only."""
    from uavugv_env.sim.kernels import count_step

    rng = np.random.default_rng(0)
    for d in (3, 5, 11, 35, 129, 131, 259):
        a = rng.uniform(-1, 1, (7, d))
        a[0, :2] = (-0.0, 1.0)
        col = rng.integers(0, 3, (7, 3))
        steps, sq = np.arange(7), np.full(7, -1.0)
        total = np.arange(7) * 10
        worlds = np.array([4, 1, 0])
        count_step(a, worlds, col, steps, sq, total)
        expect = np.full(7, -1.0)
        expect[worlds] = np.mean(a[worlds] ** 2, axis=1)
        np.testing.assert_array_equal(sq.view(np.uint64), expect.view(np.uint64))
        np.testing.assert_array_equal(steps, np.arange(7) + np.isin(np.arange(7), worlds))
        np.testing.assert_array_equal(
            total, np.arange(7) * 10 + np.where(np.isin(np.arange(7), worlds), col.sum(1), 0)
        )


def test_clip_unit_finite_is_np_clip_of_finite_arrays():
    """The actions' one-pass check: np.clip's bits when every entry is finite, else False
    with the array untouched (any shape, the empty array included)."""
    from uavugv_env.sim.kernels import clip_unit_finite

    rng = np.random.default_rng(0)
    big = np.finfo(float).max
    special = [-0.0, 0.0, -1.0, 1.0, -1.5, 1.5, 1e300, -1e-300, big, -big, 5e-324]
    cases = [np.zeros(0), np.array(special), rng.normal(0, 2, 500), rng.normal(0, 2, (7, 5))]
    cases += [np.array([np.inf, -np.inf]), np.array([np.nan]), np.array([1.0, np.inf])]
    for _ in range(300):
        a = rng.uniform(-2, 2, int(rng.integers(1, 12)))
        if rng.random() < 0.5:
            a[rng.integers(a.size)] = rng.choice([np.nan, np.inf, -np.inf, big, -big])
        cases.append(a)
    for a in cases:
        got = a.copy()
        finite = bool(np.isfinite(a).all())
        assert clip_unit_finite(got) is finite, a
        expect = np.clip(a, -1.0, 1.0) if finite else a
        np.testing.assert_array_equal(got.view(np.uint64), expect.view(np.uint64))
