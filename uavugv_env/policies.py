"""Reference policies over the environments' observations.

:class:`AnalyticPolicy` is the paper's task-priority controller
(:class:`uavugv_env.control.TaskPriorityController`) driven only by what the
observations contain: the detections, the sonar height, the IMU attitude and gyro, the
UGVs' odometry and local obstacle sensors, and the camera's calibration (a constant of
the robot, read from the env's config). It never reads the simulator's state.

Per observation mode:

- ``"known_ids"``: features in identity order. Scheme 1 or 2 on the detected robots,
  plus the formation term on the relative ground positions back-projected from the
  detections (a missed robot keeps the position its own observation reported last),
  plus obstacle avoidance from the UGVs' sensors, UGV–UGV collision avoidance and the
  ring spread on the same relative positions, all compensated on the UAV (eq. 18), and
  the UGVs' deviation from their commands too, from their odometry (UGVs moved from
  outside the policy, :meth:`AnalyticPolicy._deviation_compensation`).
- ``"estimated"``: identities and relative poses reconstructed by the localization
  filter (:mod:`uavugv_env.localization`). Once the identities are trusted
  (:class:`IdentityTrust`), the same laws as with known identities, on each identity's
  assigned detection and the filter's relative positions; before, and whenever trust is
  lost, the identity-free Scheme 1 on the raw detections that persist from frame to
  frame (:class:`PersistentDetections`) while the UGVs explore by bounded random motion.
  Trust also requires that every persistent raw detection is some identity's detection
  (a robot in view that no identity explains counts as confidence 0).
  In both, :class:`AltitudeGuard` keeps the UAV from descending on an incomplete or
  collapsed feature set and climbs when a robot nears the border or is missing.
- ``"anonymous"``: no identities, so the UGVs cannot take part in the primary task and
  no UGV motion can be compensated (its feature is unknown). The UAV runs Scheme 1 on
  the detection set (clutter included); each UGV gets only the terms that need no
  identity: its own obstacle avoidance and the navigation velocity.
- ``"image"``: raises ``ValueError`` (there are no features to servo on; learn a policy).

Actions are the controller's velocities divided by the env's action scales and clipped
to [-1, 1].
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .control import TaskPriorityController, damped_gram_solve, repulsive_velocity
from .envs.modes import make_mode
from .scenarios import SumOfSinesVelocities
from .sim import CircleObstacle, PinholeCamera
from .sim.geometry import camera_rotation

__all__ = ["AnalyticPolicy", "RandomPolicy"]


def _unwrap(env):
    """The parallel env under a gym env / wrappers, and whether it was a gym env."""
    base = getattr(env, "unwrapped", env)
    par = getattr(base, "par", None)
    if par is not None:
        return par, base
    return base, None


class PersistentDetections:
    """Raw detections that persist from frame to frame (the robots), without clutter.

    A detection is kept when a detection of one of the previous ``memory`` frames lies
    within ``radius_px`` of it. Robots move a pixel or two per frame, so a robot is kept
    unless it was missed in all those frames (probability (1 − p_D)^memory); Poisson
    clutter, uniform over the W×H image, survives with probability about
    ``M π r² / (W H)`` (1–3 % at M = 5 detections, r = 10 px). The first frame is kept
    whole. Works on normalized features ``s = ((u − cu)/f, (v − cv)/f)``.
    """

    def __init__(self, focal_px: float, radius_px: float = 10.0, memory: int = 2) -> None:
        if not radius_px > 0:
            raise ValueError(f"radius_px={radius_px!r} must be > 0")
        if memory < 1:
            raise ValueError(f"memory={memory!r} must be >= 1")
        self.radius = float(radius_px) / float(focal_px)
        self.memory = int(memory)
        self.reset()

    def reset(self) -> None:
        self._past: list[np.ndarray] = []

    def __call__(self, s: np.ndarray) -> np.ndarray:
        """The persistent rows of this frame's detections ``s`` (M, 2)."""
        s = np.asarray(s, dtype=float).reshape(-1, 2)
        if self._past:
            prev = np.concatenate(self._past, axis=0)
            if prev.shape[0]:
                d2 = ((s[:, None, :] - prev[None, :, :]) ** 2).sum(axis=2).min(axis=1)
                keep = d2 <= self.radius**2
            else:
                keep = np.zeros(s.shape[0], dtype=bool)
        else:
            keep = np.ones(s.shape[0], dtype=bool)
        self._past = [s, *self._past][: self.memory]
        return s[keep]


class IdentityTrust:
    """When to act on reconstructed identities: a hysteresis on the filter's confidences.

    Trust is gained once ``min_explore_steps`` steps have passed and the smallest
    identity confidence has stayed ``>= gain_confidence`` for ``gain_steps`` consecutive
    steps; it is lost when the smallest confidence was ``< lose_confidence`` in at least
    ``lose_steps`` of the last ``lose_window`` steps since it was gained (e.g. the filter
    swapped two identities, or lost a robot), and regained by the same rule as at the
    start (without the minimum exploration). ``update`` returns the state for this step.

    ``lose_window = lose_steps`` (the default) asks for ``lose_steps`` low steps in a
    row. A longer window also catches evidence that comes and goes: a wrong identity
    shows only in the frames where the robot it fails to explain is detected, and one
    miss in a run would restart the count (:class:`AnalyticPolicy` uses twice
    ``lose_steps``).
    """

    def __init__(
        self,
        gain_confidence: float = 0.9,
        lose_confidence: float = 0.5,
        min_explore_steps: int = 0,
        gain_steps: int = 15,
        lose_steps: int = 10,
        trusted: bool = False,
        lose_window: int | None = None,
    ) -> None:
        if not 0.0 <= lose_confidence <= gain_confidence <= 1.0:
            raise ValueError(
                f"lose_confidence={lose_confidence!r}, gain_confidence={gain_confidence!r} "
                "must satisfy 0 <= lose <= gain <= 1"
            )
        if gain_steps < 1 or lose_steps < 1:
            raise ValueError(f"gain_steps={gain_steps!r}, lose_steps={lose_steps!r} must be >= 1")
        if lose_window is None:
            lose_window = lose_steps
        if lose_window < lose_steps:
            raise ValueError(f"lose_window={lose_window!r} must be >= lose_steps={lose_steps!r}")
        self.gain_confidence = float(gain_confidence)
        self.lose_confidence = float(lose_confidence)
        self.min_explore_steps = int(max(min_explore_steps, 0))
        self.gain_steps = int(gain_steps)
        self.lose_steps = int(lose_steps)
        self.lose_window = int(lose_window)
        self.always = bool(trusted)
        self.reset()

    def reset(self) -> None:
        self.trusted = self.always
        self.steps = 0
        self._run = 0  # untrusted: consecutive confident steps
        # trusted: whether each of the last ``lose_window`` steps was low (a ring buffer)
        self._low = np.zeros(self.lose_window, dtype=bool)
        self.switches = 0  # trust gained or lost, for diagnostics

    def update(self, confidence) -> bool:
        """Fold in this step's confidences (N,) and return whether identities are trusted."""
        self.steps += 1
        if self.always:
            return True
        c = float(np.min(confidence)) if np.size(confidence) else 0.0
        if self.trusted:
            self._low[self.steps % self.lose_window] = c < self.lose_confidence
            if np.count_nonzero(self._low) >= self.lose_steps:
                self.trusted, self._run = False, 0
                self.switches += 1
        else:
            self._run = self._run + 1 if c >= self.gain_confidence else 0
            explored = self.steps >= self.min_explore_steps or self.switches > 0
            if self._run >= self.gain_steps and explored:
                self.trusted, self._run = True, 0
                self._low[:] = False
                self.switches += 1
        return self.trusted


class AltitudeGuard:
    """Limits the UAV's vertical command so that the team stays in the image.

    The variance task moves the UAV down when the features look too close together. An
    estimate of the spread that is too small (a robot missed, two tracks merged, an
    identity lost) would bring it down and push robots out of the image. So:

    - no descent unless the primary task used at least N features (the whole team);
    - no descent while a detection lies within ``margin_px`` of the image border, and a
      climb of at least ``climb_speed_mps · (depth into the margin) / margin_px``;
    - a climb of at least ``search_speed_mps`` once fewer than N robots have been
      detected for ``lost_steps`` consecutive steps (a robot left the image: widen the
      view to find it again);
    - descent no faster than ``max_descent_mps``;
    - no climb at all within ``ceiling_margin_m`` of the ceiling ``max_height_m`` (the
      episode ends there).

    The horizontal command is left as it is. Features are the camera's own (tilted) ones,
    normalized; the image is ``width_px × height_px`` with the principal point ``(cu, cv)``.
    """

    def __init__(
        self,
        num_ugvs: int,
        camera,
        max_height_m: float,
        margin_px: float = 24.0,
        climb_speed_mps: float = 0.5,
        search_speed_mps: float = 0.3,
        lost_steps: int = 10,
        max_descent_mps: float = 0.3,
        ceiling_margin_m: float = 1.5,
    ) -> None:
        self.n = int(num_ugvs)
        self.f = float(camera.focal_px)
        self.cu, self.cv = (float(c) for c in camera.principal_point_px)
        self.w, self.h = float(camera.width_px), float(camera.height_px)
        self.max_height = float(max_height_m)
        self.margin = float(margin_px)
        self.climb_speed = float(climb_speed_mps)
        self.search_speed = float(search_speed_mps)
        self.lost_steps = int(lost_steps)
        self.max_descent = float(max_descent_mps)
        self.ceiling_margin = float(ceiling_margin_m)
        self.reset()

    def reset(self) -> None:
        self._short = 0  # consecutive steps with fewer than N detected robots
        self.active = False  # whether the last call changed the command

    def border_depth(self, s: np.ndarray) -> float:
        """How far (px) the detection nearest the border lies inside the margin band."""
        if s.shape[0] == 0:
            return 0.0
        u = self.f * s[:, 0] + self.cu
        v = self.f * s[:, 1] + self.cv
        d = np.minimum(np.minimum(u, self.w - u), np.minimum(v, self.h - v))
        return float(np.clip(self.margin - d.min(), 0.0, self.margin))

    def __call__(self, v_c: np.ndarray, detected: np.ndarray, n_used: int, height_m: float):
        """The guarded command from ``v_c`` (3,), the detected robots' features
        ``detected`` (K, 2) and the number of features the task used."""
        v = np.array(v_c, dtype=float)
        vz = v[2]
        self._short = self._short + 1 if detected.shape[0] < self.n else 0
        if n_used < self.n or detected.shape[0] < self.n:
            vz = max(vz, 0.0)
        depth = self.border_depth(detected)
        floor = 0.0
        if depth > 0:
            vz = max(vz, 0.0)
            floor = self.climb_speed * depth / self.margin
        if self._short >= self.lost_steps:
            floor = max(floor, self.search_speed)
        if height_m < self.max_height - self.ceiling_margin:
            if floor > 0:
                vz = max(vz, floor)
        else:  # near the ceiling (the episode ends there): no climb at all
            vz = min(vz, 0.0)
        vz = max(vz, -self.max_descent)
        self.active = bool(vz != v[2])
        v[2] = vz
        return v


class AnalyticPolicy:
    """The paper's controller as a policy (module docstring).

    Args:
        env: a :class:`~uavugv_env.envs.UavUgvParallelEnv` or ``UavUgv-v0`` (wrapped or
            not); only its config and layouts are read.
        scheme: 1 (the UAV alone holds the primary task) or 2 (cooperative, J†).
            Anonymous observations always use Scheme 1.
        k_sigma, k_gamma: primary-task gains K_σ, K_γ (1/s).
        k_formation: formation gain K_φ (1/s).
        formation: add the formation term (default: whenever identities are known).
        obstacle_strategy: ``"add"``, ``"override"`` or ``"priority"``.
        obstacle_gain: η (m³/s) of the repulsive field; obstacle_influence_m: ρ₀ (m).
        nav_velocity: common planar velocity v_I (m/s) for the whole team.
        separation_margin_m: UGV–UGV collision avoidance (:mod:`uavugv_env.control.separation`)
            with the safety distance ``d_s = 2 r + 2 b + margin`` between the points B (r the
            body radius, b the offset of B: two points B at d_s keep the bodies at least
            ``margin`` apart whatever the headings); ``None`` disables it. Needs the
            UGVs' relative positions, so it acts where identities are used.
        k_separation: its gain K_s (1/s).
        k_spread: gain K_ρ (1/s) of the ring spread (even spacing on the formation circle;
            with the formation only); ``None`` disables it.
        variance_target_px2, centroid_target_px: override the env's targets γ_d (px²) and
            σ_d (px from the principal point); ``None`` uses the env's.
        level_features: servo in a *virtual level camera*: rotate each detection's ray by
            the estimated roll and pitch so the features are those a level camera with
            the same yaw would see, and compensate only the yaw rate. A quadrotor tilts
            by about its acceleration over g, which moves every feature; servoing on the
            tilted features couples the image error to the vehicle's acceleration and
            makes the loop oscillate. ``None``: on for the quadrotor model, off for the
            kinematic one (whose tilt is zero or a small drift that J^ω ω_c compensates).
        attitude_filter: weight α of the complementary filter on roll and pitch,
            ``est = α (est + rate · dt) + (1 − α) imu`` (used with ``level_features``).
            The default 0.995 is the steady-state Kalman gain ``1 − α ≈ σ_g dt / σ_imu``
            for the gyro noise (0.005 rad/s per frame) against the IMU attitude noise
            (2.24°): ≈ 0.13° (0.6 px) rms per axis in theory, 0.1–0.2° measured on the
            quadrotor (``tests/test_policies.py``). From the first reading the weight of
            the new reading is ``max(1 − α, 1/k)`` at the k-th reading (the running mean,
            a Kalman filter started without prior), so the estimate converges in a few
            seconds instead of carrying the first reading's noise for 1/(1 − α) frames.
        min_confidence: ``"estimated"`` mode: the reconstructed identities are used once
            every identity's confidence has stayed at or above this value for 0.5 s
            (:class:`IdentityTrust`; at 0, at once); before, and again whenever the
            smallest confidence was below ``lose_confidence`` in 1/3 s worth of the
            frames of the last 2/3 s (a frame with a persistent raw detection that is no
            identity's counts as confidence 0; that evidence comes and goes with the
            misses, so the frames need not be consecutive), the UAV holds the
            identity-free primary task alone (Scheme 1 on the raw detections that persist
            from frame to frame, :class:`PersistentDetections`: no identity, no clutter)
            and the UGVs
            drive smooth random velocities of peak speed ``explore_speed_mps`` — the
            paper's random motion, which is what lets the filter tell them apart.
        lose_confidence: see ``min_confidence``.
        min_explore_s: that random motion lasts at least this long (s) at the start: a
            confidence reached in the first seconds rests on little evidence.
        explore_excursion_m: bound on each UGV's displacement by the random motion (m):
            the sines' amplitudes are scaled down where needed, so the team's spread
            grows by at most twice this and stays in view.
        altitude_guard: ``"estimated"`` mode (default on there): limit the UAV's vertical
            command (:class:`AltitudeGuard`: no descent on an incomplete feature set or
            with a robot near the image border, a climb to bring robots back in).
        seed: seed of those random velocities.
        compensate_measured: with (trusted) identities, also cancel on the UAV the UGVs'
            deviation from the commands, measured by their odometry
            (:meth:`_deviation_compensation`; for UGVs moved from outside the policy).
            ``False``: the paper's eq. 18 alone (the commanded velocities).
    """

    def __init__(
        self,
        env,
        scheme: int = 1,
        k_sigma: float = 1.0,
        k_gamma: float = 1.0,
        k_formation: float = 0.5,
        formation: bool | None = None,
        obstacle_strategy: str = "add",
        obstacle_gain: float = 0.05,
        obstacle_influence_m: float = 0.6,
        nav_velocity=(0.0, 0.0),
        separation_margin_m: float | None = 0.1,
        k_separation: float = 2.0,
        k_spread: float | None = 0.5,
        variance_target_px2: float | None = None,
        centroid_target_px=None,
        level_features: bool | None = None,
        attitude_filter: float = 0.995,
        min_confidence: float = 0.9,
        explore_speed_mps: float = 0.15,
        min_explore_s: float = 15.0,
        seed: int = 0,
        lose_confidence: float = 0.5,
        explore_excursion_m: float = 0.4,
        altitude_guard: bool | None = None,
        compensate_measured: bool = True,
    ) -> None:
        self.par, self.gym_env = _unwrap(env)
        cfg = self.par.config
        self.config = cfg
        # The observation mode object (the env's own, rebuilt from its config): its
        # layouts are how this policy reads the observations.
        self.obs_mode = make_mode(cfg)
        self.mode = self.obs_mode.name
        if self.obs_mode.image_shape is not None:
            raise ValueError(
                "AnalyticPolicy needs detections; observation_mode='image' has none. "
                "Use 'known_ids' or 'anonymous', or train a policy on images."
            )
        if scheme not in (1, 2):
            raise ValueError(f"scheme={scheme!r} is not one of (1, 2)")
        self.identities = self.obs_mode.identity
        self.scheme = scheme if self.identities else 1
        if formation is None:
            formation = self.identities
        if formation and not self.identities:
            raise ValueError(
                "formation=True needs identities (observation_mode 'known_ids' or 'estimated')"
            )
        self.camera = PinholeCamera(cfg.sim.camera)
        cam = cfg.sim.camera
        self.half_size = np.array([cam.width_px / 2.0, cam.height_px / 2.0])
        self.f = cam.focal_px
        self.ugv_radius = cfg.sim.ugv.radius_m
        self.nav = np.asarray(nav_velocity, dtype=float).reshape(2)
        self.controller = TaskPriorityController(
            scheme=self.scheme,
            k_sigma=k_sigma,
            k_gamma=k_gamma,
            sigma_d=cfg.sigma_d
            if centroid_target_px is None
            else tuple(np.asarray(centroid_target_px, dtype=float) / cam.focal_px),
            gamma_d=cfg.gamma_d
            if variance_target_px2 is None
            else float(variance_target_px2) / cam.focal_px**2,
            formation_radius_m=cfg.formation_radius_m if formation else None,
            k_formation=k_formation,
            obstacle_strategy=obstacle_strategy,
            obstacle_gain=obstacle_gain,
            obstacle_influence_m=obstacle_influence_m,
            obstacle_max_speed_mps=cfg.ugv_speed,
            separation_distance_m=None
            if separation_margin_m is None or not self.identities
            else 2.0 * (cfg.sim.ugv.radius_m + cfg.sim.ugv.offset_b_m) + separation_margin_m,
            k_separation=k_separation,
            separation_max_speed_mps=cfg.ugv_speed,
            ring_spread_gain=k_spread if formation else None,
            max_uav_speed_mps=cfg.uav_speed_mps,
            max_ugv_speed_mps=cfg.ugv_speed,
        )
        if level_features is None:
            level_features = cfg.sim.uav.model == "quadrotor"
        self.level_features = bool(level_features)
        if not 0.0 <= attitude_filter < 1.0:
            raise ValueError(f"attitude_filter={attitude_filter!r} is outside [0, 1)")
        self.attitude_filter = float(attitude_filter)
        self._tilt = None  # filtered (roll, pitch)
        self._tilt_count = 0  # IMU readings in the filter
        if not 0.0 <= min_confidence <= 1.0:
            raise ValueError(f"min_confidence={min_confidence!r} is outside [0, 1]")
        self.min_confidence = float(min_confidence)
        self.min_explore_steps = int(round(max(min_explore_s, 0.0) / cfg.sim.control_dt_s))
        rate = 1.0 / cfg.sim.control_dt_s
        self.trust = IdentityTrust(
            gain_confidence=self.min_confidence,
            lose_confidence=min(float(lose_confidence), self.min_confidence),
            min_explore_steps=self.min_explore_steps,
            # a zero threshold trusts at once (nothing to wait for)
            gain_steps=max(1, int(round(0.5 * rate))) if self.min_confidence > 0 else 1,
            lose_steps=max(1, int(round(rate / 3.0))),
            lose_window=2 * max(1, int(round(rate / 3.0))),
            trusted=self.mode == "known_ids",
        )
        self._trusted = self.trust.trusted
        self._explore = SumOfSinesVelocities(
            cfg.num_ugvs, np.random.default_rng(seed), speed_mps=max(explore_speed_mps, 1e-6)
        )
        if not explore_excursion_m > 0:
            raise ValueError(f"explore_excursion_m={explore_excursion_m!r} must be > 0")
        scale = np.minimum(1.0, explore_excursion_m / self._explore.max_excursion_m)
        self._explore.amplitude = self._explore.amplitude * scale[:, None, None]
        estimated = self.mode == "estimated"
        if altitude_guard is None:
            altitude_guard = estimated
        if altitude_guard and not estimated:
            raise ValueError("altitude_guard=True needs observation_mode='estimated'")
        self.persistent = PersistentDetections(cam.focal_px) if estimated else None
        self.altitude_guard = (
            AltitudeGuard(cfg.num_ugvs, cam, cfg.sim.uav.max_height_m) if altitude_guard else None
        )
        self._steps = 0
        self.dt = cfg.sim.control_dt_s
        #: identity-free Scheme 1 (the UAV alone), used without (trusted) identities
        self.free_controller = (
            self.controller
            if not self.identities
            else dataclasses.replace(
                self.controller,
                scheme=1,
                formation_radius_m=None,
                separation_distance_m=None,
                ring_spread_gain=None,
            )
        )
        self.n = cfg.num_ugvs
        self.agents = list(self.par.possible_agents)
        self.uav_layout = self.obs_mode.uav_layout
        self.ugv_layout = self.obs_mode.ugv_layout
        self._last_rel = np.zeros((self.n, 2))
        self._b = cfg.sim.ugv.offset_b_m
        self.compensate_measured = bool(compensate_measured)
        self._match_px = 1.0  # an identity's detection is a raw one (float32 rounding)
        #: estimated mode: persistent raw detections that no identity held in the last
        #: ``act`` (any makes that frame's confidence 0 for :class:`IdentityTrust`)
        self.unexplained = 0
        #: (N, 2) with trusted identities: the UGVs' point-B velocities measured by their
        #: odometry over the last frame minus the last ``act``'s commands (m/s, world axes)
        self.observed_deviation = np.zeros((self.n, 2))
        #: the controller's :class:`~uavugv_env.control.ControlOutput` of the last ``act``
        #: (``None`` when nothing was detected): its terms, saturation and ``avoiding``.
        self.last_output = None

    def reset(self) -> None:
        """Forget the remembered positions, the attitude filter and the identity lock
        (call at episode start)."""
        self._last_rel = np.zeros((self.n, 2))
        self.observed_deviation = np.zeros((self.n, 2))
        self.unexplained = 0
        self._tilt = None
        self._tilt_count = 0
        self.trust.reset()
        self._trusted = self.trust.trusted
        if self.persistent is not None:
            self.persistent.reset()
        if self.altitude_guard is not None:
            self.altitude_guard.reset()
        self._steps = 0

    @property
    def identities_trusted(self) -> bool:
        """Whether the last ``act`` used the reconstructed (or known) identities."""
        return bool(self._trusted)

    @property
    def tilt_estimate_rad(self) -> np.ndarray | None:
        """The attitude filter's (roll, pitch) in rad (``None`` before the first reading
        or without ``level_features``)."""
        return None if self._tilt is None else self._tilt.copy()

    def continue_from(self, other: AnalyticPolicy) -> None:
        """Take over another policy's onboard estimates on the same vehicle: the attitude
        filter and the remembered relative positions (e.g. when a mission switches from
        one controller to another mid-episode, so the new one does not restart its
        attitude filter from a single noisy IMU reading); in estimated mode also the
        recent raw detections and the altitude guard's count of short frames."""
        if other.n != self.n:
            raise ValueError(f"other policy has {other.n} UGVs, this one {self.n}")
        self._tilt = None if other._tilt is None else other._tilt.copy()
        self._tilt_count = other._tilt_count
        self._last_rel = other._last_rel.copy()
        if self.persistent is not None and other.persistent is not None:
            self.persistent._past = [a.copy() for a in other.persistent._past]
        if self.altitude_guard is not None and other.altitude_guard is not None:
            self.altitude_guard._short = other.altitude_guard._short

    # --- decoding -------------------------------------------------------------------
    def _uav_geometry(self, uav_state: np.ndarray):
        height = max(float(uav_state[0]), 1e-2)
        roll, pitch = float(uav_state[1]), float(uav_state[2])
        yaw = float(np.arctan2(uav_state[4], uav_state[3]))
        gyro = np.asarray(uav_state[5:8], dtype=float)
        if self.level_features:
            # Complementary filter: the gyro (camera frame; body = diag(1, -1, -1) camera)
            # carries the tilt between the noisy IMU readings.
            rates = np.array([gyro[0], -gyro[1]])
            meas = np.array([roll, pitch])
            self._tilt_count += 1
            w = max(1.0 - self.attitude_filter, 1.0 / self._tilt_count)
            self._tilt = (
                meas if self._tilt is None else (1 - w) * (self._tilt + rates * self.dt) + w * meas
            )
            roll, pitch = float(self._tilt[0]), float(self._tilt[1])
        return height, camera_rotation(roll, pitch, yaw), gyro

    def _to_level(self, s: np.ndarray, rot: np.ndarray, height: float):
        """Features, depths, rotation and rates of the virtual level camera."""
        yaw = float(np.arctan2(rot[1, 0], rot[0, 0]))
        level = camera_rotation(0.0, 0.0, yaw)
        rays = np.concatenate([s, np.ones((s.shape[0], 1))], axis=1) @ (level.T @ rot).T
        with np.errstate(divide="ignore", invalid="ignore"):
            s_level = rays[:, :2] / rays[:, 2:3]
        ok = rays[:, 2] > 1e-6
        return np.where(ok[:, None], s_level, 0.0), np.full(s.shape[0], height), level, ok

    def _features(self, image_normalized: np.ndarray) -> np.ndarray:
        return np.asarray(image_normalized, dtype=float) * self.half_size / self.f

    # --- acting ---------------------------------------------------------------------
    def act(self, observations: dict) -> dict:
        """Actions (agent → array) for the parallel env's observations."""
        uav = self.uav_layout.unpack(observations["uav"])
        ugv = [self.ugv_layout.unpack(observations[f"ugv_{k}"]) for k in range(self.n)]
        height, rot, gyro = self._uav_geometry(uav["uav_state"])
        cfg = self.config
        detected = None
        if self.persistent is not None:  # estimated: the robots among the raw detections
            detected = self.persistent(self._features(uav["detections"][uav["mask"] > 0.5]))
        use_ids = self.identities and self._identities_trusted(uav, detected)
        self._steps += 1
        self.observed_deviation = np.zeros((self.n, 2))
        if self.identities:
            vis = uav["visible"] > 0.5
            s = self._features(uav["features"])
            rel = np.array([u["rel_position"] for u in ugv], dtype=float)
            own_vis = np.array([u["own_visible"][0] > 0.5 for u in ugv])
            self._last_rel = np.where(own_vis[:, None], rel, self._last_rel)
            positions = self._last_rel
        else:
            mask = uav["mask"] > 0.5
            s = self._features(uav["detections"][mask])
            vis = np.ones(s.shape[0], dtype=bool)
            positions = None
        if detected is not None and not use_ids:  # the identity-free primary task on them
            s, vis = detected, np.ones(detected.shape[0], dtype=bool)
        v_c = np.zeros(3)
        v_g = np.zeros((self.n, 2))
        self.last_output = None
        if self.level_features:
            s, depths, rot, ok = self._to_level(np.where(vis[:, None], s, 0.0), rot, height)
            vis = vis & ok
            gyro = np.array([0.0, 0.0, gyro[2]])  # the level camera only turns in yaw
        if vis.any():
            if not self.level_features:
                depths = self.camera.ground_depths(np.where(vis[:, None], s, 0.0), height, rot)
                depths = np.where(vis & np.isfinite(depths), depths, height)
            if use_ids:
                obstacles = self._sensed_obstacles(positions, ugv)
                out = self.controller.command(
                    s,
                    depths,
                    rot,
                    gyro,
                    positions=positions,
                    obstacles=obstacles,
                    nav_velocity=self.nav,
                    visible=vis,
                )
                v_c, v_g = out.v_c, out.v_g
                self.observed_deviation = self.measured_ugv_velocities(ugv) - v_g
                if self.compensate_measured:
                    v_c = v_c + self._deviation_compensation(out.task, self.observed_deviation)
            else:
                sv, zv = s[vis], depths[vis]
                out = self.free_controller.command(sv, zv, rot, gyro, nav_velocity=self.nav)
                v_c = out.v_c
            self.last_output = out
        if self.altitude_guard is not None:
            v_c = self.altitude_guard(v_c, detected, int(vis.sum()), height)
        if not use_ids:
            v_g = self._identity_free_ugv_terms(ugv)
            if self.identities:  # estimated, not yet trusted: the random motion
                v_g = v_g + self._explore(self._steps * self.dt)
        actions = {"uav": np.clip(v_c / cfg.uav_speed_mps, -1, 1).astype(np.float32)}
        for k in range(self.n):
            actions[f"ugv_{k}"] = np.clip(v_g[k] / cfg.ugv_speed, -1, 1).astype(np.float32)
        return actions

    def measured_ugv_velocities(self, ugv: list) -> np.ndarray:
        """(N, 2) each UGV's point-B velocity over the last frame (m/s, world axes) from
        its own odometry in ``ugv`` (its unpacked observations): forward speed v, yaw rate
        ω and heading θ give ``v_B = v (cos θ, sin θ) + b ω (−sin θ, cos θ)``."""
        odo = np.array([u["odometry"] for u in ugv], dtype=float)
        v, w, c, s = odo[:, 0], odo[:, 1], odo[:, 2], odo[:, 3]
        b = self._b
        return np.stack([v * c - b * w * s, v * s + b * w * c], axis=1)

    def _deviation_compensation(self, task, deviation: np.ndarray) -> np.ndarray:
        """(3,) ``−(J^c)⁻¹ J^g d`` for the UGVs' deviation ``d = v̂_g − v_g`` of their
        predicted velocities from the commands (``observed_deviation``).

        The controller's compensation (eq. 18) assumes that the UGVs execute its commands
        ``v_g``. They may not: their actions may come from elsewhere (a user, a scripted
        motion; in Scheme 2 their share of the primary task is then never carried out),
        or the wheels may be limited. With their velocities predicted one frame ahead as
        the last frame's, measured by their odometry (:meth:`measured_ugv_velocities`;
        for UGVs that follow the commands, the last command), this term makes the image
        error obey ``ė = −K e`` for the UGVs' actual motion, not the commanded one.
        ``J^c``, ``J^g`` are those of ``task`` (its visible robots), inverted with the
        controller's damping. Stateless: the same observations give the same command."""
        out = np.zeros(3)
        if task is None or not np.any(deviation):
            return out
        rows = task.rows
        jc = task.J_c[:rows, :rows]
        jg2 = task.J_g_stack[:rows].reshape(rows, -1)
        y, _ = damped_gram_solve(
            jc @ jc.T, jg2 @ deviation.reshape(-1), self.controller.damping_rel
        )
        out[:rows] = -(jc.T @ y)
        return out

    def _identities_trusted(self, uav: dict, detected: np.ndarray | None) -> bool:
        """Whether to act on the reconstructed identities (see ``min_confidence``).

        A frame in which a robot among the raw detections (``detected``, the persistent
        ones) is no identity's detection counts as confidence 0 (``unexplained``): the
        identities do not account for every robot in view, e.g. two of them hold one
        robot (the filter's evidence cannot tell robots apart that have long moved
        alike, standing still in formation, and its confidences can stay high while
        wrong). Acting on them would steer the unexplained robot on another's estimate
        and leave it out of the primary task, so it could leave the image."""
        if self.mode != "estimated":
            return self.mode == "known_ids"
        self.unexplained = self._unexplained_detections(uav, detected)
        conf = np.asarray(uav["confidence"], dtype=float)
        self._trusted = self.trust.update(np.zeros_like(conf) if self.unexplained else conf)
        return self._trusted

    def _unexplained_detections(self, uav: dict, detected: np.ndarray) -> int:
        """How many of the ``detected`` features (K, 2) (normalized) lie farther than
        ``match_px`` from every identity's detection in this frame."""
        if detected.shape[0] == 0:
            return 0
        held = self._features(uav["features"])[uav["visible"] > 0.5]
        if held.shape[0] == 0:
            return int(detected.shape[0])
        d2 = ((detected[:, None, :] - held[None, :, :]) ** 2).sum(axis=2).min(axis=1)
        return int(np.count_nonzero(d2 > (self._match_px / self.f) ** 2))

    def _sensed_obstacles(self, positions: np.ndarray, ugv: list) -> tuple:
        """Obstacle points sensed by the UGVs, as small discs in the positions' frame.

        Distances in the repulsive field are those of the point B; each sensed point is
        inflated by the UGV radius so the body keeps clear.
        """
        obs = []
        for k, u in enumerate(ugv):
            vec, prox = u["obstacle"][:2], u["obstacle"][2]
            if prox > 0:
                c = positions[k] + vec
                obs.append(
                    CircleObstacle(center=(float(c[0]), float(c[1])), radius=self.ugv_radius)
                )
        return tuple(obs)

    def _identity_free_ugv_terms(self, ugv: list) -> np.ndarray:
        """Each UGV's own avoidance (from its sensor) plus the navigation velocity."""
        ctrl = self.controller
        v = np.tile(self.nav, (self.n, 1))
        for k, u in enumerate(ugv):
            vec, prox = u["obstacle"][:2], u["obstacle"][2]
            if prox > 0:
                ob = CircleObstacle(center=(float(vec[0]), float(vec[1])), radius=self.ugv_radius)
                rep, _ = repulsive_velocity(
                    np.zeros((1, 2)),
                    (ob,),
                    ctrl.obstacle_gain,
                    ctrl.obstacle_influence_m,
                    ctrl.obstacle_max_speed_mps,
                )
                v[k] += rep[0]
        return v

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        """SB3-style ``(action, state)`` for ``UavUgv-v0`` observations (single or batched)."""
        if self.gym_env is None:
            raise ValueError("predict() is for UavUgv-v0; use act() with the parallel env")
        obs = np.asarray(observation, dtype=np.float32)
        if obs.ndim == 2:
            acts = [self.predict(o, deterministic=deterministic)[0] for o in obs]
            return np.stack(acts), None
        slices = self.gym_env.obs_slices
        par_obs = {a: obs[slices[a]] for a in self.agents}
        acts = self.act(par_obs)
        return np.concatenate([acts[a] for a in self.agents]).astype(np.float32), None


class RandomPolicy:
    """Uniform random actions from the env's spaces, seeded (a baseline)."""

    def __init__(self, env, seed: int | None = None) -> None:
        self.par, self.gym_env = _unwrap(env)
        self.rng = np.random.default_rng(seed)

    def act(self, observations: dict) -> dict:
        return {
            a: self.rng.uniform(-1, 1, self.par.action_space(a).shape).astype(np.float32)
            for a in observations
        }

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        n = 3 + 2 * self.par.num_ugvs
        obs = np.asarray(
            observation if not isinstance(observation, dict) else observation["vector"]
        )
        shape = (obs.shape[0], n) if obs.ndim == 2 else (n,)
        return self.rng.uniform(-1, 1, shape).astype(np.float32), None
