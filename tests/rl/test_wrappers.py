"""TerminationPenalty charges the remaining steps at termination, never at truncation."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import uavugv_env  # noqa: F401
from uavugv_env.rl.wrappers import TerminationPenalty, termination_penalty


def test_penalty_formula():
    assert termination_penalty(1.0, 100, 900) == 800.0
    assert termination_penalty(2.0, 900, 900) == 0.0
    with pytest.raises(ValueError, match="per_step"):
        TerminationPenalty(gym.make("UavUgv-v0", num_ugvs=2), per_step=-1)


def test_terminated_episode_is_charged():
    kw = {"num_ugvs": 2, "max_cycles": 300, "lost_timeout_s": 0.0}
    raw = gym.make("UavUgv-v0", **kw)
    env = TerminationPenalty(gym.make("UavUgv-v0", **kw), per_step=1.0)
    away = np.zeros(7, np.float32)
    away[3::2] = 1.0  # every UGV drives east, out of the image
    raw.reset(seed=0)
    env.reset(seed=0)
    for t in range(1, 300):
        _, r0, term0, trunc0, _ = raw.step(away)
        _, r1, term1, trunc1, info = env.step(away)
        assert term0 == term1
        if term1:
            assert r1 == pytest.approx(r0 - (300 - t))
            assert info["termination_penalty"] == 300 - t
            break
        assert r1 == r0
    else:
        pytest.fail("the team was never lost")


def test_truncation_is_not_charged():
    env = TerminationPenalty(gym.make("UavUgv-v0", num_ugvs=2, max_cycles=5))
    raw = gym.make("UavUgv-v0", num_ugvs=2, max_cycles=5)
    env.reset(seed=1)
    raw.reset(seed=1)
    for _ in range(5):
        _, r1, _, trunc, info = env.step(np.zeros(7, np.float32))
        _, r0, *_ = raw.step(np.zeros(7, np.float32))
        assert r1 == r0 and "termination_penalty" not in info
    assert trunc


def test_with_the_alive_bonus_losing_the_team_early_does_not_pay():
    """The env's default reward (alive bonus): driving every UGV out of the image ends the
    episode early with a lower return than standing still for the whole episode."""
    kw = {"num_ugvs": 2, "max_cycles": 300}
    returns = {}
    for name, ugv in (("away", 1.0), ("still", 0.0)):
        env = gym.make("UavUgv-v0", **kw)
        env.reset(seed=0)
        action = np.zeros(7, np.float32)
        action[3::2] = ugv
        total, steps, terminated = 0.0, 0, False
        while True:
            _, r, terminated, truncated, _ = env.step(action)
            total += r
            steps += 1
            if terminated or truncated:
                break
        returns[name] = (total, steps, terminated)
    assert returns["away"][2] and returns["away"][1] < 300
    assert not returns["still"][2] and returns["still"][1] == 300
    assert returns["still"][0] > returns["away"][0]
