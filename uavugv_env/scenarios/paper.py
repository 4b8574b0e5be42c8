"""The scenario of the paper's Sect. VII, with every choice the paper leaves open.

Timeline (t in seconds):

- 0 – ``random_phase_s`` (30 s): the UGVs drive smooth random velocities
  (:class:`~uavugv_env.scenarios.SumOfSinesVelocities`, the same in every run of a seed) so
  that the localization system can reconstruct their identities; the UAV alone holds the
  primary task (Scheme 1 on the anonymous detections, which needs no identity).
- from ``random_phase_s``: Scheme 2 with the formation (circle of radius R) and the
  navigation velocity v_I for the whole team.
- after about 55 s the team meets the obstacle: the UGVs' repulsive fields act, the
  formation breaks, the UAV compensates (it climbs to hold the variance), and the
  formation recovers once the obstacle is behind.

The UAV is the quadrotor model of the paper's simulation (rotational and rotor dynamics,
drag and wind gusts; thrust + attitude inputs from the inversion of the translational
dynamics, altitude loop on the sonar, attitude loop on the IMU;
:mod:`uavugv_env.sim.quadrotor`); ``uav_model="kinematic"`` flies the kinematic one.

The paper gives the camera (320×240 px, f = 272.94 px, 30 Hz), the pixel noise (variance
10 px²), the sonar quantization (2.56 cm), the IMU attitude noise (variance 5 deg²) and
encoder noise; these are the simulator's defaults. It gives no gains, N, R, b, obstacle
geometry, navigation velocity or targets: the values chosen here are in
:class:`PaperScenario` and nowhere else.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

from ..localization import LocalizerParams
from ..sim.config import (
    CircleObstacle,
    QuadrotorConfig,
    SimConfig,
    UAVConfig,
    UGVConfig,
    WorldConfig,
    _check_int,
    _check_range,
)

__all__ = ["PaperScenario"]


@dataclass(frozen=True)
class PaperScenario:
    """All the choices of the paper reproduction (module docstring).

    Attributes:
        num_ugvs: N (the paper's figures show four UGVs).
        uav_model: ``"quadrotor"`` (default; the paper simulates a quadrotor with rotor
            dynamics and aerodynamic disturbances, :mod:`uavugv_env.sim.quadrotor`) or
            ``"kinematic"`` (velocities realized exactly, level camera). With the
            quadrotor the controller servos in the virtual level camera (IMU
            de-rotation, :class:`~uavugv_env.policies.AnalyticPolicy` ``level_features``)
            and the criteria are judged in that camera (:mod:`uavugv_env.paper`).
        duration_s: length of a run.
        random_phase_s: length of the random-motion phase (30 s in the paper).
        uav_height_m: the UAV's starting height; it starts level, yaw 0, above the origin.
        start_spread_m: the UGVs start uniformly in a square of this half-size about the
            origin (non-overlapping).
        random_speed_mps: peak speed of the random motion.
        k_sigma, k_gamma: primary-task gains (1/s).
        k_formation: formation gain (1/s).
        formation_radius_m: R.
        offset_b_m: the UGVs' offset b of the point B (m).
        variance_target_px2, centroid_target_px: the mission's γ_d (px²) and σ_d (px
            from the centre), from the start of the control phase.
        random_phase_variance_px2: γ_d the UAV holds during the random motion: a smaller
            image spread, i.e. a higher UAV and a wider margin to the image border while
            the UGVs move unpredictably. The switch to the mission's γ_d at t₀ is the
            step that Fig. 4 and Fig. 5 show converging.
        nav_velocity_mps: v_I, from the start of the control phase.
        obstacle: the obstacle on the team's path.
        gust_std_mps: horizontal wind-gust standard deviation of the quadrotor model (a
            third of it vertically; 2 s correlation time). The paper names aerodynamic
            disturbances, not their size; 0.3 m/s is the turbulence of a light breeze
            close to the ground (or of an indoor arena with air handling), the conditions
            in which a 1-kg quadrotor servos ground robots from 3–5 m. The quadrotor
            rejects it through its accelerometer drag feed-forward and velocity PI
            (:mod:`uavugv_env.sim.quadrotor`); the residual is ≈ 1 px of level-camera
            centroid error, but the tilts it takes to hold position (a few tenths of a
            degree, 4.8 px per degree) keep the real camera's centroid error at 4–5 px.
        localizer_evidence_time_s, localizer_branching: the localization filter's
            evidence memory (s) and whether doubtful associations branch (see
            :class:`~uavugv_env.localization.LocalizerParams`). In formation the robots move
            alike for long stretches, so evidence that tells them apart must be kept longer
            than in random motion, and branching on every doubtful association lets a
            coasting hypothesis take over an identity; the filter's defaults are tuned for
            random motion.
        obstacle_strategy, obstacle_gain, obstacle_influence_m: the UGVs' avoidance.
        separation_margin_m, k_separation: UGV–UGV collision avoidance in the control
            phase (:mod:`uavugv_env.control.separation`): the safety distance between the
            points B is ``2 r + 2 b + separation_margin_m`` (0.6 m with r = 0.15 m,
            b = 0.1 m), gain K_s (1/s); ``None`` disables it. In the random phase the
            UGVs' motion comes from the scenario (as in the paper), without avoidance.
        k_spread: gain K_ρ (1/s) of the ring spread, which spreads the robots evenly
            around the formation circle (the formation error alone fixes only each
            robot's distance from the centroid); ``None`` disables it.
        seed: seed of the run (the simulator's noise and the random velocities).
    """

    num_ugvs: int = 4
    uav_model: str = "quadrotor"
    duration_s: float = 100.0
    random_phase_s: float = 30.0
    uav_height_m: float = 4.0
    start_spread_m: float = 0.9
    random_speed_mps: float = 0.15
    k_sigma: float = 1.0
    k_gamma: float = 1.0
    k_formation: float = 0.5
    formation_radius_m: float = 0.8
    offset_b_m: float = 0.1
    variance_target_px2: float = 1800.0
    random_phase_variance_px2: float = 1000.0
    centroid_target_px: tuple[float, float] = (0.0, 0.0)
    nav_velocity_mps: tuple[float, float] = (0.12, 0.0)
    obstacle: CircleObstacle = field(
        default_factory=lambda: CircleObstacle(center=(5.0, 0.0), radius=0.45)
    )
    gust_std_mps: float = 0.3
    localizer_evidence_time_s: float = 5.0
    localizer_branching: bool = False
    obstacle_strategy: str = "add"
    obstacle_gain: float = 0.05
    obstacle_influence_m: float = 0.6
    separation_margin_m: float | None = 0.1
    k_separation: float = 2.0
    k_spread: float | None = 0.5
    seed: int = 0

    def __post_init__(self) -> None:
        _check_int("num_ugvs", self.num_ugvs, 2, 64)
        if self.uav_model not in ("kinematic", "quadrotor"):
            raise ValueError(
                f"uav_model={self.uav_model!r} is not one of ('kinematic', 'quadrotor')"
            )
        _check_range("duration_s", self.duration_s, 1.0, 3600.0)
        _check_range("random_phase_s", self.random_phase_s, 0.0, self.duration_s)
        _check_range("uav_height_m", self.uav_height_m, 1.0, 15.0)
        _check_range("start_spread_m", self.start_spread_m, 0.2, 5.0)
        _check_range("random_speed_mps", self.random_speed_mps, 0.0, 0.6, low_open=True)
        for name in ("k_sigma", "k_gamma", "k_formation"):
            _check_range(name, getattr(self, name), 0.0, 20.0, low_open=True)
        _check_range("formation_radius_m", self.formation_radius_m, 0.1, 10.0)
        _check_range("offset_b_m", self.offset_b_m, 0.01, 1.0)
        _check_range("variance_target_px2", self.variance_target_px2, 1.0, 1e5)
        _check_range("random_phase_variance_px2", self.random_phase_variance_px2, 1.0, 1e5)
        _check_range("gust_std_mps", self.gust_std_mps, 0.0, 10.0)
        _check_range("localizer_evidence_time_s", self.localizer_evidence_time_s, 0.1, 60.0)
        if not isinstance(self.localizer_branching, bool):
            raise ValueError(f"localizer_branching={self.localizer_branching!r} must be a bool")
        _check_range("obstacle_gain", self.obstacle_gain, 0.0, 10.0, low_open=True)
        _check_range("obstacle_influence_m", self.obstacle_influence_m, 0.0, 5.0, low_open=True)
        if self.separation_margin_m is not None:
            _check_range("separation_margin_m", self.separation_margin_m, 0.0, 2.0)
        _check_range("k_separation", self.k_separation, 0.0, 20.0, low_open=True)
        if self.k_spread is not None:
            _check_range("k_spread", self.k_spread, 0.0, 20.0, low_open=True)
        _check_int("seed", self.seed, 0, 2**63 - 1)

    @property
    def steps(self) -> int:
        return int(round(self.duration_s * 30.0))

    @property
    def random_steps(self) -> int:
        return int(round(self.random_phase_s * 30.0))

    def sim_config(self) -> SimConfig:
        """The simulator: paper sensors (the defaults), the UAV model, b, the obstacle."""
        quad = dataclasses.replace(
            QuadrotorConfig(),
            gust_std_xy_mps=self.gust_std_mps,
            gust_std_z_mps=self.gust_std_mps / 3,
        )
        uav = dataclasses.replace(UAVConfig(), model=self.uav_model, quadrotor=quad)
        return SimConfig(
            num_ugvs=self.num_ugvs,
            uav=uav,
            ugv=dataclasses.replace(UGVConfig(), offset_b_m=self.offset_b_m),
            world=WorldConfig(arena_half_size_m=12.0, obstacles=(self.obstacle,)),
        )

    def localizer_params(self) -> LocalizerParams:
        """The localization filter's parameters for this scenario."""
        overrides = {"evidence_time_s": self.localizer_evidence_time_s}
        if not self.localizer_branching:
            overrides["branch_chi2"] = 1e4  # beyond the gate: never branch
        return LocalizerParams.from_sim_config(self.sim_config(), **overrides)

    def env_kwargs(self, observation_mode: str) -> dict:
        """Keyword arguments of :func:`uavugv_env.parallel_env` for this scenario."""
        extra = (
            {"localizer_params": self.localizer_params()} if observation_mode == "estimated" else {}
        )
        return dict(
            **extra,
            sim=self.sim_config(),
            observation_mode=observation_mode,
            max_cycles=self.steps,
            variance_target_px2=self.variance_target_px2,
            centroid_target_px=self.centroid_target_px,
            formation_radius_m=self.formation_radius_m,
            init_height_m=(self.uav_height_m, self.uav_height_m + 1e-6),
            random_yaw=False,
            lost_timeout_s=5.0,
        )

    def policy_gains(self) -> dict:
        """Gains of :class:`~uavugv_env.policies.AnalyticPolicy` for the control phase."""
        return dict(
            k_sigma=self.k_sigma,
            k_gamma=self.k_gamma,
            k_formation=self.k_formation,
            obstacle_strategy=self.obstacle_strategy,
            obstacle_gain=self.obstacle_gain,
            obstacle_influence_m=self.obstacle_influence_m,
            separation_margin_m=self.separation_margin_m,
            k_separation=self.k_separation,
            k_spread=self.k_spread,
            nav_velocity=self.nav_velocity_mps,
        )
