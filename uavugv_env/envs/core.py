"""The env core: B ≥ 1 worlds of the RL problem, stepped as arrays (the one core).

:class:`Core` owns a :class:`~uavugv_env.sim.world.World` of B worlds and turns it into
the RL problem, in Gymnasium's functional verbs: :meth:`Core.reset_worlds` (starting
state), :meth:`Core.step` (actions → SI commands → physics and sensing), then for every
world the observations (:attr:`Core.obs`, and :attr:`Core.images` in ``"image"`` mode),
the reward and its named terms, the metrics and the episode's end. Every front end is a
view of it: the PettingZoo parallel and AEC envs and ``gym.make("UavUgv-v0")`` at B = 1
(:class:`UavUgvCore`), ``gym.make_vec(..., vectorization_mode="vector_entry_point")`` at
B (:class:`~uavugv_env.envs.vector.UavUgvVectorEnv`). There is no second implementation:
world i of a batch with per-world noise is the single env reset with seed s + i.

What an observation contains comes from the robots' sensors (detections, sonar, IMU,
odometry, the UGVs' local obstacle sensor), through the observation mode object
(:mod:`uavugv_env.envs.modes`); the reward and the metrics may use the simulator's ground
truth. See :class:`uavugv_env.envs.parallel.UavUgvParallelEnv` for the observation
tables, the reward formula and the episode's end.

The flat observation of world b, ``obs[b]``, is the UAV's vector then the N UGVs'
vectors, in ``possible_agents`` order (``split`` gives views of the parts).
"""

from __future__ import annotations

import numpy as np

from ..sim import _generator_kernels, kernels, threads
from ..sim._generator_kernels import bitgen_addresses
from ..sim.batch import FrameNoise, draw_noise_batched_raw, draw_noise_per_world, split_normals
from ..sim.config import CircleObstacle
from ..sim.geometry import wrap_angle
from ..sim.world import World, as_index
from ._fused import (
    PARTS,
    sense_one_batched,
    sense_one_drawn,
    sense_worlds,
    sense_worlds_parallel,
)
from .config import EnvConfig
from .image import render_camera_images
from .modes import Sensed, make_mode
from .reward import REWARD_TERMS

__all__ = [
    "CHUNK_WORLDS",
    "FUSED",
    "FUSED_MODES",
    "METRICS",
    "Core",
    "UavUgvCore",
    "task_errors",
    "uav_layout",
    "ugv_layout",
]

#: Worlds sensed per numpy pass: the temporaries of a chunk stay in the CPU's cache.
#: (A world's batched noise does not depend on the chunks: :class:`~uavugv_env.sim.batch.BatchNoise`.)
CHUNK_WORLDS = 1024
#: The default of ``Core(fused=None)``: the fused kernel where it applies (B >= 1).
FUSED = True
#: The observation modes the fused kernel (:mod:`uavugv_env.envs._fused`) computes.
FUSED_MODES = ("known_ids", "anonymous")
#: The metrics of every mode (``estimated`` adds ``id_accuracy``, ``localization_rmse_m``).
METRICS = (
    "centroid_error_px",
    "variance_error_px2",
    "formation_error_m2",
    "ugvs_in_fov",
    "num_ugvs",
    "collisions",
    "uav_height_m",
    "ugv_contacts",
    "min_ugv_distance_m",
)
INT_METRICS = ("ugvs_in_fov", "num_ugvs", "collisions", "ugv_contacts")
# the metrics in the fused kernel's float and int blocks, in the kernel's row order
_METRICS_F = (
    "centroid_error_px",
    "variance_error_px2",
    "formation_error_m2",
    "uav_height_m",
    "min_ugv_distance_m",
)
_METRICS_I = ("ugvs_in_fov", "collisions", "ugv_contacts")
#: Worlds from which the fused kernel runs over numba's threads (when more than one is
#: set: :mod:`uavugv_env.sim.threads`).
PARALLEL_MIN_WORLDS = 256
#: The fewest worlds of one parallel task (up to four tasks a thread).
MIN_CHUNK_WORLDS = 64


def uav_layout(cfg: EnvConfig):
    """Layout of the UAV's vector observation for ``cfg.observation_mode``."""
    return make_mode(cfg).uav_layout


def ugv_layout(cfg: EnvConfig):
    """Layout of each UGV's observation for ``cfg.observation_mode``."""
    return make_mode(cfg).ugv_layout


def task_errors(features, valid, config: EnvConfig) -> np.ndarray:
    """(K, 3) task errors (e_σ image-normalized (2), e_γ / γ_d) from features (K, L, 2)
    valid where ``valid`` (K, L); zeros for a world with no valid feature.

    σ and γ are the image moments of :func:`~uavugv_env.sim.camera.image_moments` (the
    readable definition); the compiled :func:`~uavugv_env.sim.kernels.task_errors`
    computes them here."""
    cam = config.sim.camera
    half = (cam.width_px / 2.0, cam.height_px / 2.0)
    return kernels.task_errors(features, valid, config.sigma_d, config.gamma_d, cam.focal_px, half)


class Core:
    """B worlds of the env (module docstring).

    Args:
        config: the env config.
        batch_size: B >= 1.
        noise: ``"per_world"`` or ``"batched"`` (:mod:`uavugv_env.sim.world`).
        fused: sense with the fused kernel (:mod:`uavugv_env.envs._fused`): one compiled
            pass per step from the drawn noise to the observations, metrics and reward,
            bit-identical to the generic path. It applies to the modes of
            :data:`FUSED_MODES` while no world has a polygon obstacle (the generic path
            runs otherwise); with per-world noise it keeps the frame's draws, and
            :attr:`last_frame` is rebuilt from them when read (the same
            :class:`~uavugv_env.sim.world.Frame`). ``None``: :data:`FUSED`.
    """

    def __init__(
        self,
        config: EnvConfig,
        batch_size: int = 1,
        noise: str = "per_world",
        fused: bool | None = None,
    ) -> None:
        self.config = cfg = config
        self.world = World(cfg.sim, batch_size, noise)
        self.batch_size = b = self.world.batch_size
        self.n = n = cfg.num_ugvs
        self.camera = self.world.camera
        cam = cfg.sim.camera
        self.f = cam.focal_px
        self.half_size = np.array([cam.width_px / 2.0, cam.height_px / 2.0])
        self._scale = self.f / self.half_size
        self._reward_params = kernels.reward_params(cfg)
        # constants of the step and of the episode's end
        # the actions' scales (the UAV's speed for its 3 entries, the UGVs' for theirs)
        # and the commands' buffers (rewritten every step; the world does not keep them)
        self._cmd_scale = np.array([float(cfg.uav_speed_mps)] * 3 + [float(cfg.ugv_speed)] * 2 * n)
        self._uav_cmd, self._ugv_cmd = np.empty((b, 3)), np.empty((b, n, 2))
        self._yaw_rate = np.zeros(b)  # the UAV's yaw is not actuated
        self._yaw_rate.flags.writeable = False
        uav = cfg.sim.uav
        self._height_range = (uav.min_height_m, uav.max_height_m)
        self._lost_steps, self._max_cycles = cfg.lost_timeout_steps, cfg.max_cycles
        self.mode = make_mode(cfg)
        self.mode.reset(b)
        self.uav_layout = self.mode.uav_layout
        self.ugv_layout = self.mode.ugv_layout
        self.du, self.dg = self.uav_layout.size, self.ugv_layout.size
        team = self.mode.team_space()
        vector = team["vector"] if self.mode.image_shape is not None else team
        self._low, self._high = vector.low, vector.high
        self.obs = np.zeros((b, self.du + n * self.dg), np.float32)
        shape = self.mode.image_shape
        self.images = None if shape is None else np.zeros((b, *shape, 1), np.uint8)
        # The frame's derived state, (B, ...) arrays.
        self.steps = np.zeros(b, dtype=np.int64)
        self.out_of_view_steps = np.zeros((b, n), dtype=np.int64)
        self.action_sq = np.zeros(b)
        self.total_collisions = np.zeros(b, dtype=np.int64)
        self.uav_state = np.zeros((b, 8))
        self.task = np.zeros((b, 3))
        self.est_height = np.zeros(b)
        self.est_rot = np.zeros((b, 3, 3))
        self.id_features = np.zeros((b, n, 2))
        self.id_visible = np.zeros((b, n), dtype=bool)
        self.true_features = np.zeros((b, n, 2))
        self.true_visible = np.zeros((b, n), dtype=bool)
        names = METRICS + (
            ("id_accuracy", "localization_rmse_m") if self.mode.name == "estimated" else ()
        )
        self.metrics = {k: np.zeros(b, np.int64 if k in INT_METRICS else np.float64) for k in names}
        self.metrics["num_ugvs"][:] = n
        self.reward_terms = {k: np.zeros(b) for k in REWARD_TERMS}
        # the fused kernel writes (K, B) blocks; the dicts' arrays are rows of them
        self._metrics_f = np.zeros((len(_METRICS_F), b))
        self._metrics_i = np.zeros((len(_METRICS_I), b), np.int64)
        self._terms = np.zeros((len(REWARD_TERMS), b))
        self._link_blocks()
        # info_copies' plan: the metrics outside the blocks, and the dict's key order
        self._metric_extra = tuple(k for k in names if k not in _METRICS_F + _METRICS_I)
        self._info_keys = (dict.fromkeys(REWARD_TERMS), dict.fromkeys(names))
        self.rewards = np.zeros(b)
        self._last_frame = None  # the last Frame, when one pass sensed every world
        self._frame_src = None  # or the fused pass's draws to rebuild it from
        self.obstacles: list[tuple] = [()] * b
        self._circles = np.zeros((b, 0, 3))
        self._slot_kind = np.zeros((b, 0), dtype=np.int8)  # 0 none, 1 circle, 2 polygon
        self._has_polygon = False
        self._all_worlds = np.arange(b, dtype=np.int64)
        if fused is None:
            fused = FUSED
        self.fused = bool(fused) and self.mode.name in FUSED_MODES
        if self.fused:
            self._init_fused()

    def _link_blocks(self) -> None:
        """Point the metric and reward-term dicts' arrays at the rows of the blocks the
        fused kernel writes: after ``__init__``, and after a copy or an unpickling, which
        turn views into separate arrays. The dicts are mutated in place, so holders of
        them see the rows."""
        for block, keys in (
            (self._metrics_f, _METRICS_F),
            (self._metrics_i, _METRICS_I),
            (self._terms, REWARD_TERMS),
        ):
            for i, k in enumerate(keys):
                d = self.reward_terms if block is self._terms else self.metrics
                block[i] = d[k]
                d[k] = block[i]

    def __getstate__(self) -> dict:
        state = dict(self.__dict__)
        state["_bitgens"] = None  # addresses of this object's generators, not the copy's
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._link_blocks()

    def info_copies(self, templates=None) -> tuple:
        """``(("reward_terms", terms), ("metrics", metrics))``: new arrays of the reward
        terms and the metrics (in the dicts' order), one copy per block.

        ``templates``: ``None`` or a ``(terms, metrics)`` pair of dicts whose keys start
        with the names (in the dicts' order); the results are copies of them with the
        names' values replaced (the vector env's templates hold its masks)."""
        if templates is None:
            templates = self._info_keys
        f, i, t = self._metrics_f.copy(), self._metrics_i.copy(), self._terms.copy()
        terms, metrics = templates[0].copy(), templates[1].copy()
        terms.update(zip(REWARD_TERMS, t, strict=True))
        metrics.update(zip(_METRICS_F, f, strict=True))
        metrics.update(zip(_METRICS_I, i, strict=True))
        for k in self._metric_extra:
            metrics[k] = self.metrics[k].copy()
        return ("reward_terms", terms), ("metrics", metrics)

    # --- starting state -----------------------------------------------------------
    def reset_worlds(self, index, gens, starts) -> None:
        """Start the worlds ``index`` from ``starts`` (:func:`~uavugv_env.envs.start.draw_start`),
        ``gens`` their generators from now on, and sense their first frame.

        Everything is validated before any world changes."""
        idx = as_index(index, self.batch_size)
        if idx.size == 0:
            return
        self.world.reset(
            idx,
            gens,
            np.stack([s.uav_position for s in starts]),
            np.array([s.uav_yaw for s in starts]),
            np.stack([np.asarray(s.ugv_poses, dtype=float) for s in starts]),
            [s.obstacles for s in starts],
        )
        for j, w in enumerate(idx):
            self.obstacles[w] = tuple(starts[j].obstacles)
        self._pack_obstacles(idx)
        self.mode.reset_worlds(idx, starts)
        self.steps[idx] = 0
        self.out_of_view_steps[idx] = 0
        self.total_collisions[idx] = 0
        self.action_sq[idx] = 0.0
        self._after_step(idx)

    def _pack_obstacles(self, index) -> None:
        """Circles of the worlds ``index`` into the (B, K, 3) slots; polygons flagged."""
        k = max((len(self.obstacles[i]) for i in index), default=0)
        if k > self._circles.shape[1]:  # grow the slots (rare: at most once per size)
            b, old = self.batch_size, self._circles.shape[1]
            circles = np.zeros((b, k, 3))
            circles[..., 2] = 1.0
            circles[:, :old] = self._circles
            kind = np.zeros((b, k), dtype=np.int8)
            kind[:, :old] = self._slot_kind
            self._circles, self._slot_kind = circles, kind
        self._slot_kind[index] = 0
        for i in index:
            for j, ob in enumerate(self.obstacles[i]):
                if isinstance(ob, CircleObstacle):
                    self._circles[i, j] = (*ob.center, ob.radius)
                    self._slot_kind[i, j] = 1
                else:
                    self._slot_kind[i, j] = 2
        self._has_polygon = bool(np.any(self._slot_kind == 2))

    # --- transition ---------------------------------------------------------------
    def step(self, actions, index=None) -> None:
        """Step the worlds ``index`` (None: all) with checked actions (B, 3 + 2N) in
        [-1, 1] (the front ends check and clip them), then sense and evaluate them."""
        b = self.batch_size
        a = np.ascontiguousarray(actions, dtype=np.float64)
        uav_cmd, ugv_cmd = self._uav_cmd, self._ugv_cmd
        kernels.scale_actions(a, self._cmd_scale, uav_cmd, ugv_cmd)
        idx = None if index is None else as_index(index, b)
        self.world.advance(uav_cmd, self._yaw_rate, ugv_cmd, idx)  # checked by the front ends
        kernels.count_step(
            a, self._all_worlds if idx is None else idx, self.world.ground.step_collisions,
            self.steps, self.action_sq, self.total_collisions,
        )  # fmt: skip
        self._after_step(idx)

    @property
    def last_frame(self):
        """The last :class:`~uavugv_env.sim.world.Frame` when one pass sensed every world
        (``None`` otherwise, e.g. after a partial step); on the fused path rebuilt from
        the frame's draws when first read (:meth:`World.frame_from_noise
        <uavugv_env.sim.world.World.frame_from_noise>`)."""
        if self._last_frame is None and self._frame_src is not None:
            sel, noise, inc, wheel, odo = self._frame_src
            if isinstance(noise, tuple):  # the one world's buffers, which the next step reuses
                noise = FrameNoise(*(a.copy() for a in noise))
            self._last_frame = self.world.frame_from_noise(
                sel, noise, inc.copy(), wheel.copy(), odo.copy()
            )
            self._frame_src = None
        return self._last_frame

    @last_frame.setter
    def last_frame(self, frame) -> None:
        self._last_frame = frame
        self._frame_src = None

    def _after_step(self, idx) -> None:
        """Sense and evaluate the worlds ``idx`` (None: all), a chunk at a time."""
        b = self.batch_size
        if idx is not None and idx.size == 0:
            return
        if idx is not None and idx.size == b and np.array_equal(idx, np.arange(b)):
            idx = None
        if self.fused and not self._has_polygon:
            self.last_frame = None
            if idx is None and b == 1:
                self._sense_one()
            else:
                self._sense_fused(idx)
            return
        if idx is None and b > CHUNK_WORLDS:
            self.last_frame = None
            for lo in range(0, b, CHUNK_WORLDS):
                self._sense(slice(lo, min(lo + CHUNK_WORLDS, b)))
        elif idx is None:
            self._sense(slice(None))
        else:
            self._sense(idx)

    def _sense(self, sel) -> None:
        """Read every sensor of the worlds ``sel`` and derive their observations,
        metrics, reward and counters."""
        cfg = self.config
        mode = self.mode
        n = self.n
        world = self.world
        worlds = np.arange(self.batch_size)[sel]
        frame = world.sense(sel, detections=mode.needs_detections)
        if isinstance(sel, slice) and worlds.shape[0] == self.batch_size:
            self.last_frame = frame
        elif not isinstance(sel, slice):
            self.last_frame = None
        k = worlds.shape[0]
        proj = frame.truth
        vis_true = proj.visible
        self.true_features[sel] = proj.features
        self.true_visible[sel] = vis_true
        self.out_of_view_steps[sel] = np.where(vis_true, 0, self.out_of_view_steps[sel] + 1)
        # The UAV's state estimate from the IMU and the sonar.
        att = frame.imu_attitude
        est_rot = _camera_rotations(att[:, 0], att[:, 1], att[:, 2])
        height = frame.sonar_range_m * np.maximum(-est_rot[:, 2, 2], 0.0)
        uav_state = np.empty((k, 8))
        uav_state[:, 0] = height
        uav_state[:, 1:3] = att[:, :2]
        uav_state[:, 3] = kernels.cos(att[:, 2])
        uav_state[:, 4] = kernels.sin(att[:, 2])
        uav_state[:, 5:] = frame.gyro
        # Detection slots (the first M detections, image-normalized).
        m = cfg.num_slots
        slots = np.zeros((k, m, 2))
        mask = np.zeros((k, m))
        det = frame.detections
        if det is not None:
            width = min(m, det.features.shape[1])
            slots[:, :width] = det.features[:, :width] * self._scale
            mask[:, :width] = det.valid[:, :width]
        sensed = Sensed(
            worlds, frame, world.uav_state.velocity[sel], height, est_rot, slots, mask, self._scale
        )
        ids = mode.identities(sensed)
        if ids is not None:
            self.id_features[sel], self.id_visible[sel] = ids
        task = task_errors(*mode.task_features(sensed, ids), cfg)
        self.uav_state[sel] = uav_state
        self.task[sel] = task
        self.est_height[sel] = height
        self.est_rot[sel] = est_rot
        # Observation vectors: each part clipped, then written where it goes.
        uav_vals, ugv_vals = mode.values(sensed, ids)
        uav_vals["uav_state"] = uav_state
        uav_vals["task"] = task
        inc, th = frame.odometry_increments, frame.odometry_poses[..., 2]
        dt = world.dt
        od = np.stack(
            [inc[..., 0] / dt, inc[..., 2] / dt, kernels.cos(th), kernels.sin(th)], axis=-1
        )
        ugv_vals["odometry"] = od
        ugv_vals["obstacle"] = self._obstacle_sensing(sel)
        ugv_vals["uav_state"] = np.broadcast_to(uav_state[:, None], (k, n, 8))
        ugv_vals["task"] = np.broadcast_to(task[:, None], (k, n, 3))
        obs = np.empty((k, self.obs.shape[1]), np.float32)
        ul, gl = self.uav_layout, self.ugv_layout
        for p in ul.parts:
            obs[:, ul.slices[p.name]] = uav_vals[p.name].reshape(k, p.size)
        ugv = obs[:, self.du :].reshape(k, n, self.dg)
        for p in gl.parts:
            ugv[:, :, gl.slices[p.name]] = ugv_vals[p.name].reshape(k, n, p.size)
        np.clip(obs, self._low, self._high, out=obs)  # every part into its bounds, at once
        self.obs[sel] = obs
        if self.images is not None:
            self._render_images(sel, worlds)
        self._evaluate(sel, worlds, proj, sensed)

    # --- the fused path ---------------------------------------------------------------
    def _init_fused(self) -> None:
        """The fused kernel's constants (:mod:`uavugv_env.envs._fused`)."""
        cfg = self.config
        cam, sens = cfg.sim.camera, cfg.sim.sensors
        ul, gl = self.uav_layout, self.ugv_layout
        shapes = {
            "detections": (self.config.num_slots, 2),
            "mask": (self.config.num_slots,),
            "features": (self.n, 2),
            "visible": (self.n,),
            "uav_state": (8,),
            "task": (3,),
            "own_feature": (2,),
            "own_visible": (1,),
            "rel_position": (2,),
            "odometry": (4,),
            "obstacle": (3,),
        }
        for lay in (ul, gl):
            for p in lay.parts:
                if p.name not in shapes or tuple(p.shape) != shapes[p.name]:
                    raise ValueError(
                        f"part {p.name!r} {p.shape} is not one the fused kernel writes"
                    )
        self._uav_off = np.array([ul.slices[p].start if p in ul else -1 for p in PARTS])
        self._ugv_off = np.array([gl.slices[p].start if p in gl else -1 for p in PARTS])
        pp = cam.principal_point_px
        self._cam_prm = np.array(
            [cam.focal_px, pp[0], pp[1], cam.width_px, cam.height_px, cam.detection_prob,
             self._scale[0], self._scale[1]], dtype=float,
        )  # fmt: skip
        lo, hi, q = sens.sonar_min_range_m, sens.sonar_max_range_m, sens.sonar_quantum_m
        if q > 0:
            lo_q, hi_q = np.ceil(lo / q - 1e-9) * q, np.floor(hi / q + 1e-9) * q
        else:
            lo_q, hi_q = lo, hi
        self._sonar_prm = np.array([lo, hi, q, lo_q, hi_q], dtype=float)
        self._task_prm = np.array(
            [cfg.sigma_d[0], cfg.sigma_d[1], cfg.gamma_d, cam.focal_px,
             self.half_size[0], self.half_size[1]], dtype=float,
        )  # fmt: skip
        n = self.n
        self._noise_hit = np.empty((self.batch_size, n))
        self._noise_normals = np.empty((self.batch_size, 4 * n + 7))
        self._odo_out = (np.empty((self.batch_size, n, 3)), np.empty((self.batch_size, n, 2)))
        self._p_d, self._clutter_rate = float(cam.detection_prob), float(cam.clutter_rate)
        self._std: dict = {}  # the kernel's noise scales, per noise dtype
        self._bitgens = None  # (world 0's generator, its bitgen_t address, its lock) at B = 1
        self._anonymous = self.mode.name == "anonymous"
        self._kernel_scalars = (
            float(cfg.obstacle_sensing_m), float(self.world.dt), int(cfg.num_slots)
        )  # fmt: skip
        # one world's buffers (the kernel's inputs, rewritten every step)
        self._noise_one = (
            np.empty((1, n)), np.empty((1, n, 2)), np.empty(1, np.int64), np.empty(1),
            np.empty((1, 3)), np.empty((1, 3)), np.empty((1, n, 2)),
        )  # fmt: skip
        self._proj_out = (
            np.empty((1, n, 2)), np.empty((1, n)), np.empty((1, n, 2)),
            np.empty((1, n), dtype=np.bool_), np.empty((1, n), dtype=np.int64),
            np.empty((1, n), dtype=np.bool_),
        )  # fmt: skip
        # _sense_one's bound constants (the arguments _sense_fused derives every step)
        pp = cam.principal_point_px
        self._proj_args = tuple(
            float(x) for x in (cam.focal_px, pp[0], pp[1], cam.width_px, cam.height_px)
        )
        self._wheel_geom = np.array([cfg.sim.ugv.wheel_radius_m, cfg.sim.ugv.wheel_base_m])
        # sense_worlds' constants (with the float64 noise scales) and outputs (the core's
        # arrays, written in place)
        self._one_head = (self._cam_prm, self._sonar_prm, self._noise_std(np.dtype(np.float64)))
        self._one_tail = (
            self._task_prm, self._reward_params,
            *self._kernel_scalars,
            self._uav_off, self._ugv_off, self.du, self.dg, self._low, self._high,
            self.obs, self.true_features, self.true_visible, self.out_of_view_steps,
            self.uav_state, self.task, self.est_height, self.est_rot,
            self.id_features, self.id_visible, self._metrics_f, self._metrics_i,
            self._terms, self.rewards,
        )  # fmt: skip

    def _draw_batched(self, worlds):
        """The batched noise of the worlds ``worlds`` (the stream's next frame of each):
        (hit, normals, counts, clutter, keys)."""
        k = worlds.shape[0]
        out = (self._noise_hit[:k], self._noise_normals[:k])
        return draw_noise_batched_raw(
            self.world.batch_noise, worlds, self.n, self.config.sim.camera,
            self.mode.needs_detections, out,
        )  # fmt: skip

    def _sense_one(self) -> None:
        """:meth:`_sense_fused` of a batch of one world (the single envs' step, and the
        vector env's at B = 1): the same kernels, numpy operations and draws, in the same
        order, with the arguments bound once (:meth:`_init_fused`)."""
        w = self.world
        ground = w.ground
        position, rotation, attitude, omega_c = w.uav_arrays()
        n = self.n
        pts = ground.point_positions
        odo = w.odometry_poses
        inc, wheel_inc = self._odo_out
        if w.noise != "per_world":  # the stream's draws and sensing in one compiled call
            stream = w.batch_noise
            sense_one_batched(
                stream.key, stream.frames, self._clutter_rate, self.mode.needs_detections,
                self._noise_normals, self._noise_one, self._all_worlds, self._anonymous,
                pts, ground.positions, position, rotation, omega_c,
                self._circles, self._slot_kind, ground.step_collisions, self.steps,
                self.action_sq, attitude, ground.wheel_angles, w._enc_last,
                self._wheel_geom, odo, inc, wheel_inc,
                *self._one_head, *self._one_tail,
            )  # fmt: skip
            return
        fns = _generator_kernels.distributions()
        if fns is not None:
            # projection, draws and sensing in one compiled call (into the one world's
            # noise buffers: the frame, when read, is rebuilt from copies of them)
            gens = w.gens
            cached = self._bitgens
            if cached is None or cached[0] is not gens[0]:  # (a reseed or a copy)
                lock = gens[0].bit_generator.lock
                cached = self._bitgens = (gens[0], bitgen_addresses(gens), lock)
            buf = self._noise_one
            with cached[2]:
                clutter, keys = sense_one_drawn(
                    fns, cached[1], self._p_d, self._clutter_rate,
                    self._proj_args, self._proj_out, buf, self._all_worlds, self._anonymous,
                    pts, ground.positions, position, rotation, omega_c,
                    self._circles, self._slot_kind, ground.step_collisions, self.steps,
                    self.action_sq, attitude, ground.wheel_angles, w._enc_last,
                    self._wheel_geom, odo, inc, wheel_inc,
                    *self._one_head, *self._one_tail,
                )  # fmt: skip
            hit, pixel, counts, sonar, imu, gyro, enc = buf
            noise = (hit, pixel, clutter, counts, keys, sonar, imu, gyro, enc)  # (FrameNoise's)
            self._frame_src = (slice(None), noise, inc, wheel_inc, odo)
            return
        # per-world noise where numpy's draws cannot be called: the draws in Python
        out = self._proj_out  # the draws need the points in view
        kernels.project_serial(pts, position, rotation, *self._proj_args, *out)
        noise = draw_noise_per_world(w.gens, n, out[5], self.camera.config)
        hit, pixel, keys, clutter, counts = (
            noise.hit, noise.pixel, noise.keys, noise.clutter, noise.clutter_count
        )  # fmt: skip
        sonar, imu, gyro, enc = noise.sonar, noise.imu, noise.gyro, noise.encoders
        self._frame_src = (slice(None), noise, inc, wheel_inc, odo)
        # The IMU, the encoders and the odometry (World.sense's): in the kernel.
        sense_worlds(
            0, 1, self._all_worlds, self._anonymous,
            pts, ground.positions, position, rotation, omega_c,
            self._circles, self._slot_kind, ground.step_collisions, self.steps, self.action_sq,
            hit, pixel, keys, clutter, counts, sonar, gyro, imu,
            attitude, ground.wheel_angles, w._enc_last, enc, self._wheel_geom, odo,
            inc, wheel_inc, self._cam_prm, self._sonar_prm, self._noise_std(pixel.dtype),
            *self._one_tail,
        )  # fmt: skip

    def _noise_std(self, dtype) -> np.ndarray:
        """(σ_px, σ_sonar, σ_gyro, σ_enc, σ_att) in the noise's dtype (the kernel's
        products round in it, as numpy's do)."""
        std = self._std.get(dtype)
        if std is None:
            cam, sens = self.config.sim.camera, self.config.sim.sensors
            std = self._std[dtype] = np.array(
                [cam.pixel_noise_std_px, sens.sonar_noise_std_m, sens.gyro_noise_std_radps,
                 sens.encoder_noise_std_rad, sens.imu_attitude_noise_std_rad], dtype=dtype,
            )  # fmt: skip
        return std

    def _sense_fused(self, idx) -> None:
        """The fused :meth:`_sense` of the worlds ``idx`` (None: all), in one pass."""
        cfg = self.config
        w = self.world
        n = self.n
        worlds = self._all_worlds if idx is None else idx
        sel = slice(None) if idx is None else idx
        k = worlds.shape[0]
        ground = w.ground
        u = w.uav_state
        noise = None
        if w.noise == "per_world":
            if k == 1:  # World._project's kernel into buffers (the draws need vis_c)
                cam = cfg.sim.camera
                out = self._proj_out
                if idx is None:
                    pts, pos, rot = ground.point_positions, u.position, u.rotation
                else:
                    pts, pos, rot = ground.point_positions[idx], u.position[idx], u.rotation[idx]
                kernels.project_ground(
                    pts, pos, rot, cam.focal_px, cam.principal_point_px, cam.width_px,
                    cam.height_px, out,
                )  # fmt: skip
                noise = draw_noise_per_world([w.gens[worlds[0]]], n, out[5], cam)
            else:
                _, _, vis_c = w._project(sel)
                noise = draw_noise_per_world([w.gens[i] for i in worlds], n, vis_c, cfg.sim.camera)
            hit, pixel, keys, clutter = noise.hit, noise.pixel, noise.keys, noise.clutter
            counts, sonar, imu, gyro, enc = (
                noise.clutter_count, noise.sonar, noise.imu, noise.gyro, noise.encoders
            )  # fmt: skip
        else:
            hit, normals, counts, clutter, keys = self._draw_batched(worlds)
            pixel, enc, sonar, imu, gyro = split_normals(normals, n)
        # The IMU, the encoders and the odometry (World.sense's): in the kernel.
        inc, wheel_inc = self._odo_out
        if noise is not None and idx is None:  # the frame, rebuilt if it is read
            self._frame_src = (sel, noise, inc, wheel_inc, w.odometry_poses)
        std = self._noise_std(pixel.dtype)
        t = threads.get_num_threads()
        if t > 1 and k >= PARALLEL_MIN_WORLDS:
            threads.apply_to_numba()
            chunks = max(1, min(k // MIN_CHUNK_WORLDS, 4 * t))
            kernel, lead = sense_worlds_parallel, (chunks,)
        else:
            kernel, lead = sense_worlds, (0, k)
        kernel(
            *lead, worlds, self._anonymous,
            ground.point_positions, ground.positions, u.position, u.rotation, u.omega_c,
            self._circles, self._slot_kind, ground.step_collisions, self.steps, self.action_sq,
            hit, pixel, keys, clutter, counts, sonar, gyro, imu,
            u.attitude, ground.wheel_angles, w._enc_last, enc, self._wheel_geom, w.odometry_poses,
            inc, wheel_inc,
            self._cam_prm, self._sonar_prm, std, self._task_prm, self._reward_params,
            *self._kernel_scalars,
            self._uav_off, self._ugv_off, self.du, self.dg, self._low, self._high,
            self.obs, self.true_features, self.true_visible, self.out_of_view_steps,
            self.uav_state, self.task, self.est_height, self.est_rot,
            self.id_features, self.id_visible, self._metrics_f, self._metrics_i,
            self._terms, self.rewards,
        )  # fmt: skip

    def _render_images(self, sel, worlds) -> None:
        """The ``"image"`` observation of the worlds: the picture from the camera model."""
        w = self.world
        out = render_camera_images(
            self.camera,
            w.uav_state.position[sel],
            w.uav_state.rotation[sel],
            w.ground.point_positions[sel],
            self.config.sim.ugv.radius_m,
            [self.obstacles[i] for i in worlds],
            self.mode.image_shape,
            out=self.images[sel] if isinstance(sel, slice) else None,
        )
        if not isinstance(sel, slice):
            self.images[sel] = out

    def _obstacle_sensing(self, sel) -> np.ndarray:
        """(K, N, 3): vector to the nearest obstacle point within range, and proximity."""
        rng_m = self.config.obstacle_sensing_m
        points = self.world.ground.point_positions[sel]
        k, n = points.shape[:2]
        out = np.zeros((k, n, 3))
        kind = self._slot_kind[sel]
        if kind.shape[1] == 0 or not kind.any():
            return out
        circles = self._circles[sel]
        worlds = np.arange(self.batch_size)[sel]
        best = np.full((k, n), np.inf)
        for j in range(circles.shape[1]):
            c = circles[:, None, j, :]
            diff = points - c[..., :2]
            dist = np.sqrt(diff[..., 0] * diff[..., 0] + diff[..., 1] * diff[..., 1])
            at_centre = dist < 1e-12
            nrm = diff / np.where(at_centre, 1.0, dist)[..., None]
            nrm[at_centre] = (1.0, 0.0)
            rho = dist - c[..., 2]
            cp = points - rho[..., None] * nrm
            for w in np.flatnonzero(kind[:, j] == 2):
                cp[w], rho[w] = self.obstacles[worlds[w]][j].closest_points(points[w])
            closer = (kind[:, j, None] > 0) & (rho < best) & (rho < rng_m)
            best = np.where(closer, rho, best)
            out[..., :2] = np.where(closer[..., None], cp - points, out[..., :2])
            out[..., 2] = np.where(closer, 1.0 - np.maximum(rho, 0.0) / rng_m, out[..., 2])
        return out

    # --- metrics, reward ------------------------------------------------------------
    def _evaluate(self, sel, worlds, proj, sensed) -> None:
        """Ground-truth metrics (the env docstring's *Info*) and the reward terms.

        ``collisions`` and ``ugv_contacts`` count the contacts begun during the step (0
        at reset); ``min_ugv_distance_m`` is the smallest centre distance between two
        UGVs (m; ``inf`` with one UGV)."""
        w = self.world
        m = self.metrics
        started = self.steps[sel] > 0
        coll = w.ground.step_collisions[sel]
        collisions = np.where(started, coll.sum(axis=1), 0)
        p = w.ground.point_positions[sel]
        centroid, variance, formation, in_fov, min_d, terms, reward = kernels.evaluate_frame(
            np.nan_to_num(proj.features),
            proj.visible,
            p,
            w.ground.poses[sel, :, :2],
            collisions,
            self.action_sq[sel],
            self._reward_params,
        )
        m["centroid_error_px"][sel] = centroid
        m["variance_error_px2"][sel] = variance
        m["formation_error_m2"][sel] = formation
        m["ugvs_in_fov"][sel] = in_fov
        m["collisions"][sel] = collisions
        m["uav_height_m"][sel] = w.uav_state.position[sel, 2]
        m["ugv_contacts"][sel] = np.where(started, coll[:, 0], 0)
        m["min_ugv_distance_m"][sel] = min_d
        if self.mode.name == "estimated":
            yaw = w.uav_state.attitude[sel, 2]
            c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
            d = p - w.uav_state.position[sel, None, :2]
            truth_y = np.stack([c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]], -1)
            for key, v in self.mode.metrics(sensed, truth_y).items():
                m[key][sel] = v
        for j, name in enumerate(REWARD_TERMS):
            self.reward_terms[name][sel] = terms[:, j]
        self.rewards[sel] = reward

    # --- episode end ----------------------------------------------------------------
    def terminal(self, out=None) -> tuple[np.ndarray, np.ndarray]:
        """``(terminated, truncated)`` (B,) bools: see the env docstring's *Episode End*.
        ``out``: ``None`` (new arrays) or two (B,) bool arrays to write them into."""
        if out is None:
            out = np.empty(self.batch_size, bool), np.empty(self.batch_size, bool)
        term_out, trunc_out = out
        if self.batch_size == 1:  # (Python numbers: a third of the arrays' cost)
            term, at_max = self.terminal_one()
            term_out[0] = term
            trunc_out[0] = at_max and not term
            return out
        z = self.world.uav_arrays()[0][:, 2]
        oov = self.out_of_view_steps
        most = oov[:, 0].copy()  # max over the UGVs (a column loop: 10x numpy's axis=1)
        for k in range(1, oov.shape[1]):
            np.maximum(most, oov[:, k], out=most)
        term_out[:] = self.terminated(z, self.steps, most)
        np.greater_equal(self.steps, self._max_cycles, out=trunc_out)
        trunc_out &= ~term_out
        return out

    def terminal_one(self) -> tuple[bool, bool]:
        """World 0's ``(terminated, steps >= max_cycles)`` as Python bools (the B = 1
        envs' episode end; the height is the one sensed this frame, the UAV's true
        height, ``metrics["uav_height_m"]``)."""
        steps = self.steps.item(0)
        z = self.metrics["uav_height_m"].item(0)
        term = self.terminated(z, steps, max(self.out_of_view_steps[0].tolist()))
        return bool(term), steps >= self._max_cycles

    def terminated(self, height_m, steps, max_out_of_view_steps):
        """The one definition of *terminated* (the env docstring's *Episode End*), for
        (B,) arrays or one world's Python numbers: the UAV's height at its floor or
        ceiling, or a UGV out of view for more than ``lost_timeout_s`` after a step."""
        lo, hi = self._height_range
        lost = (steps > 0) & (max_out_of_view_steps > self._lost_steps)
        return (height_m <= lo) | (height_m >= hi) | lost

    # --- views ------------------------------------------------------------------------
    def split(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(uav (B, d_uav), ugv (B, N, d_ugv))`` views of a (B, ·) batch of flat observations."""
        return obs[:, : self.du], obs[:, self.du :].reshape(obs.shape[0], self.n, self.dg)

    def state(self) -> np.ndarray:
        """(B, 4 + 3N) float32 global states: UAV position (3), yaw, each UGV's (x, y, θ)."""
        b = self.batch_size
        out = np.empty((b, 4 + 3 * self.n), np.float32)
        out[:, :3] = self.world.uav_state.position
        out[:, 3] = self.world.uav_state.attitude[:, 2]
        out[:, 4:] = self.world.ground.poses.reshape(b, 3 * self.n)
        return out


def _camera_rotations(roll, pitch, yaw) -> np.ndarray:
    from ..sim.batch import camera_rotations

    return camera_rotations(roll, pitch, wrap_angle(yaw))


class UavUgvCore:
    """The one-world view of :class:`Core` used by the single envs (B = 1).

    It drives a ``Core(config, 1)`` and exposes world 0's state the way a one-world
    simulator would: ``sim`` (:class:`~uavugv_env.sim.simulator.Simulator` of the same
    world), ``frame`` (the last :class:`~uavugv_env.sim.simulator.SensorFrame`), the
    metrics as Python numbers, and the observations of the agents.

    Args:
        config: the environment config.
    """

    def __init__(self, config: EnvConfig) -> None:
        from ..sim.simulator import Simulator

        self.config = config
        self.batch = Core(config, 1)
        self.n = config.num_ugvs
        self.sim = Simulator(world=self.batch.world)
        self.camera = self.batch.camera
        self.f = self.batch.f
        self.half_size = self.batch.half_size
        self.mode = self.batch.mode
        self.uav_layout = self.batch.uav_layout
        self.ugv_layout = self.batch.ugv_layout
        self.rng: np.random.Generator | None = None
        self._frame = None
        self._zeros = np.zeros((1, 3 + 2 * self.n))

    # --- starting state, transition ----------------------------------------------------
    def initial(self, rng: np.random.Generator, options: dict | None = None) -> None:
        """Draw the starting state (:func:`~uavugv_env.envs.start.draw_start`, whose
        ``options`` fix parts of it) and sense the first frame.

        Everything is validated before any state changes: a refused start raises
        ``ValueError``/``TypeError`` and leaves this core and ``rng`` untouched."""
        from .start import draw_start

        start = draw_start(self.config, self.camera, rng, options)  # validates first
        self.batch.reset_worlds(np.array([0]), [rng], [start])
        self.rng = rng
        self._frame = None

    def transition(self, actions: np.ndarray) -> None:
        """Step with the team's checked, clipped actions (3 + 2N,) in [-1, 1]."""
        self.batch.step(actions[None])
        self._frame = None

    # --- world 0's state ------------------------------------------------------------
    @property
    def steps(self) -> int:
        return int(self.batch.steps[0])

    @property
    def frame(self):
        """The last frame's sensor readings (a :class:`~uavugv_env.sim.simulator.SensorFrame`)."""
        if self._frame is None and self.batch.last_frame is not None:
            self._frame = self.batch.last_frame.world(0)
        return self._frame

    @property
    def det_features(self) -> np.ndarray:
        """(L, 2) this frame's detections, normalized features."""
        return self.frame.detections.features

    @property
    def true_features(self) -> np.ndarray:
        return self.batch.true_features[0]

    @property
    def true_visible(self) -> np.ndarray:
        return self.batch.true_visible[0]

    @property
    def out_of_view_steps(self) -> np.ndarray:
        return self.batch.out_of_view_steps[0]

    @property
    def total_collisions(self) -> int:
        return int(self.batch.total_collisions[0])

    @property
    def id_features(self) -> np.ndarray:
        return self.batch.id_features[0]

    @property
    def id_visible(self) -> np.ndarray:
        return self.batch.id_visible[0]

    @property
    def uav_state(self) -> np.ndarray:
        return self.batch.uav_state[0]

    @property
    def task(self) -> np.ndarray:
        return self.batch.task[0]

    @property
    def est_rot(self) -> np.ndarray:
        return self.batch.est_rot[0]

    @property
    def est_height(self) -> float:
        return float(self.batch.est_height[0])

    @property
    def localizer(self):
        locs = getattr(self.mode, "localizers", None)
        return None if locs is None else locs[0]

    @property
    def estimate(self):
        ests = getattr(self.mode, "estimates", None)
        return None if ests is None else ests[0]

    @property
    def metrics(self) -> dict:
        """World 0's metrics as Python numbers (a new dict)."""
        return {k: v.item(0) for k, v in self.batch.metrics.items()}

    # --- observations, reward, end ---------------------------------------------------
    def team_observation(self) -> np.ndarray:
        """(d_uav + N d_ugv,) a copy of the flat observation: the UAV's vector, then the
        UGVs' in order (the gym env's observation; in ``"image"`` mode its ``"vector"``)."""
        return self.batch.obs[0].copy()

    def uav_observation(self) -> np.ndarray:
        return self.batch.obs[0, : self.batch.du].copy()

    def ugv_observations(self) -> np.ndarray:
        """(N, size) UGV observations."""
        return self.batch.obs[0, self.batch.du :].reshape(self.n, self.batch.dg).copy()

    def camera_image(self) -> np.ndarray:
        """The ``"image"`` observation: (H, W, 1) uint8 rendered from the camera model."""
        return self.batch.images[0].copy()

    def reward(self) -> tuple[float, dict]:
        """The team reward and its named terms (formula in the env docstring)."""
        terms = {k: v.item(0) for k, v in self.batch.reward_terms.items()}
        return self.batch.rewards.item(0), terms

    def terminal(self) -> tuple[bool, bool]:
        """``(terminated, truncated)``: see the env docstring's *Episode End*
        (:meth:`Core.terminal_one`; truncated at ``max_cycles`` steps, also when
        terminated)."""
        return self.batch.terminal_one()
