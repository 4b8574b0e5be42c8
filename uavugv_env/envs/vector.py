"""The batched vector env: ``gym.make_vec("UavUgv-v0", num_envs=B, vectorization_mode="vector_entry_point")``.

:class:`UavUgvVectorEnv` runs B worlds of :class:`~uavugv_env.envs.gym_env.UavUgvEnv` as
arrays with a leading batch axis: one call computes the UAVs' motion, sensing (camera
detections, sonar, IMU, encoders and odometry), observations, rewards, metrics and the
episodes' ends for all B worlds (:mod:`uavugv_env.sim.batch` holds the maths). Only the
ground physics of the ``"pymunk"`` backend is stepped world by world (pymunk has one
space per world); the ``"kinematic"`` backend steps all B grounds in one numpy call.

Spaces, reward, start and episode end are those of ``UavUgv-v0`` (its docstring and the
parallel env's are the specification); ``single_observation_space`` and
``single_action_space`` are the single env's.

Noise and seeding:

- ``noise="per_env"`` (the default with the pymunk backend): every world has its own
  generator, seeded like a single env (``reset(seed=s)`` seeds world i with ``s + i``, a
  list gives one seed per world) and drawn in the single env's order. World i is then the
  same run as ``gym.make("UavUgv-v0")`` reset with that seed and given the same actions
  (to floating-point rounding: batched sums add in another order);
- ``noise="batched"`` (the default with the kinematic backend): starts are still drawn
  from each world's generator, but the per-frame sensor noise comes from one generator
  for the batch (reseeded from all the worlds' seeds by a fully seeded reset, continued
  otherwise): a few large draws instead of ten small ones per world, the fast choice at
  large B.

Autoreset: ``autoreset_mode`` is ``"NextStep"`` (Gymnasium's default; the step after an
episode ends resets that world and returns its first observation with reward 0),
``"SameStep"`` (the ending step resets it at once; the last observation and info are in
``infos["final_obs"]`` / ``infos["final_info"]`` under the masks ``"_final_obs"`` /
``"_final_info"``), or ``"Disabled"`` (reset ended worlds yourself with
``reset(options={"reset_mask": mask})``). ``metadata["autoreset_mode"]`` says which.

Infos are in Gymnasium's vector form: ``infos["metrics"][name]`` and
``infos["reward_terms"][name]`` are (B,) arrays, with the masks ``infos["_metrics"]``
and ``infos["_reward_terms"]``.

Supported configurations: observation modes ``"known_ids"`` and ``"anonymous"``, the
kinematic UAV without attitude drift. Other configurations raise ``ValueError``; run
them with ``gym.make_vec(..., vectorization_mode="sync")``.

>>> import gymnasium as gym
>>> import numpy as np
>>> import uavugv_env
>>> envs = gym.make_vec("UavUgv-v0", num_envs=3, vectorization_mode="vector_entry_point", num_ugvs=2)
>>> obs, infos = envs.reset(seed=0)
>>> obs.shape, infos["metrics"]["ugvs_in_fov"].tolist()
((3, 63), [2, 2, 2])
>>> obs, rew, term, trunc, infos = envs.step(np.zeros((3, 7), np.float32))
>>> rew.shape, envs.metadata["autoreset_mode"].value
((3,), 'NextStep')
"""

from __future__ import annotations

import copy
from collections.abc import Mapping
from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from ..control.separation import min_pair_distances
from ..sim import PinholeCamera
from ..sim.batch import (
    camera_rotations,
    canonical_order,
    detect,
    draw_noise_batched,
    draw_noise_per_world,
    gather_rows,
    level_features,
    odometry_step,
    row_count,
    row_sum,
    sonar_ranges,
    tagged_features,
    uav_step,
)
from ..sim.config import CircleObstacle, PolygonObstacle
from ..sim.geometry import wrap_angle
from ..sim.ground import GroundWorld
from ..sim.uav import check_uav_reset
from .config import EnvConfig, make_env_config
from .core import relative_ground_positions, uav_layout, ugv_layout
from .parallel import check_seed
from .reward import REWARD_TERMS, reward_terms
from .start import draw_start

__all__ = ["UavUgvVectorEnv", "VECTOR_OBSERVATION_MODES"]

#: Observation modes the batched env computes.
VECTOR_OBSERVATION_MODES = ("known_ids", "anonymous")
NOISE_MODES = ("per_env", "batched")
#: Worlds sensed per numpy pass: the temporaries of a chunk stay in the CPU's cache.
_CHUNK = 1024
_INT_METRICS = ("ugvs_in_fov", "num_ugvs", "collisions", "ugv_contacts")
_METRICS = (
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


class _PymunkGrounds:
    """B pymunk ground worlds behind the batched backend's interface."""

    def __init__(self, config, batch: int) -> None:
        self.worlds = [GroundWorld(config) for _ in range(batch)]
        n = config.num_ugvs
        self.point_positions = np.zeros((batch, n, 2))
        self.poses = np.zeros((batch, n, 3))
        self.wheel_angles = np.zeros((batch, n, 2))
        self.step_collisions = np.zeros((batch, 3), dtype=np.int64)

    def _read(self, b: int) -> None:
        w = self.worlds[b]
        self.point_positions[b] = w._points
        self.poses[b] = w._poses
        self.wheel_angles[b] = w.wheel_angles
        c = w.step_collisions
        self.step_collisions[b] = (c["ugv_ugv"], c["ugv_obstacle"], c["ugv_wall"])

    def reset(self, index, poses, obstacles) -> None:
        for j, b in enumerate(index):
            self.worlds[b].reset(poses[j], obstacles[j])
            self._read(b)

    def step(self, u, index) -> None:
        for b in index:
            self.worlds[b].step(u[b])
            self._read(b)


class UavUgvVectorEnv(VectorEnv):
    """B worlds of ``UavUgv-v0`` in one batched env (module docstring).

    Args:
        num_envs: B, the number of worlds.
        autoreset_mode: ``"NextStep"``, ``"SameStep"`` or ``"Disabled"`` (or the enum).
        noise: ``"per_env"`` or ``"batched"``; ``None`` picks ``"per_env"`` for the
            pymunk backend and ``"batched"`` for the kinematic one.
        render_mode: only ``None`` (render a single env instead).
        config: an :class:`EnvConfig`; keywords as for ``gym.make("UavUgv-v0", ...)``.
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(
        self,
        num_envs: int = 1,
        *,
        autoreset_mode: str | AutoresetMode = AutoresetMode.NEXT_STEP,
        noise: str | None = None,
        render_mode: str | None = None,
        config: EnvConfig | None = None,
        **kwargs: Any,
    ) -> None:
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)):
            raise ValueError(f"num_envs={num_envs!r} must be an int >= 1")
        if num_envs < 1:
            raise ValueError(f"num_envs={num_envs!r} must be >= 1")
        try:
            self.autoreset_mode = AutoresetMode(autoreset_mode)
        except ValueError:
            allowed = [m.value for m in AutoresetMode]
            raise ValueError(f"autoreset_mode={autoreset_mode!r} is not one of {allowed}") from None
        if render_mode is not None:
            raise ValueError(
                f"render_mode={render_mode!r}: the vector env does not render; render a "
                "single env (gym.make('UavUgv-v0', render_mode=...))"
            )
        cfg = make_env_config(config, **kwargs)
        self.config = cfg
        _check_supported(cfg)
        backend = cfg.sim.world.ground_backend
        if noise is None:
            noise = "per_env" if backend == "pymunk" else "batched"
        if noise not in NOISE_MODES:
            raise ValueError(f"noise={noise!r} is not one of {NOISE_MODES}")
        self.noise = noise
        self.backend = backend
        self.num_envs = int(num_envs)
        self.render_mode = None
        self.metadata = {"autoreset_mode": self.autoreset_mode, "render_modes": []}
        b, n = self.num_envs, cfg.num_ugvs
        self.n = n
        self.camera = PinholeCamera(cfg.sim.camera)
        cam = cfg.sim.camera
        self._half = np.array([cam.width_px / 2.0, cam.height_px / 2.0])
        self._f = cam.focal_px
        self._c = np.array(cam.principal_point_px)
        self.dt = cfg.sim.control_dt_s
        # Spaces: those of the single gym env.
        self.uav_layout = uav_layout(cfg)
        self.ugv_layout = ugv_layout(cfg)
        du, dg = self.uav_layout.size, self.ugv_layout.size
        self._du, self._dg = du, dg
        low = np.concatenate([self.uav_layout.low, np.tile(self.ugv_layout.low, n)])
        high = np.concatenate([self.uav_layout.high, np.tile(self.ugv_layout.high, n)])
        self.single_observation_space = spaces.Box(low, high, dtype=np.float32)
        self.single_action_space = spaces.Box(-1.0, 1.0, (3 + 2 * n,), dtype=np.float32)
        self.observation_space = batch_space(self.single_observation_space, b)
        self.action_space = batch_space(self.single_action_space, b)
        self._low, self._high = low, high
        # Ground backend.
        if backend == "pymunk":
            self.ground = _PymunkGrounds(cfg.sim, b)
        else:
            from ..sim.kinematic_ground import BatchKinematicGround

            self.ground = BatchKinematicGround(cfg.sim, b)
        # World state.
        self.gens: list[np.random.Generator | None] = [None] * b
        self.batch_rng = np.random.default_rng()
        self.uav_pos = np.zeros((b, 3))
        self.uav_pos[:, 2] = cfg.sim.uav.min_height_m
        self.uav_yaw = np.zeros(b)
        self.enc_last = np.zeros((b, n, 2))
        self.odo = np.zeros((b, n, 3))
        self.steps = np.zeros(b, dtype=np.int64)
        self.out_of_view = np.zeros((b, n), dtype=np.int64)
        self.action_sq = np.zeros(b)
        self.obstacles: list[tuple] = [()] * b
        self._circles = np.zeros((b, 0, 3))
        self._slot_kind = np.zeros((b, 0), dtype=np.int8)  # 0 none, 1 circle, 2 polygon
        # Derived per frame.
        self.obs = np.zeros((b, self.single_observation_space.shape[0]), np.float32)
        self.metrics = {
            k: np.zeros(b, np.int64 if k in _INT_METRICS else np.float64) for k in _METRICS
        }
        self.metrics["num_ugvs"][:] = n
        self.reward_terms = {k: np.zeros(b) for k in REWARD_TERMS}
        self.rewards = np.zeros(b)
        self.terminations = np.zeros(b, dtype=bool)
        self.truncations = np.zeros(b, dtype=bool)
        self._autoreset = np.zeros(b, dtype=bool)
        self._started = False

    # --- reset --------------------------------------------------------------------
    def reset(self, *, seed: int | list | None = None, options: dict | None = None):
        """Reset every world (or those of ``options["reset_mask"]``); see the module doc."""
        b = self.num_envs
        if options is not None and not isinstance(options, Mapping):
            raise TypeError(f"options={options!r} must be a dict or None")
        opts = dict(options or {})
        mask = opts.pop("reset_mask", None)
        if mask is None:
            index = np.arange(b)
        else:
            mask = np.asarray(mask)
            if mask.shape != (b,) or mask.dtype != np.bool_:
                raise ValueError(
                    f"options['reset_mask'] must be a bool array of shape ({b},); got "
                    f"dtype {mask.dtype} and shape {mask.shape}"
                )
            if not self._started and not mask.all():
                raise ValueError("the first reset() must reset every world (no reset_mask)")
            index = np.flatnonzero(mask)
        # Validate everything (seeds, options, every world's start) before changing any
        # state: the starts are drawn on copies of the generators, which replace them
        # only when every world's start is valid.
        seeds = self._seeds(seed, index)
        gens = []
        for j, i in enumerate(index):
            if seeds[j] is not None or self.gens[i] is None:
                gens.append(seeding.np_random(seeds[j])[0])
            else:
                gens.append(copy.deepcopy(self.gens[i]))
        starts = [draw_start(self.config, self.camera, g, opts) for g in gens]
        for j, i in enumerate(index):
            self.gens[i] = gens[j]
        if mask is None and self.noise == "batched" and all(s is not None for s in seeds):
            # A fully seeded reset reseeds the batch's noise stream; otherwise it goes on.
            self.batch_rng = np.random.default_rng(np.random.SeedSequence(seeds))
        self._reset_worlds(index, starts=starts)
        self._started = True
        self._autoreset[index] = False
        self.rewards[index] = 0.0
        self.terminations[index] = False
        self.truncations[index] = False
        return self.obs.copy(), self._infos(index if mask is not None else None)

    def _seeds(self, seed, index) -> list:
        k = index.shape[0]
        if seed is None:
            return [None] * k
        if isinstance(seed, (int, np.integer)) and not isinstance(seed, (bool, np.bool_)):
            if seed < 0:
                raise ValueError(f"seed={seed!r} must be >= 0")
            return [int(seed) + int(i) for i in index]
        if isinstance(seed, (str, bytes, dict)) or not hasattr(seed, "__iter__"):
            raise ValueError(f"seed={seed!r} must be None, an int >= 0 or one seed per world")
        seeds = list(seed)
        if len(seeds) != self.num_envs:
            raise ValueError(
                f"seed has {len(seeds)} entries; expected one per world ({self.num_envs})"
            )
        for i, s in enumerate(seeds):
            try:
                seeds[i] = check_seed(s)
            except ValueError as exc:
                raise ValueError(f"seed[{i}]: {exc}") from None
        return [seeds[int(i)] for i in index]

    def _reset_worlds(self, index, starts: list | None = None) -> None:
        """Reset the worlds ``index`` to ``starts`` (drawn from their generators when
        ``None``) and sense their first frame."""
        if index.shape[0] == 0:
            return
        cfg = self.config
        if starts is None:
            starts = [draw_start(cfg, self.camera, self.gens[i]) for i in index]
        for s in starts:
            check_uav_reset(cfg.sim.uav, s.uav_position, s.uav_yaw)
        poses = np.stack([np.asarray(s.ugv_poses, dtype=float) for s in starts])
        obstacles = [s.obstacles for s in starts]
        self.ground.reset(index, poses, obstacles)
        for j, i in enumerate(index):
            self.uav_pos[i] = starts[j].uav_position
            self.uav_yaw[i] = starts[j].uav_yaw
            self.obstacles[i] = obstacles[j]
        self._pack_obstacles(index)
        self.enc_last[index] = self.ground.wheel_angles[index]
        self.odo[index] = self.ground.poses[index]
        self.steps[index] = 0
        self.out_of_view[index] = 0
        self.action_sq[index] = 0.0
        self._sense(index, per_world=self.noise == "per_env" or index.shape[0] < self.num_envs)
        self._evaluate(index)

    def _pack_obstacles(self, index) -> None:
        """Circles of the worlds ``index`` into the (B, K, 3) slots; polygons flagged."""
        k = max((len(self.obstacles[i]) for i in index), default=0)
        if k > self._circles.shape[1]:  # grow the slots (rare: at most once per size)
            b, old = self.num_envs, self._circles.shape[1]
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
                    assert isinstance(ob, PolygonObstacle)
                    self._slot_kind[i, j] = 2

    # --- step ---------------------------------------------------------------------
    def step(self, actions):
        """Step every world (module docstring for autoreset); returns batched arrays."""
        if not self._started:
            raise RuntimeError("step() called before reset()")
        a = self._check_actions(actions)
        cfg = self.config
        b, n = self.num_envs, self.n
        resetting = self._autoreset.copy()
        if self.autoreset_mode == AutoresetMode.DISABLED and resetting.any():
            raise RuntimeError(
                f"worlds {np.flatnonzero(resetting).tolist()} have ended; with "
                "autoreset_mode='Disabled' reset them with reset(options={'reset_mask': mask})"
            )
        stepping = ~resetting
        all_step = bool(stepping.all())
        step_index = np.arange(b) if all_step else np.flatnonzero(stepping)
        uav_cmd = a[:, :3] * cfg.uav_speed_mps
        ugv_cmd = a[:, 3:].reshape(b, n, 2) * cfg.ugv_speed
        if self.backend == "pymunk":
            self.ground.step(ugv_cmd, step_index)
        else:
            self.ground.step(ugv_cmd)
        new_pos, _ = uav_step(self.uav_pos, uav_cmd, self.dt, cfg.sim.uav)
        self.uav_pos[step_index] = new_pos[step_index]
        self.steps[step_index] += 1
        self.action_sq[step_index] = np.mean(a[step_index] ** 2, axis=1)
        if self.noise == "per_env" and not all_step:
            self._sense(step_index, per_world=True)
            self._evaluate(step_index)
        else:  # sense all (worlds that reset below are overwritten), a chunk at a time
            for lo in range(0, b, _CHUNK):
                part = slice(lo, min(lo + _CHUNK, b))
                self._sense(part, per_world=self.noise == "per_env")
                self._evaluate(part)
        term, trunc = self._terminal()
        self.terminations[step_index] = term[step_index]
        self.truncations[step_index] = trunc[step_index]
        final = None
        if self.autoreset_mode == AutoresetMode.SAME_STEP:
            ended = np.flatnonzero(self.terminations | self.truncations)
            if ended.shape[0]:
                final = (ended, self.obs[ended].copy(), self._info_arrays(ended))
                rewards = self.rewards.copy()
                self._reset_worlds(ended)
                self.rewards[:] = rewards
        elif resetting.any():
            index = np.flatnonzero(resetting)
            self._reset_worlds(index)
            self.rewards[index] = 0.0
            self.terminations[index] = False
            self.truncations[index] = False
        if self.autoreset_mode != AutoresetMode.SAME_STEP:
            self._autoreset = self.terminations | self.truncations
        infos = self._infos(None)
        if final is not None:
            ended, last_obs, last_info = final
            fo = np.full(b, None, dtype=object)
            for j, i in enumerate(ended):
                fo[i] = last_obs[j]
            m = np.zeros(b, dtype=bool)
            m[ended] = True
            infos["final_obs"], infos["_final_obs"] = fo, m
            infos["final_info"], infos["_final_info"] = self._spread(last_info, ended), m.copy()
        return (
            self.obs.copy(),
            self.rewards.copy(),
            self.terminations.copy(),
            self.truncations.copy(),
            infos,
        )

    def _check_actions(self, actions) -> np.ndarray:
        shape = (self.num_envs, 3 + 2 * self.n)
        if isinstance(actions, (dict, str, bytes)):
            raise TypeError(
                f"actions must be an array of real numbers of shape {shape}, "
                f"not a {type(actions).__name__}"
            )
        try:
            raw = np.asarray(actions)
        except (TypeError, ValueError) as exc:  # ragged sequences
            raise ValueError(f"actions must be an array of shape {shape}") from exc
        if raw.dtype.kind not in "biuf":
            raise TypeError(
                f"actions must be an array of real numbers of shape {shape} (got dtype {raw.dtype})"
            )
        a = raw.astype(np.float64)
        if a.shape != shape:
            raise ValueError(f"actions has shape {a.shape}; expected {shape}")
        bad = ~np.isfinite(a)
        if bad.any():
            i, j = (int(v) for v in np.argwhere(bad)[0])
            raise ValueError(
                f"actions[{i}, {j}] = {a[i, j]!r} is not finite; actions must be finite "
                "numbers in [-1, 1] (no world was stepped)"
            )
        return np.clip(a, -1.0, 1.0)

    # --- sensing --------------------------------------------------------------------
    def _sense(self, idx, per_world: bool) -> None:
        """Read every sensor of the worlds ``idx`` and derive their observations."""
        cfg = self.config
        cam = cfg.sim.camera
        sens = cfg.sim.sensors
        n = self.n
        mode = cfg.observation_mode
        pos = self.uav_pos[idx]
        yaw = self.uav_yaw[idx]
        k = pos.shape[0]
        points = self.ground.point_positions[idx]
        s = level_features(points, pos, np.cos(yaw), np.sin(yaw))
        pix = s * self._f
        pix += self._c
        vis = (pix[..., 0] >= 0.0) & (pix[..., 0] <= cam.width_px)
        vis &= pix[..., 1] >= 0.0
        vis &= pix[..., 1] <= cam.height_px
        canon = canonical_order(pix)
        vis_c = gather_rows(vis, canon)
        if per_world:
            gens = [self.gens[i] for i in np.arange(self.num_envs)[idx]]
            noise = draw_noise_per_world(gens, n, vis_c, cam)
        else:
            noise = draw_noise_batched(
                self.batch_rng, k, n, vis_c, cam, permute=mode == "anonymous"
            )
        if mode == "known_ids":
            id_f, id_v = tagged_features(pix, vis, canon, noise, cam)
        else:
            det = detect(pix, canon, noise, cam)
        # Sonar and IMU: the camera is level, so the slant range is the height.
        rng_m, _ = sonar_ranges(pos[:, 2], np.ones(k), noise.sonar, sens)
        att = noise.imu * sens.imu_attitude_noise_std_rad
        att[:, 2] += yaw
        att[:, 2] = wrap_angle(att[:, 2])
        # Encoders and odometry.
        angles = self.ground.wheel_angles[idx]
        wheel = angles - self.enc_last[idx]
        wheel += noise.encoders * sens.encoder_noise_std_rad
        self.enc_last[idx] = angles
        odo = self.odo[idx]
        inc = odometry_step(odo, wheel, cfg.sim.ugv)
        self.odo[idx] = odo
        # What the observations share (UavUgvCore._after_sensing).
        self.out_of_view[idx] = np.where(vis, 0, self.out_of_view[idx] + 1)
        est_rot = camera_rotations(att[:, 0], att[:, 1], att[:, 2])
        height = rng_m * np.maximum(-est_rot[:, 2, 2], 0.0)
        uav_state = np.empty((k, 8))
        uav_state[:, 0] = height
        uav_state[:, 1:3] = att[:, :2]
        uav_state[:, 3] = np.cos(att[:, 2])
        uav_state[:, 4] = np.sin(att[:, 2])
        np.multiply(noise.gyro, sens.gyro_noise_std_radps, out=uav_state[:, 5:])
        _clip_part(uav_state, self.uav_layout.part("uav_state"))
        if mode == "known_ids":
            task = self._task_errors(id_f, id_v)
        else:
            task = self._task_errors(det.features, det.valid)
        _clip_part(task, self.uav_layout.part("task"))
        # Observation vectors: each part clipped once, then written where it goes.
        obs = (
            self.obs[idx]
            if isinstance(idx, slice)
            else np.empty((k, self.obs.shape[1]), np.float32)
        )
        ul, gl = self.uav_layout.slices, self.ugv_layout.slices
        ugv = obs[:, self._du :].reshape(k, n, self._dg)
        obs[:, ul["uav_state"]] = uav_state
        obs[:, ul["task"]] = task
        ugv[:, :, gl["uav_state"]] = uav_state[:, None, :]
        ugv[:, :, gl["task"]] = task[:, None, :]
        th = odo[..., 2]
        od = np.empty((k, n, 4))
        np.divide(inc[..., 0], self.dt, out=od[..., 0])
        np.divide(inc[..., 2], self.dt, out=od[..., 1])
        np.cos(th, out=od[..., 2])
        np.sin(th, out=od[..., 3])
        ugv[:, :, gl["odometry"]] = _clip_part(od, self.ugv_layout.part("odometry"))
        ugv[:, :, gl["obstacle"]] = _clip_part(
            self._obstacle_sensing(idx, points), self.ugv_layout.part("obstacle")
        )
        if mode == "known_ids":
            norm = id_f * self._f / self._half * id_v[..., None]
            _clip_part(norm, self.uav_layout.part("features"))
            obs[:, ul["features"]] = norm.reshape(k, 2 * n)
            obs[:, ul["visible"]] = id_v
            ugv[:, :, gl["own_feature"]] = norm
            ugv[:, :, gl["own_visible"]] = id_v[..., None]
            rel = relative_ground_positions(id_f, id_v, height, est_rot)
            ugv[:, :, gl["rel_position"]] = _clip_part(rel, self.ugv_layout.part("rel_position"))
        else:
            m = cfg.num_slots
            slots = np.zeros((k, m, 2))
            mask = np.zeros((k, m), np.float32)
            width = min(m, det.features.shape[1])
            slots[:, :width] = det.features[:, :width] * self._f / self._half
            _clip_part(slots, self.uav_layout.part("detections"))
            mask[:, :width] = det.valid[:, :width]
            obs[:, ul["detections"]] = slots.reshape(k, 2 * m)
            obs[:, ul["mask"]] = mask
            ugv[:, :, gl["detections"]] = slots.reshape(k, 1, 2 * m)
            ugv[:, :, gl["mask"]] = mask[:, None, :]
        if not isinstance(idx, slice):
            self.obs[idx] = obs
        self._true = (s, vis, points)

    def _task_errors(self, feats, valid) -> np.ndarray:
        """(K, 3) task errors (UavUgvCore._task_errors) from features that are zero
        where ``valid`` is False."""
        cfg = self.config
        count = row_count(valid)
        safe = np.maximum(count, 1)
        sigma = row_sum(feats) / safe[:, None]
        dev = feats - sigma[:, None, :]
        sq = dev[..., 0] ** 2 + dev[..., 1] ** 2
        sq *= valid
        gamma = 0.5 * row_sum(sq) / safe
        out = np.empty((feats.shape[0], 3))
        out[:, :2] = (np.asarray(cfg.sigma_d) - sigma) * self._f / self._half
        out[:, 2] = (cfg.gamma_d - gamma) / cfg.gamma_d
        out[count == 0] = 0.0
        return out

    def _obstacle_sensing(self, idx, points) -> np.ndarray:
        """(K, N, 3): vector to the nearest obstacle point within range, and proximity."""
        rng_m = self.config.obstacle_sensing_m
        k, n = points.shape[:2]
        out = np.zeros((k, n, 3))
        if self._circles.shape[1] == 0 or not self._slot_kind[idx].any():
            return out
        circles = self._circles[idx]
        kind = self._slot_kind[idx]
        worlds = np.arange(self.num_envs)[idx]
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

    # --- metrics, reward, episode end ------------------------------------------------
    def _evaluate(self, idx) -> None:
        """Metrics and reward terms (UavUgvCore._metrics and reward) of the worlds idx."""
        cfg = self.config
        s, vis, p = self._true
        m = self.metrics
        n = self.n
        sigma = row_sum(s) / n
        dev = s - sigma[:, None, :]
        gamma = 0.5 * (row_sum(dev[..., 0] ** 2 + dev[..., 1] ** 2) / n)
        e = np.asarray(cfg.sigma_d) - sigma
        centroid = np.sqrt(e[:, 0] ** 2 + e[:, 1] ** 2) * self._f
        variance = np.abs(cfg.gamma_d - gamma) * self._f**2
        q = p - (row_sum(p) / n)[:, None, :]
        e_phi = 0.5 * cfg.formation_radius_m**2 - 0.5 * (q[..., 0] ** 2 + q[..., 1] ** 2)
        formation = np.sqrt(row_sum(e_phi**2) / n)
        in_fov = row_count(vis)
        collisions = np.where(self.steps[idx] > 0, self.ground.step_collisions[idx].sum(axis=1), 0)
        m["centroid_error_px"][idx] = centroid
        m["variance_error_px2"][idx] = variance
        m["formation_error_m2"][idx] = formation
        m["ugvs_in_fov"][idx] = in_fov
        m["collisions"][idx] = collisions
        m["uav_height_m"][idx] = self.uav_pos[idx, 2]
        m["ugv_contacts"][idx] = np.where(
            self.steps[idx] > 0, self.ground.step_collisions[idx, 0], 0
        )
        m["min_ugv_distance_m"][idx] = min_pair_distances(self.ground.poses[idx, :, :2])
        terms = reward_terms(
            cfg,
            {
                "centroid_error_px": centroid,
                "variance_error_px2": variance,
                "formation_error_m2": formation,
                "ugvs_in_fov": in_fov,
                "collisions": collisions,
            },
            self.action_sq[idx],
        )
        total = 0.0
        for name in REWARD_TERMS:
            self.reward_terms[name][idx] = terms[name]
            total = total + terms[name]
        self.rewards[idx] = total

    def _terminal(self):
        cfg = self.config
        z = self.uav_pos[:, 2]
        uav = cfg.sim.uav
        out = (z <= uav.min_height_m) | (z >= uav.max_height_m)
        lost = (self.steps > 0) & np.any(self.out_of_view > cfg.lost_timeout_steps, axis=1)
        term = out | lost
        trunc = (self.steps >= cfg.max_cycles) & ~term
        return term, trunc

    # --- infos --------------------------------------------------------------------
    def _info_arrays(self, index) -> dict:
        """The metrics and reward terms of the worlds ``index`` (copies)."""
        return {
            "reward_terms": {k: v[index] for k, v in self.reward_terms.items()},
            "metrics": {k: v[index] for k, v in self.metrics.items()},
        }

    def _spread(self, values: dict, index) -> dict:
        """Vector-info form of per-world values given for the worlds ``index``."""
        mask = np.zeros(self.num_envs, dtype=bool)
        mask[index] = True
        out: dict = {}
        for group, arrays in values.items():
            sub = {}
            for key, v in arrays.items():
                full = np.zeros(self.num_envs, dtype=v.dtype)
                full[index] = v
                sub[key] = full
                sub["_" + key] = mask.copy()
            out[group] = sub
            out["_" + group] = mask.copy()
        return out

    def _infos(self, index) -> dict:
        """Vector-form infos of the worlds ``index`` (``None``: every world)."""
        if index is None:  # every world: copy the arrays once, all masks True
            out: dict = {}
            for group, arrays in (("reward_terms", self.reward_terms), ("metrics", self.metrics)):
                sub = {}
                for key, v in arrays.items():
                    sub[key] = v.copy()
                    sub["_" + key] = np.ones(self.num_envs, dtype=bool)
                out[group] = sub
                out["_" + group] = np.ones(self.num_envs, dtype=bool)
            return out
        return self._spread(self._info_arrays(index), index)

    # --- multi-agent views ----------------------------------------------------------
    def split_observations(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The agents' observations in a (B, ·) batch of observations (views, no copy).

        Returns ``(uav, ugv)``: ``uav`` (B, d_uav) is the parallel env's ``"uav"``
        observation of each world, ``ugv`` (B, N, d_ugv) its ``"ugv_k"`` observations
        (the flat vector is the agents' vectors in ``possible_agents`` order).
        """
        obs = np.asarray(obs)
        if obs.ndim != 2 or obs.shape[1] != self.single_observation_space.shape[0]:
            raise ValueError(
                f"obs has shape {obs.shape}; expected (B, {self.single_observation_space.shape[0]})"
            )
        return obs[:, : self._du], obs[:, self._du :].reshape(obs.shape[0], self.n, self._dg)

    def state(self) -> np.ndarray:
        """(B, 4 + 3N) float32 global states, the parallel env's ``state()`` of each world:
        UAV position (3), yaw, then each UGV's (x, y, θ). After a step that ended a world
        (autoreset ``"NextStep"``) it is that world's final state until the next step."""
        out = np.empty((self.num_envs, 4 + 3 * self.n), np.float32)
        out[:, :3] = self.uav_pos
        out[:, 3] = self.uav_yaw
        out[:, 4:] = self.ground.poses.reshape(self.num_envs, 3 * self.n)
        return out

    def render(self):
        """The vector env does not render (``render_mode`` is None): warns, returns None."""
        import gymnasium

        gymnasium.logger.warn(
            "UavUgvVectorEnv does not render; render a single env (gym.make('UavUgv-v0', "
            "render_mode='rgb_array'))"
        )
        return None

    def close_extras(self, **kwargs: Any) -> None:
        self.ground = None


def _clip_part(values: np.ndarray, part) -> np.ndarray:
    """Clip a part's values into its bounds, in place (as Layout.pack does)."""
    return np.clip(values, part.low, part.high, out=values)


def _check_supported(cfg: EnvConfig) -> None:
    if cfg.observation_mode not in VECTOR_OBSERVATION_MODES:
        raise ValueError(
            f"observation_mode={cfg.observation_mode!r} is not batched; the vector env "
            f"supports {VECTOR_OBSERVATION_MODES}. Use gym.make_vec(..., "
            "vectorization_mode='sync') for the others"
        )
    uav = cfg.sim.uav
    if uav.model != "kinematic":
        raise ValueError(
            f"uav.model={uav.model!r} is not batched; the vector env supports 'kinematic'. "
            "Use gym.make_vec(..., vectorization_mode='sync') for the quadrotor"
        )
    if uav.drift_tilt_std_rad != 0.0:
        raise ValueError(
            f"uav.drift_tilt_std_rad={uav.drift_tilt_std_rad!r}: the vector env supports "
            "only 0 (no attitude drift)"
        )
