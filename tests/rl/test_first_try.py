"""The env default that lets a first PPO run beat the zero action (benchmarks/first_try.py).

Diagnosis: the UAV's action is a world-frame velocity while its camera image turns with
the (unactuated) yaw. With a random starting yaw the velocity that centres the image is
the image error *rotated by the yaw*, so averaged over episodes a policy that is nearly
linear in its observation (any MLP early in training) gets no consistent gradient toward
centring, and the deterministic policy is the drift its noisy updates left. With the
default yaw 0 the map is one fixed linear function of the observation.
"""

from __future__ import annotations

import numpy as np

from uavugv_env.envs import UavUgvParallelEnv
from uavugv_env.envs.config import EnvConfig


def test_the_default_start_yaw_is_zero_as_documented():
    assert EnvConfig().random_yaw is False
    assert "``False`` (the default)" in EnvConfig.__doc__
    assert "yaw 0" in UavUgvParallelEnv.__doc__
    assert "uniform in [-π, π) with ``random_yaw=True``" in UavUgvParallelEnv.__doc__
    env = UavUgvParallelEnv(observation_mode="anonymous")
    for seed in range(5):
        env.reset(seed=seed)
        np.testing.assert_allclose(
            env.core.sim.uav.rotation, np.diag([1.0, -1.0, -1.0]), atol=1e-12
        )


def _centring_fit(random_yaw: bool, seeds) -> float:
    """Held-out R² of the linear map task error e_σ → world offset of the UGV centroid."""
    env = UavUgvParallelEnv(observation_mode="anonymous", random_yaw=random_yaw)
    x, y = [], []
    for seed in seeds:
        obs, _ = env.reset(seed=seed)
        task = env.uav_layout.unpack(obs["uav"])["task"]
        sim = env.core.sim
        height = sim.uav.position[2]
        # The horizontal UAV velocity that centres the image points at the UGV centroid.
        y.append((sim.ground.point_positions.mean(axis=0) - sim.uav.position[:2]) / height)
        x.append([task[0], task[1], 1.0])
    x, y = np.asarray(x), np.asarray(y)
    n = len(x) // 2
    w, *_ = np.linalg.lstsq(x[:n], y[:n], rcond=None)
    res = y[n:] - x[n:] @ w
    return float(np.min(1.0 - res.var(axis=0) / y[n:].var(axis=0)))


def test_default_centring_command_is_a_fixed_linear_function_of_the_observation():
    seeds = range(100, 160)
    assert _centring_fit(random_yaw=False, seeds=seeds) > 0.95
    assert _centring_fit(random_yaw=True, seeds=seeds) < 0.5  # the map turns with the yaw
