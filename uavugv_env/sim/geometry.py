"""Rotations, skew matrices and frame helpers.

Frames (design.md §2): the world frame W has x east, y north, z up, and the ground is the
plane z = 0. The camera frame C has its origin at the focus, z along the optical axis,
x to image-right and y to image-down; the camera and UAV body frames coincide. A level,
down-looking camera with yaw ψ has ``R_c = Rz(ψ) · diag(1, -1, -1)``.

All angles are in radians, counter-clockwise positive about the named axis. Every function
accepts scalars or arrays where noted and never mutates its inputs.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "CAMERA_FROM_LEVEL",
    "camera_rotation",
    "camera_angles",
    "exp_so3",
    "log_so3",
    "rot_x",
    "rot_y",
    "rot_z",
    "rpy_to_matrix",
    "matrix_to_rpy",
    "skew",
    "unskew",
    "wrap_angle",
    "rot2d",
]

#: Fixed rotation from a level, forward-left-up frame to the down-looking camera frame:
#: a half turn about x (image-right = x, image-down = -y, optical axis = -z).
CAMERA_FROM_LEVEL = np.diag([1.0, -1.0, -1.0])


def rot_x(angle: float) -> np.ndarray:
    """Rotation by ``angle`` (rad) about x."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(angle: float) -> np.ndarray:
    """Rotation by ``angle`` (rad) about y."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(angle: float) -> np.ndarray:
    """Rotation by ``angle`` (rad) about z."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rot2d(angle):
    """Planar rotation matrix; vectorized: ``angle`` of shape (...) gives (..., 2, 2)."""
    c, s = np.cos(angle), np.sin(angle)
    return np.stack([np.stack([c, -s], axis=-1), np.stack([s, c], axis=-1)], axis=-2)


def rpy_to_matrix(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """Z-Y-X (yaw, pitch, roll) Euler angles to a rotation: ``Rz(yaw) Ry(pitch) Rx(roll)``."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def matrix_to_rpy(rot: np.ndarray) -> tuple[float, float, float]:
    """Inverse of :func:`rpy_to_matrix` (pitch in [-π/2, π/2])."""
    pitch = float(np.arcsin(np.clip(-rot[2, 0], -1.0, 1.0)))
    roll = float(np.arctan2(rot[2, 1], rot[2, 2]))
    yaw = float(np.arctan2(rot[1, 0], rot[0, 0]))
    return roll, pitch, yaw


def camera_rotation(roll: float = 0.0, pitch: float = 0.0, yaw: float = 0.0) -> np.ndarray:
    """Camera-to-world rotation ``R_c`` for a UAV with the given attitude.

    The attitude angles are those of the UAV's level (forward-left-up) body frame; the
    camera looks down: ``R_c = Rz(yaw) Ry(pitch) Rx(roll) · diag(1, -1, -1)``. At zero roll
    and pitch this is design.md's ``Rz(ψ) · diag(1, -1, -1)``.
    """
    r = rpy_to_matrix(roll, pitch, yaw)
    r[:, 1:] *= -1.0  # · diag(1, -1, -1)
    return r


def camera_angles(rot_c: np.ndarray) -> tuple[float, float, float]:
    """(roll, pitch, yaw) of the UAV from a camera rotation; inverse of :func:`camera_rotation`."""
    return matrix_to_rpy(rot_c @ CAMERA_FROM_LEVEL.T)


def skew(w) -> np.ndarray:
    """The skew matrix ``S(w)`` with ``S(w) x = w × x``; vectorized over leading axes."""
    w = np.asarray(w, dtype=float)
    out = np.zeros(w.shape[:-1] + (3, 3))
    out[..., 0, 1] = -w[..., 2]
    out[..., 0, 2] = w[..., 1]
    out[..., 1, 0] = w[..., 2]
    out[..., 1, 2] = -w[..., 0]
    out[..., 2, 0] = -w[..., 1]
    out[..., 2, 1] = w[..., 0]
    return out


def unskew(m: np.ndarray) -> np.ndarray:
    """Inverse of :func:`skew` (takes the skew-symmetric part)."""
    m = np.asarray(m, dtype=float)
    return 0.5 * np.stack(
        [m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] - m[..., 0, 1]],
        axis=-1,
    )


def exp_so3(w) -> np.ndarray:
    """Rodrigues' formula: the rotation ``exp(S(w))`` for a rotation vector ``w`` (rad)."""
    w = np.asarray(w, dtype=float)
    theta = float(np.linalg.norm(w))
    k = skew(w)
    if theta < 1e-8:
        return np.eye(3) + k + 0.5 * k @ k
    return np.eye(3) + (np.sin(theta) / theta) * k + ((1.0 - np.cos(theta)) / theta**2) * k @ k


def log_so3(rot: np.ndarray) -> np.ndarray:
    """Rotation vector ``w`` with ``exp_so3(w) = rot`` (angle in [0, π]).

    The angle is ``atan2(|vee(R - R^T)| / 2, (tr R - 1) / 2)``, accurate over the whole
    range; near a half turn the axis comes from the symmetric part of R, with its sign
    taken from the skew part.
    """
    r = np.asarray(rot, dtype=float)
    w_sin = unskew(r)  # sin(θ) · axis
    sin_t = float(np.linalg.norm(w_sin))
    cos_t = (np.trace(r) - 1.0) / 2.0
    theta = float(np.arctan2(sin_t, cos_t))
    if theta < 1e-8:
        return w_sin
    if cos_t > -0.9:
        return (theta / sin_t) * w_sin
    # Near π: (R + R^T)/2 - cos θ I = (1 - cos θ) a a^T.
    sym = 0.5 * (r + r.T) - cos_t * np.eye(3)
    i = int(np.argmax(np.diag(sym)))
    axis = sym[:, i] / np.sqrt(max(sym[i, i], 1e-300))
    axis /= np.linalg.norm(axis)
    if float(axis @ w_sin) < 0.0:
        axis = -axis
    return theta * axis


def wrap_angle(angle):
    """Wrap angles (rad) to [-π, π)."""
    out = (np.asarray(angle) + np.pi) % (2.0 * np.pi) - np.pi
    # (a + π) % 2π can round up to 2π for a + π just below 0.
    return np.where(out >= np.pi, out - 2.0 * np.pi, out)
