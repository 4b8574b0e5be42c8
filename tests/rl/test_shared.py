"""SharedUGVVecEnv and UAVControlEnv: the parameter-sharing wrappers are faithful."""

from __future__ import annotations

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from uavugv_env.envs import RewardWeights, UavUgvParallelEnv
from uavugv_env.rl.shared import SharedUGVVecEnv, UAVControlEnv, make_uav_controller

KW = {"num_ugvs": 3, "observation_mode": "known_ids", "max_cycles": 6}


def test_slots_are_the_ugvs_of_each_env_and_match_the_parallel_env():
    venv = SharedUGVVecEnv(KW, n_envs=2, uav="hover")
    assert venv.num_envs == 6
    venv.seed(10)
    obs = venv.reset()
    refs = [UavUgvParallelEnv(**KW) for _ in range(2)]
    ref_obs = [r.reset(seed=10 + i)[0] for i, r in enumerate(refs)]
    for slot in range(6):
        i, k = divmod(slot, 3)
        np.testing.assert_array_equal(obs[slot], ref_obs[i][f"ugv_{k}"])
    rng = np.random.default_rng(0)
    for _ in range(3):
        actions = rng.uniform(-1, 1, (6, 2)).astype(np.float32)
        obs, rewards, dones, infos = venv.step(actions)
        for i, r in enumerate(refs):
            acts = {"uav": np.zeros(3, np.float32)}
            acts.update({f"ugv_{k}": actions[3 * i + k] for k in range(3)})
            o, rew, *_ = r.step(acts)
            for k in range(3):
                np.testing.assert_array_equal(obs[3 * i + k], o[f"ugv_{k}"])
            np.testing.assert_allclose(rewards[3 * i : 3 * i + 3], rew["uav"], rtol=1e-6)
        assert not dones.any()


def test_episode_end_resets_all_slots_of_an_env_together():
    venv = SharedUGVVecEnv(KW, n_envs=2, uav="analytic1")
    venv.seed(0)
    venv.reset()
    for _ in range(KW["max_cycles"]):
        obs, rewards, dones, infos = venv.step(np.zeros((6, 2), np.float32))
    assert dones.all()
    for slot, info in enumerate(infos):
        assert info["TimeLimit.truncated"]
        assert info["terminal_observation"].shape == venv.observation_space.shape
        assert ("episode" in info) == (slot % 3 == 0)  # one team episode per env
    assert infos[0]["episode"]["l"] == KW["max_cycles"]
    obs, _, dones, _ = venv.step(np.zeros((6, 2), np.float32))
    assert not dones.any()


def test_agent_id_is_a_one_hot_suffix():
    venv = SharedUGVVecEnv(KW, n_envs=1, uav="hover", agent_id=True)
    obs = venv.reset()
    np.testing.assert_array_equal(obs[:, -3:], np.eye(3))
    assert venv.observation_space.contains(obs[0])


def test_image_mode_uses_the_state_vector():
    kw = {**KW, "observation_mode": "image"}
    venv = SharedUGVVecEnv(kw, n_envs=1, uav="hover")
    obs = venv.reset()
    assert obs.shape == (3, UavUgvParallelEnv(**kw).ugv_layout.size)
    with pytest.raises(ValueError, match="detections"):
        SharedUGVVecEnv(kw, n_envs=1, uav="analytic1")


def test_uav_control_env_passes_the_gymnasium_checker():
    env = UAVControlEnv({**KW, "observation_mode": "anonymous"})
    check_env(env, skip_render_check=True)
    obs, _ = env.reset(seed=0)
    calls = []

    def ugvs(rows):
        calls.append(rows.shape)
        return np.full((3, 2), 0.5)

    env.ugv_policy = ugvs
    env.step(env.action_space.sample())
    size = UavUgvParallelEnv(**{**KW, "observation_mode": "anonymous"}).ugv_layout.size
    assert calls == [(3, size)]


def test_unknown_uav_controller():
    with pytest.raises(ValueError, match="analytic1"):
        make_uav_controller("nope", UavUgvParallelEnv(**KW))


def test_termination_penalty_in_the_shared_vecenv():
    kw = {**KW, "max_cycles": 200, "lost_timeout_s": 0.0}
    venv = SharedUGVVecEnv(kw, n_envs=1, uav="hover", termination_penalty=1.0)
    venv.seed(0)
    venv.reset()
    away = np.tile([1.0, 0.0], (3, 1)).astype(np.float32)  # drive out of view
    dones = np.zeros(3, dtype=bool)
    while not dones[0]:
        _, rewards, dones, infos = venv.step(away)
    assert dones.all() and not infos[0]["TimeLimit.truncated"]
    steps = infos[0]["episode"]["l"]
    assert steps < 200
    # the slots' training reward carries the penalty (the env's own step reward is at
    # most the alive bonus); the logged return is the env's
    assert rewards[0] <= RewardWeights().alive - (200 - steps)
    assert infos[0]["episode"]["r"] > -3.0 * steps
