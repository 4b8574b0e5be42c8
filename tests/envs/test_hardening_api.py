"""Hardening of the env APIs (issue 15, items 1, 3, 4, 5 and 9): bad input is refused at
once with an error naming the field, a refused call changes nothing (the generator
included), and every accepted start is inside the walls with finite observations."""

import copy

import gymnasium as gym
import numpy as np
import pytest

import uavugv_env
from uavugv_env.envs.vector import UavUgvVectorEnv
from uavugv_env.sim import (
    CircleObstacle,
    GroundWorld,
    PinholeCamera,
    SimConfig,
    UGVConfig,
    WorldConfig,
)
from uavugv_env.sim.geometry import camera_rotation
from uavugv_env.sim.kinematic_ground import BatchKinematicGround, KinematicGroundWorld

BACKENDS = ["pymunk", "kinematic"]
R = UGVConfig().radius_m


def _zero(env):
    return {a: np.zeros(env.action_space(a).shape, np.float32) for a in env.agents}


# --- item 1: the AEC env checks each action at its own turn ------------------------
def _aec_cycle(env, actions):
    for a in actions:
        env.step(a)
    return env.last()[0]


def test_aec_refuses_a_bad_action_at_its_own_turn_and_changes_nothing():
    e = uavugv_env.env(num_ugvs=2)
    twin = uavugv_env.env(num_ugvs=2)
    e.reset(seed=0)
    twin.reset(seed=0)
    with pytest.raises(ValueError, match="'uav'.*non-finite entry \\[0\\]"):
        e.step(np.array([np.nan, 0.0, 0.0]))
    assert e.agent_selection == "uav"
    with pytest.raises(TypeError, match="'uav'"):
        e.step({"vx": 1.0})
    assert e.agent_selection == "uav"
    acts = [np.array([0.3, -0.2, 0.1]), np.array([0.5, 0.0]), np.array([0.0, -0.5])]
    np.testing.assert_array_equal(_aec_cycle(e, acts), _aec_cycle(twin, acts))
    # a bad UGV action is refused at that UGV's turn; the others' stored actions stay
    e.step(acts[0])
    twin.step(acts[0])
    with pytest.raises(ValueError, match="'ugv_0'"):
        e.step(np.array([np.inf, 0.0]))
    assert e.agent_selection == "ugv_0"
    np.testing.assert_array_equal(_aec_cycle(e, acts[1:]), _aec_cycle(twin, acts[1:]))
    np.testing.assert_array_equal(e.unwrapped.state(), twin.unwrapped.state())


# --- item 3: one pixel-noise bound for every mode; rel_position always finite ----
@pytest.mark.parametrize("mode", ["known_ids", "anonymous", "image", "estimated"])
def test_pixel_noise_bound_is_the_same_in_every_mode(mode):
    with pytest.raises(ValueError, match=r"pixel_noise_var_px2=100000000.0 .*10000.0\]"):
        gym.make("UavUgv-v0", observation_mode=mode, pixel_noise_var_px2=1e8)
    gym.make("UavUgv-v0", observation_mode=mode, pixel_noise_var_px2=1e4, num_ugvs=2)


def test_rel_position_is_finite_when_a_ray_misses_the_ground():
    """The NaN's cause: a noisy feature whose ray does not point down has no ground point
    (depth inf); it used to enter the centroid and poison every UGV's rel_position."""
    from uavugv_env.envs.modes import relative_ground_positions  # the one formula

    cam = PinholeCamera()
    rot = camera_rotation(0.3, -0.2, 0.7)
    h = 4.0
    rng = np.random.default_rng(0)
    feats = rng.uniform(-0.5, 0.5, (5, 2))
    feats[3] = 20.0 * rot[2, :2] / np.linalg.norm(rot[2, :2])  # ray above the horizon
    down = feats @ rot[2, :2] + rot[2, 2]
    assert down[3] > 0 and np.all(np.delete(down, 3) < 0)
    vis = np.array([True, True, False, True, True])
    rel = relative_ground_positions(feats[None], vis[None], np.array([h]), rot[None])[0]
    assert np.all(np.isfinite(rel))
    ok = vis & (down < 0)
    ground = cam.back_project(feats[ok], [0.0, 0.0, h], rot)  # the readable oracle
    np.testing.assert_allclose(rel[ok], ground - ground.mean(axis=0), atol=1e-12)
    np.testing.assert_array_equal(rel[~ok], 0.0)


def test_large_pixel_noise_gives_finite_observations():
    env = gym.make("UavUgv-v0", pixel_noise_var_px2=1e4, num_ugvs=3)
    obs, _ = env.reset(seed=0)
    for _ in range(30):
        assert env.observation_space.contains(obs) and np.all(np.isfinite(obs))
        obs, *_ = env.step(np.zeros(env.action_space.shape, np.float32))


# --- item 4: starts inside the walls, the same for both grounds ----------------------
@pytest.mark.parametrize("backend", BACKENDS)
def test_random_starts_are_inside_a_small_arena(backend):
    a = 1.0
    env = uavugv_env.parallel_env(arena_half_size_m=a, ground_backend=backend)
    for seed in range(8):
        env.reset(seed=seed)
        poses = env.core.sim.ground.poses
        assert np.all(np.abs(poses[:, :2]) <= a - R + 1e-12), poses
    vec = UavUgvVectorEnv(4, arena_half_size_m=a, ground_backend=backend)
    vec.reset(seed=0)
    assert np.all(np.abs(vec.core.world.ground.poses[..., :2]) <= a - R + 1e-12)


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("x", [100.0, 1e300, 10.0 - R + 1e-6])
def test_poses_outside_the_walls_are_refused(backend, x):
    poses = np.array([[x, 0.0, 0.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [-1.0, 0.0, 0.0]])
    env = uavugv_env.parallel_env(ground_backend=backend)
    with pytest.raises(ValueError, match=r"options\['ugv_poses'\]\[0\]\[0\].*outside the walls"):
        env.reset(seed=0, options={"ugv_poses": poses})
    vec = UavUgvVectorEnv(2, ground_backend=backend)
    with pytest.raises(ValueError, match=r"options\['ugv_poses'\]\[0\]\[0\].*outside the walls"):
        vec.reset(seed=0, options={"ugv_poses": poses})
    # the ground worlds themselves refuse them too (no backend moves a robot back)
    cfg = SimConfig(num_ugvs=4, world=WorldConfig(ground_backend=backend))
    world = GroundWorld(cfg) if backend == "pymunk" else KinematicGroundWorld(cfg)
    with pytest.raises(ValueError, match=r"poses\[0\]\[0\]=.*outside the walls"):
        world.reset(poses)
    batch = BatchKinematicGround(cfg, 2)
    with pytest.raises(ValueError, match=r"poses\[1\]\[0\]\[0\]=.*outside the walls"):
        batch.reset(np.arange(2), np.stack([poses * 0, poses]), [(), ()])


def test_a_pose_on_the_wall_limit_is_accepted_by_both_grounds():
    lim = 10.0 - R
    poses = np.array([[lim, -lim, 0.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [-1.0, 0.0, 0.0]])
    for backend in BACKENDS:
        env = uavugv_env.parallel_env(ground_backend=backend)
        env.reset(seed=0, options={"ugv_poses": poses})
        np.testing.assert_array_equal(env.core.sim.ground.poses[0, :2], poses[0, :2])


def test_a_pose_inside_an_obstacle_is_refused():
    ob = CircleObstacle((2.0, 0.0), 0.5)
    poses = np.array([[2.0 - 0.5 - R + 0.01, 0.0, 0.0]])
    env = uavugv_env.parallel_env(num_ugvs=1, obstacles=(ob,))
    with pytest.raises(ValueError, match=r"options\['ugv_poses'\]\[0\].*inside obstacles\[0\]"):
        env.reset(seed=0, options={"ugv_poses": poses})
    with pytest.raises(ValueError, match=r"inside obstacles\[0\]"):
        env.reset(
            seed=0, options={"ugv_poses": poses * 0, "obstacles": [CircleObstacle((0, 0), 1)]}
        )


def test_a_config_that_cannot_hold_the_ugvs_is_refused():
    with pytest.raises(ValueError, match="num_ugvs=4 UGVs .* do not fit .*arena_half_size_m=0.3"):
        uavugv_env.parallel_env(num_ugvs=4, arena_half_size_m=0.3)
    with pytest.raises(ValueError, match="arena_half_size_m=0.1 must exceed ugv.radius_m"):
        SimConfig(world=WorldConfig(arena_half_size_m=0.1))
    uavugv_env.parallel_env(num_ugvs=1, arena_half_size_m=0.3).reset(seed=0)


# --- item 5: a refused reset changes nothing, in every API ------------------------
NAN_POSES = {"ugv_poses": np.full((2, 3), np.nan)}


def test_parallel_refused_reset_keeps_episode_and_generator():
    env = uavugv_env.parallel_env(num_ugvs=2)
    twin = uavugv_env.parallel_env(num_ugvs=2)
    for e in (env, twin):
        e.reset(seed=5)
        e.step(_zero(e))
    for bad in ({"seed": 99, "options": NAN_POSES}, {"seed": "abc"}, {"options": [1, 2]}):
        with pytest.raises((ValueError, TypeError)):
            env.reset(**bad)
    assert env._np_random_seed == twin._np_random_seed == 5
    a = env.step(_zero(env))[0]
    b = twin.step(_zero(twin))[0]
    for k in a:
        np.testing.assert_array_equal(a[k], b[k])
    oa, _ = env.reset()  # the next unseeded reset continues the same stream
    ob, _ = twin.reset()
    for k in oa:
        np.testing.assert_array_equal(oa[k], ob[k])


def test_gym_refused_reset_keeps_episode_and_generators():
    env = gym.make("UavUgv-v0", num_ugvs=2).unwrapped
    twin = gym.make("UavUgv-v0", num_ugvs=2).unwrapped
    for e in (env, twin):
        e.reset(seed=5)
    with pytest.raises(ValueError, match="ugv_poses"):
        env.reset(seed=99, options=NAN_POSES)
    assert env.np_random.bit_generator.state == twin.np_random.bit_generator.state
    act = np.full(7, 0.2, np.float32)
    np.testing.assert_array_equal(env.step(act)[0], twin.step(act)[0])
    np.testing.assert_array_equal(env.reset()[0], twin.reset()[0])


def test_aec_refused_reset_keeps_the_episode():
    env = uavugv_env.env(num_ugvs=2)
    twin = uavugv_env.env(num_ugvs=2)
    for e in (env, twin):
        e.reset(seed=5)
    with pytest.raises(ValueError, match="ugv_poses"):
        env.reset(seed=99, options=NAN_POSES)
    acts = [np.array([0.3, -0.2, 0.1]), np.array([0.5, 0.0]), np.array([0.0, -0.5])]
    np.testing.assert_array_equal(_aec_cycle(env, acts), _aec_cycle(twin, acts))


@pytest.mark.parametrize("backend", BACKENDS)
def test_vector_refused_reset_keeps_every_world(backend):
    env = UavUgvVectorEnv(3, num_ugvs=2, ground_backend=backend)
    twin = UavUgvVectorEnv(3, num_ugvs=2, ground_backend=backend)
    act = np.full((3, 7), 0.3, np.float32)
    for e in (env, twin):
        e.reset(seed=5)
        e.step(act)
    gens = [copy.deepcopy(g.bit_generator.state) for g in env.gens]
    batch = copy.deepcopy(env.core.world.batch_rng.bit_generator.state)
    noise = copy.deepcopy(env.core.world.batch_noise)
    bad_world = {
        "ugv_poses": np.array([[0.0, 0.0, 0.0], [0.5, 0.0, 0.0]]),
        "obstacles": [CircleObstacle((0.5, 0.0), 0.1)],
    }
    for bad in (
        {"seed": 99, "options": NAN_POSES},
        {"seed": [1, 2, "x"]},
        {"seed": 7, "options": bad_world},
        {"options": {"reset_mask": np.array([True, False, True]), "uav_yaw": np.inf}},
    ):
        with pytest.raises((ValueError, TypeError)):
            env.reset(**bad)
    assert [g.bit_generator.state for g in env.gens] == gens
    assert env.core.world.batch_rng.bit_generator.state == batch
    assert env.core.world.batch_noise.key == noise.key
    np.testing.assert_array_equal(env.core.world.batch_noise.frames, noise.frames)
    np.testing.assert_array_equal(env.step(act)[0], twin.step(act)[0])
    np.testing.assert_array_equal(env.reset()[0], twin.reset()[0])


# --- item 9: error types and messages ----------------------------------------------
@pytest.mark.parametrize(
    "action, err, match",
    [
        ({"uav": 0}, TypeError, "'team' must be an array of real numbers .*not a dict"),
        (np.ones(7) * 0.5j, TypeError, "'team' .*real numbers.*complex"),
        (["0.5"] * 7, TypeError, "'team' .*real numbers.*<U3"),
        ([[0.1] * 7, [0.1]], ValueError, "'team' must be an array of shape"),
        (np.zeros(6), ValueError, "'team' has shape \\(6,\\); expected \\(7,\\)"),
    ],
)
def test_bad_gym_actions(action, err, match):
    env = gym.make("UavUgv-v0", num_ugvs=2).unwrapped
    env.reset(seed=0)
    before = env.par.state()
    with pytest.raises(err, match=match):
        env.step(action)
    np.testing.assert_array_equal(env.par.state(), before)
    assert env.core.steps == 0


def test_bad_vector_actions_are_type_errors():
    env = UavUgvVectorEnv(2, num_ugvs=1)
    env.reset(seed=0)
    with pytest.raises(TypeError, match="actions must be an array of real numbers"):
        env.step(np.zeros((2, 5), complex))
    with pytest.raises(TypeError, match="not a dict"):
        env.step({"a": 1})


@pytest.mark.parametrize(
    "kwargs, err, match",
    [
        ({"obstacles": None}, TypeError, "obstacles=None must be a sequence of CircleObstacle"),
        ({"init_height_m": "4"}, TypeError, "init_height_m='4' must be a pair"),
        ({"init_height_m": (4, 5, 6)}, ValueError, "init_height_m=.* it has 3 entries"),
        ({"image_shape": 84}, TypeError, "image_shape=84 must be a pair \\(height, width\\)"),
        ({"obstacle_radius_m": None}, TypeError, "obstacle_radius_m=None must be a pair"),
        ({"centroid_target_px": [0.0]}, ValueError, "centroid_target_px=.* 1 entries"),
        ({"random_yaw": 1}, TypeError, "random_yaw=1 must be a bool"),
        ({"init_height_m": 0.5}, ValueError, "init_height_m\\[0\\]=0.5 is outside"),
        (
            {"arena_half_size_m": 0.4, "num_ugvs": 1, "num_random_obstacles": 1},
            ValueError,
            "obstacle_radius_m\\[1\\]=0.5 must be below arena_half_size_m=0.4",
        ),
    ],
)
def test_bad_config_values_name_the_field(kwargs, err, match):
    with pytest.raises(err, match=match):
        uavugv_env.parallel_env(**kwargs)


def test_legitimate_config_values_work():
    env = uavugv_env.parallel_env(random_yaw=np.bool_(False), init_height_m=5, num_ugvs=2)
    assert env.config.random_yaw is False and env.config.init_height_m == (5.0, 5.0)
    env.reset(seed=0)
    assert env.core.sim.uav.position[2] == 5.0 and env.core.sim.uav.attitude[2] == 0.0
    env = uavugv_env.parallel_env(init_height_m=(4, 5), num_ugvs=2)
    assert env.config.init_height_m == (4.0, 5.0)


@pytest.mark.parametrize(
    "options, err, match",
    [
        ({"obstacles": [1, 2]}, TypeError, r"options\['obstacles'\]\[0\]=1 must be a Circle"),
        ({"obstacles": 3}, TypeError, r"options\['obstacles'\]=3 must be a sequence"),
        ({"uav_yaw": np.inf}, ValueError, r"options\['uav_yaw'\]=.*inf.* must be finite"),
        ({"uav_yaw": "0.1"}, TypeError, r"options\['uav_yaw'\]='0.1' must be an array of real"),
        ({"uav_position": [0, np.nan, 4]}, ValueError, r"options\['uav_position'\]\[1\]=.*nan"),
        ({"uav_position": [0, 0]}, ValueError, r"options\['uav_position'\] has shape \(2,\)"),
        ({"uav_position": [11, 0, 4]}, ValueError, r"\[0\]=11.0 is outside the arena"),
        ({"uav_position": [0, 0, 0.5]}, ValueError, r"\[2\]=0.5 is outside .*\(0.5, 20.0\)"),
        ({"uav_position": [0, 0, 20.0]}, ValueError, r"\[2\]=20.0 is outside"),
        ({"ugv_poses": np.zeros((3, 3))}, ValueError, r"ugv_poses'\] has shape \(3, 3\)"),
        ({"ugv_poses": np.full((2, 3), 1j)}, TypeError, r"(?s)ugv_poses'\]=.*real numbers"),
        ("opts", TypeError, "options='opts' must be a dict or None"),
    ],
)
def test_bad_reset_options_name_the_option(options, err, match):
    env = uavugv_env.parallel_env(num_ugvs=2)
    with pytest.raises(err, match=match):
        env.reset(seed=0, options=options)
    assert env._np_random is None  # nothing was seeded


@pytest.mark.parametrize("seed", ["abc", 1.5, True, -1, [1, 2]])
def test_bad_seeds_name_the_seed(seed):
    with pytest.raises(ValueError, match="seed=.* must be None or an int >= 0"):
        uavugv_env.parallel_env(num_ugvs=2).reset(seed=seed)
    with pytest.raises(ValueError, match="seed"):
        gym.make("UavUgv-v0", num_ugvs=2).reset(seed=seed)
    vec = UavUgvVectorEnv(2, num_ugvs=1)
    if not isinstance(seed, list):
        with pytest.raises(ValueError, match="seed=.*must be"):
            vec.reset(seed=seed)


def test_vector_seed_string_is_not_counted_as_entries():
    vec = UavUgvVectorEnv(3, num_ugvs=1)
    with pytest.raises(ValueError, match="seed='abc' must be None, an int >= 0 or one seed"):
        vec.reset(seed="abc")
    with pytest.raises(ValueError, match=r"seed\[1\]: seed='x'"):
        vec.reset(seed=[0, "x", 2])


def test_render_before_reset_is_a_clear_error():
    env = uavugv_env.parallel_env(num_ugvs=2, render_mode="rgb_array")
    with pytest.raises(RuntimeError, match="render\\(\\) called before reset\\(\\)"):
        env.render()
    env.reset(seed=0)
    assert env.render().dtype == np.uint8


def test_a_start_just_above_the_floor_runs():
    env = uavugv_env.parallel_env(num_ugvs=1)
    h = env.config.sim.uav.min_height_m + 0.3
    env.reset(seed=0, options={"uav_position": [0.0, 0.0, h], "ugv_poses": [[0.0, 0.0, 0.0]]})
    _, _, terms, truncs, _ = env.step(_zero(env))
    assert not terms["uav"] and not truncs["uav"]


def test_reward_weights_as_a_mapping_equal_the_dataclass_and_change_only_their_terms():
    """``reward_weights={"collision": 7.0}`` (JSON-friendly) is the default weights with
    that one replaced: the rollout is bit-identical to the dataclass form, and the reward
    differs from the default only by the collision term's change."""
    from uavugv_env.envs.config import RewardWeights

    kw = dict(
        num_ugvs=6, arena_half_size_m=2.0, ground_backend="kinematic", observation_mode="anonymous"
    )
    envs = [
        uavugv_env.parallel_env(**kw, reward_weights={"collision": 7.0}),
        uavugv_env.parallel_env(**kw, reward_weights=RewardWeights(collision=7.0)),
        uavugv_env.parallel_env(**kw),
    ]
    assert envs[0].config.reward_weights == RewardWeights(collision=7.0)
    for env in envs:
        env.reset(seed=2)
    rng = np.random.default_rng(0)
    total = 0
    for _ in range(100):
        act = {a: rng.uniform(-1, 1, envs[0].action_space(a).shape) for a in envs[0].agents}
        outs = [env.step(act) for env in envs]
        rewards = [o[1]["uav"] for o in outs]
        assert rewards[0] == rewards[1]
        contacts = outs[2][4]["uav"]["metrics"]["collisions"]
        assert rewards[0] - rewards[2] == pytest.approx(-(7.0 - 0.5) * contacts, abs=1e-9)
        total += contacts
    assert total > 0  # the seed was chosen to crowd six UGVs into contacts


@pytest.mark.parametrize(
    "weights, match",
    [
        ({"colision": 1.0}, "unknown weight 'colision'; the weights are centroid"),
        ({"collision": "1"}, "reward_weights.collision='1' must be a number"),
        ({"collision": True}, "reward_weights.collision=True must be a number"),
        ({"formation": -1.0}, "reward_weights.formation=-1.0 is outside"),
        ({"alive": float("nan")}, "reward_weights.alive=nan must be finite"),
    ],
)
def test_bad_reward_weight_mappings_name_the_weight(weights, match):
    with pytest.raises(ValueError, match=match):
        uavugv_env.parallel_env(reward_weights=weights)


@pytest.mark.parametrize("cap", [None, 2 * 0.7**2, 0.05])
def test_formation_term_saturates_at_the_formation_cap(cap):
    """The formation term is ``-w_f · min(e_φ / cap, 1)`` with cap = R²/2 by default
    (some random starts are above it: the term is flat there); 2R² is above every
    random start (the term has a slope at each); a small cap saturates it at all."""
    env = uavugv_env.parallel_env(
        num_ugvs=4, ground_backend="kinematic", formation_radius_m=0.7, formation_cap_m2=cap
    )
    expected_cap = 0.5 * 0.7**2 if cap is None else cap
    assert env.config.formation_cap == pytest.approx(expected_cap)
    w = env.config.reward_weights.formation
    saturated = 0
    for seed in range(40):
        env.reset(seed=seed)
        _, _, _, _, infos = env.step({a: np.zeros(env.action_space(a).shape) for a in env.agents})
        e = infos["uav"]["metrics"]["formation_error_m2"]
        term = infos["uav"]["reward_terms"]["formation"]
        assert term == pytest.approx(-w * min(e / expected_cap, 1.0), rel=1e-12, abs=1e-15)
        saturated += e >= expected_cap
    if cap is None:
        assert 0 < saturated < 40
    else:
        assert saturated == (40 if cap == 0.05 else 0)


def test_bad_formation_cap_is_refused():
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(ValueError, match="formation_cap_m2="):
            uavugv_env.parallel_env(formation_cap_m2=bad)
