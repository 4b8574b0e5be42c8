"""Known answers and properties of the localization metrics (uavugv_env.localization.metrics)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from uavugv_env.localization.metrics import (
    identity_accuracy,
    identity_correct,
    identity_switches,
    matched_identity,
    ospa,
    position_rmse,
    time_to_lock,
)

FAST = settings(max_examples=60, deadline=None)
coords = st.floats(-5.0, 5.0, allow_nan=False)
point_sets = st.lists(st.tuples(coords, coords), min_size=0, max_size=6).map(
    lambda pts: np.array(pts, dtype=float).reshape(-1, 2)
)


# --- OSPA ---------------------------------------------------------------------------
def test_ospa_identical_sets_is_zero():
    x = np.array([[0.0, 0.0], [1.0, 2.0], [-3.0, 0.5]])
    assert ospa(x, x, cutoff_m=1.0, order_p=2.0) == 0.0
    assert ospa(x, x[::-1], cutoff_m=1.0, order_p=1.0) == 0.0  # order does not matter


def test_ospa_empty_sets():
    empty = np.empty((0, 2))
    assert ospa(empty, empty, 1.0) == 0.0
    assert ospa(empty, [[0.0, 0.0]], 0.7) == 0.7
    assert ospa([[0.0, 0.0], [1.0, 1.0]], empty, 0.7, 2.0) == 0.7


@pytest.mark.parametrize("p", [1.0, 2.0, 3.0])
def test_ospa_one_missing_point(p):
    """X = {a, b}, Y = {a}: d = (c^p / 2)^(1/p) = c (1/2)^(1/p)."""
    c = 0.5
    x = np.array([[0.0, 0.0], [3.0, 0.0]])
    assert ospa(x, x[:1], c, p) == pytest.approx(c * 0.5 ** (1.0 / p))
    # n = 4, m = 1, all matched exactly: c (3/4)^(1/p)
    y = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [3.0, 0.0]])
    assert ospa(y[:1], y, c, p) == pytest.approx(c * 0.75 ** (1.0 / p))


def test_ospa_known_distances_below_and_above_cutoff():
    assert ospa([[0.0, 0.0]], [[0.3, 0.4]], cutoff_m=1.0) == pytest.approx(0.5)
    assert ospa([[0.0, 0.0]], [[3.0, 4.0]], cutoff_m=1.0) == pytest.approx(1.0)  # cut off
    # two points each 0.1 and 0.3 away, p = 2: sqrt((0.01 + 0.09) / 2)
    x = [[0.0, 0.0], [5.0, 0.0]]
    y = [[5.3, 0.0], [0.1, 0.0]]
    assert ospa(x, y, 1.0, 2.0) == pytest.approx(math.sqrt(0.05))


def test_ospa_uses_the_optimal_assignment():
    # Greedy nearest would pair (0, 0.9) first; the optimum pairs crosswise.
    x = np.array([[0.0, 0.0], [1.0, 0.0]])
    y = np.array([[0.9, 0.0], [-0.9, 0.0]])
    assert ospa(x, y, 5.0, 1.0) == pytest.approx(0.5)


@FAST
@given(x=point_sets, y=point_sets, c=st.floats(0.1, 3.0), p=st.sampled_from([1.0, 2.0]))
def test_ospa_is_symmetric_and_bounded(x, y, c, p):
    d = ospa(x, y, c, p)
    assert d == pytest.approx(ospa(y, x, c, p))
    assert 0.0 <= d <= c + 1e-12


@FAST
@given(x=point_sets, shift=st.floats(0.01, 1.0))
def test_ospa_is_zero_iff_equal(x, shift):
    assert ospa(x, x, 1.0) == 0.0
    if len(x):
        y = x.copy()
        y[0, 0] += shift
        assert ospa(x, y, 1.0) > 0.0
        assert ospa(x, x[1:], 1.0) > 0.0


def test_ospa_rejects_bad_parameters():
    with pytest.raises(ValueError, match="cutoff_m"):
        ospa([[0.0, 0.0]], [[0.0, 0.0]], 0.0)
    with pytest.raises(ValueError, match="order_p"):
        ospa([[0.0, 0.0]], [[0.0, 0.0]], 1.0, 0.5)
    with pytest.raises(ValueError, match="dimension"):
        ospa([[0.0, 0.0]], [[0.0, 0.0, 0.0]], 1.0)


# --- identities -----------------------------------------------------------------------
TRUTH = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])


def test_identity_correct_nearest_and_assignment():
    est = TRUTH + 0.05
    assert identity_correct(est, TRUTH).all()
    swapped = TRUTH[[1, 0, 2]]
    assert identity_correct(swapped, TRUTH).tolist() == [[False, False, True]]
    assert identity_correct(swapped, TRUTH, "assignment").tolist() == [[False, False, True]]
    # Two estimates near robot 0: "nearest" calls both 0; the assignment keeps one-to-one.
    est = np.array([[0.0, 0.05], [0.1, 0.0], [0.0, 1.0]])
    assert matched_identity(est, TRUTH).tolist() == [[0, 0, 2]]
    assert sorted(matched_identity(est, TRUTH, "assignment")[0].tolist()) == [0, 1, 2]
    # ... and a gate turns a far match into no match.
    assert matched_identity(est, TRUTH, "assignment")[0, 1] == 1  # 0.9 m away
    assert matched_identity(est, TRUTH, "assignment", gate_m=0.3)[0].tolist() == [0, -1, 2]
    with pytest.raises(ValueError, match="method"):
        identity_correct(est, TRUTH, "magic")


def test_identity_accuracy_known_values():
    c = np.array([[True, True], [True, False], [False, False]])
    assert identity_accuracy(c) == pytest.approx(0.5)
    assert identity_accuracy(c, mask=c) == 1.0
    assert math.isnan(identity_accuracy(c, mask=np.zeros_like(c)))


def test_time_to_lock_known_values():
    t = np.arange(6) * 0.5
    ok = np.array([False, True, False, True, True, True])
    assert time_to_lock(t, ok) == 1.5
    assert time_to_lock(t, np.ones(6, dtype=bool)) == 0.0
    assert time_to_lock(t, np.r_[ok[:-1], False]) == math.inf
    # With a dwell, the first run that lasts long enough (or reaches the end) counts.
    assert time_to_lock(t, ok, dwell_s=0.0) == 0.5
    assert time_to_lock(t, ok, dwell_s=1.0) == 1.5
    ok2 = np.array([True, True, True, False, False, False])
    assert time_to_lock(t, ok2, dwell_s=1.0) == 0.0
    assert time_to_lock(t, ok2, dwell_s=2.0) == math.inf
    # (T, N) input: all identities must be right.
    both = np.stack([ok, np.ones(6, dtype=bool)], axis=1)
    assert time_to_lock(t, both) == 1.5


def test_identity_switches_known_values():
    m = np.array([[0, 1, 2], [0, 1, 2], [1, 0, 2], [1, 0, 2], [0, 1, 2]])
    assert identity_switches(m) == 4  # two swaps of two identities
    assert identity_switches(m[:2]) == 0
    assert identity_switches(m[:1]) == 0


def test_position_rmse_known_values():
    truth = np.zeros((2, 1, 2))
    est = np.array([[[3.0, 0.0]], [[0.0, 4.0]]])
    assert position_rmse(est, truth) == pytest.approx(math.sqrt((9 + 16) / 2))
    assert position_rmse(est, truth, mask=np.array([[True], [False]])) == pytest.approx(3.0)
    with pytest.raises(ValueError, match="shape"):
        position_rmse(est, np.zeros((2, 2, 2)))
