"""The environment core shared by the PettingZoo and Gymnasium front ends.

:class:`UavUgvCore` owns a :class:`~uavugv_env.sim.Simulator` and turns it into an RL
problem, in Gymnasium's functional verbs: :meth:`initial` (starting state),
:meth:`transition` (SI commands → physics and sensing), :meth:`observations`,
:meth:`reward`, :meth:`terminal`. The front ends only translate actions and dictionaries.

Everything an observation contains comes from the robots' sensors (detections, sonar,
IMU, odometry, the UGVs' local obstacle sensor); the reward and the metrics may use the
simulator's ground truth. See :class:`uavugv_env.envs.parallel.UavUgvParallelEnv` for
the observation tables, the reward formula and the episode's end.
"""

from __future__ import annotations

import math

import numpy as np

from ..control.separation import min_pair_distances
from ..localization import RelativeLocalizer
from ..sim import PinholeCamera, Simulator
from ..sim.batch import row_count, row_sum
from ..sim.geometry import camera_rotation, rot2d
from .config import IDENTITY_MODES, EnvConfig
from .image import render_camera_image
from .layout import Layout, Part
from .start import draw_start

__all__ = ["UavUgvCore", "relative_ground_positions", "uav_layout", "ugv_layout"]


def _uav_state_part() -> Part:
    return Part(
        "uav_state",
        (8,),
        -30.0,
        30.0,
        "height_m (sonar + IMU), roll, pitch (rad), cos yaw, sin yaw, gyro x, y, z (rad/s)",
    )


def _task_part() -> Part:
    return Part(
        "task",
        (3,),
        -10.0,
        10.0,
        "e_σ (2, image-normalized: px / half-size) and e_γ / γ_d, from the detections",
    )


def _odometry_part() -> Part:
    return Part(
        "odometry",
        (4,),
        -10.0,
        10.0,
        "own forward speed (m/s), yaw rate (rad/s), cos and sin of the odometry heading",
    )


def _confidence_part(n: int) -> Part:
    return Part(
        "confidence",
        (n,),
        0.0,
        1.0,
        "the localization filter's confidence in each identity's estimate",
    )


def _detection_parts(m: int) -> list[Part]:
    return [
        Part(
            "detections",
            (m, 2),
            -1.5,
            1.5,
            "detections in random order (clutter included), image-normalized; 0 in empty slots",
        ),
        Part("mask", (m,), 0.0, 1.0, "1 for a filled slot"),
    ]


def _obstacle_part() -> Part:
    return Part(
        "obstacle",
        (3,),
        -10.0,
        10.0,
        "vector to the nearest obstacle point in range (m, world axes), proximity 1 - d/range",
    )


def uav_layout(cfg: EnvConfig) -> Layout:
    """Layout of the UAV's vector observation for ``cfg.observation_mode``."""
    n, m = cfg.num_ugvs, cfg.num_slots
    mode = cfg.observation_mode
    if mode in IDENTITY_MODES:
        parts = [
            Part(
                "features",
                (n, 2),
                -1.5,
                1.5,
                "each UGV's detection in identity order, image-normalized ((u-cu)/(W/2), (v-cv)/(H/2)); 0 if missed",
            ),
            Part("visible", (n,), 0.0, 1.0, "1 where that UGV was detected this frame"),
        ]
        if mode == "estimated":
            # The raw detections too: the identity-free primary task needs no identities.
            parts += [_confidence_part(n), *_detection_parts(m)]
    elif mode == "anonymous":
        parts = _detection_parts(m)
    else:  # image: the picture is a separate Dict entry
        parts = []
    return Layout([*parts, _uav_state_part(), _task_part()])


def ugv_layout(cfg: EnvConfig) -> Layout:
    """Layout of each UGV's observation for ``cfg.observation_mode``."""
    m = cfg.num_slots
    mode = cfg.observation_mode
    parts = [_odometry_part(), _obstacle_part()]
    if mode in IDENTITY_MODES:
        ident = [
            Part("own_feature", (2,), -1.5, 1.5, "own detection, image-normalized; 0 if missed"),
            Part("own_visible", (1,), 0.0, 1.0, "1 if detected this frame"),
            Part(
                "rel_position",
                (2,),
                -20.0,
                20.0,
                "own ground position minus the team's ground centroid (m, world axes)",
            ),
        ]
        if mode == "estimated":
            ident += [
                Part("est_heading", (2,), -1.0, 1.0, "cos, sin of the estimated heading (world)"),
                Part("confidence", (1,), 0.0, 1.0, "the filter's confidence in this identity"),
            ]
        parts = [*ident, *parts]
    elif mode == "anonymous":
        parts = [
            *parts,
            Part(
                "detections", (m, 2), -1.5, 1.5, "the UAV's anonymous detections (as for the UAV)"
            ),
            Part("mask", (m,), 0.0, 1.0, "1 for a filled slot"),
        ]
    parts += [_uav_state_part()]
    if mode != "image":
        parts += [_task_part()]
    return Layout(parts)


def relative_ground_positions(feats, visible, height, rot) -> np.ndarray:
    """``rel_position``: (K, N, 2) back-projected ground positions minus their centroid.

    The batched :meth:`PinholeCamera.back_project` of the features ``feats`` (K, N, 2)
    from the camera at (0, 0, ``height`` (K,)) with the rotations ``rot`` (K, 3, 3), for
    the ``visible`` (K, N) ones; the centroid is theirs. A feature whose ray does not
    point down (a large pixel noise on a tilted camera) has no ground point: it is left
    out of the centroid and gets 0, like a missed one, so every entry is finite. Used by
    the single and the vector env.
    """
    s0, s1 = feats[..., 0], feats[..., 1]
    down = rot[:, None, 2, 0] * s0 + rot[:, None, 2, 1] * s1 + rot[:, None, 2, 2]
    hits = visible & (down < -1e-9)
    z = np.where(hits, -height[:, None] / np.where(hits, down, -1.0), 0.0)
    ground = np.stack(
        [
            z * (rot[:, None, 0, 0] * s0 + rot[:, None, 0, 1] * s1 + rot[:, None, 0, 2]),
            z * (rot[:, None, 1, 0] * s0 + rot[:, None, 1, 1] * s1 + rot[:, None, 1, 2]),
        ],
        axis=-1,
    )
    cnt = row_count(hits)
    centroid = row_sum(np.where(hits[..., None], ground, 0.0)) / np.maximum(cnt, 1)[:, None]
    return np.where(hits[..., None], ground - centroid[:, None, :], 0.0)


class UavUgvCore:
    """Simulator + observations + reward + metrics (module docstring).

    Args:
        config: the environment config.
    """

    def __init__(self, config: EnvConfig) -> None:
        self.config = config
        self.n = config.num_ugvs
        self.sim = Simulator(config.sim)
        self.camera: PinholeCamera = self.sim.camera
        cam = config.sim.camera
        self.half_size = np.array([cam.width_px / 2.0, cam.height_px / 2.0])
        self.cu, self.cv = cam.principal_point_px
        self.f = cam.focal_px
        self.uav_layout = uav_layout(config)
        self.ugv_layout = ugv_layout(config)
        self.rng = np.random.default_rng(0)
        self.steps = 0
        self.out_of_view_steps = np.zeros(self.n, dtype=np.int64)
        self.total_collisions = 0
        self.frame = None
        self.last_action_sq = 0.0
        self.localizer: RelativeLocalizer | None = None
        self.estimate = None

    # --- starting state -----------------------------------------------------------
    def initial(self, rng: np.random.Generator, options: dict | None = None) -> None:
        """Draw the starting state (:func:`~uavugv_env.envs.start.draw_start`, whose
        ``options`` fix parts of it) and sense the first frame.

        Everything is validated before any state changes: a refused start raises
        ``ValueError``/``TypeError`` and leaves this core and ``rng`` untouched."""
        cfg = self.config
        start = draw_start(cfg, self.camera, rng, options)  # validates first: may raise
        self.rng = rng
        self.sim.reset(rng, start.uav_position, start.uav_yaw, start.ugv_poses, start.obstacles)
        self.estimate = None
        if cfg.observation_mode == "estimated":
            self.localizer = RelativeLocalizer.from_sim_config(
                cfg.sim, np.random.default_rng(start.filter_seed), params=cfg.localizer_params
            )
        self.steps = 0
        self.out_of_view_steps[:] = 0
        self.total_collisions = 0
        self.last_action_sq = 0.0
        self.frame = self.sim.sense()
        self._after_sensing()

    # --- transition ---------------------------------------------------------------
    def transition(self, uav_velocity, ugv_velocities, action_sq: float = 0.0) -> None:
        """Step the simulator with SI commands (W frame) and sense the new frame."""
        self.sim.step(uav_velocity, 0.0, ugv_velocities)
        self.steps += 1
        self.total_collisions += sum(self.sim.ground.step_collisions.values())
        self.last_action_sq = float(action_sq)
        self.frame = self.sim.sense()
        self._after_sensing()

    def _after_sensing(self) -> None:
        """Derive what every observation shares from the new sensor frame."""
        frame = self.frame
        s_true, _, vis_true = self.sim.true_features()
        self.true_features = s_true
        self.true_visible = vis_true
        self.out_of_view_steps = np.where(vis_true, 0, self.out_of_view_steps + 1)
        imu = frame.imu
        roll, pitch, yaw = imu.attitude_rpy
        self.est_rot = camera_rotation(roll, pitch, yaw)
        self.est_height = self.sim.sonar.height(frame.sonar.range_m, self.est_rot)
        self.uav_state = np.array(
            [self.est_height, roll, pitch, math.cos(yaw), math.sin(yaw), *imu.gyro_radps]
        )
        det = frame.detections
        self.det_features = det.features  # normalized s (M, 2)
        self.id_features = np.zeros((self.n, 2))
        self.id_visible = np.zeros(self.n, dtype=bool)
        if self.config.observation_mode == "estimated":
            # Identities reconstructed by the filter: each identity's assigned detection.
            est = self.localizer.step(frame, self.sim.uav.velocity)
            self.estimate = est
            idx = est.detection_index
            self.id_visible = idx >= 0
            self.id_features[self.id_visible] = det.features[idx[self.id_visible]]
        else:
            # Identity-ordered detections (tagged robots): clutter cannot carry a tag.
            real = det.source >= 0
            self.id_features[det.source[real]] = det.features[real]
            self.id_visible[det.source[real]] = True
        if self.config.observation_mode in IDENTITY_MODES:
            self.task = self._task_errors(self.id_features[self.id_visible])
        else:
            self.task = self._task_errors(det.features)
        self.metrics = self._metrics()

    def _task_errors(self, s: np.ndarray) -> np.ndarray:
        """(e_σ image-normalized (2,), e_γ / γ_d) from normalized features (K, 2)."""
        if s.shape[0] == 0:
            return np.zeros(3)
        sigma = s.mean(axis=0)
        gamma = 0.5 * float(np.mean(np.sum((s - sigma) ** 2, axis=1)))
        sigma_d = np.asarray(self.config.sigma_d)
        e_sigma = (sigma_d - sigma) * self.f / self.half_size
        gamma_d = self.config.gamma_d
        return np.array([e_sigma[0], e_sigma[1], (gamma_d - gamma) / gamma_d])

    # --- observations ---------------------------------------------------------------
    def _image_normalized(self, s: np.ndarray) -> np.ndarray:
        return s * self.f / self.half_size

    def _slots(self) -> tuple[np.ndarray, np.ndarray]:
        m = self.config.num_slots
        feats = self._image_normalized(self.det_features[:m])
        slots = np.zeros((m, 2))
        mask = np.zeros(m)
        slots[: feats.shape[0]] = feats
        mask[: feats.shape[0]] = 1.0
        return slots, mask

    def _odometry(self) -> np.ndarray:
        inc = self.frame.odometry_increments
        dt = self.sim.dt
        th = self.frame.odometry_poses[:, 2]
        return np.stack([inc[:, 0] / dt, inc[:, 2] / dt, np.cos(th), np.sin(th)], axis=1)

    def _obstacle_sensing(self) -> np.ndarray:
        """(N, 3): vector to the nearest obstacle point within range, and proximity."""
        rng_m = self.config.obstacle_sensing_m
        p = self.sim.ground.point_positions
        out = np.zeros((self.n, 3))
        best = np.full(self.n, np.inf)
        for ob in self.sim.ground.obstacles:
            cp, d = ob.closest_points(p)
            closer = (d < best) & (d < rng_m)
            best = np.where(closer, d, best)
            out[closer, :2] = cp[closer] - p[closer]
            out[closer, 2] = 1.0 - np.maximum(d[closer], 0.0) / rng_m
        return out

    def uav_observation(self) -> np.ndarray:
        vals = {"uav_state": self.uav_state, "task": self.task}
        mode = self.config.observation_mode
        if mode in IDENTITY_MODES:
            vals["features"] = self._image_normalized(self.id_features) * self.id_visible[:, None]
            vals["visible"] = self.id_visible
            if mode == "estimated":
                vals["confidence"] = self.estimate.confidence
                vals["detections"], vals["mask"] = self._slots()
        elif mode == "anonymous":
            vals["detections"], vals["mask"] = self._slots()
        return self.uav_layout.pack(vals)

    def ugv_observations(self) -> np.ndarray:
        """(N, size) UGV observations."""
        mode = self.config.observation_mode
        vals = {
            "uav_state": self.uav_state,
            "task": self.task,
            "odometry": self._odometry(),
            "obstacle": self._obstacle_sensing(),
        }
        if mode in IDENTITY_MODES:
            vis = self.id_visible
            if mode == "estimated":
                # The filter's poses (frame Y) in world axes, relative to their centroid.
                est = self.estimate
                ground = est.position_m @ rot2d(est.uav_yaw_rad).T
                vals["rel_position"] = ground - ground.mean(axis=0)
                heading = est.heading_rad + est.uav_yaw_rad
                vals["est_heading"] = np.stack([np.cos(heading), np.sin(heading)], axis=1)
                vals["confidence"] = est.confidence[:, None]
            else:
                vals["rel_position"] = relative_ground_positions(
                    self.id_features[None],
                    vis[None],
                    np.array([self.est_height]),
                    self.est_rot[None],
                )[0]
            vals["own_feature"] = self._image_normalized(self.id_features) * vis[:, None]
            vals["own_visible"] = vis.astype(np.float64)[:, None]
        elif mode == "anonymous":
            vals["detections"], vals["mask"] = self._slots()
        return self.ugv_layout.pack_rows(vals, self.n)

    def camera_image(self) -> np.ndarray:
        """The ``"image"`` observation: (H, W, 1) uint8 rendered from the camera model."""
        return render_camera_image(
            self.camera,
            self.sim.uav.position,
            self.sim.uav.rotation,
            self.sim.ground.point_positions,
            self.config.sim.ugv.radius_m,
            self.sim.ground.obstacles,
            self.config.image_shape,
        )

    # --- reward, metrics, termination ----------------------------------------------
    def _metrics(self) -> dict:
        """Ground-truth metrics of the frame (the env docstring's *Info*), plus
        ``ugv_contacts`` (UGV–UGV contacts begun during the step, 0 at reset) and
        ``min_ugv_distance_m`` (the smallest centre distance between two UGVs, m; ``inf``
        with one UGV)."""
        cfg = self.config
        s = self.true_features
        sigma = s.mean(axis=0)
        gamma = 0.5 * float(np.mean(np.sum((s - sigma) ** 2, axis=1)))
        sigma_d = np.asarray(cfg.sigma_d)
        p = self.sim.ground.point_positions
        d2 = np.sum((p - p.mean(axis=0)) ** 2, axis=1)
        e_phi = 0.5 * cfg.formation_radius_m**2 - 0.5 * d2
        out = {
            "centroid_error_px": float(np.linalg.norm(sigma_d - sigma) * self.f),
            "variance_error_px2": float(abs(cfg.gamma_d - gamma) * self.f**2),
            "formation_error_m2": float(np.sqrt(np.mean(e_phi**2))),
            "ugvs_in_fov": int(self.true_visible.sum()),
            "num_ugvs": int(self.n),
            "collisions": int(sum(self.sim.ground.step_collisions.values())) if self.steps else 0,
            "uav_height_m": float(self.sim.uav.position[2]),
            # UGV–UGV contacts begun during the step, and the smallest centre distance
            # between two UGVs (m; inf for one UGV)
            "ugv_contacts": int(self.sim.ground.step_collisions["ugv_ugv"]) if self.steps else 0,
            "min_ugv_distance_m": min_pair_distances(self.sim.ground.poses[:, :2]),
        }
        if self.estimate is not None:
            # The filter's estimates against the truth in the UAV's yaw-aligned frame Y:
            # identity k is right when its estimate is nearest to UGV k.
            uav = self.sim.uav.position
            truth = (p - uav[:2]) @ rot2d(float(self.sim.uav.attitude[2]))
            est = self.estimate.position_m
            d = np.linalg.norm(est[:, None, :] - truth[None, :, :], axis=2)
            out["id_accuracy"] = float(np.mean(np.argmin(d, axis=1) == np.arange(self.n)))
            err2 = np.sum((est - truth) ** 2, axis=1)
            out["localization_rmse_m"] = float(np.sqrt(np.mean(err2)))
        return out

    def reward(self) -> tuple[float, dict]:
        """The team reward and its named terms (formula in the env docstring)."""
        from .reward import REWARD_TERMS, reward_terms  # the vector env's formula too

        terms = reward_terms(self.config, self.metrics, self.last_action_sq)
        terms = {k: float(terms[k]) for k in REWARD_TERMS}
        return float(sum(terms.values())), terms

    def terminal(self) -> tuple[bool, bool]:
        """``(terminated, truncated)``: see the env docstring's *Episode End*."""
        cfg = self.config
        z = self.sim.uav.position[2]
        uav = cfg.sim.uav
        out_of_envelope = bool(z <= uav.min_height_m or z >= uav.max_height_m)
        lost = bool(self.steps > 0 and np.any(self.out_of_view_steps > cfg.lost_timeout_steps))
        return out_of_envelope or lost, self.steps >= cfg.max_cycles
