"""Evaluation is reproducible per seed; adapters flatten exactly as UavUgv-v0; intervals."""

from __future__ import annotations

import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
from scipy import stats

import uavugv_env  # noqa: F401
from uavugv_env.envs import UavUgvParallelEnv
from uavugv_env.envs.config import OBSERVATION_MODES
from uavugv_env.rl.evaluation import (
    METRICS,
    PeriodicEvaluator,
    SB3TeamPolicy,
    library_policy,
    mean_ci,
    run_episodes,
    summarize,
)

KW = {"num_ugvs": 3, "max_cycles": 30}


def values(episodes):
    return [{k: v for k, v in e.values.items() if k != "decision_time_ms"} for e in episodes]


@pytest.mark.parametrize(
    ("name", "mode"),
    [
        ("analytic1", "known_ids"),
        ("analytic2", "known_ids"),
        ("analytic1", "anonymous"),
        ("random", "known_ids"),
    ],
)
def test_reproducible_per_seed(name, mode):
    env = UavUgvParallelEnv(**KW, observation_mode=mode)
    policy = library_policy(name, env)
    a = run_episodes(env, policy, [5, 6])
    b = run_episodes(env, policy, [6, 5])  # order does not matter
    assert values(a) == values(b[::-1])
    assert set(a[0].values) == set(METRICS)


def test_analytic_beats_random():
    env = UavUgvParallelEnv(**KW)
    good = summarize(run_episodes(env, library_policy("analytic1", env), [0, 1]))
    bad = summarize(run_episodes(env, library_policy("random", env), [0, 1]))
    assert good["centroid_error_px"][0] < bad["centroid_error_px"][0]


def test_mean_ci_is_the_student_t_interval():
    x = [1.0, 2.0, 4.0]
    m, lo, hi = mean_ci(x)
    half = stats.t.ppf(0.975, 2) * np.std(x, ddof=1) / np.sqrt(3)
    assert (
        m == pytest.approx(7 / 3)
        and hi - m == pytest.approx(half)
        and m - lo == pytest.approx(half)
    )
    assert mean_ci([3.0]) == (3.0, 3.0, 3.0)


@pytest.mark.parametrize("mode", OBSERVATION_MODES)  # includes "estimated" once it exists
def test_sb3_adapter_flattens_like_the_gym_env(mode):
    genv = gym.make("UavUgv-v0", **KW, observation_mode=mode)
    flat, _ = genv.reset(seed=3)
    par = UavUgvParallelEnv(**KW, observation_mode=mode)
    obs, _ = par.reset(seed=3)
    mine = SB3TeamPolicy(None, par).flatten(obs)
    if mode == "image":
        np.testing.assert_array_equal(mine["image"], flat["image"])
        np.testing.assert_array_equal(mine["vector"], flat["vector"])
    else:
        np.testing.assert_array_equal(mine, flat)


def test_periodic_evaluator_csv_and_best(tmp_path):
    kw = {**KW, "max_cycles": 10}
    ev = PeriodicEvaluator(kw, [0], tmp_path)
    env = ev.env
    _, best1 = ev(library_policy("random", env), 100)
    _, best2 = ev(library_policy("analytic1", env), 200)
    rows = (tmp_path / "eval.csv").read_text().splitlines()
    assert rows[0].split(",")[:2] == ["timesteps", "wall_s"] and len(rows) == 3
    assert best1
    resumed = PeriodicEvaluator(kw, [0], tmp_path)  # resuming keeps the best so far
    assert resumed.best_score == ev.best_score


def test_core_package_imports_without_torch():
    code = (
        "import sys; sys.modules['torch'] = None; sys.modules['stable_baselines3'] = None\n"
        "import uavugv_env, uavugv_env.policies, uavugv_env.rollout, uavugv_env.cli\n"
        "assert 'uavugv_env.rl' not in sys.modules\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)


def test_best_is_ranked_by_the_penalized_score(tmp_path):
    from uavugv_env.rl.evaluation import EpisodeStats

    ev = PeriodicEvaluator({**KW, "max_cycles": 100}, [0], tmp_path, termination_penalty=1.0)
    short = EpisodeStats(0, 20, True, {"episode_return": -10.0})
    full = EpisodeStats(0, 100, False, {"episode_return": -50.0})
    assert ev.score(short) == -90.0 and ev.score(full) == -50.0
    assert ev.score(full) > ev.score(short)  # losing the team early never ranks higher
