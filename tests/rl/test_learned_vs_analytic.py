"""benchmarks/learned_vs_analytic.py: training-seed families, their rows and intervals."""

import importlib.util
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def bench():
    spec = importlib.util.spec_from_file_location(
        "learned_vs_analytic", ROOT / "benchmarks" / "learned_vs_analytic.py"
    )
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_family_stats_known_answer(bench):
    """K = 3 runs, E = 3 evaluation seeds. Per-run means 2, 4, 6: mean 4, s = 2, so the
    training-seed interval is 4 ± t(0.975, 2)·2/√3 = 4 ± 4.9683. Per-evaluation-seed
    means over the runs 3, 4, 5: s = 1, interval 4 ± 4.3027/√3 = 4 ± 2.4841."""
    x = [[1.0, 2.0, 3.0], [3.0, 4.0, 5.0], [5.0, 6.0, 7.0]]
    st = bench.family_stats(x)
    t = 4.302652729911275  # scipy.stats.t.ppf(0.975, 2)
    assert t == pytest.approx(stats.t.ppf(0.975, 2))
    assert st["mean"] == pytest.approx(4.0)
    assert st["lo"] == pytest.approx(4.0 - t * 2 / np.sqrt(3))
    assert st["hi"] == pytest.approx(4.0 + t * 2 / np.sqrt(3))
    assert st["hi"] - st["mean"] == pytest.approx(4.96828, abs=1e-4)
    assert st["eval_hi"] - st["mean"] == pytest.approx(2.48414, abs=1e-4)
    assert st["eval_lo"] == pytest.approx(4.0 - t / np.sqrt(3))


def test_family_stats_edge_cases(bench):
    """Equal per-run means: a zero-width training-seed interval however noisy the
    episodes; one run: the training-seed interval is the mean, the evaluation one is that
    run's; a wrong shape is refused."""
    st = bench.family_stats([[0.0, 10.0], [10.0, 0.0]])
    assert st["lo"] == st["hi"] == st["mean"] == 5.0
    assert st["eval_lo"] == st["eval_hi"] == 5.0  # (5, 5) over the evaluation seeds
    one = bench.family_stats([[1.0, 2.0, 3.0]])
    assert one["lo"] == one["hi"] == 2.0 and one["eval_lo"] < 2.0 < one["eval_hi"]
    with pytest.raises(ValueError, match="values has shape"):
        bench.family_stats([1.0, 2.0])


def test_family_of_reads_the_suffix_or_the_run_json_key(bench):
    assert bench.family_of("ppo_anonymous_mlp_s0") == "ppo_anonymous_mlp"
    assert bench.family_of("ppo_anonymous_mlp_s12") == "ppo_anonymous_mlp"
    assert bench.family_of("ppo_anonymous_mlp") == "ppo_anonymous_mlp"
    assert bench.family_of("runs_seed") == "runs_seed"
    assert bench.family_of("x_s1", {"family": "mine"}) == "mine"
    assert bench.family_of("x_s1", {"family": ""}) == "x"


def test_group_runs_makes_one_row_per_family_and_keeps_single_runs(bench):
    env = {"env_kwargs": {"observation_mode": "anonymous", "num_ugvs": 4}}
    other = {"env_kwargs": {"observation_mode": "known_ids", "num_ugvs": 4}}
    runs = [
        ("ppo_anonymous_mlp_s0", env),
        ("ppo_known_ids", other),
        ("ppo_anonymous_mlp_s1", env),
        ("ppo_anonymous_mlp_s2", env),
        ("ppo_anonymous_set_s0", env),  # a family of one: its own name
        ("odd_s0", env),
        ("odd_s1", other),  # another env: not pooled with odd_s0
    ]
    assert bench.group_runs(runs) == [
        ("ppo_anonymous_mlp (3 seeds)", [0, 2, 3]),
        ("ppo_known_ids", [1]),
        ("ppo_anonymous_set_s0", [4]),
        ("odd_s0", [5]),
        ("odd_s1", [6]),
    ]
