"""The throughput benchmark's measurements run (tiny budgets; the figures are its job)."""

import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def bench():
    spec = importlib.util.spec_from_file_location(
        "throughput", ROOT / "benchmarks" / "throughput.py"
    )
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.parametrize("backend", ["pymunk", "kinematic"])
def test_vector_and_single_rows_measure_positive_rates(bench, backend):
    rate, mb = bench._vector(4, backend, 0.05)
    assert rate > 0 and mb > 0
    rate, _ = bench._single("gym", 4, backend, 0.05)
    assert rate > 0


def test_pymunk_cost_ratio_is_above_one(bench):
    """The vector env does the bare pymunk steps and more, so the ratio exceeds 1."""
    ratio, _ = bench._pymunk_cost(2, 0.05)
    assert ratio > 1.0


def test_ppo_row_trains(bench):
    pytest.importorskip("stable_baselines3")
    rate, _ = bench._ppo("batched", 2, "kinematic", 256)
    assert rate > 0
