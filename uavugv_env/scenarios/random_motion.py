"""Smooth random UGV velocities: the paper's "random motion" phase (Sect. VII).

Each UGV's point velocity follows an independent two-dimensional Ornstein–Uhlenbeck
process, discretized exactly at the control period ``dt``:

    u_{t+1} = a u_t + sqrt(1 - a²) · speed_std · ξ_t,    a = exp(-dt / time_constant_s)

plus an optional pull ``-k_home (p_k - home)`` towards a home point that keeps the team in a
region (e.g. under a hovering UAV). Speeds are capped at ``max_speed_mps`` keeping the
direction. Random numbers come from the generator passed in, in a fixed order.
"""

from __future__ import annotations

import numpy as np

__all__ = ["SmoothRandomVelocities", "SumOfSinesVelocities"]


class SmoothRandomVelocities:
    """Ornstein–Uhlenbeck point velocities for N UGVs (module docstring).

    Args:
        num_ugvs: N.
        speed_std_mps: stationary standard deviation of each velocity component.
        time_constant_s: correlation time of the velocities.
        max_speed_mps: speed cap per robot.
        k_home: gain (1/s) of the pull towards ``home`` (0 disables it).
        home: (2,) point in W the pull aims at.
    """

    def __init__(
        self,
        num_ugvs: int,
        speed_std_mps: float = 0.25,
        time_constant_s: float = 2.0,
        max_speed_mps: float = 0.5,
        k_home: float = 0.0,
        home=(0.0, 0.0),
    ) -> None:
        if speed_std_mps < 0 or not np.isfinite(speed_std_mps):
            raise ValueError(f"speed_std_mps={speed_std_mps!r} must be finite and >= 0")
        if time_constant_s <= 0 or not np.isfinite(time_constant_s):
            raise ValueError(f"time_constant_s={time_constant_s!r} must be finite and > 0")
        if max_speed_mps <= 0 or not np.isfinite(max_speed_mps):
            raise ValueError(f"max_speed_mps={max_speed_mps!r} must be finite and > 0")
        if k_home < 0 or not np.isfinite(k_home):
            raise ValueError(f"k_home={k_home!r} must be finite and >= 0")
        self.n = int(num_ugvs)
        self.speed_std = float(speed_std_mps)
        self.tau = float(time_constant_s)
        self.max_speed = float(max_speed_mps)
        self.k_home = float(k_home)
        self.home = np.asarray(home, dtype=float).reshape(2)
        self.state = np.zeros((self.n, 2))

    def reset(self, rng: np.random.Generator) -> None:
        """Draw the initial velocities from the stationary distribution."""
        self.state = rng.standard_normal((self.n, 2)) * self.speed_std

    def __call__(self, positions, dt: float, rng: np.random.Generator) -> np.ndarray:
        """Next velocities (N, 2) in m/s given the current point positions (N, 2)."""
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"dt={dt!r} must be finite and > 0 (s)")
        a = np.exp(-dt / self.tau)
        self.state = a * self.state + np.sqrt(1.0 - a * a) * self.speed_std * rng.standard_normal(
            (self.n, 2)
        )
        u = self.state - self.k_home * (np.asarray(positions, dtype=float) - self.home)
        speed = np.linalg.norm(u, axis=1, keepdims=True)
        return np.where(speed > self.max_speed, u * (self.max_speed / np.maximum(speed, 1e-300)), u)


class SumOfSinesVelocities:
    """Open-loop smooth random velocities with bounded displacement.

    Each UGV's velocity is ``u_k(t) = Σ_i A_ki (cos(ω_ki t + φ_ki), sin(ω_ki t + ψ_ki))``
    with random frequencies ω in ``[omega_min, omega_max]`` (rad/s), phases and amplitudes
    (speed split over ``n_terms`` sines). The displacement stays within
    ``Σ_i A_ki / ω_ki`` of the start, so the team neither disperses nor drifts, and the
    whole sequence is fixed by the seed alone: two runs that differ in everything else
    (the paper's known and reconstructed identities) get the same velocities.

    Args:
        num_ugvs: N.
        rng: generator the parameters are drawn from (once, here).
        speed_mps: peak speed per robot (the amplitudes sum to it).
        omega_min, omega_max: frequency band (rad/s), 0 < omega_min <= omega_max.
        n_terms: number of sines per axis.
    """

    def __init__(
        self,
        num_ugvs: int,
        rng: np.random.Generator,
        speed_mps: float = 0.15,
        omega_min: float = 0.3,
        omega_max: float = 1.2,
        n_terms: int = 3,
    ) -> None:
        if not (np.isfinite(speed_mps) and speed_mps > 0):
            raise ValueError(f"speed_mps={speed_mps!r} must be finite and > 0")
        if not (0 < omega_min <= omega_max < np.inf):
            raise ValueError(
                f"omega_min={omega_min!r}, omega_max={omega_max!r} must satisfy 0 < min <= max"
            )
        if n_terms < 1:
            raise ValueError(f"n_terms={n_terms!r} must be >= 1")
        shape = (int(num_ugvs), int(n_terms), 2)
        self.omega = rng.uniform(omega_min, omega_max, shape)
        self.phase = rng.uniform(-np.pi, np.pi, shape)
        w = rng.dirichlet(np.ones(n_terms), size=int(num_ugvs))  # (N, n_terms)
        self.amplitude = speed_mps * w[:, :, None] / np.sqrt(2.0)

    def __call__(self, t_s: float) -> np.ndarray:
        """Velocities (N, 2) in m/s at time ``t_s``."""
        return np.sum(self.amplitude * np.cos(self.omega * t_s + self.phase), axis=1)

    @property
    def max_excursion_m(self) -> np.ndarray:
        """(N,) bound on each robot's displacement from its mean position (m): on each
        axis j the displacement is ``Σ_i (A_ki/ω_kij) sin(ω_kij t + φ_kij)``, at most
        ``Σ_i A_ki/ω_kij``, and the two axes' frequencies differ."""
        per_axis = np.sum(self.amplitude / self.omega, axis=1)  # (N, 2)
        return np.hypot(per_axis[:, 0], per_axis[:, 1])
