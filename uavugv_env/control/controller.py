"""The task-priority controller of the paper (Sect. IV–V, eq. 8–19) as a pure function.

Symbols (units in brackets; design.md §2 and :mod:`uavugv_env.control.primary`):

* ``e = (e_σ, e_γ) = (σ_d - σ, γ_d - γ)`` primary-task error (image units);
  ``K = diag(K_σ, K_γ)`` [1/s]; ``J = [J^c | J^g]`` and ``J^ω`` its Jacobians;
* ``v = (v_c, v_g,1 … v_g,N)``: UAV velocity ``v_c ∈ R³`` and UGV velocities
  ``v_g,k ∈ R²``, all in the world frame [m/s]; ``ω_c`` the measured body rate [rad/s];
* ``f = K e - J^ω ω_c``                                                   (eq. 13)

Primary task, with a right inverse ``G`` (``J G = I``; the paper writes GJ = I):

    Scheme 1:  G = [(J^c)⁻¹; 0]       the UAV alone holds the primary task      (eq. 15)
    Scheme 2:  G = J† = Jᵀ (J Jᵀ)⁻¹   minimum-norm cooperation of all robots
               J Jᵀ = J^c J^cᵀ + Σ_k J^g_k J^g_kᵀ   (3×3, accumulated in O(N))

so that ``ė = -J v - J^ω ω_c = -K e`` (Prop. 1, eq. 14).

Additional UGV terms (eq. 16–19), each compensated on the UAV:

    ṽ_φ   = -J_φ† K_φ e_φ                           formation (eq. 19, :mod:`.formation`)
    ṽ_ρ                                             ring spread: even angular spacing, in
                                                    the formation's null space
                                                    (:func:`.formation.ring_spread_velocity`)
    v_rep                                           obstacle avoidance (:mod:`.obstacles`)
    ṽ_s   = -½ J_sᵀ K_s e_s                         UGV–UGV collision avoidance
                                                    (:mod:`.separation`)
    v_I                                             navigation, on every UGV and (v_I, 0) on
                                                    the UAV; ``J (v_I,0, v_I, …, v_I) = 0``
    Δv_g  = v_g - (G f)_g - v_I                     every UGV deviation from the nominal
    ṽ_c   = -(J^c)⁻¹ J^g Δv_g                       UAV compensation (eq. 18, sign fixed)

With ``ṽ_c`` the full command still satisfies ``J v = f``, hence ``ė = -K e`` whatever the
additional terms are. Obstacle strategies for a UGV that is avoiding (``avoiding[k]``):

* ``"add"``:      ``v_g,k = (G f)_k + ṽ_φ,k + ṽ_ρ,k + v_rep,k + v_I``;
* ``"override"``: ``v_g,k = v_rep,k`` (every other term of that UGV dropped);
* ``"priority"``: ``v_g,k = v_rep,k + (I - n_k n_kᵀ)((G f)_k + ṽ_φ,k + ṽ_ρ,k + v_I)``, with
  ``n_k = v_rep,k/|v_rep,k|``: avoidance is the top-priority task ``n_kᵀ v_g,k``, the
  other terms act only in its null space (if the repulsions cancel, ``v_rep,k = 0``, nothing
  is projected).

The collision-avoidance term ``ṽ_s`` is a safety term: it is added under every strategy
(never dropped or projected), ``v_g,k ← v_g,k + ṽ_s,k``. Both it and ``ṽ_ρ`` are off unless
``separation_distance_m`` / ``ring_spread_gain`` are set, and need ``positions``.

In all three the UAV compensates ``Δv_g``, so the primary task is kept. In Scheme 1 the UGV
command is exactly the sum of the additional terms.

Saturation. With limits ``v_c,max`` and ``v_g,max`` (Euclidean norms) the WHOLE command is
scaled by one factor ``α = min(1, v_c,max/|v_c|, v_g,max/max_k |v_g,k|) ∈ (0, 1]``; the
direction of ``v`` is kept and, while saturated, ``ė = -α K e - (1 - α) J^ω ω_c`` (the
exponential decay slows to rate αK; with no rotational drift exactly ``ė = -α K e``).

Robustness.

* Damping: every inverse is the damped least-squares ``Jᵀ (J Jᵀ + λ² I)⁻¹`` of
  :mod:`.linalg`, with ``λ = 0`` (exact) while the smallest singular value of the inverted
  block is above ``damping_rel`` times its largest (γ → 0 and coincident features make
  ``J^c`` singular, since ``det J^c ∝ γ``). While damped, ``J G ≠ I`` and the compensation
  is approximate, so ė departs (boundedly) from -K e; :attr:`ControlOutput.damped` says
  so. The formation pseudoinverse is damped as in :mod:`.formation` (a UGV on the
  centroid, collinear UGVs).
* Lost robots: the primary task is computed on the visible set only (``visible`` mask).
  A lost UGV has ``J^g_k = 0``: it gets no primary term (in Scheme 2 it receives only the
  additional-task terms), and its motion is not compensated — it moves no feature, so it
  cannot perturb the task until it re-enters the image, where its feature makes a jump
  in σ and γ. The formation and obstacle terms still use all positions (they come from
  localization/odometry, not from the image).
* One visible feature: ``γ ≡ 0``, so the variance row is dropped (rank-2 task, centroid
  only): the UAV acts with its horizontal velocity only (``v_c,z = 0``), ``J^c`` is
  replaced by its horizontal 2×2 block, and the compensation cancels centroid effects only.
* No visible feature: there is no primary task; primary and compensation terms are zero
  (the UAV gets only the navigation velocity) and :attr:`ControlOutput.task` is ``None``.
* Finite output: inputs are validated (``ValueError`` naming the argument for mis-shaped,
  non-finite or out-of-range input, see :mod:`._validation` for the bounds), and with those
  bounds every intermediate is finite, so the command is finite.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from . import _validation as val
from .formation import (
    DEFAULT_DAMPING_REL,
    MIN_DAMPING_M,
    formation_velocity_unchecked,
    ring_spread_velocity_unchecked,
)
from .linalg import damped_gram_solve
from .obstacles import Obstacle, check_obstacles, repulsive_velocity_unchecked
from .primary import PrimaryTask, _check_depths, compute_primary_task
from .separation import separation_velocity_unchecked

__all__ = ["ControlOutput", "TaskPriorityController", "OBSTACLE_STRATEGIES"]

OBSTACLE_STRATEGIES = ("add", "override", "priority")


@dataclass(frozen=True)
class ControlOutput:
    """One command of :class:`TaskPriorityController` and its separated terms.

    The terms are before saturation, and they add up:
    ``v_c = saturation · (primary_c + compensation + navigation_c)`` and
    ``v_g = saturation · (primary_g + formation + spread + obstacle + separation +
    navigation_g)``. For an
    avoiding UGV under ``"override"``/``"priority"`` the terms are as applied (zeroed or
    projected).

    Attributes:
        v_c: (3,) UAV velocity command, world frame (m/s).
        v_g: (N, 2) UGV velocity commands, world frame (m/s).
        primary_c: (3,) ``(G f)_c``, the UAV's primary term (m/s).
        primary_g: (N, 2) ``(G f)_g`` (zero in Scheme 1).
        formation: (N, 2) formation term ``ṽ_φ`` (zero when disabled).
        obstacle: (N, 2) repulsive term ``v_rep``.
        separation: (N, 2) UGV–UGV collision-avoidance term ``ṽ_s`` (zero when disabled).
        spread: (N, 2) ring-spread term ``ṽ_ρ`` (zero when disabled).
        navigation_c: (3,) ``(v_I, 0)``.
        navigation_g: (N, 2) ``v_I`` per UGV.
        compensation: (3,) UAV compensation ``ṽ_c``.
        saturation: the common scale α ∈ (0, 1].
        avoiding: (N,) bool, obstacle avoidance active per UGV.
        separating: (N,) bool, the UGV is closer than the safety distance to another.
        damped: True if any inverse was damped (near a singular configuration).
        task: the :class:`PrimaryTask` used (``None`` when no feature is visible).
    """

    v_c: np.ndarray
    v_g: np.ndarray
    primary_c: np.ndarray
    primary_g: np.ndarray
    formation: np.ndarray
    obstacle: np.ndarray
    navigation_c: np.ndarray
    navigation_g: np.ndarray
    compensation: np.ndarray
    saturation: float
    avoiding: np.ndarray
    damped: bool
    task: PrimaryTask | None = field(repr=False)
    separation: np.ndarray | None = None
    spread: np.ndarray | None = None
    separating: np.ndarray | None = None


def _right_inverse_apply(jc: np.ndarray, jg2: np.ndarray | None, b: np.ndarray, eps: float):
    """``(Jᵀ y, y, λ²)`` with ``y = (J Jᵀ + λ² I)⁻¹ b`` for ``J = [jc | jg2]``."""
    a = jc @ jc.T
    if jg2 is not None:
        a = a + jg2 @ jg2.T
    y, lam2 = damped_gram_solve(a, b, eps)
    return jc.T @ y, y, lam2


@dataclass(frozen=True, kw_only=True)
class TaskPriorityController:
    """The analytic task-priority controller (paper eq. 13–19; design.md §2).

    Gains and limits are fixed at construction and validated (``ValueError`` naming the
    field, its value and the allowed range); :meth:`command` is pure.

    Args:
        scheme: 1 (UAV alone holds the primary task) or 2 (pseudoinverse cooperation).
        k_sigma: K_σ (1/s) > 0, a number or 2 numbers (diagonal).
        k_gamma: K_γ (1/s) > 0.
        sigma_d: desired centroid σ_d (normalized image coordinates).
        gamma_d: desired variance γ_d > 0 (normalized image units²).
        formation_radius_m: R (m) of the formation circle; ``None`` disables formation.
        k_formation: K_φ (1/s) > 0.
        formation_damping_m: damping length ε (m) of the formation pseudoinverse;
            ``None`` means ``0.05 R`` (:data:`.formation.DEFAULT_DAMPING_REL`).
        obstacle_strategy: ``"add"``, ``"override"`` or ``"priority"``.
        obstacle_gain: η (m³/s) > 0 of the repulsive field.
        obstacle_influence_m: influence distance ρ₀ (m) > 0.
        obstacle_max_speed_mps: cap on each UGV's repulsive speed (m/s) > 0.
        separation_distance_m: safety distance d_s (m) of the UGV–UGV collision
            avoidance (:mod:`.separation`) between the points B; ``None`` disables it.
        k_separation: K_s (1/s) > 0.
        separation_max_speed_mps: cap on each UGV's separation speed (m/s) > 0.
        ring_spread_gain: K_ρ (1/s) > 0 of the ring-spread term (even spacing on the
            formation circle, :func:`.formation.ring_spread_velocity`; only with the
            formation); ``None`` disables it.
        max_uav_speed_mps: limit on ``|v_c|`` (m/s) > 0, or ``None`` (no limit).
        max_ugv_speed_mps: limit on each ``|v_g,k|`` (m/s) > 0, or ``None`` (no limit).
        damping_rel: relative singular-value threshold ε_rel ∈ [1e-6, 0.5] of the damped
            inverses (:mod:`.linalg`).

    Example:
        >>> import numpy as np
        >>> from uavugv_env.sim.geometry import camera_rotation
        >>> ctrl = TaskPriorityController(scheme=2, k_sigma=1.0, k_gamma=1.0, gamma_d=0.02)
        >>> s = np.array([[0.1, 0.0], [-0.1, 0.05], [0.0, -0.1]])
        >>> out = ctrl.command(s, np.full(3, 5.0), camera_rotation(), np.zeros(3))
        >>> out.v_c.shape, out.v_g.shape, out.saturation
        ((3,), (3, 2), 1.0)
    """

    scheme: int = 2
    k_sigma: float | Sequence[float] = 1.0
    k_gamma: float = 1.0
    sigma_d: Sequence[float] = (0.0, 0.0)
    gamma_d: float = 0.05
    formation_radius_m: float | None = None
    k_formation: float = 1.0
    formation_damping_m: float | None = None
    obstacle_strategy: str = "add"
    obstacle_gain: float = 0.1
    obstacle_influence_m: float = 1.0
    obstacle_max_speed_mps: float = 1.0
    separation_distance_m: float | None = None
    k_separation: float = 2.0
    separation_max_speed_mps: float = 1.0
    ring_spread_gain: float | None = None
    max_uav_speed_mps: float | None = None
    max_ugv_speed_mps: float | None = None
    damping_rel: float = 1e-3

    def __post_init__(self) -> None:
        if self.scheme not in (1, 2) or isinstance(self.scheme, bool):
            raise ValueError(f"scheme={self.scheme!r} is not one of (1, 2)")
        ks = val.check_gain("k_sigma", self.k_sigma, 2)
        kg = val.check_scalar("k_gamma", self.k_gamma, 0.0, val.MAX_PARAM, low_open=True)
        object.__setattr__(self, "_gains", np.array([ks[0], ks[1], kg]))
        sd = val.check_array(f"sigma_d={self.sigma_d!r}", self.sigma_d, (2,), val.MAX_FEATURE)
        object.__setattr__(self, "sigma_d", (float(sd[0]), float(sd[1])))
        object.__setattr__(self, "_sigma_d", sd)
        val.check_scalar("gamma_d", self.gamma_d, 0.0, val.MAX_FEATURE**2, low_open=True)
        if self.formation_radius_m is not None:
            val.check_scalar(
                "formation_radius_m", self.formation_radius_m, 1e-6, val.MAX_POSITION_M
            )
        val.check_scalar("k_formation", self.k_formation, 0.0, val.MAX_PARAM, low_open=True)
        if self.formation_damping_m is not None:
            val.check_scalar(
                "formation_damping_m",
                self.formation_damping_m,
                MIN_DAMPING_M,
                val.MAX_POSITION_M,
            )
        if self.obstacle_strategy not in OBSTACLE_STRATEGIES:
            raise ValueError(
                f"obstacle_strategy={self.obstacle_strategy!r} is not one of {OBSTACLE_STRATEGIES}"
            )
        val.check_scalar("obstacle_gain", self.obstacle_gain, 0.0, val.MAX_PARAM, low_open=True)
        val.check_scalar(
            "obstacle_influence_m", self.obstacle_influence_m, 1e-3, val.MAX_POSITION_M
        )
        val.check_scalar(
            "obstacle_max_speed_mps",
            self.obstacle_max_speed_mps,
            0.0,
            val.MAX_PARAM,
            low_open=True,
        )
        if self.separation_distance_m is not None:
            val.check_scalar(
                "separation_distance_m", self.separation_distance_m, 1e-6, val.MAX_POSITION_M
            )
        val.check_scalar("k_separation", self.k_separation, 0.0, val.MAX_PARAM, low_open=True)
        val.check_scalar(
            "separation_max_speed_mps",
            self.separation_max_speed_mps,
            0.0,
            val.MAX_PARAM,
            low_open=True,
        )
        if self.ring_spread_gain is not None:
            val.check_scalar(
                "ring_spread_gain", self.ring_spread_gain, 0.0, val.MAX_PARAM, low_open=True
            )
        for name in ("max_uav_speed_mps", "max_ugv_speed_mps"):
            value = getattr(self, name)
            if value is not None:
                val.check_scalar(name, value, 0.0, val.MAX_PARAM, low_open=True)
        val.check_scalar("damping_rel", self.damping_rel, 1e-6, 0.5)

    @property
    def gains(self) -> np.ndarray:
        """``diag(K)`` as (3,): (K_σ1, K_σ2, K_γ) in 1/s."""
        return self._gains.copy()

    @property
    def formation_damping(self) -> float:
        """The damping length ε (m) actually used by the formation term."""
        if self.formation_damping_m is not None:
            return float(self.formation_damping_m)
        return max(DEFAULT_DAMPING_REL * float(self.formation_radius_m or 0.0), MIN_DAMPING_M)

    def command(
        self,
        features,
        depths,
        rot_c,
        omega_c,
        positions=None,
        obstacles: Sequence[Obstacle] = (),
        nav_velocity=None,
        visible=None,
    ) -> ControlOutput:
        """Velocity commands ``v = G f + [ṽ_c; ṽ_g] + v_I``, saturated by α.

        The law (paper eq. 13–19, design.md §2; see the module docstring for the damping,
        lost-robot and single-feature rules)::

            f     = K e - J^ω ω_c                              (eq. 13)
            v_c   = α [ (G f)_c + ṽ_c + (v_I, 0) ]
            v_g,k = α [ (G f)_k + ṽ_φ,k + ṽ_ρ,k + v_rep,k + ṽ_s,k + v_I ]   ("add")
            ṽ_c   = -(J^c)⁻¹ J^g Δv_g                          (eq. 18, sign fixed)

        where ``e = (σ_d - σ, γ_d - γ)`` (eq. 9, 11) from the visible ``features``,
        ``K = diag(k_sigma, k_gamma)``, ``J = [J^c | J^g]``, ``J^ω`` (eq. 8, 10, 12),
        ``G = [(J^c)⁻¹; 0]`` (Scheme 1, eq. 15) or ``J†`` (Scheme 2), ``ṽ_φ = -J_φ† K_φ e_φ``
        (eq. 19) the formation term, ``ṽ_ρ`` the ring spread, ``ṽ_s`` the UGV–UGV
        collision avoidance, ``v_rep`` the repulsive velocity, ``v_I`` the
        navigation velocity, ``Δv_g`` the UGV deviation from ``(G f)_g + v_I`` and α the
        saturation factor. Then ``ė = -α K e - (1 - α) J^ω ω_c`` (``-K e`` unsaturated).

        Args:
            features: (N, 2) normalized image features ``s_k`` in robot order (rows of
                robots with ``visible[k] = False`` are ignored; they may be NaN).
            depths: (N,) depths ``z_k`` (m), in [1e-3, 1e5] for visible robots.
            rot_c: (3, 3) camera-to-world rotation ``R_c``.
            omega_c: (3,) body rate ω_c in the camera frame (rad/s), ``|ω| ≤ 1e3``.
            positions: (N, 2) planar UGV positions (m), any frame consistent with the
                velocities (only relative positions matter for the formation; the
                obstacles must be in the same frame). Required with formation/obstacles.
            obstacles: circle and convex polygon obstacles.
            nav_velocity: (2,) common planar velocity v_I (m/s), or ``None`` (zero).
            visible: (N,) boolean mask of the features in view; ``None`` = all.

        Returns:
            A :class:`ControlOutput`.

        Raises:
            ValueError: naming the argument, for mis-shaped, non-finite or out-of-range
                input.
        """
        s = val.check_shape("features", features, (None, 2))
        n = s.shape[0]
        if n < 1:
            raise ValueError("features has shape (0, 2); expected at least one robot")
        vis = val.check_visible(visible, n)
        mask = None if vis.all() else vis
        s = val.check_array("features", s, (n, 2), val.MAX_FEATURE, mask)
        z = _check_depths(depths, n, mask)
        r = val.check_rotation(rot_c)
        w = val.check_array("omega_c", omega_c, (3,), val.MAX_OMEGA_RADPS)
        obs = check_obstacles(obstacles)
        need_positions = (
            self.formation_radius_m is not None
            or self.separation_distance_m is not None
            or len(obs) > 0
        )
        if positions is None:
            if need_positions:
                raise ValueError(
                    "positions is required when formation_radius_m or separation_distance_m "
                    "is set or obstacles are given"
                )
            p = None
        else:
            p = val.check_array("positions", positions, (n, 2), val.MAX_POSITION_M)
        if nav_velocity is None:
            v_i = None
        else:
            v_i = val.check_array("nav_velocity", nav_velocity, (2,), val.MAX_NAV_SPEED_MPS)
        return self._command(s, z, r, w, p, obs, v_i, vis)

    def _command(self, s, z, r, w, p, obs, v_i, vis) -> ControlOutput:
        n = s.shape[0]
        eps = self.damping_rel
        damped = False
        prim_c = np.zeros(3)
        prim_g = np.zeros((n, 2))
        task = None
        jc = jg2 = None
        if vis.any():
            task = compute_primary_task(s, z, r, self._sigma_d, float(self.gamma_d), vis)
            f = self._gains * task.error - task.J_w @ w
            if task.rows == 3:
                jc = task.J_c
                jg2 = task.J_g_stack.reshape(3, 2 * n)
            else:  # one feature: centroid rows, horizontal UAV velocity only
                f = f[:2]
                jc = task.J_c[:2, :2]
                jg2 = task.J_g_stack[:2].reshape(2, 2 * n)
            if self.scheme == 1:
                x, _, lam2 = _right_inverse_apply(jc, None, f, eps)
            else:
                x, y, lam2 = _right_inverse_apply(jc, jg2, f, eps)
                prim_g = (y @ jg2).reshape(n, 2)
            prim_c[: x.shape[0]] = x
            damped = lam2 > 0.0

        # Additional UGV terms.
        if self.formation_radius_m is not None:
            form, _ = formation_velocity_unchecked(
                p,
                float(self.formation_radius_m),
                float(self.k_formation),
                self.formation_damping,
            )
            if self.ring_spread_gain is not None:
                spread = ring_spread_velocity_unchecked(
                    p, float(self.ring_spread_gain), self.formation_damping
                )
            else:
                spread = np.zeros((n, 2))
        else:
            form = np.zeros((n, 2))
            spread = np.zeros((n, 2))
        if self.separation_distance_m is not None:
            sep, separating = separation_velocity_unchecked(
                p,
                float(self.separation_distance_m),
                float(self.k_separation),
                float(self.separation_max_speed_mps),
            )
        else:
            sep = np.zeros((n, 2))
            separating = np.zeros(n, dtype=bool)
        if obs:
            rep, avoiding = repulsive_velocity_unchecked(
                p,
                obs,
                float(self.obstacle_gain),
                float(self.obstacle_influence_m),
                float(self.obstacle_max_speed_mps),
            )
        else:
            rep = np.zeros((n, 2))
            avoiding = np.zeros(n, dtype=bool)
        nav_c = np.zeros(3)
        if v_i is not None:
            nav_c[:2] = v_i
            nav_g = np.broadcast_to(v_i, (n, 2)).copy()
        else:
            nav_g = np.zeros((n, 2))

        # Nominal UGV motion (G f)_g + v_I satisfies J v = f together with the UAV's terms.
        nominal = prim_g + nav_g
        if avoiding.any() and self.obstacle_strategy != "add":
            idx = np.flatnonzero(avoiding)
            if self.obstacle_strategy == "override":
                for term in (prim_g, form, spread, nav_g):
                    term[idx] = 0.0
            else:  # "priority": project the other terms on the null space of n_k^T
                rv = rep[idx]
                norm = np.sqrt(rv[:, 0] * rv[:, 0] + rv[:, 1] * rv[:, 1])
                unit = rv / np.where(norm > 0.0, norm, 1.0)[:, None]
                for term in (prim_g, form, spread, nav_g):
                    t = term[idx]
                    term[idx] = t - unit * (t[:, 0] * unit[:, 0] + t[:, 1] * unit[:, 1])[:, None]
        v_g = prim_g + form + spread + rep + sep + nav_g
        delta = v_g - nominal

        comp = np.zeros(3)
        if task is not None and np.any(delta):
            b = jg2 @ delta.reshape(-1)
            x, _, lam2 = _right_inverse_apply(jc, None, b, eps)
            comp[: x.shape[0]] = -x
            damped = damped or lam2 > 0.0
        v_c = prim_c + comp + nav_c

        alpha = 1.0
        if self.max_uav_speed_mps is not None:
            speed = float(np.sqrt(v_c @ v_c))
            if speed > self.max_uav_speed_mps:
                alpha = self.max_uav_speed_mps / speed
        if self.max_ugv_speed_mps is not None:
            speed = float(np.sqrt(np.max(v_g[:, 0] * v_g[:, 0] + v_g[:, 1] * v_g[:, 1])))
            if speed > self.max_ugv_speed_mps:
                alpha = min(alpha, self.max_ugv_speed_mps / speed)
        if alpha < 1.0:
            v_out_c = alpha * v_c
            v_out_g = alpha * v_g
        else:
            v_out_c = v_c
            v_out_g = v_g
        return ControlOutput(
            v_c=v_out_c,
            v_g=v_out_g,
            primary_c=prim_c,
            primary_g=prim_g,
            formation=form,
            obstacle=rep,
            navigation_c=nav_c,
            navigation_g=nav_g,
            compensation=comp,
            saturation=alpha,
            avoiding=avoiding,
            damped=bool(damped),
            task=task,
            separation=sep,
            spread=spread,
            separating=separating,
        )
