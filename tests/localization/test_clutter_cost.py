"""The filter's cost grows gently with clutter (issue 15, item 7): an exact gate and a cap
on the hypothesis slots. Complexity properties, not timings (those are in
``benchmarks/localization.py --timing``)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import uavugv_env
from uavugv_env.localization import LocalizerParams, RelativeLocalizer, ekf


def _hypotheses(rng, k):
    mean = np.column_stack([rng.uniform(-2, 2, (k, 2)), rng.uniform(-np.pi, np.pi, k)])
    a = rng.normal(0, 0.05, (k, 3, 3))
    cov = a @ a.transpose(0, 2, 1) + 1e-4 * np.eye(3)
    return mean, cov


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), k=st.integers(1, 60), m=st.integers(1, 300))
def test_tree_gate_equals_the_dense_gate(seed, k, m):
    """The k-d tree path gives exactly the dense path's gated statistics."""
    rng = np.random.default_rng(seed)
    mean, cov = _hypotheses(rng, k)
    pts = rng.uniform(-2.2, 2.2, (m, 2))
    rvar = rng.uniform(1e-5, 1e-3, m)
    d_dense, g_dense, n_dense = ekf.gated_innovation_stats(
        mean, cov, 0.1, pts, rvar, 16.0, dense_below=10**9
    )
    d_tree, g_tree, n_tree = ekf.gated_innovation_stats(
        mean, cov, 0.1, pts, rvar, 16.0, dense_below=0
    )
    np.testing.assert_array_equal(np.isfinite(d_dense), np.isfinite(d_tree))
    ok = np.isfinite(d_dense)
    np.testing.assert_allclose(d_tree[ok], d_dense[ok], rtol=1e-12)
    np.testing.assert_allclose(g_tree[ok], g_dense[ok], rtol=1e-12, atol=1e-12)
    # the dense path agrees with the ungated statistics inside the gate
    d_all, g_all = ekf.innovation_stats(mean, cov, 0.1, pts, rvar)
    np.testing.assert_array_equal(ok, d_all < 16.0)
    assert n_dense == k * m and ok.sum() <= n_tree <= k * m


def test_slots_stop_growing_with_clutter():
    slots = [LocalizerParams(clutter_rate=c).slots(4) for c in (0.0, 1.0, 4.0, 50.0, 1000.0)]
    assert slots[0] < slots[1] < slots[2]
    assert slots[2] == slots[3] == slots[4]  # capped by clutter_slots (κ ≥ 4)
    assert LocalizerParams(clutter_rate=1000.0, clutter_slots=100).slots(4) > slots[4]
    with pytest.raises(ValueError, match="clutter_slots"):
        LocalizerParams(clutter_slots=-1)


@pytest.mark.parametrize("clutter", [200.0, 1000.0])
def test_likelihood_evaluations_are_a_small_part_of_all_pairs(clutter):
    """In the env at a dense clutter, the gate evaluates a few percent of the (hypothesis,
    detection) pairs, and the hypotheses do not grow with κ."""
    env = uavugv_env.parallel_env(num_ugvs=4, observation_mode="estimated", clutter_rate=clutter)
    env.reset(seed=0)
    loc = env.core.localizer
    zero = {a: np.zeros(env.action_space(a).shape, np.float32) for a in env.agents}
    evals = pairs = 0
    for _ in range(5):
        env.step(zero)
        evals += loc.likelihood_evaluations
        pairs += loc.mean.shape[0] * env.core.det_features.shape[0]
    assert loc.mean.shape[0] == 4 * LocalizerParams(clutter_rate=4.0).slots(4)
    assert evals < 0.1 * pairs


def test_assignment_confidence_uses_the_joint_assignment():
    """Identity 0's best hypothesis sits on identity 1's target, which identity 1 holds
    with more evidence: the joint assignment (0 → 1, 1 → 0) has a margin of 11 nats over
    the alternative, so identity 0 is confident (per-identity odds would give 0.27)."""
    score = np.array([[10.0, 9.0], [12.0, 0.0]])
    cost = np.concatenate([-score, np.full((2, 2), 1e11)], axis=1)
    from scipy.optimize import linear_sum_assignment

    rows, cols = linear_sum_assignment(cost)
    t_of = np.empty(2, dtype=np.int64)
    t_of[rows] = cols
    np.testing.assert_array_equal(t_of, [1, 0])
    conf = RelativeLocalizer._assignment_confidence(cost, rows, cols, np.array([True, True]), t_of)
    np.testing.assert_allclose(conf, 1.0 / (1.0 + np.exp(-11.0)))
    none = RelativeLocalizer._assignment_confidence(cost, rows, cols, np.array([False, True]), t_of)
    assert none[0] == 0.0
