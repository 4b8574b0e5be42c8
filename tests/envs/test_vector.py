"""The batched vector env against Gymnasium's SyncVectorEnv of single envs, autoreset, seeding."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode, SyncVectorEnv

import uavugv_env  # noqa: F401  (registers UavUgv-v0)
from uavugv_env.envs.vector import UavUgvVectorEnv
from uavugv_env.sim import CircleObstacle, PolygonObstacle, UAVConfig

OBSTACLES = (
    PolygonObstacle(((1.0, 1.0), (2.0, 1.0), (2.0, 2.0))),
    CircleObstacle((-1.5, 0.5), 0.3),
)


def _kwargs(mode: str, **extra) -> dict:
    kw = dict(
        num_ugvs=4,
        observation_mode=mode,
        clutter_rate=0.5,
        detection_prob=0.95,
        max_cycles=60,
        num_random_obstacles=2,
        obstacles=OBSTACLES,
    )
    kw.update(extra)
    return kw


def _actions(rng, b: int, dim: int) -> np.ndarray:
    a = rng.uniform(-1.0, 1.0, (b, dim)).astype(np.float32)
    a[:, :3] *= 0.3  # the UAV wanders slowly, so episodes end both ways
    return a


def _equal_obs(x, y) -> None:
    if isinstance(y, dict):
        assert set(x) == set(y)
        for k in y:
            np.testing.assert_array_equal(x[k], y[k], err_msg=k)
    else:
        np.testing.assert_array_equal(x, y)


CONFIGS = {
    "known_ids": dict(),
    "anonymous": dict(),
    "estimated": dict(max_cycles=40),
    "image": dict(image_shape=(40, 48)),
    "quadrotor": dict(uav=UAVConfig(model="quadrotor"), max_cycles=30),
    "drift": dict(uav=UAVConfig(drift_tilt_std_rad=0.05)),
    "kinematic_ground": dict(ground_backend="kinematic"),
}


@pytest.mark.parametrize("case", list(CONFIGS))
@pytest.mark.parametrize("autoreset", ["NextStep", "SameStep"])
def test_vector_env_equals_independent_single_envs(case, autoreset):
    """Same seeds, same actions: world i of the batched env is, bit for bit, the single
    env's run (one core: the single env is the same core at B = 1), in every mode and
    configuration, across autoresets."""
    b = 3
    mode = case if case in ("known_ids", "anonymous", "estimated", "image") else "anonymous"
    kw = _kwargs(mode, **CONFIGS[case])
    steps = 300 if case in ("known_ids", "anonymous", "drift", "kinematic_ground") else 90
    vec = gym.make_vec(
        "UavUgv-v0",
        num_envs=b,
        vectorization_mode="vector_entry_point",
        autoreset_mode=autoreset,
        noise="per_env",
        **kw,
    )
    ref = SyncVectorEnv(
        [lambda: gym.make("UavUgv-v0", **kw) for _ in range(b)], autoreset_mode=autoreset
    )
    o1, i1 = vec.reset(seed=[3, 9, 11])
    o2, i2 = ref.reset(seed=[3, 9, 11])
    _equal_obs(o1, o2)
    rng = np.random.default_rng(0)
    ends = 0
    for _ in range(steps):
        a = _actions(rng, b, vec.single_action_space.shape[0])
        o1, r1, te1, tr1, i1 = vec.step(a)
        o2, r2, te2, tr2, i2 = ref.step(a)
        _equal_obs(o1, o2)
        np.testing.assert_array_equal(r1, r2)
        np.testing.assert_array_equal(te1, te2)
        np.testing.assert_array_equal(tr1, tr2)
        for k, v in i2["metrics"].items():
            np.testing.assert_array_equal(i1["metrics"][k], v, err_msg=k)
        for k, v in i2["reward_terms"].items():
            np.testing.assert_array_equal(i1["reward_terms"][k], v, err_msg=k)
        if "final_obs" in i2:
            np.testing.assert_array_equal(i1["_final_obs"], i2["_final_obs"])
            for w in np.flatnonzero(i2["_final_obs"]):
                _equal_obs(i1["final_obs"][w], i2["final_obs"][w])
            fm1, fm2 = i1["final_info"]["metrics"], i2["final_info"]["metrics"]
            for w in np.flatnonzero(i2["_final_obs"]):
                assert fm1["formation_error_m2"][w] == fm2["formation_error_m2"][w]
        ends += int(te1.sum() + tr1.sum())
    assert ends >= (6 if steps == 300 else 2)  # the comparison went through autoresets


def test_spaces_and_metadata_match_the_single_env():
    vec = gym.make_vec("UavUgv-v0", num_envs=5, vectorization_mode="vector_entry_point", num_ugvs=3)
    single = gym.make("UavUgv-v0", num_ugvs=3)
    assert isinstance(vec, UavUgvVectorEnv)
    assert vec.single_observation_space == single.observation_space
    assert vec.single_action_space == single.action_space
    assert vec.observation_space.shape == (5, *single.observation_space.shape)
    assert vec.metadata["autoreset_mode"] is AutoresetMode.NEXT_STEP
    obs, infos = vec.reset(seed=1)
    assert vec.observation_space.contains(obs)
    assert infos["_metrics"].all() and infos["metrics"]["ugvs_in_fov"].dtype.kind == "i"


def test_next_step_autoreset_returns_the_first_observation_with_zero_reward():
    vec = UavUgvVectorEnv(2, max_cycles=5, num_ugvs=2)
    twin = UavUgvVectorEnv(2, max_cycles=5, num_ugvs=2)
    vec.reset(seed=0)
    twin.reset(seed=0)
    zero = np.zeros((2, 7), np.float32)
    for _ in range(4):
        vec.step(zero)
    _, _, term, trunc, _ = vec.step(zero)
    assert trunc.all() and not term.any()
    obs, rew, term, trunc, infos = vec.step(zero)  # the autoreset step
    np.testing.assert_array_equal(rew, 0.0)
    assert not term.any() and not trunc.any()
    assert (vec.core.steps == 0).all()
    assert infos["metrics"]["collisions"].tolist() == [0, 0]
    # The worlds restarted from their own generators: not their first start again.
    first, _ = twin.reset(seed=0)
    assert not np.allclose(obs, first)


def test_disabled_autoreset_needs_a_masked_reset_that_touches_only_masked_worlds():
    vec = UavUgvVectorEnv(3, max_cycles=3, num_ugvs=2, autoreset_mode="Disabled")
    assert vec.metadata["autoreset_mode"] is AutoresetMode.DISABLED
    vec.reset(seed=4)
    zero = np.zeros((3, 7), np.float32)
    for _ in range(3):
        obs, _, _, trunc, _ = vec.step(zero)
    assert trunc.all()
    with pytest.raises(RuntimeError, match="reset_mask"):
        vec.step(zero)
    mask = np.array([True, False, True])
    new, infos = vec.reset(options={"reset_mask": mask})
    np.testing.assert_array_equal(new[1], obs[1])
    assert not np.allclose(new[0], obs[0])
    np.testing.assert_array_equal(infos["_metrics"], mask)
    assert vec.core.steps.tolist() == [0, 3, 0]
    with pytest.raises(RuntimeError, match="reset_mask"):
        vec.step(zero)  # world 1 has still ended
    vec.reset(options={"reset_mask": ~mask})
    vec.step(zero)
    assert vec.core.steps.tolist() == [1, 1, 1]


@pytest.mark.parametrize("noise", ["per_env", "batched"])
def test_same_seed_and_actions_give_bit_identical_rollouts(noise):
    def run(seed):
        vec = UavUgvVectorEnv(
            4, noise=noise, observation_mode="anonymous", clutter_rate=1.0, max_cycles=40
        )
        out = [vec.reset(seed=seed)[0]]
        rng = np.random.default_rng(1)
        for _ in range(100):
            obs, rew, *_ = vec.step(_actions(rng, 4, vec.single_action_space.shape[0]))
            out += [obs, rew]
        return out

    a, b, c = run(7), run(7), run(8)
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    assert not all(np.array_equal(x, y) for x, y in zip(a, c, strict=True))


def test_per_env_seeding_world_i_is_the_run_of_seed_plus_i():
    kw = dict(num_ugvs=3, observation_mode="anonymous", clutter_rate=0.5)
    vec = UavUgvVectorEnv(3, **kw)
    alone = UavUgvVectorEnv(1, **kw)
    obs, _ = vec.reset(seed=20)
    one, _ = alone.reset(seed=22)
    np.testing.assert_array_equal(obs[2], one[0])
    a = np.full((3, 9), 0.2, np.float32)
    for _ in range(20):
        obs, *_ = vec.step(a)
        one, *_ = alone.step(a[2:])
    np.testing.assert_array_equal(obs[2], one[0])


def test_batched_noise_has_the_detector_statistics():
    """With one generator for the batch, detections still follow p_D and the clutter rate."""
    p_d, lam, n = 0.8, 1.5, 4
    vec = UavUgvVectorEnv(
        512,
        noise="batched",
        observation_mode="anonymous",
        detection_prob=p_d,
        clutter_rate=lam,
        num_ugvs=n,
    )
    obs, _ = vec.reset(seed=0)
    mask = vec.uav_layout.unpack(obs)["mask"]
    in_view = vec.metrics["ugvs_in_fov"]
    assert (in_view == n).all()
    # E[detections] = p_D N + λ (slots M = N + 4 rarely overflow at these rates).
    mean = mask.sum(axis=1).mean()
    sd = np.sqrt(n * p_d * (1 - p_d) + lam) / np.sqrt(512)
    assert abs(mean - (p_d * n + lam)) < 4 * sd


def test_bad_actions_name_the_entry_and_leave_every_world_untouched():
    vec = UavUgvVectorEnv(2, num_ugvs=2)
    twin = UavUgvVectorEnv(2, num_ugvs=2)
    vec.reset(seed=3)
    twin.reset(seed=3)
    bad = np.zeros((2, 7), np.float32)
    bad[1, 4] = np.nan
    with pytest.raises(ValueError, match=r"actions\[1, 4\]"):
        vec.step(bad)
    with pytest.raises(ValueError, match="shape"):
        vec.step(np.zeros((3, 7)))
    a = np.full((2, 7), 0.5, np.float32)
    np.testing.assert_array_equal(vec.step(a)[0], twin.step(a)[0])


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        (dict(num_envs=0), "num_envs=0"),
        (dict(autoreset_mode="Sometimes"), "autoreset_mode='Sometimes'"),
        (dict(noise="loud"), "noise='loud'"),
        (dict(render_mode="human"), "render_mode='human'"),
    ],
)
def test_unsupported_configurations_raise_clear_errors(kwargs, match):
    kwargs = {"num_envs": 2, **kwargs}
    with pytest.raises(ValueError, match=match):
        UavUgvVectorEnv(**kwargs)


def test_seed_list_must_match_the_batch():
    vec = UavUgvVectorEnv(2)
    with pytest.raises(ValueError, match="one per world"):
        vec.reset(seed=[1, 2, 3])


def test_chunked_sensing_gives_the_same_run(monkeypatch):
    """Large batches are sensed a chunk at a time; with per-env noise that changes nothing."""
    import uavugv_env.envs.core as core

    def run(chunk):
        monkeypatch.setattr(core, "CHUNK_WORLDS", chunk)
        vec = UavUgvVectorEnv(
            5, observation_mode="anonymous", clutter_rate=1.0, max_cycles=30, num_random_obstacles=2
        )
        out = [vec.reset(seed=1)[0]]
        rng = np.random.default_rng(0)
        for _ in range(60):
            obs, rew, *_ = vec.step(_actions(rng, 5, vec.single_action_space.shape[0]))
            out += [obs, rew]
        return out

    assert all(np.array_equal(x, y) for x, y in zip(run(1024), run(2), strict=True))


def test_kinematic_backend_runs_batched_and_is_deterministic():
    def run():
        vec = gym.make_vec(
            "UavUgv-v0",
            num_envs=16,
            vectorization_mode="vector_entry_point",
            ground_backend="kinematic",
            observation_mode="anonymous",
            max_cycles=50,
        )
        assert vec.noise == "batched"
        out = [vec.reset(seed=0)[0]]
        rng = np.random.default_rng(2)
        ends = 0
        for _ in range(120):
            obs, rew, term, trunc, infos = vec.step(
                _actions(rng, 16, vec.single_action_space.shape[0])
            )
            assert vec.observation_space.contains(obs) and np.isfinite(rew).all()
            ends += int(term.sum() + trunc.sum())
            out += [obs, rew]
        assert ends >= 16
        return out

    assert all(np.array_equal(x, y) for x, y in zip(run(), run(), strict=True))


def test_backends_agree_on_contact_free_motion():
    """Same worlds and noise, small commands away from contacts: the ground backends'
    observations differ only by their contact-free disagreement (millimetres)."""
    kw = dict(num_ugvs=2, noise="per_env", random_yaw=False)
    start = {"ugv_poses": np.array([[-0.8, 0.0, 0.0], [0.8, 0.0, np.pi / 2]])}
    envs = [UavUgvVectorEnv(2, ground_backend=g, **kw) for g in ("pymunk", "kinematic")]
    for e in envs:
        e.reset(seed=5, options=start)
    a = np.zeros((2, 7), np.float32)
    a[:, 3:] = [0.3, 0.1, -0.2, 0.3]
    for _ in range(60):
        o1, *_ = envs[0].step(a)
        o2, *_ = envs[1].step(a)
    p1, p2 = (e.core.world.ground.point_positions for e in envs)
    assert np.abs(p1 - p2).max() < 5e-3
    assert np.abs(p1 - p2).max() > 0.0  # two models, not one
    np.testing.assert_allclose(o1, o2, atol=5e-3)  # every observation part


def test_an_unseeded_reset_continues_the_batched_noise_stream():
    """After reset(seed=s), reset() goes on deterministically in both noise modes."""

    def run(noise):
        vec = UavUgvVectorEnv(
            3, noise=noise, num_ugvs=2, observation_mode="anonymous", clutter_rate=1.0
        )
        vec.reset(seed=0)
        obs, _ = vec.reset()
        return np.concatenate([obs, vec.step(np.zeros((3, 7), np.float32))[0]])

    for noise in ("batched", "per_env"):
        np.testing.assert_array_equal(run(noise), run(noise))


def test_a_bad_seed_is_a_clear_error():
    vec = UavUgvVectorEnv(2)
    with pytest.raises(ValueError, match="seed=True"):
        vec.reset(seed=True)


def test_info_masks_are_read_only_and_new_values_every_step_also_in_copies():
    """The masks of a step are one all-True read-only array (in a deep copy and an
    unpickled env too); the values are new arrays, which a later step does not touch."""
    import copy
    import pickle

    vec = UavUgvVectorEnv(num_envs=2, num_ugvs=2, ground_backend="kinematic")
    vec.reset(seed=0)
    a = np.zeros((2, 7), np.float32)
    for env in (vec, copy.deepcopy(vec), pickle.loads(pickle.dumps(vec))):
        _, _, _, _, infos = env.step(a)
        masks = [infos["_metrics"], infos["_reward_terms"], infos["metrics"]["_ugvs_in_fov"]]
        for m in masks:
            assert m.dtype == np.bool_ and m.all() and not m.flags.writeable
            with pytest.raises(ValueError, match="read-only"):
                m[0] = False
        kept = infos["metrics"]["uav_height_m"]
        want = kept.copy()
        kept_terms = infos["reward_terms"]["effort"]
        env.step(np.ones((2, 7), np.float32))
        np.testing.assert_array_equal(kept, want)  # (a new array each step)
        assert kept.flags.writeable and not np.shares_memory(kept, env.core.metrics["uav_height_m"])
        assert not np.shares_memory(kept_terms, env.core.reward_terms["effort"])
