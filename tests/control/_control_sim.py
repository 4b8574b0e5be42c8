"""Ideal kinematics for the controller tests (design.md §2), independent of the controller.

State: UAV focus ``x_c`` (3,) in W, camera rotation ``R_c``, UGV ground points ``p`` (N, 2).
Dynamics: ``ẋ_c = v_c``, ``Ṙ_c = R_c S(ω_c)`` (ω_c a given drift), ``ṗ_k = v_g,k``.
Features come from :meth:`PinholeCamera.project`, the errors from their definitions (not
from the controller), so the tests check the controller against the geometry.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from uavugv_env.sim.camera import PinholeCamera
from uavugv_env.sim.geometry import camera_rotation, exp_so3

CAMERA = PinholeCamera()


@dataclass
class State:
    x_c: np.ndarray
    rot_c: np.ndarray
    p: np.ndarray

    def moved(self, v_c, v_g, omega_c, dt: float) -> State:
        return State(
            self.x_c + dt * np.asarray(v_c),
            self.rot_c @ exp_so3(dt * np.asarray(omega_c)),
            self.p + dt * np.asarray(v_g),
        )


def observe(state: State) -> tuple[np.ndarray, np.ndarray]:
    """Features (N, 2) and depths (N,) of the UGV points."""
    return CAMERA.project(state.p, state.x_c, state.rot_c)


def task_error(features, sigma_d, gamma_d, visible=None) -> np.ndarray:
    """``e = (σ_d - σ, γ_d - γ)`` straight from the definitions (design.md §2)."""
    s = np.asarray(features)
    if visible is not None:
        s = s[visible]
    sigma = s.mean(axis=0)
    gamma = 0.5 * np.mean(np.sum((s - sigma) ** 2, axis=1))
    return np.array([sigma_d[0] - sigma[0], sigma_d[1] - sigma[1], gamma_d - gamma])


def command(ctrl, state: State, omega_c, **kw):
    s, z = observe(state)
    return ctrl.command(s, z, state.rot_c, omega_c, **kw)


def fd_error_rate(ctrl, state: State, omega_c, h: float = 1e-6, visible=None, **kw):
    """Central finite difference of the true error along the commanded motion.

    Returns ``(ė_fd (3,), e (3,), output)``.
    """
    out = command(ctrl, state, omega_c, visible=visible, **kw)
    plus = state.moved(out.v_c, out.v_g, omega_c, h)
    minus = state.moved(out.v_c, out.v_g, omega_c, -h)
    sd, gd = ctrl.sigma_d, ctrl.gamma_d
    e_p = task_error(observe(plus)[0], sd, gd, visible)
    e_m = task_error(observe(minus)[0], sd, gd, visible)
    e_0 = task_error(observe(state)[0], sd, gd, visible)
    return (e_p - e_m) / (2.0 * h), e_0, out


def simulate(ctrl, state: State, omega_c, dt: float, steps: int, visible=None, **kw):
    """Classical RK4 under the controller (re-evaluated at every stage); the rotation is
    integrated exactly, ``R(t + h) = R(t) exp(h S(ω_c))`` (ω_c is a constant drift).

    Returns times (T,), errors (T, 3) from the definitions, and the final state. With
    ``with_positions=True`` the true UGV positions are passed to the controller.
    """
    with_positions = kw.pop("with_positions", False)
    times = np.arange(steps + 1) * dt
    errors = np.empty((steps + 1, 3))
    sd, gd = ctrl.sigma_d, ctrl.gamma_d
    half_rot = exp_so3(0.5 * dt * np.asarray(omega_c))

    def rate(x_c, rot, p):
        s, z = CAMERA.project(p, x_c, rot)
        extra = {"positions": p} if with_positions else {}
        out = ctrl.command(s, z, rot, omega_c, visible=visible, **kw, **extra)
        return out.v_c, out.v_g

    for i in range(steps + 1):
        errors[i] = task_error(observe(state)[0], sd, gd, visible)
        if i == steps:
            break
        x, r0, p = state.x_c, state.rot_c, state.p
        r_half = r0 @ half_rot
        r_full = r_half @ half_rot
        c1, g1 = rate(x, r0, p)
        c2, g2 = rate(x + 0.5 * dt * c1, r_half, p + 0.5 * dt * g1)
        c3, g3 = rate(x + 0.5 * dt * c2, r_half, p + 0.5 * dt * g2)
        c4, g4 = rate(x + dt * c3, r_full, p + dt * g3)
        state = State(
            x + dt / 6.0 * (c1 + 2 * c2 + 2 * c3 + c4),
            r_full,
            p + dt / 6.0 * (g1 + 2 * g2 + 2 * g3 + g4),
        )
    return times, errors, state


def random_state(rng: np.random.Generator, n: int, tilt: float = 0.15) -> State:
    """A generic start: UGVs in a disc of radius 1–3 m, UAV 3–8 m above, small tilt."""
    radius = rng.uniform(1.0, 3.0)
    ang = rng.uniform(0.0, 2.0 * np.pi, n)
    rad = radius * np.sqrt(rng.uniform(0.05, 1.0, n))
    centre = rng.uniform(-2.0, 2.0, 2)
    p = centre + np.stack([rad * np.cos(ang), rad * np.sin(ang)], axis=1)
    x_c = np.array([*(centre + rng.uniform(-0.5, 0.5, 2)), rng.uniform(3.0, 8.0)])
    rot = camera_rotation(
        rng.uniform(-tilt, tilt), rng.uniform(-tilt, tilt), rng.uniform(-np.pi, np.pi)
    )
    return State(x_c, rot, p)


def log_slope(times: np.ndarray, values: np.ndarray) -> float:
    """Least-squares slope of ``log|values|`` against time."""
    return float(np.polyfit(times, np.log(np.abs(values)), 1)[0])
