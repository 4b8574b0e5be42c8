"""The relative localization filter for B worlds, compiled (the env's filter).

:class:`BatchRelativeLocalizer` holds B independent filters in fixed-size slot arrays
with a leading batch axis and runs one frame of K of them in compiled kernels
(:mod:`._filter_kernels`), spread over numba's threads for batches of at least
:data:`PARALLEL_MIN_WORLDS` worlds (thread count: :mod:`uavugv_env.sim.threads`). Each
world is the readable :class:`~uavugv_env.localization.filter.RelativeLocalizer` (the
specification and the test oracle): the same model, the same decisions (identities,
associations, seeds, assignment, ties included), the same poses, covariances and scores
to rounding (``tests/localization/test_batch_filter.py``).

State per world w (K = N · M slots, M = :meth:`LocalizerParams.slots`): ``mean[w]``
(K, 3), ``cov[w]`` (K, 3, 3), ``score[w]``, ``alive[w]``, ``age[w]``, ``misses[w]``,
``assoc[w]`` (K,), ``leads[w]`` (N,) the reported slot of each identity, ``uav[w]`` the
UAV state filter's (roll, pitch, yaw, height), ``frames[w]``.

Randomness (the batch protocol): world w draws only from its own generator ``rng[w]``,
exactly what the reference draws: ``rng[w].random((N, D))`` (D = this frame's usable
detections) in a frame where some detection is unexplained for some identity, nothing
otherwise. So world w of a batch is bit-identical to a batch of one with the same
generator and inputs, whatever the thread count.

    >>> import numpy as np
    >>> from uavugv_env.sim import SimConfig
    >>> f = BatchRelativeLocalizer.from_sim_config(SimConfig(num_ugvs=2), batch_size=3)
    >>> f.reset(np.arange(3), [np.random.default_rng(s) for s in range(3)])
    >>> f.mean.shape, f.leads.shape
    ((3, 80, 3), (3, 2))
"""

from __future__ import annotations

import functools

import numpy as np

from ..sim import threads
from ..sim.batching import as_index, check_batch_size
from ..sim.config import CameraConfig, SimConfig, UGVConfig
from . import _filter_kernels as K
from .filter import LocalizationEstimate, model_constants
from .params import LocalizerParams

__all__ = ["BatchRelativeLocalizer", "PARALLEL_MIN_WORLDS", "WorldLocalizer"]

#: Smallest number of stepped worlds spread over numba's threads (when more than one).
PARALLEL_MIN_WORLDS = 16
#: ``gated_innovation_stats``'s dense/tree switch (only the reported evaluation count
#: depends on it).
_DENSE_BELOW = 4096


class BatchRelativeLocalizer:
    """B relative localization filters (module docstring).

    Args:
        batch_size: B.
        num_ugvs: N.
        params: model and tuning; defaults to :class:`LocalizerParams` ().
        camera: camera intrinsics and rate; ugv: UGV geometry.

    Call :meth:`reset` with the worlds to start and their generators, then :meth:`step`
    every frame; the estimate of the stepped worlds is in the ``est_*`` arrays
    (:meth:`estimate` gives one world's as a
    :class:`~uavugv_env.localization.filter.LocalizationEstimate`).
    """

    def __init__(
        self,
        batch_size: int,
        num_ugvs: int,
        params: LocalizerParams | None = None,
        camera: CameraConfig | None = None,
        ugv: UGVConfig | None = None,
    ) -> None:
        b = check_batch_size(batch_size)
        if isinstance(num_ugvs, bool) or not isinstance(num_ugvs, (int, np.integer)):
            raise ValueError(f"num_ugvs={num_ugvs!r} must be an integer in [1, 10000]")
        if not 1 <= int(num_ugvs) <= 10_000:
            raise ValueError(f"num_ugvs={num_ugvs!r} is outside the allowed range [1, 10000]")
        self.batch_size = b
        self.n = n = int(num_ugvs)
        self.params = p = params if params is not None else LocalizerParams()
        self.camera = cam = camera if camera is not None else CameraConfig()
        self.ugv = ugv if ugv is not None else UGVConfig()
        c = model_constants(n, p, cam, self.ugv)
        self.m = m = int(c["m"])
        self.dt, self.b = c["dt"], c["b"]
        fp = np.empty(K.NUM_F)
        fp[K.F_DT] = c["dt"]
        fp[K.F_B] = c["b"]
        fp[K.F_BETA] = c["_beta"]
        fp[K.F_FEATURE_VAR] = c["_feature_var"]
        fp[K.F_TILT_VAR] = c["_tilt_var"]
        fp[K.F_HEIGHT_VAR] = c["_height_var"]
        fp[K.F_HEADING_SEED_VAR] = c["_heading_seed_var"]
        fp[K.F_Q_TRAVEL] = c["_q_travel"]
        fp[K.F_Q_POS] = c["_q_pos"]
        fp[K.F_Q_HEADING] = c["_q_heading"]
        fp[K.F_Q_POS_CONTACT] = c["_q_pos_contact"]
        fp[K.F_Q_HEADING_CONTACT] = c["_q_heading_contact"]
        fp[K.F_RADIUS] = c["_radius"]
        fp[K.F_CONTACT_MARGIN] = p.contact_margin_m
        fp[K.F_LOST_MARGIN] = p.lost_track_margin_m
        fp[K.F_PD] = p.detection_prob
        fp[K.F_CLUTTER] = p.clutter_rate
        fp[K.F_GATE] = p.gate_chi2
        fp[K.F_BRANCH] = p.branch_chi2
        fp[K.F_MIN_SCORE] = p.min_score
        fp[K.F_MERGE] = p.merge_heading_rad
        fp[K.F_SAME_TARGET] = p.same_target_radius_m
        fp[K.F_FOCAL] = c["_f"]
        fp[K.F_CU] = c["_cu"]
        fp[K.F_CV] = c["_cv"]
        fp[K.F_WIDTH] = c["_w"]
        fp[K.F_HEIGHT] = c["_h"]
        fp[K.F_AREA_PER_H2] = c["_area_per_h2"]
        fp[K.F_ATT_GAIN] = p.attitude_filter_gain
        fp[K.F_HEIGHT_GAIN] = p.height_filter_gain
        ip = np.empty(K.NUM_I, dtype=np.int64)
        ip[K.I_N] = n
        ip[K.I_M] = m
        ip[K.I_HEADINGS] = p.seed_headings
        ip[K.I_CONFIRM] = p.confirm_frames
        ip[K.I_TENTATIVE_MISSES] = p.tentative_misses
        ip[K.I_MAX_MISSES] = p.max_misses
        ip[K.I_LOST_MISSES] = p.lost_track_misses
        ip[K.I_DENSE_BELOW] = _DENSE_BELOW
        self._fp, self._ip = fp, ip
        k = n * m
        self.mean = np.zeros((b, k, 3))
        self.cov = np.tile(np.eye(3), (b, k, 1, 1))
        self.score = np.zeros((b, k))
        self.alive = np.zeros((b, k), dtype=bool)
        self.age = np.zeros((b, k), dtype=np.int64)
        self.misses = np.zeros((b, k), dtype=np.int64)
        self.assoc = np.full((b, k), -1, dtype=np.int64)
        self.leads = np.full((b, n), -1, dtype=np.int64)
        self.uav = np.zeros((b, 4))
        self.uav[:, K.U_HEIGHT] = np.nan
        self.uav_initialized = np.zeros(b, dtype=bool)
        self.frames = np.zeros(b, dtype=np.int64)
        #: (hypothesis, detection) likelihoods evaluated in each world's last frame
        self.likelihood_evaluations = np.zeros(b, dtype=np.int64)
        # The last estimate of each world (LocalizationEstimate's fields).
        self.est_position = np.zeros((b, n, 2))
        self.est_heading = np.zeros((b, n))
        self.est_covariance = np.tile(np.eye(3), (b, n, 1, 1))
        self.est_confidence = np.zeros((b, n))
        self.est_assigned = np.zeros((b, n), dtype=bool)
        self.est_detection_index = np.full((b, n), -1, dtype=np.int64)
        self.est_features = np.full((b, n, 2), np.nan)
        self.est_in_view = np.zeros((b, n), dtype=bool)
        self.est_uav = np.zeros((b, 4))  # roll, pitch, yaw, height of the estimate
        self.rng: list[np.random.Generator | None] = [None] * b

    @classmethod
    def from_sim_config(
        cls, config: SimConfig, batch_size: int, params: LocalizerParams | None = None
    ) -> BatchRelativeLocalizer:
        """B filters for a simulator configuration (``params`` default to
        :meth:`LocalizerParams.from_sim_config`)."""
        if params is None:
            params = LocalizerParams.from_sim_config(config)
        return cls(batch_size, config.num_ugvs, params, config.camera, config.ugv)

    # --- state --------------------------------------------------------------------------
    def reset(self, index, rng) -> None:
        """Forget everything in the worlds ``index`` (int array, k of them); ``rng`` is a
        list of k generators, world ``index[j]``'s own from now on."""
        idx = as_index(index, self.batch_size)
        rngs = list(rng)
        if len(rngs) != idx.shape[0]:
            raise ValueError(f"rng has {len(rngs)} generators; expected {idx.shape[0]} (index)")
        for j, g in enumerate(rngs):
            if not isinstance(g, np.random.Generator):
                raise ValueError(f"rng[{j}]={g!r} must be a numpy.random.Generator")
        self.mean[idx] = 0.0
        self.cov[idx] = np.eye(3)
        self.score[idx] = 0.0
        self.alive[idx] = False
        self.age[idx] = 0
        self.misses[idx] = 0
        self.assoc[idx] = -1
        self.leads[idx] = -1
        self.uav[idx] = 0.0
        self.uav[idx, K.U_HEIGHT] = np.nan
        self.uav_initialized[idx] = False
        self.frames[idx] = 0
        self.likelihood_evaluations[idx] = 0
        for w, g in zip(idx.tolist(), rngs, strict=True):
            self.rng[w] = g

    # --- one frame ----------------------------------------------------------------------
    def step(
        self,
        features,
        counts,
        sonar_range_m,
        sonar_valid,
        attitude_rpy,
        gyro_radps,
        odometry_increments,
        uav_velocity_mps,
        index=None,
    ) -> None:
        """Fold in one frame of the worlds ``index`` (None: all B; k worlds), as
        :meth:`RelativeLocalizer.update` does for one.

        Args:
            features: (k, L, 2) anonymous normalized detections, padded; world j's are
                ``features[j, :counts[j]]``.
            counts: (k,) detections per world.
            sonar_range_m, sonar_valid: (k,) sonar slant ranges (m) and validity.
            attitude_rpy, gyro_radps: (k, 3) IMU attitude (rad) and gyro rates (rad/s).
            odometry_increments: (k, N, 3) robot-frame axle increments, identity order.
            uav_velocity_mps: (k, 3) UAV velocities in W (m/s).

        Everything is validated before any world changes.
        """
        idx = np.arange(self.batch_size) if index is None else as_index(index, self.batch_size)
        kk = idx.shape[0]
        feats = np.ascontiguousarray(features, dtype=float)
        if feats.ndim != 3 or feats.shape[0] != kk or feats.shape[2] != 2:
            raise ValueError(f"features has shape {feats.shape}; expected ({kk}, L, 2)")
        cnt = np.ascontiguousarray(counts, dtype=np.int64).reshape(-1)
        if cnt.shape != (kk,) or (cnt < 0).any() or (cnt > feats.shape[1]).any():
            raise ValueError(
                f"counts={cnt.tolist()!r} must be {kk} integers in [0, {feats.shape[1]}]"
            )

        def vec(name, value, shape, dtype=float):
            arr = np.ascontiguousarray(value, dtype=dtype)
            if arr.shape != shape:
                raise ValueError(f"{name} has shape {arr.shape}; expected {shape}")
            return arr

        rng_m = vec("sonar_range_m", sonar_range_m, (kk,))
        valid = vec("sonar_valid", sonar_valid, (kk,), bool)
        att = vec("attitude_rpy", attitude_rpy, (kk, 3))
        gyro = vec("gyro_radps", gyro_radps, (kk, 3))
        odo = vec("odometry_increments", odometry_increments, (kk, self.n, 3))
        vel = vec("uav_velocity_mps", uav_velocity_mps, (kk, 3))
        used = np.arange(feats.shape[1])[None, :] < cnt[:, None]
        for name, bad in (
            ("features", (~np.isfinite(feats).all(axis=2) & used).any(axis=1)),
            ("odometry_increments", ~np.isfinite(odo).all(axis=(1, 2))),
            ("uav_velocity_mps", ~np.isfinite(vel).all(axis=1)),
        ):
            if bad.any():
                j = int(np.argmax(bad))
                raise ValueError(f"{name} of world {int(idx[j])} must be finite")
        if kk == 0:
            return
        dmax = max(feats.shape[1], 1)
        n = self.n
        pts = np.zeros((kk, dmax, 2))
        rvar = np.zeros((kk, dmax))
        det_index = np.zeros((kk, dmax), dtype=np.int64)
        want = np.zeros((kk, n, dmax), dtype=bool)
        hrp = np.zeros((kk, 3))
        n_det = np.zeros(kk, dtype=np.int64)
        need = np.zeros(kk, dtype=bool)
        t = threads.get_num_threads()
        parallel = kk >= PARALLEL_MIN_WORLDS and t > 1
        if parallel:
            threads.apply_to_numba()
            chunks = min(kk // 8, 4 * t)
            run_a = functools.partial(K._frames_a_parallel, chunks)
            run_b = functools.partial(K._frames_b_parallel, chunks)
        else:
            run_a = functools.partial(K._frames_a_range, 0, kk)
            run_b = functools.partial(K._frames_b_range, 0, kk)
        run_a(
            idx, self.mean, self.cov, self.score, self.alive, self.age, self.misses,
            self.assoc, self.leads, self.uav, self.uav_initialized,
            self.likelihood_evaluations, feats, cnt, rng_m, valid, att, gyro, odo, vel,
            self._fp, self._ip, pts, rvar, det_index, want, hrp, n_det, need,
        )  # fmt: skip
        # The seeds' heading offsets: each world from its own generator, as the reference.
        offsets = np.zeros((kk, n, dmax))
        for j in np.nonzero(need)[0].tolist():
            d = int(n_det[j])
            offsets[j, :, :d] = self.rng[int(idx[j])].random((n, d))
        run_b(
            idx, self.mean, self.cov, self.score, self.alive, self.age, self.misses,
            self.assoc, self.leads, self.frames, self.uav, self._fp, self._ip, n_det, pts,
            rvar, det_index, want, need, offsets, hrp, self.est_position, self.est_heading,
            self.est_covariance, self.est_confidence, self.est_assigned,
            self.est_detection_index, self.est_features, self.est_in_view,
        )  # fmt: skip
        self.est_uav[idx, 0] = hrp[:, 1]
        self.est_uav[idx, 1] = hrp[:, 2]
        self.est_uav[idx, 2] = self.uav[idx, K.U_YAW]
        self.est_uav[idx, 3] = hrp[:, 0]

    # --- one world ----------------------------------------------------------------------
    def estimate(self, w: int) -> LocalizationEstimate | None:
        """World w's last estimate (None before its first frame)."""
        if self.frames[w] == 0:
            return None
        return LocalizationEstimate(
            position_m=self.est_position[w].copy(),
            heading_rad=self.est_heading[w].copy(),
            covariance=self.est_covariance[w].copy(),
            confidence=self.est_confidence[w].copy(),
            assigned=self.est_assigned[w].copy(),
            detection_index=self.est_detection_index[w].copy(),
            features=self.est_features[w].copy(),
            in_view=self.est_in_view[w].copy(),
            uav_roll_rad=float(self.est_uav[w, 0]),
            uav_pitch_rad=float(self.est_uav[w, 1]),
            uav_yaw_rad=float(self.est_uav[w, 2]),
            uav_height_m=float(self.est_uav[w, 3]),
        )

    def world(self, w: int) -> WorldLocalizer:
        """A view of world w with the reference filter's attribute names."""
        return WorldLocalizer(self, int(w))


class WorldLocalizer:
    """World w of a :class:`BatchRelativeLocalizer`, read through the attribute names of
    :class:`~uavugv_env.localization.filter.RelativeLocalizer` (views, not copies)."""

    def __init__(self, batch: BatchRelativeLocalizer, w: int) -> None:
        self.batch, self.w = batch, w
        self.n, self.m, self.params = batch.n, batch.m, batch.params

    mean = property(lambda self: self.batch.mean[self.w])
    cov = property(lambda self: self.batch.cov[self.w])
    score = property(lambda self: self.batch.score[self.w])
    alive = property(lambda self: self.batch.alive[self.w])
    age = property(lambda self: self.batch.age[self.w])
    misses = property(lambda self: self.batch.misses[self.w])
    assoc = property(lambda self: self.batch.assoc[self.w])
    _leads = property(lambda self: self.batch.leads[self.w])
    frames = property(lambda self: int(self.batch.frames[self.w]))
    rng = property(lambda self: self.batch.rng[self.w])
    likelihood_evaluations = property(lambda self: int(self.batch.likelihood_evaluations[self.w]))
    estimate = property(lambda self: self.batch.estimate(self.w))
