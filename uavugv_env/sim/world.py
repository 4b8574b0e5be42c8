"""The simulator of B worlds: UAVs, ground worlds, camera and sensors as batched arrays.

:class:`World` is the one simulator of the project. It steps B ≥ 1 worlds at once; every
state array has a leading batch axis B. :class:`~uavugv_env.sim.simulator.Simulator` is
its view of one world (B = 1), the env core (:mod:`uavugv_env.envs.core`) drives it at
any B. One :meth:`World.step` is one camera frame (``1 / camera.rate_hz`` seconds): the
ground worlds run their physics substeps with the UGVs' point-velocity commands, then the
UAVs integrate their (saturated) velocity commands; :meth:`World.sense` reads every sensor
at the new state.

Components (each batch-first, each with the same small interface of ``reset(index, ...)``
and ``step(..., index=None)``):

- the UAVs: :class:`~uavugv_env.sim.uav.BatchKinematicUAV` or
  :class:`~uavugv_env.sim.quadrotor.BatchQuadrotorUAV` (``uav.model``);
- the grounds: :class:`~uavugv_env.sim.kinematic_ground.BatchKinematicGround` or
  :class:`~uavugv_env.sim.ground.PymunkGrounds` (``world.ground_backend``);
- the sensors, here: the camera's detector (:class:`~uavugv_env.sim.camera.PinholeCamera`'s
  model), the sonar, the IMU, the wheel encoders and the odometry of :mod:`.sensors`.

Randomness
----------
``noise="per_world"``: world i draws only from its own generator (given at
:meth:`World.reset`), in one fixed order per frame: the UAV's step draws (attitude drift,
the quadrotor's disturbances), then the detector (hit uniforms (N,), pixel normals (N, 2)
in the points' canonical order, the clutter count and positions, the detections'
permutation), the sonar normal, the IMU's attitude (3) and gyro (3) normals, the encoder
normals (N, 2). World i of a batch is then bit-identical to a batch of one world given the
same generator and commands. ``noise="batched"`` (the fast choice at large B): the
sensors' noise comes from the batch's counter-based stream
(:class:`~uavugv_env.sim.batch.BatchNoise`: world w's t-th frame is a function of the
key, w and t), and the UAVs' draws (drift, gusts) from one generator for the batch, in
draws for all the stepped worlds at once (that stream depends on the batch); both are
seeded by :meth:`World.seed_batch_noise`.

Ground truth (poses, UAV position and rotation, the true projection) is for evaluation and
rendering; what a robot could really measure is in the :class:`Frame`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import kernels
from .batch import (
    BatchDetections,
    BatchNoise,
    draw_noise_batched,
    draw_noise_per_world,
    imu_readings,
    sonar_ranges,
)
from .batching import as_index, check_batch_size
from .camera import Detections, PinholeCamera
from .config import SimConfig
from .ground import PymunkGrounds
from .kinematic_ground import BatchKinematicGround
from .quadrotor import BatchQuadrotorUAV
from .uav import _ALL as _ALL_WORLDS
from .uav import BatchKinematicUAV

__all__ = ["NOISE_MODES", "Frame", "Projection", "UAVState", "World", "as_index"]

#: Values of ``World(noise=...)``.
NOISE_MODES = ("per_world", "batched")


@dataclass(frozen=True)
class UAVState:
    """The UAVs' state in one frame, (B, ·) read-only arrays (ground truth).

    Attributes:
        position: (B, 3) focus positions (m, W); rotation: (B, 3, 3) R_c;
        attitude: (B, 3) roll, pitch, yaw (rad); omega_c: (B, 3) body rates (camera
        frame, rad/s); velocity: (B, 3) velocities applied over the last step (m/s, W).
    """

    position: np.ndarray
    rotation: np.ndarray
    attitude: np.ndarray
    omega_c: np.ndarray
    velocity: np.ndarray


@dataclass
class Projection:
    """The true projection of the UGVs' points B in the worlds sensed (K of them).

    Attributes:
        features: (K, N, 2) normalized features (NaN behind the camera).
        depths: (K, N) depths along the optical axis (m).
        visible: (K, N) in front of the camera and inside the image.
        pixels: (K, N, 2) pixel coordinates.
    """

    features: np.ndarray
    depths: np.ndarray
    visible: np.ndarray
    pixels: np.ndarray


@dataclass
class Frame:
    """Everything the robots of K worlds sense in one frame.

    Attributes:
        detections: the anonymous detections (padded; ``None`` when not asked for).
        tagged_features: (K, N, 2) each UGV's detection in identity order (normalized; 0
            where missed): what tagged robots would give (clutter cannot carry a tag).
        tagged_visible: (K, N) where a UGV was detected.
        sonar_range_m: (K,) quantized noisy slant ranges; sonar_valid: (K,).
        imu_attitude: (K, 3) noisy roll, pitch, yaw (rad, yaw wrapped).
        gyro: (K, 3) noisy body rates (camera frame, rad/s).
        wheel_increments: (K, N, 2) noisy (right, left) wheel increments (rad).
        odometry_increments: (K, N, 3) robot-frame increments (Δx, Δy, Δθ).
        odometry_poses: (K, N, 3) dead-reckoned axle poses (W).
        truth: the true :class:`Projection` the frame was sensed from (ground truth).
    """

    detections: BatchDetections | None
    tagged_features: np.ndarray
    tagged_visible: np.ndarray
    sonar_range_m: np.ndarray
    sonar_valid: np.ndarray
    imu_attitude: np.ndarray
    gyro: np.ndarray
    wheel_increments: np.ndarray
    odometry_increments: np.ndarray
    odometry_poses: np.ndarray
    truth: Projection

    def world(self, j: int):
        """World j's frame as a :class:`~uavugv_env.sim.simulator.SensorFrame`."""
        from .sensors import IMUReading, SonarReading
        from .simulator import SensorFrame

        det = self.detections
        c = int(det.count[j])
        detections = Detections(
            pixels=det.pixels[j, :c].copy(),
            features=det.features[j, :c].copy(),
            source=det.source[j, :c].copy(),
        )
        return SensorFrame(
            detections=detections,
            sonar=SonarReading(
                range_m=float(self.sonar_range_m[j]), valid=bool(self.sonar_valid[j])
            ),
            imu=IMUReading(
                attitude_rpy=self.imu_attitude[j].copy(), gyro_radps=self.gyro[j].copy()
            ),
            wheel_increments=self.wheel_increments[j].copy(),
            odometry_increments=self.odometry_increments[j].copy(),
            odometry_poses=self.odometry_poses[j].copy(),
        )


def _make_uavs(config: SimConfig, batch: int):
    if config.uav.model == "kinematic":
        return BatchKinematicUAV(config.uav, batch)
    if config.uav.model == "quadrotor":
        # Its altitude and attitude loops read their own sonar and IMU (same noise model).
        return BatchQuadrotorUAV(config.uav, config.sensors, batch)
    raise ValueError(f"uav.model={config.uav.model!r} is not one of ('kinematic', 'quadrotor')")


def _make_grounds(config: SimConfig, batch: int):
    if config.world.ground_backend == "kinematic":
        return BatchKinematicGround(config, batch)
    return PymunkGrounds(config, batch)


class World:
    """B worlds of one UAV and N UGVs (module docstring).

    Args:
        config: the simulator configuration (every world shares it; obstacles are per
            world, given at :meth:`reset`).
        batch_size: B >= 1.
        noise: ``"per_world"`` or ``"batched"`` (module docstring).
    """

    def __init__(self, config: SimConfig, batch_size: int = 1, noise: str = "per_world") -> None:
        if not isinstance(config, SimConfig):
            raise ValueError(f"config={config!r} must be a SimConfig")
        if noise not in NOISE_MODES:
            raise ValueError(f"noise={noise!r} is not one of {NOISE_MODES}")
        self.config = config
        self.batch_size = b = check_batch_size(batch_size)
        self.n = n = config.num_ugvs
        self.noise = noise
        self.dt = config.control_dt_s
        self.camera = PinholeCamera(config.camera)
        self.uav = _make_uavs(config, b)
        self._kinematic_uav = isinstance(self.uav, BatchKinematicUAV)
        self.ground = _make_grounds(config, b)
        self.gens: list[np.random.Generator | None] = [None] * b
        self.batch_rng = np.random.default_rng()  # the UAVs' batched draws
        self.batch_noise = BatchNoise(b)  # the sensors' batched noise
        self.steps = np.zeros(b, dtype=np.int64)
        self._uav_state: UAVState | None = None
        self._uav_views: tuple | None = None  # uav_arrays()
        self._enc_last = np.zeros((b, n, 2))
        self.odometry_poses = np.zeros((b, n, 3))

    # --- the UAVs' state, read once per frame ---------------------------------------------
    @property
    def uav_state(self) -> UAVState:
        """The UAVs' (B, ·) state arrays of this frame (read-only; read once per step)."""
        if self._uav_state is None:
            u = self.uav
            arrays = [u.position, u.rotation, u.attitude, u.omega_c, u.velocity]
            for a in arrays:
                a.flags.writeable = False
            self._uav_state = UAVState(*arrays)
        return self._uav_state

    def uav_arrays(self) -> tuple:
        """``(position, rotation, attitude, omega_c)`` of :attr:`uav_state` without its
        copies, for readers within the step (the env core's sensing): read-only views
        of the kinematic model's own arrays, which its next step overwrites (keep
        :attr:`uav_state` instead); the quadrotor's come from :attr:`uav_state`."""
        if not self._kinematic_uav:
            s = self.uav_state
            return s.position, s.rotation, s.attitude, s.omega_c
        u = self.uav
        views = self._uav_views
        if (
            views is None
            or views[0].base is not u._pos
            or views[1].base is not u._rot
            or (views[2].base is not u._att or views[3].base is not u._omega)
        ):  # (rebuilt after a copy: a copied view no longer shares its array's memory)
            views = []
            for a in (u._pos, u._rot, u._att, u._omega):
                v = a.view()
                v.flags.writeable = False
                views.append(v)
            views = self._uav_views = tuple(views)
        return views

    # --- randomness -----------------------------------------------------------------
    def seed_batch_noise(self, seeds) -> None:
        """Reseed the batch's noise (``noise="batched"``: the UAVs' generator and the
        sensors' :class:`~uavugv_env.sim.batch.BatchNoise`) from the worlds' seeds."""
        self.batch_rng = np.random.default_rng(np.random.SeedSequence([int(s) for s in seeds]))
        self.batch_noise.seed(seeds)

    def _all_rng(self):
        """The noise source of the batch protocol: every world's generator, or the batch's."""
        if self.noise == "batched":
            return self.batch_rng
        return self.gens

    # --- reset ------------------------------------------------------------------------
    def check_reset(self, uav_positions, uav_yaws) -> None:
        """Validate UAV starts (k, 3) and yaws (k,) without changing anything."""
        self.uav.check_reset(np.asarray(uav_positions, float), np.asarray(uav_yaws, float))

    def reset(self, index, gens, uav_positions, uav_yaws, ugv_poses, obstacles) -> None:
        """Start the worlds ``index`` (k of them).

        Args:
            index: int array of the worlds to reset.
            gens: k generators, the worlds' noise sources from now on.
            uav_positions: (k, 3) m; uav_yaws: (k,) rad.
            ugv_poses: (k, N, 3) axle poses; obstacles: k tuples of obstacles.

        Everything is validated before any world changes (``ValueError`` naming the
        argument and the world).
        """
        idx = as_index(index, self.batch_size)
        k = idx.size
        gens = list(gens)
        if len(gens) != k or not all(isinstance(g, np.random.Generator) for g in gens):
            raise ValueError(f"gens must be {k} numpy Generators, one per world reset")
        pos = np.asarray(uav_positions, dtype=float).reshape(k, 3)
        yaw = np.asarray(uav_yaws, dtype=float).reshape(k)
        self.uav.check_reset(pos, yaw)  # the grounds validate their own arguments
        self.ground.reset(idx, np.asarray(ugv_poses, dtype=float), list(obstacles))
        for j, w in enumerate(idx):
            self.gens[w] = gens[j]
        self.uav.reset(idx, pos, yaw, self._all_rng())
        self._uav_state = None
        self._enc_last[idx] = self.ground.wheel_angles[idx]
        self.odometry_poses[idx] = self.ground.pose_rows(idx)
        self.steps[idx] = 0

    # --- step -------------------------------------------------------------------------
    def step(self, uav_velocity, uav_yaw_rate, ugv_velocity, index=None) -> None:
        """Advance the worlds ``index`` (None: all) by one frame.

        Args:
            uav_velocity: (B, 3) world-frame UAV velocity commands (m/s).
            uav_yaw_rate: (B,) yaw-rate commands (rad/s).
            ugv_velocity: (B, N, 2) world-frame point-velocity commands (m/s).
            index: the worlds to step (the others keep their state); rows of the commands
                of other worlds are ignored.
        """
        b, n = self.batch_size, self.n
        v = np.asarray(uav_velocity, dtype=float)
        w = np.asarray(uav_yaw_rate, dtype=float)
        u = np.asarray(ugv_velocity, dtype=float)
        if v.shape != (b, 3):
            raise ValueError(f"uav_velocity has shape {v.shape}; expected ({b}, 3)")
        if w.shape != (b,):
            raise ValueError(f"uav_yaw_rate has shape {w.shape}; expected ({b},)")
        if u.shape != (b, n, 2):
            raise ValueError(f"ugv_velocity has shape {u.shape}; expected ({b}, {n}, 2)")
        for name, a in (("uav_velocity", v), ("uav_yaw_rate", w), ("ugv_velocity", u)):
            if not np.all(np.isfinite(a)):
                bad = tuple(int(i) for i in np.argwhere(~np.isfinite(a))[0])
                raise ValueError(f"{name}[{', '.join(map(str, bad))}] = {a[bad]!r} is not finite")
        self.advance(v, w, u, None if index is None else as_index(index, b))

    def advance(self, uav_velocity, uav_yaw_rate, ugv_velocity, idx=None) -> None:
        """:meth:`step` of commands already checked (float64 arrays of the right shapes,
        finite; ``idx`` None or an :func:`as_index` array): the env core's call, which
        skips the second check of actions it has validated (the grounds and the
        kinematic UAV take them through their unchecked ``advance``)."""
        self.ground.advance(ugv_velocity, idx)
        worlds = _ALL_WORLDS[self.batch_size] if idx is None else idx
        if self._kinematic_uav:
            if idx is None:
                v, r = uav_velocity, uav_yaw_rate
            else:
                v, r = uav_velocity[idx], uav_yaw_rate[idx]
            self.uav.advance(worlds, v, r, self.dt, self._all_rng())
        else:
            self.uav.step(uav_velocity, uav_yaw_rate, self.dt, self._all_rng(), idx)
        self._uav_state = None
        kernels.add_one(self.steps, worlds)

    # --- ground truth ---------------------------------------------------------------
    def project(self, idx=None) -> Projection:
        """The true projection of the points B in the worlds ``idx`` (None: all)."""
        return self._project(slice(None) if idx is None else idx)[0]

    def _project(self, sel):
        """(:class:`Projection`, canonical order (K, N), in view in canonical order (K, N))."""
        cam = self.config.camera
        s, z, pix, vis, canon, vis_c = kernels.project_ground(
            self.ground.point_positions[sel],
            self.uav_state.position[sel],
            self.uav_state.rotation[sel],
            cam.focal_px,
            cam.principal_point_px,
            cam.width_px,
            cam.height_px,
        )
        return Projection(s, z, vis, pix), canon, vis_c

    # --- sensing ----------------------------------------------------------------------
    def sense(self, idx=None, detections: bool = True) -> Frame:
        """Read every sensor of the worlds ``idx`` (None: all; a slice or an int array).

        ``detections=False`` skips the anonymous detections' clutter and random order
        (tagged observations do not use them) in ``noise="batched"``; with per-world noise
        they are always drawn, so a world's stream does not depend on the observation mode.
        """
        cfg = self.config
        cam = cfg.camera
        sens = cfg.sensors
        n = self.n
        if idx is not None and not isinstance(idx, slice):
            idx = as_index(idx, self.batch_size)  # distinct worlds (one noise row each)
        sel = slice(None) if idx is None else idx
        worlds = np.arange(self.batch_size)[sel]
        proj, canon, vis_c = self._project(sel)
        if self.noise == "per_world":
            noise = draw_noise_per_world([self.gens[i] for i in worlds], n, vis_c, cam)
            want = True
        else:
            noise = draw_noise_batched(self.batch_noise, worlds, n, vis_c, cam, detections)
            want = detections
        # Encoders and odometry (the last angles and the poses are updated in place).
        view = isinstance(sel, slice)
        last = self._enc_last[sel]
        odo = self.odometry_poses[sel]
        inc, wheel = kernels.encoder_odometry(
            self.ground.wheel_angles[sel], last, noise.encoders, sens.encoder_noise_std_rad,
            odo, cfg.ugv.wheel_radius_m, cfg.ugv.wheel_base_m,
        )  # fmt: skip
        if not view:
            self._enc_last[sel] = last
            self.odometry_poses[sel] = odo
        return self.frame_from_noise(sel, noise, inc, wheel, odo.copy(), want, (proj, canon))

    def frame_from_noise(
        self, sel, noise, increments, wheel_increments, odometry_poses, detections=True,
        projection=None,
    ) -> Frame:  # fmt: skip
        """The :class:`Frame` of the worlds ``sel`` (a slice or an int array) sensed with
        the drawn ``noise`` (:class:`~uavugv_env.sim.batch.FrameNoise`) and the odometry's
        outputs of that frame (``increments``, ``wheel_increments``, ``odometry_poses``),
        as :meth:`sense` returns it: the detector, the sonar and the IMU read the worlds'
        current state (nothing changes). ``projection``: ``(Projection, canonical)`` of
        :meth:`_project`, when already computed. The fused env core rebuilds its frame
        with it on demand."""
        cam = self.config.camera
        sens = self.config.sensors
        if projection is None:
            projection = self._project(sel)[:2]
        proj, canon = projection
        pix, vis = proj.pixels, proj.visible
        f, pp = cam.focal_px, cam.principal_point_px
        tf, tv = kernels.detect_tagged(
            pix,
            vis,
            canon,
            noise.hit,
            noise.pixel,
            cam.pixel_noise_std_px,
            cam.detection_prob,
            f,
            pp,
        )
        det = None
        if detections:
            det = BatchDetections(
                *kernels.detect_anonymous(
                    pix, canon, noise.keys, noise.pixel, noise.clutter, cam.pixel_noise_std_px,
                    f, pp, cam.width_px, cam.height_px,
                )
            )  # fmt: skip
        # Sonar and IMU.
        u = self.uav_state
        rot = u.rotation[sel]
        rng_m, valid = sonar_ranges(u.position[sel, 2], -rot[:, 2, 2], noise.sonar, sens)
        att, gyro = imu_readings(u.attitude[sel], u.omega_c[sel], noise.imu, noise.gyro, sens)
        return Frame(
            det, tf, tv, rng_m, valid, att, gyro, wheel_increments, increments,
            odometry_poses, proj,
        )  # fmt: skip
