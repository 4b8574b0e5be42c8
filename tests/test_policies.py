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


# --- estimated identities: in view while identities are found (issue 14, item 1) ---------
from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from uavugv_env.policies import AltitudeGuard, IdentityTrust, PersistentDetections  # noqa: E402
from uavugv_env.scenarios import SmoothRandomVelocities  # noqa: E402
from uavugv_env.sim import CameraConfig  # noqa: E402


def _estimated_episode(seed, scheme, seconds, external, **kw):
    """An estimated-ids episode (N = 4); UGV actions from outside when ``external``."""
    env = uavugv_env.parallel_env(
        num_ugvs=4, observation_mode="estimated", max_cycles=int(seconds * 30), **kw
    )
    obs, _ = env.reset(seed=seed)
    pol = AnalyticPolicy(env, scheme=scheme, seed=seed)
    ext = SmoothRandomVelocities(4, speed_std_mps=0.15, time_constant_s=2.0, k_home=0.2)
    rng = np.random.default_rng(10_000 + seed)
    ext.reset(rng)
    start = env.core.sim.ground.point_positions.copy()
    trace, terminated = [], False
    while env.agents:
        act = pol.act(obs)
        if external:
            v = ext(env.core.sim.ground.point_positions - start, env.config.sim.control_dt_s, rng)
            for k in range(4):
                act[f"ugv_{k}"] = np.clip(v[k] / env.config.ugv_speed, -1, 1).astype(np.float32)
        obs, _, terms, _, infos = env.step(act)
        trace.append(infos["uav"]["metrics"])
        terminated = terminated or terms["uav"]
    return trace, terminated


@pytest.mark.parametrize("scheme", [1, 2])
def test_estimated_mode_keeps_every_ugv_in_view_under_external_motion(scheme):
    """Seed 5 with p_D 0.9, κ 1 and smooth random UGV motion from outside: before the
    identity-free task on persistent raw detections and the altitude guard, the UAV lost a
    robot and the episode ended after 4 s (all in view 0.49)."""
    trace, terminated = _estimated_episode(
        5, scheme, 5.0, external=True, detection_prob=0.9, clutter_rate=1.0
    )
    assert not terminated and len(trace) == 150
    assert np.mean([m["ugvs_in_fov"] == 4 for m in trace]) >= 0.99


@pytest.mark.parametrize(("scheme", "compensate"), [(1, True), (2, True), (2, False)])
def test_the_uav_cancels_ugv_motion_imposed_from_outside(scheme, compensate):
    """Every UGV's action is replaced by the same constant velocity (0.15, 0.05) m/s. The
    policy sees the deviation from its commands in the odometry and the UAV cancels it
    (``ė = −K e`` for the actual motion): the centroid error decays to about a frame's
    motion (< 2 px). Compensating only the commanded velocities, the UAV lagged 9 px
    (Scheme 1) and 16 px (Scheme 2, the UGVs' share of the task never executed)."""
    env = uavugv_env.parallel_env(num_ugvs=4, observation_mode="known_ids", max_cycles=150)
    obs, _ = env.reset(seed=0)
    pol = AnalyticPolicy(env, scheme=scheme, compensate_measured=compensate)
    v_ext = np.array([0.15, 0.05])
    errs, dev_err = [], []
    while env.agents:
        act = pol.act(obs)
        if errs:  # the last frame was moved by v_ext
            sent = np.stack([act[f"ugv_{k}"] * env.config.ugv_speed for k in range(4)])
            dev_err.append(np.abs(pol.observed_deviation - (v_ext - sent)))
        for k in range(4):
            act[f"ugv_{k}"] = (v_ext / env.config.ugv_speed).astype(np.float32)
        obs, _, terms, _, infos = env.step(act)
        errs.append(infos["uav"]["metrics"]["centroid_error_px"])
    assert not any(terms.values())
    assert np.max(dev_err) < 0.06 and np.mean(dev_err) < 0.015  # odometry noise (m/s)
    if compensate:
        assert np.mean(errs[-60:]) < 2.0
    else:  # eq. 18 alone: the UAV lags the motion it was not told about
        assert np.mean(errs[-60:]) > 5.0


def test_estimated_mode_keeps_a_team_driven_apart_from_outside_in_view():
    """Scheme 2 on trusted estimated identities (after 2 s of exploration), every UGV
    driven straight away from the team's centroid by the user at 0.075–0.19 m/s (each its
    own speed, so the filter can tell them apart). The UAV must climb to keep the
    spreading team in view. When it compensated only the commanded UGV velocities, it
    held its share of the task alone while the UGVs never carried out theirs (nor the
    commanded formation, which pulls them in): it lost a robot and the episode ended at
    14.7 s (all in view 0.86). Now it climbs to about 14 m with every UGV in view."""
    env = uavugv_env.parallel_env(num_ugvs=4, observation_mode="estimated", max_cycles=450)
    obs, _ = env.reset(seed=0)
    pol = AnalyticPolicy(env, scheme=2, seed=0, min_explore_s=2.0)
    speed = 0.15 * (0.5 + 0.25 * np.arange(4))
    in_view, trusted, terminated = [], [], False
    while env.agents:
        act = pol.act(obs)
        p = env.core.sim.ground.point_positions
        out = p - p.mean(axis=0)
        v = out / np.linalg.norm(out, axis=1, keepdims=True) * speed[:, None]
        for k in range(4):
            act[f"ugv_{k}"] = np.clip(v[k] / env.config.ugv_speed, -1, 1).astype(np.float32)
        obs, _, terms, _, infos = env.step(act)
        in_view.append(infos["uav"]["metrics"]["ugvs_in_fov"] == 4)
        trusted.append(pol.identities_trusted)
        terminated = terminated or terms["uav"]
    assert not terminated and len(in_view) == 450
    # the identity-based laws were in charge for a good part (while the UAV climbs fast
    # the filter leaves some detections to no identity: trust is then dropped)
    assert np.mean(trusted) > 0.25
    assert np.mean(in_view) >= 0.99


def test_trust_is_lost_while_a_robot_in_view_is_no_identitys_detection():
    """Identities trusted (confidence 1), then identity 0 reports identity 1's detection:
    robot 0's detection, still seen, is no identity's. Each such frame counts as
    confidence 0, so trust goes after 1/3 s (the identity-free task on the raw detections
    then keeps robot 0 in view) and comes back 0.5 s after the identities explain every
    robot again. (Trusting the confidences alone, the policy kept steering robot 0 on
    robot 1's estimate and lost it: issue 14, scheme 1 clean seed 0 at 42 s.)"""
    env = uavugv_env.parallel_env(num_ugvs=4, observation_mode="estimated")
    obs, _ = env.reset(seed=0)
    pol = AnalyticPolicy(env, scheme=1, min_explore_s=0.0)
    lay = env.uav_layout
    good = lay.unpack(obs["uav"])
    assert good["visible"].all() and good["mask"].sum() == 4  # clean start, all in view
    good = {k: v.copy() for k, v in good.items()}
    good["confidence"][:] = 1.0
    bad = {k: v.copy() for k, v in good.items()}
    bad["features"][0] = bad["features"][1]

    def run(values, steps):
        out = []
        for _ in range(steps):
            pol.act({**obs, "uav": lay.pack(values)})
            out.append((pol.identities_trusted, pol.unexplained))
        return out

    assert run(good, 15)[-1] == (True, 0)  # gained after 0.5 s
    lost = run(bad, 10)
    assert [u for _, u in lost] == [1] * 10
    assert [t for t, _ in lost] == [True] * 9 + [False]  # lost after 1/3 s
    back = run(good, 15)
    assert [t for t, _ in back] == [False] * 14 + [True]


def test_trust_is_lost_when_the_unexplained_robot_is_seen_only_now_and_then():
    """As above, but robot 0 is missed in every third frame, so the evidence against the
    identities comes and goes: frames with its detection unexplained, then a frame
    without it (nothing to explain). Trust must still go, after 10 such frames within
    the last 20 (here the 14th frame). With 10 low frames required in a row, one miss
    restarted the count and trust was never lost: issue 14, scheme 1, p_D 0.9, κ 1,
    policy motion, seed 40 steered a robot on another's estimate (the separation term
    driving the two identities on one robot apart at 0.58 m/s) until it left the image
    at 38 s and the episode ended."""
    env = uavugv_env.parallel_env(num_ugvs=4, observation_mode="estimated")
    obs, _ = env.reset(seed=0)
    pol = AnalyticPolicy(env, scheme=1, min_explore_s=0.0)
    lay = env.uav_layout
    good = {k: v.copy() for k, v in lay.unpack(obs["uav"]).items()}
    assert good["visible"].all() and good["mask"].sum() == 4
    good["confidence"][:] = 1.0
    bad = {k: v.copy() for k, v in good.items()}
    bad["features"][0] = bad["features"][1]  # identity 0 holds robot 1's detection
    missed = {k: v.copy() for k, v in bad.items()}  # ... and robot 0 is not detected
    slot = np.argmin(np.abs(good["detections"] - good["features"][0]).sum(axis=1))
    missed["mask"][slot] = 0.0
    missed["detections"][slot] = 0.0

    def step(values):
        pol.act({**obs, "uav": lay.pack(values)})
        return pol.identities_trusted, pol.unexplained

    for _ in range(15):
        assert step(good)[1] == 0
    assert pol.identities_trusted
    got = [step((bad, bad, missed)[i % 3]) for i in range(18)]
    assert [u for _, u in got] == [1, 1, 0] * 6
    trusted = [t for t, _ in got]
    assert trusted[:13] == [True] * 13 and not any(trusted[13:])


@pytest.mark.slow
def test_estimated_mode_keeps_every_ugv_in_view_with_identities_lost_now_and_then():
    """issue 14, scheme 1, p_D 0.9, κ 1, the UGVs moved by the policy, seed 40: from 35 s
    two identities share one robot on and off (the unexplained-detection evidence in
    ~70 % of the frames). Counting only low frames in a row, trust was kept, a robot was
    driven out of the image at 38 s and the episode ended at 40 s (all in view 0.949)."""
    trace, terminated = _estimated_episode(
        40, 1, 40.0, external=False, detection_prob=0.9, clutter_rate=1.0
    )
    assert not terminated and len(trace) == 1200
    assert np.mean([m["ugvs_in_fov"] == 4 for m in trace]) >= 0.99


def test_estimated_observation_has_the_raw_detections():
    env = uavugv_env.parallel_env(num_ugvs=3, observation_mode="estimated", clutter_rate=2.0)
    obs, _ = env.reset(seed=3)
    uav = env.uav_layout.unpack(obs["uav"])
    det = env.core.det_features
    m = min(det.shape[0], env.config.num_slots)
    assert uav["mask"].sum() == m
    np.testing.assert_allclose(
        uav["detections"][:m], det[:m] * env.core.f / env.core.half_size, rtol=1e-6, atol=1e-6
    )


def test_identity_trust_gains_loses_and_regains():
    trust = IdentityTrust(0.9, 0.5, min_explore_steps=5, gain_steps=3, lose_steps=2)
    seq = [1.0] * 7 + [0.4, 0.95, 0.4, 0.4, 0.95, 0.95, 0.95, 0.95]
    got = [trust.update(np.array([1.0, c])) for c in seq]
    # confident from step 1, but not before 5 steps of exploration; lost after two low
    # steps in a row (one is not enough), regained after three confident steps
    want = [False] * 4 + [True] * 3 + [True, True, True, False] + [False, False, True, True]
    assert got == want
    assert trust.switches == 3
    trust.reset()
    assert not trust.trusted and trust.switches == 0
    assert IdentityTrust(trusted=True).update(np.zeros(3))  # known ids: always


def test_identity_trust_counts_low_steps_within_a_window():
    trust = IdentityTrust(0.9, 0.5, gain_steps=2, lose_steps=3, lose_window=5)
    # gained at step 2; lows at 3, 5, 7 are 3 within 5 steps: lost at step 7
    seq = [1.0, 1.0, 0.1, 1.0, 0.1, 1.0, 0.1, 1.0]
    got = [trust.update(np.array([c])) for c in seq]
    assert got == [False, True, True, True, True, True, False, False]
    # lows spread wider than the window never add up
    trust = IdentityTrust(0.9, 0.5, gain_steps=1, lose_steps=3, lose_window=5)
    assert all(trust.update(np.array([c])) for c in [1.0] + [0.1, 1.0, 1.0] * 10)
    # lows from before trust was gained are forgotten: regained, then 2 lows are not 3
    trust = IdentityTrust(0.9, 0.5, gain_steps=1, lose_steps=3, lose_window=5)
    seq = [1.0, 0.1, 0.1, 0.1, 1.0, 0.1, 0.1, 1.0]
    got = [trust.update(np.array([c])) for c in seq]
    assert got == [True, True, True, False, True, True, True, True]


def test_identity_trust_rejects_inconsistent_thresholds():
    with pytest.raises(ValueError, match="lose_confidence"):
        IdentityTrust(gain_confidence=0.5, lose_confidence=0.8)
    with pytest.raises(ValueError, match="lose_window=2"):
        IdentityTrust(lose_steps=3, lose_window=2)


def _guard(**kw):
    return AltitudeGuard(4, CameraConfig(), max_height_m=20.0, **kw)


def _centre_features(k, spread=0.1):
    return np.array([[spread * np.cos(a), spread * np.sin(a)] for a in np.arange(k)])


def test_altitude_guard_no_descent_on_an_incomplete_or_collapsed_set():
    g = _guard()
    down = np.array([0.1, -0.2, -0.8])
    full = _centre_features(4)
    # the whole team seen and used, far from the border: descent allowed but capped
    np.testing.assert_allclose(g(down, full, 4, 4.0), [0.1, -0.2, -g.max_descent])
    # a robot missed, or the task used fewer features (e.g. two tracks merged): no descent
    assert g(down, full[:3], 3, 4.0)[2] == 0.0
    assert g(down, full, 3, 4.0)[2] == 0.0
    # horizontal command untouched
    np.testing.assert_allclose(g(down, full[:3], 3, 4.0)[:2], down[:2])


def test_altitude_guard_climbs_near_the_border_and_searches_for_a_lost_robot():
    g = _guard()
    cam = CameraConfig()
    edge = _centre_features(4)
    edge[0] = [(cam.width_px - 6.0 - cam.principal_point_px[0]) / cam.focal_px, 0.0]  # 6 px
    out = g(np.array([0.0, 0.0, -0.5]), edge, 4, 4.0)
    assert out[2] == pytest.approx(g.climb_speed * (g.margin - 6.0) / g.margin)
    # near the ceiling it never forces a climb, nor lets the task climb
    assert _guard()(np.array([0.0, 0.0, -0.5]), edge, 4, 19.0)[2] == 0.0
    assert _guard()(np.array([0.0, 0.0, 0.7]), _centre_features(4), 4, 19.0)[2] == 0.0
    g.reset()
    three = _centre_features(3)
    zs = [g(np.zeros(3), three, 3, 4.0)[2] for _ in range(g.lost_steps + 1)]
    assert all(z == 0.0 for z in zs[: g.lost_steps - 1]) and zs[-1] == g.search_speed


@settings(max_examples=60, deadline=None)
@given(
    vz=st.floats(-5, 5),
    k=st.integers(0, 6),
    n_used=st.integers(0, 6),
    h=st.floats(0.6, 25.0),
    scale=st.floats(0.0, 0.6),
)
def test_altitude_guard_never_descends_faster_than_the_command_or_the_cap(vz, k, n_used, h, scale):
    g = _guard()
    out = g(np.array([0.0, 0.0, vz]), _centre_features(k, scale), n_used, h)[2]
    assert out >= -g.max_descent - 1e-12 and out >= min(vz, 0.0)
    if (k < 4 or n_used < 4) and h < g.max_height - g.ceiling_margin:
        assert out >= 0.0
    if h >= g.max_height - g.ceiling_margin:
        assert out <= 0.0


def test_persistent_detections_keep_robots_and_drop_clutter():
    rng = np.random.default_rng(0)
    f = 272.94
    pd = PersistentDetections(f)
    robots = rng.uniform(-0.4, 0.4, (4, 2))
    kept_robots = kept_clutter = clutter_total = 0
    for t in range(300):
        robots = robots + rng.normal(0, 1.0 / f, robots.shape)  # ~1 px per frame
        seen = robots[rng.random(4) < 0.9]
        clutter = rng.uniform([-160 / f, -120 / f], [160 / f, 120 / f], (rng.poisson(1.0), 2))
        out = pd(np.concatenate([seen, clutter]))
        if t == 0:
            continue
        is_robot = np.array([np.min(np.linalg.norm(robots - o, axis=1)) < 1e-12 for o in out])
        kept_robots += is_robot.sum()
        kept_clutter += (~is_robot).sum()
        clutter_total += clutter.shape[0]
    assert kept_robots >= 0.98 * 0.9 * 4 * 299  # a robot is dropped only after 2 misses
    assert kept_clutter <= 0.05 * clutter_total


def test_continue_from_hands_over_the_recent_detections():
    env = uavugv_env.parallel_env(num_ugvs=3, observation_mode="estimated", clutter_rate=1.0)
    obs, _ = env.reset(seed=2)
    first, second = AnalyticPolicy(env), AnalyticPolicy(env, min_confidence=0.0)
    for _ in range(3):
        obs, *_ = env.step(first.act(obs))
    second.continue_from(first)
    assert len(second.persistent._past) == first.persistent.memory
    for a, b in zip(second.persistent._past, first.persistent._past, strict=True):
        np.testing.assert_array_equal(a, b)
    # the handed-over memory filters the next frame exactly as the first policy would
    raw = np.array([[0.0, 0.0], *first.persistent._past[0][:1]])
    np.testing.assert_array_equal(second.persistent(raw), first.persistent(raw))
