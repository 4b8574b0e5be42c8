"""The analytic reference policy: it keeps every UGV in view and drives the errors down."""

import gymnasium as gym
import numpy as np
import pytest

import uavugv_env
from uavugv_env.policies import AnalyticPolicy, RandomPolicy
from uavugv_env.sim import SimConfig, UAVConfig


def _run(mode, scheme, n, seed, steps=300, **kw):
    env = uavugv_env.parallel_env(num_ugvs=n, observation_mode=mode, max_cycles=steps, **kw)
    policy = AnalyticPolicy(env, scheme=scheme)
    obs, infos = env.reset(seed=seed)
    first = infos["uav"]["metrics"]
    trace = []
    while env.agents:
        obs, _, terms, _, infos = env.step(policy.act(obs))
        trace.append(infos["uav"]["metrics"])
    return first, trace, any(terms.values())


CASES = [
    (mode, scheme, n, seed)
    for mode, schemes in (("known_ids", (1, 2)), ("anonymous", (1,)))
    for scheme in schemes
    for n in (2, 4, 8)
    for seed in (0, 1)
]


@pytest.mark.parametrize(("mode", "scheme", "n", "seed"), CASES)
def test_analytic_policy_keeps_view_and_converges(mode, scheme, n, seed):
    first, trace, terminated = _run(mode, scheme, n, seed)
    assert not terminated and len(trace) == 300
    assert all(m["ugvs_in_fov"] == n for m in trace), "a UGV left the image"
    last = trace[-1]
    # pixel noise is 10 px² per axis: the centroid of n detections settles within a few px
    assert last["centroid_error_px"] < 4.0
    assert last["centroid_error_px"] < max(first["centroid_error_px"], 4.0)
    assert last["variance_error_px2"] < 0.25 * first["variance_error_px2"] + 60.0


def test_formation_converges_with_known_ids():
    first, trace, _ = _run("known_ids", 1, 4, 3, steps=600)
    assert trace[-1]["formation_error_m2"] < 0.1 * first["formation_error_m2"] + 0.02


def test_policy_reads_only_observations():
    """Two envs in the same true state but with different observations (one with its
    detections swapped for another env's) give different actions: the policy acts on the
    observations, not on the simulator."""
    env = uavugv_env.parallel_env(num_ugvs=3)
    obs, _ = env.reset(seed=0)
    policy = AnalyticPolicy(env, scheme=1)
    a1 = policy.act(obs)
    other = uavugv_env.parallel_env(num_ugvs=3)
    obs2, _ = other.reset(seed=5)
    a2 = policy.act(obs2)  # same env object behind the policy, other observations
    assert not np.allclose(a1["uav"], a2["uav"])
    again = AnalyticPolicy(env, scheme=1).act(obs2)
    np.testing.assert_array_equal(a2["uav"], again["uav"])


def test_predict_matches_act_on_gym_env():
    genv = gym.make("UavUgv-v0", num_ugvs=3)
    obs, _ = genv.reset(seed=2)
    policy = AnalyticPolicy(genv, scheme=1)
    action, state = policy.predict(obs)
    assert state is None and action.shape == genv.action_space.shape
    assert genv.action_space.contains(action)
    batch, _ = policy.predict(np.stack([obs, obs]))
    assert batch.shape == (2, *genv.action_space.shape)
    np.testing.assert_array_equal(batch[0], action)
    par_obs = {a: obs[genv.unwrapped.obs_slices[a]] for a in genv.unwrapped.agents}
    acts = AnalyticPolicy(genv.unwrapped.par, scheme=1).act(par_obs)
    np.testing.assert_allclose(np.concatenate([acts[a] for a in genv.unwrapped.agents]), action)


def test_image_mode_raises_clear_error():
    env = uavugv_env.parallel_env(observation_mode="image")
    with pytest.raises(ValueError, match="image"):
        AnalyticPolicy(env)


def test_random_policy_is_seeded_and_in_space():
    env = uavugv_env.parallel_env(num_ugvs=2)
    obs, _ = env.reset(seed=0)
    a = RandomPolicy(env, seed=3).act(obs)
    b = RandomPolicy(env, seed=3).act(obs)
    for agent in a:
        assert env.action_space(agent).contains(a[agent])
        np.testing.assert_array_equal(a[agent], b[agent])


def test_level_features_stabilize_the_quadrotor():
    """With the quadrotor, servoing in the virtual level camera converges (the tilted
    features alone make the loop oscillate)."""
    from uavugv_env.sim import QuadrotorConfig, SimConfig, UAVConfig

    calm = QuadrotorConfig(gust_std_xy_mps=0.0, gust_std_z_mps=0.0)
    sim = SimConfig(num_ugvs=4, uav=UAVConfig(model="quadrotor", quadrotor=calm))
    env = uavugv_env.parallel_env(sim=sim, max_cycles=450)
    policy = AnalyticPolicy(env, scheme=1)
    assert policy.level_features  # the default for the quadrotor
    obs, _ = env.reset(seed=0)
    trace = []
    while env.agents:
        obs, _, _, _, infos = env.step(policy.act(obs))
        trace.append(infos["uav"]["metrics"])
    assert len(trace) == 450
    assert np.mean([m["centroid_error_px"] for m in trace[-150:]]) < 5.0
    assert all(m["ugvs_in_fov"] == 4 for m in trace[-300:])


def test_attitude_filter_estimates_the_quadrotor_tilt_and_can_be_handed_over():
    """The complementary filter (default α = 0.995, started as a running mean) estimates
    roll and pitch to ≈ 0.1–0.2° rms from the 2.24°-noise IMU and the gyro; a second policy
    on the same vehicle continues from it instead of restarting."""
    sim = SimConfig(num_ugvs=4, uav=UAVConfig(model="quadrotor"))  # default gusts
    # random_yaw=True: the start these figures were measured on (before yaw 0 was the default)
    env = uavugv_env.parallel_env(sim=sim, max_cycles=600, random_yaw=True)
    policy = AnalyticPolicy(env, scheme=1)
    obs, _ = env.reset(seed=1)
    errs = []
    while env.agents:
        actions = policy.act(obs)
        errs.append(policy.tilt_estimate_rad - env.core.sim.uav.attitude[:2])
        obs, _, _, _, _ = env.step(actions)
    rms = np.degrees(np.sqrt(np.mean(np.square(errs[150:]), axis=0)))
    assert np.all(rms < 0.3), rms  # measured 0.10–0.22° (seeds 0–2)
    other = AnalyticPolicy(env, scheme=2)
    assert other.tilt_estimate_rad is None
    other.continue_from(policy)
    np.testing.assert_array_equal(other.tilt_estimate_rad, policy.tilt_estimate_rad)
