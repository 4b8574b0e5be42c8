"""Official API checkers (Gymnasium, SB3, PettingZoo) on every observation mode."""

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from pettingzoo.test import api_test, max_cycles_test, parallel_api_test, render_test
from pettingzoo.utils.conversions import parallel_to_aec

import uavugv_env

MODES = ["known_ids", "anonymous", "image", "estimated"]

# PettingZoo's api_test warns about facts of a heterogeneous team (UAV and UGV spaces
# differ by design, and the agent "uav" is named by the public contract without a
# number); every other warning fails the test.
HETEROGENEOUS = (
    "We recommend agents to be named in the format",
    "Agents have different observation space sizes",
    "Observations are different shapes",
    "Observations between agents are different classes",
    "The class of observation spaces is different between two agents",
    "Agents have different action space sizes",
    "Observation space for each agent probably should be gymnasium.spaces.box or gymnasium.spaces.discrete",
)


def _check_warnings(record):
    bad = [str(w.message) for w in record if not any(h in str(w.message) for h in HETEROGENEOUS)]
    assert not bad, bad


@pytest.mark.parametrize("mode", MODES)
def test_gymnasium_check_env(mode):
    env = gym.make("UavUgv-v0", observation_mode=mode, num_ugvs=3)
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        check_env(env.unwrapped, skip_render_check=True)
    assert not [str(w.message) for w in rec], [str(w.message) for w in rec]


@pytest.mark.parametrize("mode", MODES)
def test_sb3_check_env(mode):
    sb3_check = pytest.importorskip("stable_baselines3.common.env_checker").check_env
    env = uavugv_env.UavUgvEnv(observation_mode=mode, num_ugvs=2)
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        sb3_check(env, warn=True)
    assert not [str(w.message) for w in rec], [str(w.message) for w in rec]


@pytest.mark.parametrize("mode", MODES)
def test_parallel_api(mode):
    env = uavugv_env.parallel_env(observation_mode=mode, num_ugvs=3)
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        parallel_api_test(env, num_cycles=200)
    _check_warnings(rec)


@pytest.mark.parametrize("mode", MODES)
def test_aec_api(mode):
    env = parallel_to_aec(uavugv_env.parallel_env(observation_mode=mode, num_ugvs=3))
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        api_test(env, num_cycles=100)
    _check_warnings(rec)


def test_max_cycles():
    max_cycles_test(uavugv_env)


def test_render_test():
    render_test(lambda render_mode=None: uavugv_env.env(render_mode=render_mode, num_ugvs=3))


def test_gym_make_registers_and_passes_config():
    env = gym.make("UavUgv-v0", num_ugvs=5, clutter_rate=0.5, max_cycles=10)
    assert env.unwrapped.config.num_ugvs == 5
    assert env.unwrapped.config.sim.camera.clutter_rate == 0.5
    assert env.action_space.shape == (3 + 2 * 5,)
    env.reset(seed=0)
    for t in range(10):  # noqa: B007 (t is read after the loop)
        _, _, term, trunc, _ = env.step(np.zeros(13, np.float32))
        assert not term
    assert trunc and t == 9


def test_spaces_are_the_same_object():
    env = uavugv_env.parallel_env()
    for a in env.possible_agents:
        assert env.observation_space(a) is env.observation_space(a)
        assert env.action_space(a) is env.action_space(a)
