"""Decentralized obstacle avoidance by repulsive potential fields (paper Sect. V-C).

Each UGV computes its own repulsive velocity from the obstacles within the influence
distance ρ₀; no other robot's state is used (decentralized). Symbols: ``p_k`` the UGV's
representative point (m), ``ρ`` its signed distance to an obstacle's boundary (m, negative
inside), ``n`` the outward unit direction (from the obstacle towards the robot; inside, the
direction of the nearest way out). With the Khatib potential
``U(ρ) = (η/2)(1/ρ - 1/ρ₀)²`` for ``0 < ρ < ρ₀``:

    v_rep = -∇U = η (1/ρ - 1/ρ₀) / ρ² · n              (η in m³/s, so v_rep in m/s)

capped at ``v_max`` (m/s); at or inside the boundary (``ρ ≤ 0``) the speed is ``v_max``,
outward. Contributions of several obstacles are summed and the sum is capped at ``v_max``.
A UGV is *avoiding* while any obstacle is closer than ρ₀. Distances are those of the
representative point: inflate the obstacles by the robot radius to keep the body clear.

Distances. Circle (centre c, radius r): ``ρ = |p - c| - r``, ``n = (p - c)/|p - c|``
(``+x`` at the exact centre). Convex polygon: the distance to its boundary. Outside, the
distance to the nearest edge segment, ``n`` from the nearest boundary point to p; inside
(all edge-line distances ``h_i = (p - a_i)ᵀ n_i ≤ 0``), ``ρ = max_i h_i`` and ``n`` is the
outward normal of that edge (exact for a convex polygon, and well defined on the boundary).
All of it is vectorized over robots (and edges); the loop is over obstacles only. The
geometry lives on the obstacle classes (``distance_and_normal`` of
:class:`~uavugv_env.sim.config.CircleObstacle` and ``PolygonObstacle``), so the
controller, the env's obstacle sensor and the image renderer share one implementation.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..sim.config import CircleObstacle, PolygonObstacle

__all__ = ["obstacle_distance", "repulsive_velocity"]

Obstacle = CircleObstacle | PolygonObstacle


def obstacle_distance(positions, obstacle: Obstacle) -> tuple[np.ndarray, np.ndarray]:
    """Signed distance ρ (N,) (m, negative inside) and outward unit direction n (N, 2)."""
    p = np.asarray(positions, dtype=float)
    if p.ndim != 2 or p.shape[1] != 2:
        raise ValueError(f"positions has shape {p.shape}; expected (N, 2)")
    if not np.all(np.isfinite(p)):
        raise ValueError("positions contains non-finite values (NaN or inf)")
    if isinstance(obstacle, (CircleObstacle, PolygonObstacle)):
        return obstacle.distance_and_normal(p)
    raise ValueError(
        f"obstacle={obstacle!r} must be a CircleObstacle or a PolygonObstacle "
        "(uavugv_env.sim.config)"
    )


def check_obstacles(obstacles) -> tuple[Obstacle, ...]:
    """The obstacles as a tuple, each a Circle/PolygonObstacle (``ValueError`` otherwise)."""
    if isinstance(obstacles, (CircleObstacle, PolygonObstacle)):
        obstacles = (obstacles,)
    if not isinstance(obstacles, Sequence):
        raise ValueError(f"obstacles={obstacles!r} must be a sequence of obstacles")
    for i, obs in enumerate(obstacles):
        if not isinstance(obs, (CircleObstacle, PolygonObstacle)):
            raise ValueError(
                f"obstacles[{i}]={obs!r} must be a CircleObstacle or a PolygonObstacle"
            )
    return tuple(obstacles)


def repulsive_velocity(
    positions,
    obstacles: Sequence[Obstacle],
    gain: float,
    influence_m: float,
    max_speed_mps: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Each UGV's repulsive velocity (see the module docstring).

    Args:
        positions: (N, 2) UGV representative points (m).
        obstacles: circle and convex polygon obstacles.
        gain: η (m³/s) > 0.
        influence_m: influence distance ρ₀ (m) > 0.
        max_speed_mps: cap v_max on each UGV's repulsive speed (m/s) > 0.

    Returns:
        ``(velocity (N, 2) m/s, active (N,) bool)``.
    """
    p = np.asarray(positions, dtype=float)
    obs = check_obstacles(obstacles)
    for name, value in (
        ("gain", gain),
        ("influence_m", influence_m),
        ("max_speed_mps", max_speed_mps),
    ):
        if not (np.isfinite(value) and 0.0 < value <= 1e6):
            raise ValueError(f"{name}={value!r} is outside the allowed range (0, 1e6]")
    return repulsive_velocity_unchecked(
        p, obs, float(gain), float(influence_m), float(max_speed_mps)
    )


def repulsive_velocity_unchecked(
    p: np.ndarray,
    obstacles: tuple[Obstacle, ...],
    gain: float,
    influence_m: float,
    max_speed_mps: float,
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`repulsive_velocity` without validation of the numeric arguments."""
    n_rob = p.shape[0]
    v = np.zeros((n_rob, 2))
    active = np.zeros(n_rob, dtype=bool)
    floor = 1e-6 * influence_m
    for obs in obstacles:
        rho, n = obstacle_distance(p, obs)
        near = rho < influence_m
        if not near.any():
            continue
        rc = np.maximum(rho, floor)
        speed = np.where(
            rho > 0.0,
            np.minimum(gain * (1.0 / rc - 1.0 / influence_m) / (rc * rc), max_speed_mps),
            max_speed_mps,
        )
        speed = np.where(near, speed, 0.0)
        v += speed[:, None] * n
        active |= near
    if active.any():
        norm = np.sqrt(v[:, 0] * v[:, 0] + v[:, 1] * v[:, 1])
        over = norm > max_speed_mps
        if over.any():
            v[over] *= (max_speed_mps / norm[over])[:, None]
    return v, active
