"""The DeepSets extractor is invariant to the detection slots' order and ignores empty slots."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

import uavugv_env  # noqa: F401
from uavugv_env.envs import UavUgvParallelEnv
from uavugv_env.rl.extractors import SetExtractor, set_extractor_kwargs
from uavugv_env.rl.shared import ugv_space


@pytest.fixture(scope="module")
def setup():
    torch.manual_seed(0)
    env = gym.make("UavUgv-v0", observation_mode="anonymous", num_ugvs=3, clutter_rate=1.0)
    obs = []
    o, _ = env.reset(seed=0)
    for _ in range(20):
        obs.append(o)
        o, *_ = env.step(env.action_space.sample() * 0)
    ext = SetExtractor(env.observation_space, **set_extractor_kwargs(env)).double()
    return env, np.stack(obs), ext


def parts(env):
    base = env.unwrapped
    lay, off = base.par.uav_layout, base.obs_slices["uav"].start
    det = lay.slices["detections"]
    mask = lay.slices["mask"]
    return slice(off + det.start, off + det.stop), slice(off + mask.start, off + mask.stop)


def features(ext, obs):
    with torch.no_grad():
        return ext(torch.as_tensor(obs, dtype=torch.float64)).numpy()


def test_output_shape_and_sets_have_valid_and_empty_slots(setup):
    env, obs, ext = setup
    assert features(ext, obs).shape == (len(obs), 128)
    _, m = parts(env)
    counts = obs[:, m].sum(axis=1)
    assert (counts > 0).all() and (counts < obs[:, m].shape[1]).any()


def test_invariant_to_slot_permutation(setup):
    env, obs, ext = setup
    d, m = parts(env)
    rng = np.random.default_rng(1)
    ref = features(ext, obs)
    n_slots = m.stop - m.start
    for _ in range(5):
        perm = rng.permutation(n_slots)
        p = obs.copy()
        p[:, d] = obs[:, d].reshape(len(obs), n_slots, 2)[:, perm].reshape(len(obs), -1)
        p[:, m] = obs[:, m][:, perm]
        np.testing.assert_allclose(features(ext, p), ref, atol=1e-6, rtol=0)


def test_invariant_to_permuting_only_the_valid_slots(setup):
    env, obs, ext = setup
    d, m = parts(env)
    rng = np.random.default_rng(2)
    ref = features(ext, obs)
    p = obs.copy()
    for i in range(len(obs)):
        valid = np.flatnonzero(obs[i, m] > 0.5)
        slots = p[i, d].reshape(-1, 2)
        slots[valid] = slots[rng.permutation(valid)]
        p[i, d] = slots.ravel()
    np.testing.assert_allclose(features(ext, p), ref, atol=1e-6, rtol=0)


def test_empty_slots_do_not_matter(setup):
    env, obs, ext = setup
    d, m = parts(env)
    rng = np.random.default_rng(3)
    ref = features(ext, obs)
    p = obs.copy()
    slots = p[:, d].reshape(len(obs), -1, 2)
    empty = p[:, m] < 0.5
    slots[empty] = rng.uniform(-1.5, 1.5, (int(empty.sum()), 2))
    p[:, d] = slots.reshape(len(obs), -1)
    np.testing.assert_allclose(features(ext, p), ref, atol=1e-6, rtol=0)


def test_no_detection_at_all_is_finite(setup):
    env, obs, ext = setup
    d, m = parts(env)
    p = obs.copy()
    p[:, m] = 0.0
    assert np.isfinite(features(ext, p)).all()


def test_ugv_copies_of_the_detections_are_dropped(setup):
    env, obs, ext = setup
    base = env.unwrapped
    lay = base.par.ugv_layout
    p = obs.copy()
    for agent in base.par.possible_agents[1:]:
        off = base.obs_slices[agent].start
        s = lay.slices["detections"]
        p[:, off + s.start : off + s.stop] = 0.7
    np.testing.assert_allclose(features(ext, p), features(ext, obs), atol=1e-12)
    # … while the UAV's own detections do matter.
    d, _ = parts(env)
    q = obs.copy()
    q[:, d] += 0.1
    assert not np.allclose(features(ext, q), features(ext, obs))


def test_shared_ugv_layout_with_agent_id():
    par = UavUgvParallelEnv(observation_mode="anonymous", num_ugvs=2)
    space = ugv_space(par, agent_id=True)
    ext = SetExtractor(space, **set_extractor_kwargs(None, layout=par.ugv_layout))
    x = torch.as_tensor(np.stack([space.sample() for _ in range(4)]))
    assert ext(x).shape == (4, 128)


def test_known_ids_has_no_set():
    env = gym.make("UavUgv-v0", observation_mode="known_ids", num_ugvs=2)
    with pytest.raises(ValueError, match="detections"):
        set_extractor_kwargs(env)


def test_sb3_ppo_accepts_the_extractor():
    from stable_baselines3 import PPO

    env = gym.make("UavUgv-v0", observation_mode="anonymous", num_ugvs=2, max_cycles=20)
    model = PPO(
        "MlpPolicy",
        env,
        n_steps=32,
        batch_size=32,
        n_epochs=1,
        device="cpu",
        policy_kwargs={
            "features_extractor_class": SetExtractor,
            "features_extractor_kwargs": set_extractor_kwargs(env),
        },
    )
    model.learn(32)
    obs, _ = env.reset(seed=0)
    action, _ = model.predict(obs, deterministic=True)
    assert action.shape == (7,)


def test_small_image_extractor_in_ppo_is_small():
    """image mode with SmallImageExtractor: PPO builds, predicts, and stays far smaller
    than SB3's NatureCNN default (parameters, not just features_dim)."""
    from stable_baselines3 import PPO

    from uavugv_env.rl.extractors import SmallImageExtractor

    env = gym.make("UavUgv-v0", observation_mode="image", num_ugvs=2, max_cycles=20)
    kw = {"features_extractor_class": SmallImageExtractor, "features_extractor_kwargs": {}}
    small = PPO("MultiInputPolicy", env, n_steps=16, batch_size=16, policy_kwargs=kw, seed=0)
    nature = PPO("MultiInputPolicy", env, n_steps=16, batch_size=16, seed=0)
    vector_dim = env.observation_space["vector"].shape[0]
    assert small.policy.features_extractor.features_dim == 64 + vector_dim
    obs, _ = env.reset(seed=0)
    action, _ = small.predict(obs, deterministic=True)
    assert action.shape == env.action_space.shape and np.all(np.isfinite(action))

    def count(m):
        return sum(p.numel() for p in m.policy.parameters())

    assert count(small) < 0.25 * count(nature)


@pytest.mark.parametrize("mode", ["known_ids", "anonymous"])
def test_world_task_points_from_the_team_to_the_uav(mode):
    """−e_W (WorldTask) is the ground direction from the UAV to the UGVs' centroid."""
    from uavugv_env.rl.extractors import WorldTask, world_task_kwargs

    env = gym.make("UavUgv-v0", observation_mode=mode, pixel_noise_var_px2=0.0, clutter_rate=0.0)
    world = WorldTask(**world_task_kwargs(env))
    for seed in range(5):
        obs, _ = env.reset(seed=seed)
        sim = env.unwrapped.par.core.sim
        d = sim.ground.point_positions.mean(axis=0)[:2] - sim.uav.position[:2]
        w = world(torch.as_tensor(obs[None]))[0].numpy()
        cos = float(-w @ d / (np.linalg.norm(w) * np.linalg.norm(d)))
        assert cos > 0.99


def test_set_extractor_with_world_task_stays_invariant(setup):
    from uavugv_env.rl.extractors import world_task_kwargs

    env, obs, _ = setup
    torch.manual_seed(0)
    kw = {**set_extractor_kwargs(env), "world_task": world_task_kwargs(env)}
    ext = SetExtractor(env.observation_space, **kw).double()
    base = env.unwrapped
    lay, off = base.par.uav_layout, base.obs_slices["uav"].start
    d, m = lay.slices["detections"], lay.slices["mask"]
    perm = np.random.default_rng(1).permutation(m.stop - m.start)
    p = obs.copy()
    p[:, off + d.start : off + d.stop] = (
        obs[:, off + d.start : off + d.stop].reshape(len(obs), -1, 2)[:, perm].reshape(len(obs), -1)
    )
    p[:, off + m.start : off + m.stop] = obs[:, off + m.start : off + m.stop][:, perm]
    with torch.no_grad():
        a = ext(torch.as_tensor(obs, dtype=torch.float64))
        b = ext(torch.as_tensor(p, dtype=torch.float64))
    assert torch.allclose(a, b, atol=1e-10)


@settings(max_examples=60, deadline=None)
@given(
    b=st.integers(1, 4),
    m=st.integers(1, 6),
    h=st.integers(1, 5),
    seed=st.integers(0, 2**31 - 1),
)
def test_masked_pool_matches_a_readable_reference(b, m, h, seed):
    """``masked_pool`` (the product form for h ≥ 0) against the definition, row by row:
    the mean and the max over the filled slots only (0 without one), the fill fraction."""
    from uavugv_env.rl.sets import masked_pool

    rng = np.random.default_rng(seed)
    emb = np.maximum(rng.normal(size=(b, m, h)), 0.0)  # ReLU outputs
    mask = rng.integers(0, 2, (b, m)).astype(float)
    got = masked_pool(torch.from_numpy(emb), torch.from_numpy(mask)).numpy()
    for i in range(b):
        filled = emb[i][mask[i] > 0]
        mean = filled.mean(0) if len(filled) else np.zeros(h)
        mx = filled.max(0) if len(filled) else np.zeros(h)
        ref = np.concatenate([mean, mx, [mask[i].sum() / m]])
        np.testing.assert_allclose(got[i], ref, rtol=1e-12, atol=1e-12)


def test_the_set_pooling_imports_without_stable_baselines3():
    """``uavugv_env.rl.sets`` (what train_fast.py's set network uses) is torch only: the
    package imports the SB3 extractors on first use of their names."""
    import subprocess
    import sys

    code = (
        "import sys, uavugv_env.rl.sets; assert 'stable_baselines3' not in sys.modules; "
        "import uavugv_env.rl as r; r.SetExtractor; assert 'stable_baselines3' in sys.modules"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)
