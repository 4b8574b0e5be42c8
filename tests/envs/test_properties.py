"""Property-based hardening of every API (parallel, AEC, gym, vector; both grounds).

Hypothesis draws a config (some of its values out of range), reset options (some of them
bad) and a short rollout of actions (some NaN, inf, huge, or of the wrong type). Every
call must end one of two ways:

- refused: a ``ValueError``/``TypeError`` whose message names the field (a config
  keyword, ``options``/``seed``, or the acting agent), and the env's state, its
  generators included, bit-identical to before the call;
- accepted: a world where every pose is finite, every UGV's disc is inside the walls
  (to ``WALL_TOL_M``) and out of every obstacle (to ``PENETRATION_TOL_M``), and every
  observation is finite and inside its space.
"""

import copy

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, event, given, settings
from hypothesis import strategies as st

import uavugv_env
from uavugv_env.envs.vector import UavUgvVectorEnv
from uavugv_env.sim import CircleObstacle, PolygonObstacle, UGVConfig

#: A UGV's disc may pass a wall by this much during contact (pymunk's slop is 2 mm).
WALL_TOL_M = 0.02
#: A UGV's disc may enter an obstacle by this much during contact.
PENETRATION_TOL_M = 0.02
R = UGVConfig().radius_m

SETTINGS = settings(
    max_examples=15,
    deadline=None,
    phases=[Phase.explicit, Phase.reuse, Phase.generate, Phase.shrink],
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much],
)

FINITE = st.floats(-1.5, 1.5, allow_nan=False, width=32)
ANY_FLOAT = st.one_of(
    FINITE, st.sampled_from([np.nan, np.inf, -np.inf, 1e30, -1e30]), st.floats(width=32)
)


@st.composite
def configs(draw, modes):
    """Keyword arguments of an env: mostly valid, sometimes not."""
    a = draw(st.sampled_from([0.8, 1.5, 3.0, 10.0] * 4 + [0.3, -1.0]))
    kw = {
        "num_ugvs": draw(st.integers(1, 4)),
        "ground_backend": draw(st.sampled_from(["pymunk", "kinematic"])),
        "arena_half_size_m": a,
        "observation_mode": draw(st.sampled_from(modes)),
        "max_cycles": 6,
    }
    rare = st.integers(0, 9).map(lambda k: k == 7)  # a bad value in one draw of ten
    if draw(st.booleans()):
        bad = [1e5, np.nan] if draw(rare) else []
        kw["pixel_noise_var_px2"] = draw(st.sampled_from([0.0, 10.0, 1e4] + bad))
    if draw(st.booleans()):
        bad = [(5.0, 4.0), (0.5, 3.0), "x", None] if draw(rare) else []
        kw["init_height_m"] = draw(st.sampled_from([(1.5, 2.0), (2, 3), 4] + bad))
    if draw(st.booleans()):
        bad = [0.0, 2.0] if draw(rare) else []
        kw["init_spread"] = draw(st.sampled_from([0.3, 1.0] + bad))
    if draw(st.booleans()):
        bad = [1] if draw(rare) else []
        kw["random_yaw"] = draw(st.sampled_from([True, False, np.bool_(True)] + bad))
    if draw(st.booleans()):
        kw["num_random_obstacles"] = draw(st.integers(0, 2))
    if draw(st.booleans()):
        kw["obstacles"] = draw(obstacle_sets(abs(a)))
    return kw


def obstacle_sets(a: float):
    circle = st.builds(
        lambda x, y, r: CircleObstacle((x, y), r),
        st.floats(-a, a),
        st.floats(-a, a),
        st.floats(0.05, 0.4),
    )
    square = st.builds(
        lambda x, y: PolygonObstacle(((x, y), (x + 0.3, y), (x + 0.3, y + 0.3), (x, y + 0.3))),
        st.floats(-a, a),
        st.floats(-a, a),
    )
    sets = st.lists(st.one_of(circle, square), max_size=2).map(tuple)
    return st.integers(0, 9).flatmap(lambda k: st.just(None) if k == 7 else sets)


@st.composite
def reset_options(draw, n: int, a: float):
    """Reset options fixing parts of the start, some of them bad."""
    opts = {}
    rare = st.integers(0, 9).map(lambda k: k == 7)  # a bad value in one draw of ten
    span = 1.3 * abs(a) if draw(rare) else abs(a) - R
    if draw(st.booleans()):
        opts["uav_position"] = [
            draw(st.floats(-span, span)),
            draw(st.floats(-span, span)),
            draw(
                st.one_of(st.floats(0.3, 25.0), st.just(np.nan)) if draw(rare) else st.floats(2, 6)
            ),
        ]
    if draw(st.booleans()):
        bad = st.sampled_from([np.inf, "0"])
        opts["uav_yaw"] = draw(bad if draw(rare) else st.floats(-4, 4))
    if draw(st.booleans()):
        rows = n + 1 if draw(rare) else n
        xy = st.floats(-span, span)
        opts["ugv_poses"] = [[draw(xy), draw(xy), draw(st.floats(-4, 4))] for _ in range(rows)]
        if draw(st.integers(0, 5)) == 0:
            opts["ugv_poses"][0][0] = np.nan
    if draw(st.booleans()):
        opts["obstacles"] = draw(st.just([1, 2]) if draw(rare) else obstacle_sets(abs(a)))
    if draw(st.integers(0, 15)) == 11:
        return draw(st.sampled_from(["bad", 3, [1]]))
    return opts


def action(draw, shape):
    kind = draw(st.integers(0, 15))
    if kind == 11:
        return draw(st.sampled_from([{"x": 1}, "0.5", np.zeros(shape, complex), np.zeros(7)]))
    elements = ANY_FLOAT if kind == 12 else FINITE
    return np.array([draw(elements) for _ in range(int(np.prod(shape)))], np.float32).reshape(shape)


# --- the checks --------------------------------------------------------------------
def _names(kw) -> list[str]:
    return list(kw) + ["num_ugvs", "ugv.radius_m", "world.arena_half_size_m"]


def _refused(exc: Exception, names) -> None:
    assert isinstance(exc, (ValueError, TypeError)), repr(exc)
    msg = str(exc)
    assert any(name in msg for name in names), f"{msg!r} names none of {names}"


def _check_ground(cfg, poses, obstacles) -> None:
    """Poses finite, discs inside the walls and out of the obstacles."""
    assert np.all(np.isfinite(poses)), poses
    a = cfg.sim.world.arena_half_size_m
    assert np.all(np.abs(poses[..., :2]) <= a - R + WALL_TOL_M), (poses, a)
    xy = poses[..., :2].reshape(-1, 2)
    for ob in obstacles:
        assert np.all(ob.signed_distance(xy) >= R - PENETRATION_TOL_M), (ob, xy)


def _check_obs(space, obs) -> None:
    for x in obs.values() if isinstance(obs, dict) else [obs]:
        if isinstance(x, dict):
            for y in x.values():
                assert np.all(np.isfinite(y))
        else:
            assert np.all(np.isfinite(x))
    assert space.contains(obs), obs


def _single_fingerprint(par) -> tuple:
    core = par.core
    rng = None if par._np_random is None else repr(par._np_random.bit_generator.state)
    sim = core.sim
    return (
        rng,
        par._np_random_seed,
        core.steps,
        tuple(par.agents),
        sim.uav.position.tobytes(),
        sim.ground.poses.tobytes(),
        repr(sim.rng.bit_generator.state),
        getattr(core, "task", np.zeros(0)).tobytes(),
    )


def _make(factory, kw):
    try:
        return factory(**kw), None
    except Exception as exc:  # noqa: BLE001 - the property decides what is allowed
        event(f"config refused: {str(exc)[:50]}")
        _refused(exc, _names(kw))
        return None, exc


def _call(fn, names, fingerprint):
    """Run ``fn``; on a refusal check the error and that the fingerprint is unchanged."""
    before = fingerprint()
    try:
        out = fn()
        event(f"accepted ({names[-1]})")
        return True, out
    except Exception as exc:  # noqa: BLE001
        event(f"refused ({names[-1]}): {str(exc)[:50]}")
        _refused(exc, names)
        assert fingerprint() == before, "a refused call changed the state"
        return False, None


# --- parallel ------------------------------------------------------------------------
@SETTINGS
@given(data=st.data())
def test_parallel_env_property(data):
    kw = data.draw(configs(["known_ids", "anonymous", "image"]))
    env, _ = _make(uavugv_env.parallel_env, kw)
    if env is None:
        return
    cfg = env.config
    seed = data.draw(st.integers(0, 2**31))
    fp = lambda: _single_fingerprint(env)  # noqa: E731
    ok, out = _call(lambda: env.reset(seed=seed), _names(kw) + ["seed"], fp)
    if not ok:
        return
    _check_world(env, out[0])
    opts = data.draw(reset_options(cfg.num_ugvs, cfg.sim.world.arena_half_size_m))
    ok, out = _call(lambda: env.reset(options=opts), _names(kw) + ["options"], fp)
    if ok:
        _check_world(env, out[0])
    for _ in range(3):
        if not env.agents:
            break
        acts = {a: action(data.draw, env.action_space(a).shape) for a in env.agents}
        ok, out = _call(lambda acts=acts: env.step(acts), ["action for"], fp)
        if ok:
            _check_world(env, out[0])


def _check_world(env, obs) -> None:
    _check_ground(env.config, env.core.sim.ground.poses, env.core.sim.ground.obstacles)
    for agent, o in obs.items():
        _check_obs(env.observation_space(agent), o)


# --- AEC -------------------------------------------------------------------------------
@SETTINGS
@given(data=st.data())
def test_aec_env_property(data):
    kw = data.draw(configs(["known_ids", "anonymous"]))
    env, _ = _make(uavugv_env.env, kw)
    if env is None:
        return
    par = env.unwrapped
    seed = data.draw(st.integers(0, 2**31))
    raw = env.env  # under the order-enforcing wrapper
    fp = lambda: (_single_fingerprint(par), getattr(raw, "agent_selection", None))  # noqa: E731
    ok, _ = _call(lambda: env.reset(seed=seed), _names(kw) + ["seed"], fp)
    if not ok:
        return
    opts = data.draw(reset_options(par.config.num_ugvs, par.config.sim.world.arena_half_size_m))
    _call(lambda: env.reset(options=opts), _names(kw) + ["options"], fp)
    for _ in range(2 * len(par.possible_agents)):
        agent = env.agent_selection
        obs, _, term, trunc, _ = env.last()
        _check_ground(par.config, par.core.sim.ground.poses, par.core.sim.ground.obstacles)
        _check_obs(env.observation_space(agent), obs)
        if term or trunc:
            env.step(None)
            if not env.agents:
                break
            continue
        act = action(data.draw, env.action_space(agent).shape)
        ok, _ = _call(lambda act=act: env.step(act), [repr(agent)], fp)
        if not ok:
            assert env.agent_selection == agent


# --- gym -------------------------------------------------------------------------------
@SETTINGS
@given(data=st.data())
def test_gym_env_property(data):
    kw = data.draw(configs(["known_ids", "anonymous", "estimated"]))
    env, _ = _make(lambda **k: gym.make("UavUgv-v0", **k).unwrapped, kw)
    if env is None:
        return
    par = env.par

    def fp():
        return _single_fingerprint(par), repr(env.np_random.bit_generator.state)

    seed = data.draw(st.integers(0, 2**31))
    ok, out = _call(lambda: env.reset(seed=seed), _names(kw) + ["seed"], fp)
    if not ok:
        return
    _check_gym(env, out[0])
    opts = data.draw(reset_options(env.num_ugvs, env.config.sim.world.arena_half_size_m))
    ok, out = _call(lambda: env.reset(seed=seed + 1, options=opts), _names(kw) + ["options"], fp)
    if ok:
        _check_gym(env, out[0])
    for _ in range(3):
        act = action(data.draw, env.action_space.shape)
        ok, out = _call(lambda act=act: env.step(act), ["'team'"], fp)
        if ok:
            _check_gym(env, out[0])
            if out[2] or out[3]:
                break


def _check_gym(env, obs) -> None:
    _check_ground(env.config, env.core.sim.ground.poses, env.core.sim.ground.obstacles)
    _check_obs(env.observation_space, obs)


# --- vector ----------------------------------------------------------------------------
def _vector_fingerprint(vec) -> tuple:
    return (
        tuple(None if g is None else repr(g.bit_generator.state) for g in vec.gens),
        repr(vec.core.world.batch_rng.bit_generator.state),
        int(vec.core.world.batch_noise.key),
        vec.core.world.batch_noise.frames.tobytes(),
        vec.core.obs.tobytes(),
        vec.core.world.uav.position.tobytes(),
        vec.core.world.ground.poses.tobytes(),
        vec.core.steps.tobytes(),
        vec._autoreset.tobytes(),
    )


@SETTINGS
@given(data=st.data())
def test_vector_env_property(data):
    kw = data.draw(configs(["known_ids", "anonymous"]))
    b = data.draw(st.integers(1, 3))
    env, _ = _make(lambda **k: UavUgvVectorEnv(b, **k), kw)
    if env is None:
        return
    fp = lambda: _vector_fingerprint(env)  # noqa: E731
    seed = data.draw(
        st.one_of(st.integers(0, 2**31), st.lists(st.integers(0, 99), min_size=b, max_size=b))
    )
    ok, out = _call(lambda: env.reset(seed=seed), _names(kw) + ["seed"], fp)
    if not ok:
        return
    _check_vector(env, out[0])
    opts = data.draw(reset_options(env.n, env.config.sim.world.arena_half_size_m))
    if isinstance(opts, dict) and data.draw(st.booleans()):
        opts["reset_mask"] = np.array(data.draw(st.lists(st.booleans(), min_size=b, max_size=b)))
    ok, out = _call(lambda: env.reset(options=opts), _names(kw) + ["options"], fp)
    if ok:
        _check_vector(env, out[0])
    for _ in range(3):
        act = action(data.draw, env.action_space.shape)
        ok, out = _call(lambda act=act: env.step(act), ["actions"], fp)
        if ok:
            _check_vector(env, out[0])


def _check_vector(env, obs) -> None:
    for i in range(env.num_envs):
        _check_ground(env.config, env.core.world.ground.poses[i], env.core.obstacles[i])
    _check_obs(env.observation_space, obs)


def test_the_checks_can_fail():
    """The world check catches a robot outside the walls or inside an obstacle."""
    env = uavugv_env.parallel_env(num_ugvs=1)
    env.reset(seed=0)
    cfg = env.config
    with pytest.raises(AssertionError):
        _check_ground(cfg, np.array([[10.0, 0.0, 0.0]]), ())
    with pytest.raises(AssertionError):
        _check_ground(cfg, np.array([[0.0, 0.0, 0.0]]), (CircleObstacle((0.0, 0.2), 0.1),))
    with pytest.raises(AssertionError):
        _refused(RuntimeError("x"), ["x"])
    before = _single_fingerprint(env)
    clone = copy.deepcopy(env)
    clone.step({a: np.ones(env.action_space(a).shape) for a in clone.agents})
    assert _single_fingerprint(clone) != before
