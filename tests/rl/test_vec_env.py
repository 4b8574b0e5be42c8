"""BatchedVecEnv: SB3's VecEnv contract over the batched vector env."""

import numpy as np
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import VecMonitor

from uavugv_env.rl.vec_env import BatchedVecEnv


def test_steps_follow_sb3_conventions_at_episode_ends():
    venv = BatchedVecEnv(3, num_ugvs=2, max_cycles=5)
    venv.seed(0)
    first = venv.reset()
    assert first.shape == (3, venv.observation_space.shape[0])
    zero = np.zeros((3, 7), np.float32)
    for _ in range(5):
        venv.step_async(zero)
        obs, rew, dones, infos = venv.step_wait()
        assert rew.dtype == np.float32 and len(infos) == 3
    assert dones.all()  # truncated at max_cycles, all at once
    for i, info in enumerate(infos):
        assert info["TimeLimit.truncated"] is True
        assert info["terminal_observation"].shape == first.shape[1:]
        assert not np.array_equal(info["terminal_observation"], obs[i])  # obs is the new start
        assert "metrics" in info and "metrics" in venv.reset_infos[i]


def test_seeded_resets_repeat_and_ppo_trains():
    venv = BatchedVecEnv(4, num_ugvs=2, observation_mode="anonymous", ground_backend="kinematic")
    venv.seed(7)
    a = venv.reset()
    venv.seed(7)
    b = venv.reset()
    np.testing.assert_array_equal(a, b)
    assert venv.get_attr("render_mode") == [None] * 4
    model = PPO("MlpPolicy", VecMonitor(venv), n_steps=32, batch_size=64, n_epochs=1, seed=0)
    model.learn(256)
    assert model.num_timesteps >= 256
