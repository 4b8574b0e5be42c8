"""Rotations, skew matrices and frame helpers (uavugv_env.sim.geometry; design.md §2)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from uavugv_env.sim.geometry import (
    CAMERA_FROM_LEVEL,
    camera_angles,
    camera_rotation,
    exp_so3,
    log_so3,
    matrix_to_rpy,
    rot2d,
    rot_x,
    rot_y,
    rot_z,
    rpy_to_matrix,
    skew,
    unskew,
    wrap_angle,
)

FAST = settings(max_examples=150, deadline=None)

angles = st.floats(-10.0, 10.0, allow_nan=False, allow_infinity=False)
yaws = st.floats(-math.pi, math.pi, allow_nan=False)
rolls = st.floats(-math.pi + 1e-3, math.pi - 1e-3, allow_nan=False)
pitches = st.floats(-math.pi / 2 + 1e-3, math.pi / 2 - 1e-3, allow_nan=False)
vec3 = st.tuples(*[st.floats(-5.0, 5.0, allow_nan=False)] * 3).map(np.array)


def assert_rotation(r: np.ndarray) -> None:
    assert r.shape == (3, 3)
    np.testing.assert_allclose(r.T @ r, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(r), 1.0, atol=1e-12)


def angle_diff(a: float, b: float) -> float:
    """Smallest absolute difference between two angles (rad)."""
    return abs((a - b + math.pi) % (2 * math.pi) - math.pi)


# --- elementary rotations -----------------------------------------------------------


@FAST
@given(angles)
def test_elementary_rotations_are_proper_orthonormal(a):
    for r in (rot_x(a), rot_y(a), rot_z(a)):
        assert_rotation(r)


@FAST
@given(rolls, pitches, yaws)
def test_rpy_and_camera_rotations_are_proper_orthonormal(roll, pitch, yaw):
    assert_rotation(rpy_to_matrix(roll, pitch, yaw))
    assert_rotation(camera_rotation(roll, pitch, yaw))


def test_elementary_rotations_are_counter_clockwise():
    e1, e2, e3 = np.eye(3)
    q = math.pi / 2
    np.testing.assert_allclose(rot_z(q) @ e1, e2, atol=1e-15)  # x -> y about z
    np.testing.assert_allclose(rot_x(q) @ e2, e3, atol=1e-15)  # y -> z about x
    np.testing.assert_allclose(rot_y(q) @ e3, e1, atol=1e-15)  # z -> x about y


def test_rpy_composition_order_is_zyx():
    roll, pitch, yaw = 0.3, -0.2, 1.1
    expected = rot_z(yaw) @ rot_y(pitch) @ rot_x(roll)
    np.testing.assert_allclose(rpy_to_matrix(roll, pitch, yaw), expected, atol=1e-15)


@FAST
@given(rolls, pitches, yaws)
def test_rpy_round_trip(roll, pitch, yaw):
    r2, p2, y2 = matrix_to_rpy(rpy_to_matrix(roll, pitch, yaw))
    assert abs(p2 - pitch) < 1e-9
    assert angle_diff(r2, roll) < 1e-9
    assert angle_diff(y2, yaw) < 1e-9
    # the output angles are in their documented ranges
    assert -math.pi / 2 <= p2 <= math.pi / 2
    assert -math.pi <= r2 <= math.pi and -math.pi <= y2 <= math.pi


# --- camera rotation ----------------------------------------------------------------


@FAST
@given(yaws)
def test_level_camera_rotation_known_answer(yaw):
    r = camera_rotation(0.0, 0.0, yaw)
    expected = rot_z(yaw) @ np.diag([1.0, -1.0, -1.0])
    np.testing.assert_allclose(r, expected, atol=1e-15)
    # optical axis points straight down
    np.testing.assert_allclose(r[:, 2], [0.0, 0.0, -1.0], atol=1e-15)
    # image-right is the yaw direction, image-down is opposite to its left
    np.testing.assert_allclose(r[:, 0], [math.cos(yaw), math.sin(yaw), 0.0], atol=1e-15)
    np.testing.assert_allclose(r[:, 1], [math.sin(yaw), -math.cos(yaw), 0.0], atol=1e-15)


def test_camera_from_level_is_half_turn_about_x():
    np.testing.assert_array_equal(CAMERA_FROM_LEVEL, np.diag([1.0, -1.0, -1.0]))
    np.testing.assert_allclose(rot_x(math.pi), CAMERA_FROM_LEVEL, atol=1e-15)
    np.testing.assert_array_equal(camera_rotation(), np.diag([1.0, -1.0, -1.0]))


@FAST
@given(rolls, pitches, yaws)
def test_camera_angles_inverts_camera_rotation(roll, pitch, yaw):
    r2, p2, y2 = camera_angles(camera_rotation(roll, pitch, yaw))
    assert abs(p2 - pitch) < 1e-9
    assert angle_diff(r2, roll) < 1e-9
    assert angle_diff(y2, yaw) < 1e-9


@FAST
@given(st.floats(-0.5, 0.5), st.floats(-0.5, 0.5), yaws)
def test_small_tilt_keeps_optical_axis_downward(roll, pitch, yaw):
    axis = camera_rotation(roll, pitch, yaw)[:, 2]
    # the angle between the optical axis and -z is at most |roll| + |pitch|
    assert -axis[2] >= math.cos(abs(roll) + abs(pitch)) - 1e-12


# --- skew / unskew ------------------------------------------------------------------


@FAST
@given(vec3, vec3)
def test_skew_is_cross_product(w, x):
    s = skew(w)
    np.testing.assert_allclose(s @ x, np.cross(w, x), atol=1e-12)
    np.testing.assert_array_equal(s, -s.T)
    np.testing.assert_array_equal(unskew(s), w)


def test_skew_vectorized_over_leading_axes():
    w = np.random.default_rng(0).normal(size=(4, 5, 3))
    s = skew(w)
    assert s.shape == (4, 5, 3, 3)
    np.testing.assert_array_equal(s[2, 3], skew(w[2, 3]))
    np.testing.assert_allclose(unskew(s), w, atol=0)


def test_unskew_takes_skew_symmetric_part_and_does_not_mutate():
    w = np.array([0.3, -1.2, 2.0])
    sym = np.array([[1.0, 2.0, 3.0], [2.0, 5.0, 6.0], [3.0, 6.0, 9.0]])
    m = skew(w) + sym
    m_copy = m.copy()
    np.testing.assert_allclose(unskew(m), w, atol=1e-15)
    np.testing.assert_array_equal(m, m_copy)


# --- exp / log on SO(3) -------------------------------------------------------------

rotvecs = st.tuples(*[st.floats(-3.0, 3.0, allow_nan=False)] * 3).map(np.array)


@FAST
@given(rotvecs)
def test_exp_so3_agrees_with_matrix_exponential(w):
    r = exp_so3(w)
    assert_rotation(r)
    np.testing.assert_allclose(r, scipy.linalg.expm(skew(w)), atol=1e-12)


@FAST
@given(rotvecs)
def test_log_so3_inverts_exp_so3(w):
    assume(np.linalg.norm(w) < math.pi - 1e-3)
    np.testing.assert_allclose(log_so3(exp_so3(w)), w, atol=1e-9)


@FAST
@given(rotvecs)
def test_exp_of_log_is_identity_on_rotations(w):
    r = exp_so3(w)  # any rotation, including angles beyond pi
    v = log_so3(r)
    assert np.linalg.norm(v) <= math.pi + 1e-12
    np.testing.assert_allclose(exp_so3(v), r, atol=1e-9)


@pytest.mark.parametrize("scale", [0.0, 1e-12, 1e-9, 1e-7, 1e-4])
def test_exp_log_small_angles(scale):
    w = scale * np.array([0.6, -0.8, 0.0])
    r = exp_so3(w)
    assert_rotation(r)
    np.testing.assert_allclose(r, scipy.linalg.expm(skew(w)), atol=1e-15)
    np.testing.assert_allclose(log_so3(r), w, atol=1e-15)


AXES = [(1, 0, 0), (0, 1, 0), (0, 0, 1), (1, -2, 2), (-3, 1, 0.5)]


def _half_turn_error(gap: float, axis) -> float:
    """max |exp(log(R)) - R| for R a rotation by pi - gap about axis."""
    k = np.asarray(axis, dtype=float)
    k /= np.linalg.norm(k)
    r = exp_so3((math.pi - gap) * k)
    v = log_so3(r)
    assert np.linalg.norm(v) <= math.pi + 1e-12
    return float(np.abs(exp_so3(v) - r).max())


@pytest.mark.parametrize("gap", [0.0, 1e-2, 1e-3])
@pytest.mark.parametrize("axis", AXES)
def test_log_so3_at_and_away_from_half_turn(gap, axis):
    # at an exact half turn arccos limits theta to ~sqrt(eps) ~ 3e-8
    assert _half_turn_error(gap, axis) < 1e-7


@pytest.mark.parametrize("gap", [1e-5, 1.1e-6])
def test_log_so3_accurate_just_below_half_turn(gap):
    assert max(_half_turn_error(gap, axis) for axis in AXES) < 1e-8


def test_exp_so3_known_answer():
    np.testing.assert_allclose(exp_so3([0.0, 0.0, math.pi / 2]), rot_z(math.pi / 2), atol=1e-15)
    np.testing.assert_allclose(exp_so3([0.4, 0.0, 0.0]), rot_x(0.4), atol=1e-15)
    np.testing.assert_allclose(exp_so3([0.0, -0.7, 0.0]), rot_y(-0.7), atol=1e-15)


# --- wrap_angle ---------------------------------------------------------------------


@settings(max_examples=300, deadline=None)
@given(st.floats(-1e4, 1e4, allow_nan=False))
def test_wrap_angle_range_and_congruence(a):
    w = float(wrap_angle(a))
    assert -math.pi <= w < math.pi
    k = (a - w) / (2 * math.pi)
    assert abs(k - round(k)) < 1e-9 * max(1.0, abs(a))


@FAST
@given(st.floats(-math.pi + 1e-12, math.pi - 1e-12))
def test_wrap_angle_is_identity_inside_range(a):
    # (1 ulp below +pi may round to -pi, the same angle; keep clear of the seam)
    assert abs(float(wrap_angle(a)) - a) < 1e-15


def test_wrap_angle_known_values_and_vectorized():
    a = np.array([[0.0, math.pi, -math.pi], [3 * math.pi / 2, -3 * math.pi / 2, 7.0]])
    w = wrap_angle(a)
    assert w.shape == a.shape
    np.testing.assert_allclose(
        w,
        [[0.0, -math.pi, -math.pi], [-math.pi / 2, math.pi / 2, 7.0 - 2 * math.pi]],
        atol=1e-15,
    )


def test_wrap_angle_just_below_minus_pi():
    a = np.nextafter(-math.pi, -math.inf)
    w = float(wrap_angle(a))
    assert -math.pi <= w < math.pi


# --- rot2d --------------------------------------------------------------------------


def test_rot2d_vectorized_shape_and_values():
    a = np.linspace(-4.0, 4.0, 12).reshape(3, 4)
    r = rot2d(a)
    assert r.shape == (3, 4, 2, 2)
    for idx in np.ndindex(a.shape):
        np.testing.assert_allclose(r[idx], rot_z(a[idx])[:2, :2], atol=1e-15)
    assert rot2d(0.3).shape == (2, 2)


@FAST
@given(angles, st.tuples(st.floats(-5, 5), st.floats(-5, 5)).map(np.array))
def test_rot2d_rotates_counter_clockwise(a, x):
    r = rot2d(a)
    np.testing.assert_allclose(r.T @ r, np.eye(2), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(r), 1.0, atol=1e-12)
    y = r @ x
    assert abs(np.linalg.norm(y) - np.linalg.norm(x)) < 1e-12
    np.testing.assert_allclose(r @ [1.0, 0.0], [math.cos(a), math.sin(a)], atol=1e-15)
    # the angle from x to y is a (2D cross and dot)
    if np.linalg.norm(x) > 1e-6:
        ang = math.atan2(x[0] * y[1] - x[1] * y[0], x @ y)
        assert angle_diff(ang, a) < 1e-9
