"""Determinism, copying, identity-free observations, validation, reward and metrics."""

import copy
import pickle

import gymnasium as gym
import numpy as np
import pytest

import uavugv_env
from uavugv_env.envs import RewardWeights
from uavugv_env.envs.image import OBSTACLE_VALUE, UGV_VALUE
from uavugv_env.sim import CircleObstacle


def _random_actions(env, rng):
    return {a: rng.uniform(-1, 1, env.action_space(a).shape).astype(np.float32) for a in env.agents}


def _flat(obs):
    if isinstance(obs, dict):
        return np.concatenate([_flat(obs[k]) for k in sorted(obs)])
    return np.asarray(obs, dtype=np.float64).ravel()


def _rollout_parallel(seed, steps, **kw):
    env = uavugv_env.parallel_env(**kw)
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(123)
    out = [_flat({a: obs[a] for a in env.possible_agents})]
    rewards = []
    for _ in range(steps):
        if not env.agents:
            obs, _ = env.reset()
        obs, rew, *_ = env.step(_random_actions(env, rng))
        out.append(_flat(obs))
        rewards.append(list(rew.values()))
    return np.concatenate(out), np.array(sum(rewards, []))


@pytest.mark.parametrize("mode", ["known_ids", "anonymous", "image", "estimated"])
def test_parallel_rollout_bit_identical(mode):
    kw = dict(observation_mode=mode, num_ugvs=4, clutter_rate=1.0, detection_prob=0.9)
    a_obs, a_rew = _rollout_parallel(7, 300, **kw)
    b_obs, b_rew = _rollout_parallel(7, 300, **kw)
    assert np.array_equal(a_obs, b_obs) and np.array_equal(a_rew, b_rew)
    c_obs, _ = _rollout_parallel(8, 300, **kw)
    assert not np.array_equal(a_obs[: c_obs.size], c_obs[: a_obs.size])


def test_gym_rollout_bit_identical():
    def run(seed):
        env = gym.make("UavUgv-v0", num_ugvs=3, clutter_rate=0.5)
        obs, _ = env.reset(seed=seed)
        rng = np.random.default_rng(0)
        seq = [obs]
        for _ in range(300):
            obs, r, term, trunc, info = env.step(
                env.action_space.sample() * 0 + rng.uniform(-1, 1, 9)
            )
            seq.append(np.append(obs, r))
            if term or trunc:
                obs, _ = env.reset()
        return np.concatenate(seq)

    assert np.array_equal(run(3), run(3))
    assert not np.array_equal(run(3), run(4))


@pytest.mark.parametrize("mode", ["known_ids", "estimated"])
@pytest.mark.parametrize("how", ["pickle", "deepcopy"])
def test_copy_mid_episode_continues_identically(how, mode):
    env = uavugv_env.parallel_env(
        num_ugvs=4, clutter_rate=1.0, num_random_obstacles=2, observation_mode=mode
    )
    env.reset(seed=11)
    rng = np.random.default_rng(5)
    for _ in range(40):
        env.step(_random_actions(env, rng))
    twin = pickle.loads(pickle.dumps(env)) if how == "pickle" else copy.deepcopy(env)
    acts = [_random_actions(env, rng) for _ in range(100)]
    for a in acts:
        o1, r1, *_ = env.step(a)
        o2, r2, *_ = twin.step(a)
        assert np.array_equal(_flat(o1), _flat(o2)) and r1 == r2


def test_anonymous_observation_ignores_relabelling():
    """Relabelling the UGVs at reset gives the same UAV observation, step after step."""
    poses = np.array([[0.6, 0.2, 0.3], [-0.5, 0.4, 2.0], [0.1, -0.6, -1.0], [-0.4, -0.3, 1.2]])
    perm = np.array([2, 0, 3, 1])
    opts = dict(uav_position=[0.0, 0.0, 4.0], uav_yaw=0.3)
    kw = dict(observation_mode="anonymous", num_ugvs=4, clutter_rate=2.0, detection_prob=0.8)
    env_a = uavugv_env.parallel_env(**kw)
    env_b = uavugv_env.parallel_env(**kw)
    oa, _ = env_a.reset(seed=3, options=dict(opts, ugv_poses=poses))
    ob, _ = env_b.reset(seed=3, options=dict(opts, ugv_poses=poses[perm]))
    assert np.array_equal(oa["uav"], ob["uav"])
    vel = np.array([[0.3, 0.0], [0.0, 0.3], [-0.2, 0.1], [0.1, -0.2]])
    for _ in range(30):
        act_a = {"uav": np.zeros(3)} | {f"ugv_{k}": vel[k] for k in range(4)}
        act_b = {"uav": np.zeros(3)} | {f"ugv_{j}": vel[perm[j]] for j in range(4)}
        oa, *_ = env_a.step(act_a)
        ob, *_ = env_b.step(act_b)
        assert np.array_equal(oa["uav"], ob["uav"])


def test_anonymous_slot_order_carries_no_identity():
    env = uavugv_env.parallel_env(observation_mode="anonymous", num_ugvs=3, pixel_noise_var_px2=0.0)
    env.reset(seed=0)
    lay = env.uav_layout
    first = []
    zero = {a: np.zeros(env.action_space(a).shape) for a in env.agents}
    for _ in range(300):
        obs, *_ = env.step(zero)
        parts = lay.unpack(obs["uav"])
        truth = env.core.true_features * env.core.f / env.core.half_size
        d = np.linalg.norm(truth - parts["detections"][0], axis=1)
        first.append(int(np.argmin(d)))
    counts = np.bincount(first, minlength=3)
    assert counts.min() > 60, counts  # each identity shows up first about 1/3 of the time


def test_known_ids_features_are_in_identity_order():
    env = uavugv_env.parallel_env(num_ugvs=4, pixel_noise_var_px2=0.0, clutter_rate=3.0)
    obs, _ = env.reset(seed=2)
    parts = env.uav_layout.unpack(obs["uav"])
    truth = env.core.true_features * env.core.f / env.core.half_size
    np.testing.assert_allclose(parts["features"], truth, atol=1e-6)
    assert parts["visible"].tolist() == [1.0] * 4


@pytest.mark.parametrize(
    ("agent", "action", "match"),
    [
        ("uav", [0.0, np.nan, 0.0], r"'uav'.*\[1\]"),
        ("ugv_2", [np.inf, 0.0], r"'ugv_2'.*\[0\]"),
        ("uav", [0.0, 0.0], r"'uav'.*shape"),
        ("ugv_0", [[0.0, 0.0]], r"'ugv_0'.*shape"),
    ],
)
def test_bad_actions_raise_and_leave_state_untouched(agent, action, match):
    env = uavugv_env.parallel_env(num_ugvs=3)
    env.reset(seed=0)
    before = env.state().copy()
    steps = env.core.steps
    acts = {a: np.zeros(env.action_space(a).shape) for a in env.agents}
    acts[agent] = np.asarray(action)
    with pytest.raises(ValueError, match=match):
        env.step(acts)
    assert np.array_equal(env.state(), before) and env.core.steps == steps


def test_unknown_agent_and_gym_bad_action():
    env = uavugv_env.parallel_env(num_ugvs=2)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="unknown agent 'ugv_7'"):
        env.step({"ugv_7": np.zeros(2)})
    genv = gym.make("UavUgv-v0", num_ugvs=2)
    genv.reset(seed=0)
    with pytest.raises(ValueError, match=r"\[4\]"):
        genv.step(np.array([0, 0, 0, 0, np.nan, 0, 0], dtype=np.float32))


def test_out_of_range_actions_are_clipped():
    kw = dict(num_ugvs=2)
    e1, e2 = uavugv_env.parallel_env(**kw), uavugv_env.parallel_env(**kw)
    e1.reset(seed=4)
    e2.reset(seed=4)
    big = {
        "uav": np.array([5.0, -9.0, 3.0]),
        "ugv_0": np.array([7.0, 0.5]),
        "ugv_1": np.array([-3.0, -3.0]),
    }
    clipped = {a: np.clip(v, -1, 1) for a, v in big.items()}
    o1, *_ = e1.step(big)
    o2, *_ = e2.step(clipped)
    assert np.array_equal(_flat(o1), _flat(o2))


@pytest.mark.parametrize(
    ("kwargs", "exc", "match"),
    [
        (dict(num_ugv=3), TypeError, "num_ugv"),
        (dict(observation_mode="pixels"), ValueError, "observation_mode='pixels'"),
        (dict(num_ugvs=0), ValueError, "num_ugvs=0"),
        (dict(detection_prob=1.5), ValueError, "detection_prob=1.5"),
        (dict(clutter_rate=-1.0), ValueError, "clutter_rate=-1.0"),
        (dict(max_cycles=0), ValueError, "max_cycles=0"),
        (dict(render_mode="video"), ValueError, "render_mode='video'"),
        (dict(image_shape=(20, 84)), ValueError, r"image_shape\[0\]=20"),
        (dict(init_height_m=(0.1, 4.0)), ValueError, r"init_height_m\[0\]=0.1"),
    ],
)
def test_bad_config(kwargs, exc, match):
    with pytest.raises(exc, match=match):
        uavugv_env.parallel_env(**kwargs)
    with pytest.raises(exc, match=match):
        gym.make("UavUgv-v0", **kwargs)


def test_reward_is_sum_of_terms_and_metrics_present():
    env = uavugv_env.parallel_env(num_ugvs=4, num_random_obstacles=3)
    env.reset(seed=1)
    rng = np.random.default_rng(0)
    for _ in range(50):
        if not env.agents:
            env.reset()
        _, rew, _, _, infos = env.step(_random_actions(env, rng))
        for a in rew:
            assert rew[a] == pytest.approx(sum(infos[a]["reward_terms"].values()), abs=1e-12)
            m = infos[a]["metrics"]
            assert {
                "centroid_error_px",
                "variance_error_px2",
                "formation_error_m2",
                "ugvs_in_fov",
                "num_ugvs",
                "collisions",
            } <= set(m)
            assert m["num_ugvs"] == 4 and 0 <= m["ugvs_in_fov"] <= 4
        assert len(set(rew.values())) == 1  # one team reward


def test_metrics_known_answer():
    """UGVs on a circle of radius R centred under a level UAV: zero formation and centroid
    errors, and the variance is R²/2 in image units."""
    env = uavugv_env.parallel_env(num_ugvs=4, pixel_noise_var_px2=0.0)
    h, r = 4.0, 0.8
    b = env.config.sim.ugv.offset_b_m
    ang = np.arange(4) * np.pi / 2
    # place the axles so that the points B lie on the circle (heading tangent)
    th = ang + np.pi / 2
    pb = r * np.stack([np.cos(ang), np.sin(ang)], axis=1)
    axle = pb - b * np.stack([np.cos(th), np.sin(th)], axis=1)
    poses = np.column_stack([axle, th])
    _, infos = env.reset(seed=0, options=dict(uav_position=[0, 0, h], uav_yaw=0.0, ugv_poses=poses))
    m = infos["uav"]["metrics"]
    f = env.config.sim.camera.focal_px
    assert m["centroid_error_px"] == pytest.approx(0.0, abs=1e-9)
    assert m["formation_error_m2"] == pytest.approx(0.0, abs=1e-12)
    gamma_px2 = 0.5 * (f * r / h) ** 2
    assert m["variance_error_px2"] == pytest.approx(
        abs(env.config.variance_target_px2 - gamma_px2), rel=1e-9
    )


def test_alive_bonus_default_covers_the_capped_terms():
    """The default alive bonus is the most the four capped terms can cost, so only
    collisions and effort can make a step negative and ending early never pays."""
    w = RewardWeights()
    assert w.alive > 0
    assert w.alive >= w.centroid + w.variance + w.formation + w.in_view - 1e-12


def test_reward_positive_when_on_target_and_alive_term_reported():
    """UGVs at rest on a circle under the UAV, no action: every error term is small, the
    alive bonus is in the terms and the step's reward is positive; with ``alive=0`` the
    reward is the sum of the cost terms alone (<= 0)."""
    h, r = 4.0, 0.8
    ang = np.arange(4) * np.pi / 2
    th = ang + np.pi / 2
    rewards = {}
    for alive in (None, 0.0):
        kw = {} if alive is None else {"reward_weights": RewardWeights(alive=alive)}
        env = uavugv_env.parallel_env(num_ugvs=4, pixel_noise_var_px2=0.0, **kw)
        b = env.config.sim.ugv.offset_b_m
        pb = r * np.stack([np.cos(ang), np.sin(ang)], axis=1)
        axle = pb - b * np.stack([np.cos(th), np.sin(th)], axis=1)
        env.reset(
            seed=0,
            options=dict(
                uav_position=[0, 0, h], uav_yaw=0.0, ugv_poses=np.column_stack([axle, th])
            ),
        )
        _, rew, _, _, infos = env.step({a: np.zeros(env.action_space(a).shape) for a in env.agents})
        terms = infos["uav"]["reward_terms"]
        assert terms["alive"] == env.config.reward_weights.alive
        assert rew["uav"] == pytest.approx(sum(terms.values()), abs=1e-12)
        rewards[alive] = rew["uav"]
    assert rewards[None] > 0.0
    assert rewards[0.0] <= 0.0
    assert rewards[None] == pytest.approx(rewards[0.0] + RewardWeights().alive, abs=1e-9)


def test_termination_when_ugvs_leave_view():
    env = uavugv_env.parallel_env(num_ugvs=2, lost_timeout_s=0.5)
    env.reset(seed=0, options=dict(uav_position=[0, 0, 2.0], uav_yaw=0.0))
    acts = {"uav": np.array([1.0, 0.0, 0.0]), "ugv_0": np.zeros(2), "ugv_1": np.zeros(2)}
    for t in range(200):  # noqa: B007 (t is read after the loop)
        _, _, term, trunc, _ = env.step(acts)
        if term["uav"]:
            break
    assert term["uav"] and not trunc["uav"] and env.agents == []
    assert t < 120


def test_image_observation_shows_ugvs_and_obstacles():
    obstacle = CircleObstacle(center=(0.8, 0.0), radius=0.3)
    env = uavugv_env.parallel_env(observation_mode="image", num_ugvs=1, obstacles=(obstacle,))
    obs, _ = env.reset(
        seed=0, options=dict(uav_position=[0, 0, 4.0], uav_yaw=0.0, ugv_poses=[[-0.1, 0.0, 0.0]])
    )
    img = obs["uav"]["image"][..., 0]
    assert img.dtype == np.uint8 and img.shape == (84, 84)
    ys, xs = np.nonzero(img == UGV_VALUE)
    assert len(xs) > 0 and abs(xs.mean() - 41.5) < 2 and abs(ys.mean() - 41.5) < 2  # B at origin
    ys, xs = np.nonzero(img == OBSTACLE_VALUE)
    assert len(xs) > 0 and xs.mean() > 55  # to the image right (world +x)


def test_rgb_array_and_record_video(tmp_path):
    pytest.importorskip("pygame")
    pytest.importorskip("moviepy")
    from gymnasium.wrappers import RecordVideo

    env = gym.make("UavUgv-v0", render_mode="rgb_array", num_ugvs=2, max_cycles=20)
    frame = None
    env = RecordVideo(env, str(tmp_path), episode_trigger=lambda e: True, disable_logger=True)
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape[2] == 3 and frame.dtype == np.uint8 and frame.std() > 0
    done = False
    while not done:
        _, _, term, trunc, _ = env.step(env.action_space.sample())
        done = term or trunc
    env.close()
    videos = list(tmp_path.glob("*.mp4"))
    assert videos and videos[0].stat().st_size > 1000


def test_estimated_mode_locks_identities_and_world_streams_match_known_ids():
    """The filter reconstructs the identities from random motion, and the world (truth,
    sensors) evolves exactly as in known_ids mode under the same actions."""
    from uavugv_env.scenarios import SumOfSinesVelocities

    kw = dict(num_ugvs=4, max_cycles=400)
    est = uavugv_env.parallel_env(observation_mode="estimated", **kw)
    known = uavugv_env.parallel_env(observation_mode="known_ids", **kw)
    est.reset(seed=5)
    known.reset(seed=5)
    motion = SumOfSinesVelocities(4, np.random.default_rng(0), speed_mps=0.2)
    acc = []
    for t in range(360):
        u = motion(t / 30.0) / est.config.ugv_speed
        acts = {"uav": np.zeros(3)} | {f"ugv_{k}": u[k] for k in range(4)}
        _, _, _, _, info = est.step(acts)
        known.step(acts)
        acc.append(info["uav"]["metrics"]["id_accuracy"])
        assert np.array_equal(est.state(), known.state())
    m = info["uav"]["metrics"]
    # robots that touch can swap identities for a moment (odometry cannot see a push)
    assert acc[-1] == 1.0 and np.mean(acc[-150:]) >= 0.97
    assert m["localization_rmse_m"] < 0.06
    lay = est.ugv_layout
    parts = lay.unpack(est.core.ugv_observations()[0])
    assert {"est_heading", "confidence", "rel_position"} <= set(parts)
