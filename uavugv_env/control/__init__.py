"""The paper's analytic task-priority controller as a library (design.md §2; paper Sect. IV–V).

One camera-carrying UAV keeps N untagged UGVs in view by regulating the centroid σ and the
variance γ of their image features (the *primary task*, identity-free), while the UGVs
pursue *additional tasks* (formation on a circle, navigation, obstacle avoidance) whose
effect on the primary task the UAV compensates. Modules:

* :mod:`.primary`    — σ, γ, errors and Jacobians ``J = [J^c | J^g]``, ``J^ω`` (eq. 8–12);
* :mod:`.controller` — :class:`TaskPriorityController`: Scheme 1 / Scheme 2 (eq. 13–15),
  compensation (eq. 17–18), obstacle strategies, saturation, lost robots;
* :mod:`.formation`  — the formation term ``-J_φ† K_φ e_φ`` (eq. 19) with an O(N)
  Woodbury pseudoinverse and damping;
* :mod:`.obstacles`  — repulsive potential fields for circle and convex polygon obstacles;
* :mod:`.separation` — UGV–UGV collision avoidance (pairs closer than a safety distance,
  found on a uniform grid in O(N) on average);
* :mod:`.linalg`     — closed-form damped least-squares solves of the 2×2/3×3 Gram matrices.

Everything is vectorized over robots and costs O(N) per step. All velocities are in the
world frame (m/s), ω_c in the camera/body frame (rad/s). Only numpy is used; nothing here
imports the environments or Gymnasium.
"""

from .controller import OBSTACLE_STRATEGIES, ControlOutput, TaskPriorityController
from .formation import (
    formation_error,
    formation_jacobian,
    formation_pinv,
    formation_pinv_dense,
    formation_velocity,
    formation_velocity_dense,
    ring_spread_velocity,
)
from .linalg import damped_gram_solve
from .obstacles import obstacle_distance, repulsive_velocity
from .primary import PrimaryTask, primary_task
from .separation import (
    close_pairs,
    min_pair_distances,
    separation_error,
    separation_jacobian_dense,
    separation_velocity,
)

__all__ = [
    "close_pairs",
    "min_pair_distances",
    "ring_spread_velocity",
    "separation_error",
    "separation_jacobian_dense",
    "separation_velocity",
    "OBSTACLE_STRATEGIES",
    "ControlOutput",
    "PrimaryTask",
    "TaskPriorityController",
    "damped_gram_solve",
    "formation_error",
    "formation_jacobian",
    "formation_pinv",
    "formation_pinv_dense",
    "formation_velocity",
    "formation_velocity_dense",
    "obstacle_distance",
    "primary_task",
    "repulsive_velocity",
]
