"""Observation modes as objects: each one's layout, spaces and values from one frame.

An observation mode says what the agents see (the table in
:class:`~uavugv_env.envs.parallel.UavUgvParallelEnv`'s docstring). Each mode is one object
made by :func:`make_mode` from the env config:

- :attr:`ObservationMode.uav_layout` / :attr:`ObservationMode.ugv_layout`: the named,
  bounded parts of the UAV's and of each UGV's vector (:class:`~uavugv_env.envs.layout.Layout`);
- :attr:`ObservationMode.image_shape`: the picture's (H, W) in ``"image"`` mode, else None;
- :meth:`ObservationMode.values`: the mode's own parts for K worlds from one frame of
  sensing (:class:`Sensed`); the parts every mode shares (``uav_state``, ``task``,
  ``odometry``, ``obstacle``) are the core's (:mod:`uavugv_env.envs.core`);
- :meth:`ObservationMode.task_features`: the features the task errors e_σ, e_γ are taken
  from (identity order in the identity modes, the raw detections otherwise).

The modes are ``known_ids`` (tagged robots), ``anonymous`` (untagged detections in random
order, clutter included), ``estimated`` (untagged; the relative localization filter
reconstructs the identities, one filter per world) and ``image`` (the camera picture).
Policies read observations through the same layouts (``AnalyticPolicy`` uses
``mode.uav_layout``), never through indices.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from gymnasium import spaces

from ..localization import RelativeLocalizer
from ..localization.batch import BatchRelativeLocalizer
from ..sim import kernels
from .config import EnvConfig
from .layout import Layout, Part

__all__ = [
    "AnonymousMode",
    "EstimatedMode",
    "ImageMode",
    "KnownIdsMode",
    "ObservationMode",
    "Sensed",
    "make_mode",
    "relative_ground_positions",
]


# --- the parts ----------------------------------------------------------------------
def uav_state_part() -> Part:
    return Part(
        "uav_state",
        (8,),
        -30.0,
        30.0,
        "height_m (sonar + IMU), roll, pitch (rad), cos yaw, sin yaw, gyro x, y, z (rad/s)",
    )


def task_part() -> Part:
    return Part(
        "task",
        (3,),
        -10.0,
        10.0,
        "e_σ (2, image-normalized: px / half-size) and e_γ / γ_d, from the detections",
    )


def odometry_part() -> Part:
    return Part(
        "odometry",
        (4,),
        -10.0,
        10.0,
        "own forward speed (m/s), yaw rate (rad/s), cos and sin of the odometry heading",
    )


def obstacle_part() -> Part:
    return Part(
        "obstacle",
        (3,),
        -10.0,
        10.0,
        "vector to the nearest obstacle point in range (m, world axes), proximity 1 - d/range",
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


def _identity_uav_parts(n: int) -> list[Part]:
    return [
        Part(
            "features",
            (n, 2),
            -1.5,
            1.5,
            "each UGV's detection in identity order, image-normalized ((u-cu)/(W/2), (v-cv)/(H/2)); 0 if missed",
        ),
        Part("visible", (n,), 0.0, 1.0, "1 where that UGV was detected this frame"),
    ]


def _identity_ugv_parts() -> list[Part]:
    return [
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


def relative_ground_positions(feats, visible, height, rot) -> np.ndarray:
    """``rel_position``: (K, N, 2) back-projected ground positions minus their centroid.

    The batched :meth:`PinholeCamera.back_project` of the features ``feats`` (K, N, 2)
    from the camera at (0, 0, ``height`` (K,)) with the rotations ``rot`` (K, 3, 3), for
    the ``visible`` (K, N) ones; the centroid is theirs. A feature whose ray does not
    point down (a large pixel noise on a tilted camera) has no ground point: it is left
    out of the centroid and gets 0, like a missed one, so every entry is finite. (The
    readable reference of :func:`uavugv_env.sim.kernels.relative_ground_positions`,
    which the env runs.)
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
    cnt = np.count_nonzero(hits, axis=1)
    centroid = np.where(hits[..., None], ground, 0.0).sum(axis=1) / np.maximum(cnt, 1)[:, None]
    return np.where(hits[..., None], ground - centroid[:, None, :], 0.0)


# --- one frame of sensing, as the modes see it ---------------------------------------
@dataclass
class Sensed:
    """One frame of K worlds, as the observation modes read it.

    Attributes:
        worlds: (K,) indices of the worlds.
        frame: the :class:`~uavugv_env.sim.world.Frame` of those worlds.
        uav_velocity: (K, 3) the UAVs' applied velocities (for the filter's prediction).
        est_height: (K,) height from the sonar and the IMU's attitude (m).
        est_rot: (K, 3, 3) the camera rotation from the IMU's attitude.
        slots: (K, M, 2) the first M detections, image-normalized; mask: (K, M).
        scale: (2,) f / (W/2, H/2): normalized feature -> image-normalized.
    """

    worlds: np.ndarray
    frame: object
    uav_velocity: np.ndarray
    est_height: np.ndarray
    est_rot: np.ndarray
    slots: np.ndarray
    mask: np.ndarray
    scale: np.ndarray


class ObservationMode:
    """The base of the four modes (module docstring).

    Args:
        config: the env config.
    """

    name = ""
    #: Whether the UAV's ``features`` are in identity order (known or reconstructed).
    identity = False
    #: Whether the anonymous detections' random order and clutter are observed.
    needs_detections = True

    def __init__(self, config: EnvConfig) -> None:
        self.config = config
        self.n = config.num_ugvs
        self.m = config.num_slots
        self.uav_layout = Layout([*self._uav_parts(), uav_state_part(), task_part()])
        self.ugv_layout = Layout(self._ugv_parts())

    image_shape: tuple[int, int] | None = None

    def _uav_parts(self) -> list[Part]:
        return []

    def _ugv_parts(self) -> list[Part]:
        return [odometry_part(), obstacle_part(), uav_state_part(), task_part()]

    # --- spaces (built once; the same objects every call) -----------------------------
    def agent_spaces(self) -> dict:
        """The parallel env's observation space of each agent (``"uav"``, ``"ugv_k"``)."""
        if getattr(self, "_agent_spaces", None) is None:
            uav = self.uav_layout.space()
            out = {
                "uav": uav
                if self.image_shape is None
                else spaces.Dict({"image": self._image_space(), "state": uav})
            }
            for k in range(self.n):
                vec = self.ugv_layout.space()
                out[f"ugv_{k}"] = vec if self.image_shape is None else spaces.Dict({"state": vec})
            self._agent_spaces = out
        return self._agent_spaces

    def team_space(self) -> spaces.Space:
        """The single-agent (team) observation space: the agents' vectors concatenated in
        ``possible_agents`` order; in ``"image"`` mode ``Dict(image=..., vector=...)``."""
        if getattr(self, "_team_space", None) is None:
            n = self.n
            low = np.concatenate([self.uav_layout.low, np.tile(self.ugv_layout.low, n)])
            high = np.concatenate([self.uav_layout.high, np.tile(self.ugv_layout.high, n)])
            vector = spaces.Box(low, high, dtype=np.float32)
            self._team_space = (
                vector
                if self.image_shape is None
                else spaces.Dict({"image": self._image_space(), "vector": vector})
            )
        return self._team_space

    def _image_space(self) -> spaces.Box:
        h, w = self.image_shape
        return spaces.Box(0, 255, (h, w, 1), dtype=np.uint8)

    # --- per-world state ------------------------------------------------------------
    def reset(self, batch_size: int) -> None:
        """Allocate the per-world state of ``batch_size`` worlds (none by default)."""

    def reset_worlds(self, index, starts) -> None:
        """Start the worlds ``index`` (their :class:`~uavugv_env.envs.start.Start`)."""

    # --- values ---------------------------------------------------------------------
    def identities(self, sensed: Sensed) -> tuple[np.ndarray, np.ndarray] | None:
        """(K, N, 2) normalized features in identity order and (K, N) detected, or None."""
        return None

    def task_features(self, sensed: Sensed, ids) -> tuple[np.ndarray, np.ndarray]:
        """Normalized features (K, L, 2) and validity (K, L) that the task errors use."""
        det = sensed.frame.detections
        return det.features, det.valid

    def values(self, sensed: Sensed, ids) -> tuple[dict, dict]:
        """The mode's own parts: (UAV values (K, ...), UGV values (K, N, ...))."""
        return {}, {}

    def metrics(self, sensed: Sensed, truth_y: np.ndarray) -> dict:
        """Mode-specific metrics (K,) given the true points in frame Y (K, N, 2)."""
        return {}


class KnownIdsMode(ObservationMode):
    """Tagged robots: each UGV's detection in identity order; clutter cannot carry a tag."""

    name = "known_ids"
    identity = True
    needs_detections = False

    def _uav_parts(self) -> list[Part]:
        return _identity_uav_parts(self.n)

    def _ugv_parts(self) -> list[Part]:
        return [*_identity_ugv_parts(), *super()._ugv_parts()]

    def identities(self, sensed: Sensed):
        f = sensed.frame
        return f.tagged_features, f.tagged_visible

    def task_features(self, sensed: Sensed, ids):
        return ids

    def values(self, sensed: Sensed, ids):
        feats, vis = ids
        norm = feats * sensed.scale * vis[..., None]
        uav = {"features": norm, "visible": vis}
        ugv = {
            "own_feature": norm,
            "own_visible": vis[..., None],
            "rel_position": self._rel_position(sensed, ids),
        }
        return uav, ugv

    def _rel_position(self, sensed: Sensed, ids) -> np.ndarray:
        feats, vis = ids  # the compiled relative_ground_positions
        return kernels.relative_ground_positions(feats, vis, sensed.est_height, sensed.est_rot)


class AnonymousMode(ObservationMode):
    """Untagged detections in random order, clutter included, for every agent."""

    name = "anonymous"

    def _uav_parts(self) -> list[Part]:
        return _detection_parts(self.m)

    def _ugv_parts(self) -> list[Part]:
        return [
            odometry_part(),
            obstacle_part(),
            *_detection_parts(self.m),
            uav_state_part(),
            task_part(),
        ]

    def values(self, sensed: Sensed, ids):
        vals = {"detections": sensed.slots, "mask": sensed.mask}
        k = sensed.slots.shape[0]
        ugv = {
            "detections": np.broadcast_to(sensed.slots[:, None], (k, self.n, self.m, 2)),
            "mask": np.broadcast_to(sensed.mask[:, None], (k, self.n, self.m)),
        }
        return vals, ugv


class ImageMode(ObservationMode):
    """The camera picture (a separate ``"image"`` entry) and the shared vector parts."""

    name = "image"

    def __init__(self, config: EnvConfig) -> None:
        super().__init__(config)
        self.image_shape = tuple(config.image_shape)

    def _ugv_parts(self) -> list[Part]:
        return [odometry_part(), obstacle_part(), uav_state_part()]


class EstimatedMode(KnownIdsMode):
    """Untagged robots whose identities the relative localization filter reconstructs.

    One filter per world (seeded from the start's ``filter_seed``), all B of them in one
    compiled :class:`~uavugv_env.localization.batch.BatchRelativeLocalizer` stepped with
    the frame's batch arrays: ``features`` holds each identity's assigned detection;
    ``detections``/``mask`` the raw ones for identity-free use. With
    ``reference = True`` (a class attribute, for tests and the side-by-side benchmark)
    the worlds run the readable per-world
    :class:`~uavugv_env.localization.RelativeLocalizer` instead, the compiled filter's
    oracle (the same identities; poses and confidences equal to rounding).
    """

    name = "estimated"
    needs_detections = True
    #: Run the readable per-world reference filter instead of the compiled batch one.
    reference = False

    def _uav_parts(self) -> list[Part]:
        confidence = Part(
            "confidence",
            (self.n,),
            0.0,
            1.0,
            "the localization filter's confidence in each identity's estimate",
        )
        return [*_identity_uav_parts(self.n), confidence, *_detection_parts(self.m)]

    def _ugv_parts(self) -> list[Part]:
        extra = [
            Part("est_heading", (2,), -1.0, 1.0, "cos, sin of the estimated heading (world)"),
            Part("confidence", (1,), 0.0, 1.0, "the filter's confidence in this identity"),
        ]
        return [*_identity_ugv_parts(), *extra, *ObservationMode._ugv_parts(self)]

    def reset(self, batch_size: int) -> None:
        self._reference = bool(self.reference)
        if self._reference:
            self._localizers: list[RelativeLocalizer | None] = [None] * batch_size
            self._estimates: list = [None] * batch_size
        else:
            self.filter = BatchRelativeLocalizer.from_sim_config(
                self.config.sim, batch_size, params=self.config.localizer_params
            )

    def reset_worlds(self, index, starts) -> None:
        cfg = self.config
        rngs = [np.random.default_rng(start.filter_seed) for start in starts]
        if not self._reference:
            self.filter.reset(np.asarray(index, dtype=np.int64), rngs)
            return
        for w, rng in zip(index, rngs, strict=True):
            self._localizers[w] = RelativeLocalizer.from_sim_config(
                cfg.sim, rng, params=cfg.localizer_params
            )
            self._estimates[w] = None

    @property
    def localizers(self) -> list:
        """Each world's filter: a :class:`~uavugv_env.localization.batch.WorldLocalizer`
        view (the reference's :class:`RelativeLocalizer` with ``reference``)."""
        if self._reference:
            return self._localizers
        return [self.filter.world(w) for w in range(self.filter.batch_size)]

    @property
    def estimates(self) -> list:
        """Each world's last :class:`~uavugv_env.localization.LocalizationEstimate`."""
        if self._reference:
            return self._estimates
        return [self.filter.estimate(w) for w in range(self.filter.batch_size)]

    def identities(self, sensed: Sensed):
        frame = sensed.frame
        det = frame.detections
        k = sensed.worlds.shape[0]
        if self._reference:
            idx = np.empty((k, self.n), dtype=np.int64)
            for j, w in enumerate(sensed.worlds):
                est = self._localizers[w].step(frame.world(j), sensed.uav_velocity[j])
                self._estimates[w] = est
                idx[j] = est.detection_index
        else:
            self.filter.step(
                det.features,
                det.count,
                frame.sonar_range_m,
                frame.sonar_valid,
                frame.imu_attitude,
                frame.gyro,
                frame.odometry_increments,
                sensed.uav_velocity,
                index=sensed.worlds,
            )
            idx = self.filter.est_detection_index[sensed.worlds]
        vis = idx >= 0
        if det.features.shape[1] == 0:
            return np.zeros((k, self.n, 2)), vis
        feats = np.take_along_axis(det.features, np.maximum(idx, 0)[..., None], axis=1)
        feats[~vis] = 0.0
        return feats, vis

    def _estimate_arrays(self, worlds):
        """(position (K, N, 2), heading (K, N), confidence (K, N), UAV yaw (K,))."""
        if self._reference:
            ests = [self._estimates[w] for w in worlds]
            return (
                np.array([e.position_m for e in ests]),
                np.array([e.heading_rad for e in ests]),
                np.array([e.confidence for e in ests]),
                np.array([e.uav_yaw_rad for e in ests]),
            )
        f = self.filter
        return (
            f.est_position[worlds],
            f.est_heading[worlds],
            f.est_confidence[worlds],
            f.est_uav[worlds, 2],
        )

    def values(self, sensed: Sensed, ids):
        uav, ugv = super().values(sensed, ids)
        _, heading, conf, yaw = self._estimate_arrays(sensed.worlds)
        uav["confidence"] = conf
        uav["detections"], uav["mask"] = sensed.slots, sensed.mask
        ugv["confidence"] = conf[..., None]
        heading = heading + yaw[:, None]
        ugv["est_heading"] = np.stack([np.cos(heading), np.sin(heading)], axis=-1)
        return uav, ugv

    def _rel_position(self, sensed: Sensed, ids) -> np.ndarray:
        # The filter's poses (frame Y) in world axes, relative to their centroid.
        pos, _, _, yaw = self._estimate_arrays(sensed.worlds)
        c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
        ground = np.stack(
            [c * pos[..., 0] - s * pos[..., 1], s * pos[..., 0] + c * pos[..., 1]], axis=-1
        )
        return ground - ground.mean(axis=1, keepdims=True)

    def metrics(self, sensed: Sensed, truth_y: np.ndarray) -> dict:
        """``id_accuracy`` (identity k right when its estimate is nearest to UGV k) and
        ``localization_rmse_m``, against the truth in the UAV's yaw-aligned frame Y."""
        est = self._estimate_arrays(sensed.worlds)[0]
        d = np.linalg.norm(est[:, :, None, :] - truth_y[:, None, :, :], axis=-1)
        right = np.argmin(d, axis=2) == np.arange(self.n)[None, :]
        err2 = np.sum((est - truth_y) ** 2, axis=-1)
        return {
            "id_accuracy": right.mean(axis=1),
            "localization_rmse_m": np.sqrt(err2.mean(axis=1)),
        }


_MODES = {m.name: m for m in (KnownIdsMode, AnonymousMode, ImageMode, EstimatedMode)}


def make_mode(config: EnvConfig) -> ObservationMode:
    """The observation mode object of ``config.observation_mode``."""
    return _MODES[config.observation_mode](config)
