"""Relative localization with identity reconstruction from anonymous detections.

The camera sees N identical UGVs; only their odometry tells them apart. The filter keeps,
for every identity k, a bank of pose hypotheses, each one an EKF that is driven by *that
identity's* odometry and corrected by the anonymous detection it associates with, and it
scores each hypothesis by the evidence (a log-likelihood ratio with forgetting) that its
detections move the way identity k's odometry says. A one-to-one assignment on those scores
gives the identities.

State (per identity k, M hypothesis slots; all in frame Y of :mod:`.geometry`):
    ``x_{k,i} = (p_x, p_y, θ)`` the wheel-axle pose (m, m, rad) with covariance
    ``P_{k,i}``, an evidence score ``ℓ_{k,i}`` (nats), an age and a miss counter.

Motion model (per frame Δt = 1 / camera rate, :mod:`.ekf`):
    ``p' = Rz(Δψ)^T (p + R(θ) δ_k,xy - Rz(ψ)^T v_c,xy Δt)``, ``θ' = θ + δ_k,θ - Δψ``
    with ``δ_k`` identity k's odometry increment (axle, robot frame), ``v_c`` the UAV
    velocity (known, optionally noisy), ψ the filtered UAV yaw and Δψ the gyro yaw
    increment. Process noise: encoder noise mapped to travel and heading, plus slip random
    walks ``slip_std_mps² Δt`` (position) and ``heading_slip_std_radps² Δt`` (heading), plus
    ``(uav_velocity_noise_std_mps Δt)²``.

Measurement model:
    Detections are back-projected into Y with the filtered height and tilt
    (:func:`.geometry.back_project_yaw_frame`), each with isotropic variance
    :func:`.geometry.ground_noise_var` (pixel noise, residual tilt error, height error).
    A UGV inside the image (its predicted point B projects into the image: ``v = 1``) is
    detected with probability p_D at ``z ~ N(h(x), H P H^T + r)`` with
    ``h(x) = p + b (cos θ, sin θ)``; false detections and the other N - 1 robots form a
    Poisson background of density ``λ = (κ + p_D (N - 1) + 0.1) / A`` per m², A the
    image footprint at the current height. The single-target likelihood ratio of a
    frame's detections Z against "all background" is

        LR(Z | x) = 1 - p_D v + p_D v Σ_m N(z_m; h(x), S_m) / λ

    and the evidence is ``ℓ ← β ℓ + log LR`` with ``β = exp(-Δt / evidence_time_s)``: a
    sliding (exponential) window of log-likelihood ratios. A hypothesis on the right robot
    gains about ``log(p_D g / λ)`` per frame; one on another robot drifts off that robot's
    track as soon as the two robots' motions differ (its odometry is the wrong one, and
    heading and position noise are small), and loses evidence.

    Each hypothesis is EKF-updated with its most likely detection if that one is inside
    the Mahalanobis gate (``gate_chi2``); otherwise it coasts on odometry.

Hypothesis management (recovery):
    - Seeding: every detection that no hypothesis of identity k gates is seeded for k with
      ``seed_headings`` headings (evenly spaced, a random offset from the generator),
      evidence 0, position at the detection; seeds take free slots or replace hypotheses
      with negative evidence. So a robot entering the view, or a wrong lock, always has a
      fresh alternative that can win.
    - Pruning: a tentative hypothesis (age ≤ ``confirm_frames``) dies after
      ``tentative_misses`` consecutive misses in view, a confirmed one after ``max_misses`` consecutive misses in view, any one whose
      evidence falls below ``min_score``. Out of view, hypotheses coast on odometry and keep
      their evidence (only forgetting acts), so a robot that leaves and comes back is found
      where its odometry says.
    - Duplicates (same detection or closer than ``merge_distance_m``, and headings closer
      than ``merge_heading_rad``): the one with the lower evidence is dropped.

Assignment:
    Before that, the identities' reported hypotheses of the previous frame ("leads") share
    the detections one-to-one (global nearest neighbour by Mahalanobis², a miss costing
    the gate), so that two locked identities do not both follow one robot when robots
    meet. Targets are this frame's detections plus clusters (radius
    ``same_target_radius_m``) of each identity's three best coasting hypotheses. The score of identity k for target t is the best evidence
    among k's hypotheses on t; ``scipy.optimize.linear_sum_assignment`` maximizes the total
    evidence, one target per identity (i.e. minimizes the negative log-likelihood). The
    reported pose of k is its best hypothesis on its target ("best-hypothesis selection":
    the max-evidence mode, not a mean over modes). Its confidence is
    ``exp(ℓ_{k,t*}) / Σ_t exp(ℓ_{k,t})`` over the targets k has hypotheses on.

Output (:class:`LocalizationEstimate`): per identity the point **B**'s position and the
heading θ in frame Y, the covariance of (B_x, B_y, θ), the confidence, whether the identity
holds a target of its own, the index of its detection in this frame, and its predicted
image feature.

Randomness: only the seed headings' offsets, from the ``np.random.Generator`` given to the
constructor or :meth:`RelativeLocalizer.reset`; the same inputs and seed give bit-identical
outputs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

from ..sim.config import CameraConfig, SimConfig, UGVConfig
from . import ekf
from .geometry import (
    UAVStateFilter,
    back_project_yaw_frame,
    ground_noise_var,
    project_yaw_frame,
)
from .params import LocalizerParams

__all__ = ["LocalizationEstimate", "RelativeLocalizer"]

_BIG = 1e12
_DUMMY = 1e11


@dataclass(frozen=True)
class LocalizationEstimate:
    """The filter's output for one frame (all in frame Y of the UAV; identity order).

    Attributes:
        position_m: (N, 2) position of each UGV's representative point B (m).
        heading_rad: (N,) heading θ^Y of each UGV (rad, CCW from Y's x axis).
        covariance: (N, 3, 3) covariance of (B_x, B_y, θ) of the selected hypothesis.
        confidence: (N,) probability in [0, 1] that the identity's target is right, given
            its own hypotheses (0 when unassigned).
        assigned: (N,) True where the identity holds a target of its own.
        detection_index: (N,) index into this frame's detections of the identity's
            detection, -1 if it has none this frame.
        features: (N, 2) normalized image features where each B is predicted (NaN when
            behind the camera).
        in_view: (N,) True where the predicted B projects inside the image.
        uav_roll_rad, uav_pitch_rad, uav_yaw_rad: the filtered UAV attitude (rad).
        uav_height_m: the filtered UAV height (m); NaN before a valid sonar reading.
    """

    position_m: np.ndarray
    heading_rad: np.ndarray
    covariance: np.ndarray
    confidence: np.ndarray
    assigned: np.ndarray
    detection_index: np.ndarray
    features: np.ndarray
    in_view: np.ndarray
    uav_roll_rad: float
    uav_pitch_rad: float
    uav_yaw_rad: float
    uav_height_m: float

    @property
    def pose(self) -> np.ndarray:
        """(N, 3) = (B_x, B_y, θ) in Y."""
        return np.concatenate([self.position_m, self.heading_rad[:, None]], axis=1)


class RelativeLocalizer:
    """Identity-reconstructing relative localization filter (module docstring).

    Args:
        num_ugvs: N.
        rng: generator for the filter's randomness (seed heading offsets).
        params: model and tuning; defaults to :class:`LocalizerParams` ().
        camera: camera intrinsics (image size, focal length, principal point, rate).
        ugv: UGV geometry (offset b of the point B, wheel radius and base).

    Each frame call :meth:`update` (or :meth:`step` with a
    :class:`~uavugv_env.sim.SensorFrame`) after the simulator has stepped and sensed.
    """

    def __init__(
        self,
        num_ugvs: int,
        rng: np.random.Generator,
        params: LocalizerParams | None = None,
        camera: CameraConfig | None = None,
        ugv: UGVConfig | None = None,
    ) -> None:
        if isinstance(num_ugvs, bool) or not isinstance(num_ugvs, (int, np.integer)):
            raise ValueError(f"num_ugvs={num_ugvs!r} must be an integer in [1, 10000]")
        if not 1 <= int(num_ugvs) <= 10_000:
            raise ValueError(f"num_ugvs={num_ugvs!r} is outside the allowed range [1, 10000]")
        self.n = int(num_ugvs)
        self.params = params if params is not None else LocalizerParams()
        self.camera = camera if camera is not None else CameraConfig()
        self.ugv = ugv if ugv is not None else UGVConfig()
        p, cam, u = self.params, self.camera, self.ugv
        self.dt = 1.0 / cam.rate_hz
        self.b = float(u.offset_b_m)
        self.m = p.slots(self.n)
        self._cu, self._cv = cam.principal_point_px
        self._f = float(cam.focal_px)
        self._w, self._h = float(cam.width_px), float(cam.height_px)
        self._area_per_h2 = self._w * self._h / (self._f * self._f)
        wheel = p.encoder_noise_std_rad * u.wheel_radius_m  # m per wheel per frame
        self._q_travel = 0.5 * wheel * wheel
        self._q_pos = p.slip_std_mps**2 * self.dt + (p.uav_velocity_noise_std_mps * self.dt) ** 2
        self._q_heading = (
            p.heading_slip_std_radps**2 * self.dt
            + 2.0 * (wheel / u.wheel_base_m) ** 2
            + (p.gyro_noise_std_radps * self.dt) ** 2
        )
        self._beta = math.exp(-self.dt / p.evidence_time_s)
        self._log_miss_floor = math.log(1.0 - p.detection_prob)
        self._feature_var = p.pixel_noise_var_px2 / (p.focal_px * p.focal_px)
        self._tilt_var = p.filtered_attitude_std_rad**2
        self._height_var = p.filtered_height_std_m**2
        self._heading_seed_var = (math.pi / p.seed_headings) ** 2
        self.uav = UAVStateFilter(p.attitude_filter_gain, p.height_filter_gain)
        self.reset(rng)

    @classmethod
    def from_sim_config(
        cls,
        config: SimConfig,
        rng: np.random.Generator,
        params: LocalizerParams | None = None,
        **overrides,
    ) -> RelativeLocalizer:
        """A filter for a simulator configuration; ``params`` default to
        :meth:`LocalizerParams.from_sim_config` (``overrides`` replace fields of them)."""
        if params is None:
            params = LocalizerParams.from_sim_config(config, **overrides)
        elif overrides:
            raise TypeError("pass either params or keyword overrides, not both")
        return cls(config.num_ugvs, rng, params, config.camera, config.ugv)

    # --- state --------------------------------------------------------------------------
    def reset(self, rng: np.random.Generator | None = None) -> None:
        """Forget everything (a new run); ``rng`` replaces the generator if given."""
        if rng is not None:
            if not isinstance(rng, np.random.Generator):
                raise ValueError(f"rng={rng!r} must be a numpy.random.Generator")
            self.rng = rng
        k = self.n * self.m
        self.mean = np.zeros((k, 3))
        self.cov = np.tile(np.eye(3), (k, 1, 1))
        self.score = np.zeros(k)
        self.alive = np.zeros(k, dtype=bool)
        self.age = np.zeros(k, dtype=np.int64)
        self.misses = np.zeros(k, dtype=np.int64)
        self.assoc = np.full(k, -1, dtype=np.int64)
        self._leads = np.full(self.n, -1, dtype=np.int64)
        self.uav.reset()
        self.frames = 0
        self._estimate: LocalizationEstimate | None = None

    @property
    def estimate(self) -> LocalizationEstimate | None:
        """The last estimate (None before the first update)."""
        return self._estimate

    def permute_identities(self, perm) -> None:
        """Give identity k the hypotheses of identity ``perm[k]`` (a permutation of 0..N-1).

        Meant for testing recovery: swapping two entries forces a wrong lock.
        """
        perm = np.asarray(perm)
        if sorted(perm.tolist()) != list(range(self.n)):
            raise ValueError(f"perm={perm.tolist()!r} is not a permutation of 0..{self.n - 1}")
        n, m = self.n, self.m
        for name in ("mean", "cov", "score", "alive", "age", "misses", "assoc"):
            arr = getattr(self, name)
            shaped = arr.reshape((n, m) + arr.shape[1:])
            setattr(self, name, shaped[perm].reshape(arr.shape).copy())
        old = self._leads[perm]
        self._leads = np.where(old >= 0, old - perm * m + np.arange(n) * m, -1)

    # --- one frame ----------------------------------------------------------------------
    def step(self, frame, uav_velocity_mps) -> LocalizationEstimate:
        """:meth:`update` from a :class:`~uavugv_env.sim.SensorFrame` (its ``detections``,
        ``sonar``, ``imu`` and ``odometry_increments``) and the UAV velocity (3,) in W."""
        return self.update(
            frame.detections.features,
            frame.sonar.range_m,
            frame.sonar.valid,
            frame.imu.attitude_rpy,
            frame.imu.gyro_radps,
            frame.odometry_increments,
            uav_velocity_mps,
        )

    def update(
        self,
        features,
        sonar_range_m: float,
        sonar_valid: bool,
        attitude_rpy,
        gyro_radps,
        odometry_increments,
        uav_velocity_mps,
    ) -> LocalizationEstimate:
        """Fold in one frame and return the estimate.

        Args:
            features: (M, 2) anonymous normalized detections ``((u - cu)/f, (v - cv)/f)``.
            sonar_range_m: sonar slant range (m); ``sonar_valid`` its validity flag.
            attitude_rpy: (3,) IMU roll, pitch, yaw (rad).
            gyro_radps: (3,) gyro body rate in the camera frame over the last frame (rad/s).
            odometry_increments: (N, 3) robot-frame axle increments (Δx, Δy, Δθ) over the
                last frame (m, m, rad), identity order.
            uav_velocity_mps: (3,) UAV velocity in W over the last frame (m/s).
        """
        feats = np.asarray(features, dtype=float).reshape(-1, 2)
        odo = np.asarray(odometry_increments, dtype=float)
        if odo.shape != (self.n, 3):
            raise ValueError(
                f"odometry_increments has shape {odo.shape}; expected ({self.n}, 3)"
            )
        vel = np.asarray(uav_velocity_mps, dtype=float).reshape(-1)
        if vel.shape != (3,):
            raise ValueError(f"uav_velocity_mps has shape {vel.shape}; expected (3,)")
        for name, arr in (("features", feats), ("odometry_increments", odo), ("uav_velocity_mps", vel)):
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"{name} must be finite")
        p = self.params
        dt, b = self.dt, self.b
        uav = self.uav
        yaw_prev = uav.yaw
        first = not uav.initialized
        dpsi = uav.update(attitude_rpy, gyro_radps, sonar_range_m, sonar_valid, vel[2], dt)
        height = uav.height_m
        roll, pitch = uav.roll, uav.pitch

        # 1. Predict every hypothesis with its identity's odometry and the UAV's motion.
        if not first and self.alive.any():
            cy, sy = math.cos(yaw_prev), math.sin(yaw_prev)
            shift = np.array([cy * vel[0] + sy * vel[1], -sy * vel[0] + cy * vel[1]]) * dt
            odo_k = np.repeat(odo, self.m, axis=0)
            self.mean, self.cov = ekf.predict(
                self.mean, self.cov, odo_k, shift, dpsi,
                self._q_pos, self._q_heading, self._q_travel,
            )

        # 2. Detections in Y.
        have_height = math.isfinite(height) and height > 0
        if have_height and feats.shape[0]:
            pts = back_project_yaw_frame(feats, height, roll, pitch)
            ok = np.all(np.isfinite(pts), axis=1)
            det_index = np.nonzero(ok)[0]
            pts, feats_ok = pts[ok], feats[ok]
            rvar = ground_noise_var(
                feats_ok, pts, height, self._feature_var, self._tilt_var, self._height_var
            )
        else:
            pts = np.empty((0, 2))
            det_index = np.empty(0, dtype=np.int64)
            rvar = np.empty(0)
        n_det = pts.shape[0]

        # 3. Which hypotheses should be seen, the likelihood ratios and associations.
        alive = self.alive
        hb = ekf.point_b(self.mean, b)
        if have_height:
            s_pred, z_pred = project_yaw_frame(hb, height, roll, pitch)
            u_pix = self._f * s_pred[:, 0] + self._cu
            v_pix = self._f * s_pred[:, 1] + self._cv
            in_view = (
                (z_pred > 0) & (u_pix >= 0) & (u_pix <= self._w) & (v_pix >= 0) & (v_pix <= self._h)
            )
            area = self._area_per_h2 * height * height
        else:
            s_pred = np.full_like(hb, np.nan)
            in_view = np.zeros(hb.shape[0], dtype=bool)
            area = 1.0
        p_d = p.detection_prob * in_view
        k_all = self.mean.shape[0]
        if n_det and alive.any():
            d2, log_g = ekf.innovation_stats(self.mean, self.cov, b, pts, rvar)
            gated = (d2 < p.gate_chi2) & alive[:, None]
            best = np.argmax(log_g, axis=1)
            rows = np.arange(k_all)
            hit = gated[rows, best]
            self._associate_leads(d2, best, hit)
            lam = (p.clutter_rate + p.detection_prob * (self.n - 1) + 0.1) / area
            lik = np.exp(log_g).sum(axis=1) / lam
            log_lr = np.log(1.0 - p_d + p_d * lik)
        else:
            gated = np.zeros((k_all, n_det), dtype=bool)
            best = np.zeros(k_all, dtype=np.int64)
            hit = np.zeros(k_all, dtype=bool)
            log_lr = np.log(1.0 - p_d)
        self.score = np.where(alive, self._beta * self.score + log_lr, self.score)

        # 4. EKF update of the hypotheses that gate a detection.
        upd = np.nonzero(hit)[0]
        if upd.size:
            j = best[upd]
            self.mean[upd], self.cov[upd] = ekf.update(
                self.mean[upd], self.cov[upd], b, pts[j], rvar[j]
            )
        self.assoc = np.where(hit, best, -1)
        self.age = np.where(alive, self.age + 1, self.age)
        seen_miss = alive & in_view & ~hit
        self.misses = np.where(hit, 0, np.where(seen_miss, self.misses + 1, self.misses))

        # 5. Prune, then drop duplicates.
        tentative = self.age <= p.confirm_frames
        kill = (
            (tentative & (self.misses >= p.tentative_misses))
            | (self.misses > p.max_misses)
            | (self.score < p.min_score)
        )
        self.alive = alive & ~kill
        self._drop_duplicates()

        # 6. Seed unexplained detections.
        if n_det:
            explained = np.zeros((self.n, n_det), dtype=bool)
            on = np.nonzero(self.alive & (self.assoc >= 0))[0]
            explained[on // self.m, self.assoc[on]] = True
            self._seed(~explained, pts, rvar)

        # 7. Assign identities and report.
        self.frames += 1
        est = self._assign(pts, det_index, height, roll, pitch)
        self._estimate = est
        return est

    # --- hypothesis management ------------------------------------------------------------
    def _associate_leads(self, d2: np.ndarray, best: np.ndarray, hit: np.ndarray) -> None:
        """Global nearest neighbour for the identities' current hypotheses (in place).

        The hypotheses reported last frame ("leads", one per identity) share the
        detections one-to-one (``linear_sum_assignment`` on Mahalanobis², a miss costing
        the gate), so two locked identities cannot both follow one robot when robots
        meet; every other hypothesis keeps its own nearest detection.
        """
        leads = self._leads[self._leads >= 0]
        leads = leads[self.alive[leads]]
        if leads.size == 0:
            return
        gate = self.params.gate_chi2
        cost = np.minimum(d2[leads], gate)
        cost = np.concatenate([cost, np.full((leads.size, leads.size), gate)], axis=1)
        rows, cols = linear_sum_assignment(cost)
        n_det = d2.shape[1]
        li = leads[rows]
        ok = (cols < n_det) & (d2[li, np.minimum(cols, n_det - 1)] < gate)
        best[li[ok]] = cols[ok]
        hit[li] = ok

    def _drop_duplicates(self) -> None:
        n, m, p = self.n, self.m, self.params
        alive = self.alive.reshape(n, m)
        if alive.sum() < 2:
            return
        mean = self.mean.reshape(n, m, 3)
        score = np.where(alive, self.score.reshape(n, m), -np.inf)
        assoc = self.assoc.reshape(n, m)
        dth = mean[:, :, None, 2] - mean[:, None, :, 2]
        dth = np.abs((dth + np.pi) % (2.0 * np.pi) - np.pi)
        dxy = mean[:, :, None, :2] - mean[:, None, :, :2]
        close = (dxy[..., 0] ** 2 + dxy[..., 1] ** 2) < p.merge_distance_m**2
        same = (assoc[:, :, None] == assoc[:, None, :]) & (assoc[:, :, None] >= 0)
        dup = (same | close) & (dth < p.merge_heading_rad)
        dup &= alive[:, :, None] & alive[:, None, :]
        idx = np.arange(m)
        si, sj = score[:, :, None], score[:, None, :]
        better = (sj > si) | ((sj == si) & (idx[None, None, :] < idx[None, :, None]))
        kill = (dup & better).any(axis=2)
        self.alive = (alive & ~kill).reshape(-1)

    def _seed(self, want: np.ndarray, pts: np.ndarray, rvar: np.ndarray) -> None:
        """Seed detection j for identity k where ``want[k, j]`` (N, D)."""
        if not want.any():
            return
        n, m, h = self.n, self.m, self.params.seed_headings
        n_det = pts.shape[0]
        offsets = self.rng.random((n, n_det)) * (2.0 * math.pi / h)
        # Seeds in a row-major (identity, detection, heading) order.
        want_s = np.repeat(want, h, axis=1)  # (N, D·H)
        rank = np.cumsum(want_s, axis=1) - 1
        prio = np.where(self.alive.reshape(n, m), self.score.reshape(n, m), -np.inf)
        order = np.argsort(prio, axis=1, kind="stable")  # weakest slots first
        ok = want_s & (rank < m)
        kk, cols = np.nonzero(ok)
        slot = order[kk, rank[kk, cols]]
        free = prio[kk, slot] < 0.0
        kk, cols, slot = kk[free], cols[free], slot[free]
        if kk.size == 0:
            return
        det = cols // h
        head = offsets[kk, det] + (cols % h) * (2.0 * math.pi / h)
        mean, cov = ekf.seed(pts[det], rvar[det], head, self._heading_seed_var, self.b)
        flat = kk * m + slot
        self._leads[np.isin(self._leads, flat)] = -1
        self.mean[flat] = mean
        self.cov[flat] = cov
        self.score[flat] = 0.0
        self.alive[flat] = True
        self.age[flat] = 0
        self.misses[flat] = 0
        self.assoc[flat] = det

    # --- assignment -------------------------------------------------------------------------
    def _assign(self, pts, det_index, height, roll, pitch) -> LocalizationEstimate:
        n, m, p = self.n, self.m, self.params
        n_det = pts.shape[0]
        alive_idx = np.nonzero(self.alive)[0]
        hb_all = ekf.point_b(self.mean[alive_idx], self.b) if alive_idx.size else np.empty((0, 2))
        ident = alive_idx // m
        score = self.score[alive_idx]
        tgt = self.assoc[alive_idx].copy()
        # Coasting hypotheses: each identity's best three, clustered by position.
        coast = np.nonzero(tgt < 0)[0]
        keep = tgt >= 0
        n_tgt = n_det
        if coast.size:
            order = coast[np.lexsort((-score[coast], ident[coast]))]
            grp = ident[order]
            first = np.searchsorted(grp, grp, side="left")
            rank = np.arange(order.size) - first
            order = order[rank < 3]
            order = order[np.argsort(-score[order], kind="stable")]
            # Only coasting hypotheses are clustered together: one that coasts next to a
            # detection lost that detection to another identity's lead (or is outside
            # its gate), so it is a different target.
            centers = np.empty((n_det + order.size, 2))
            r2 = p.same_target_radius_m**2
            for i in order:
                c = centers[n_det:n_tgt]
                d2 = (c[:, 0] - hb_all[i, 0]) ** 2 + (c[:, 1] - hb_all[i, 1]) ** 2
                j = int(np.argmin(d2)) + n_det if n_tgt > n_det else -1
                if j >= 0 and d2[j - n_det] < r2:
                    tgt[i] = j
                else:
                    centers[n_tgt] = hb_all[i]
                    tgt[i] = n_tgt
                    n_tgt += 1
                keep[i] = True
        cand = np.nonzero(keep)[0]
        best_score = np.full((n, max(n_tgt, 1)), -np.inf)
        best_hyp = np.full((n, max(n_tgt, 1)), -1, dtype=np.int64)
        if cand.size:
            o = cand[np.argsort(-score[cand], kind="stable")]
            key = ident[o] * n_tgt + tgt[o]
            _, first = np.unique(key, return_index=True)
            sel = o[first]
            best_score[ident[sel], tgt[sel]] = score[sel]
            best_hyp[ident[sel], tgt[sel]] = alive_idx[sel]
        finite = np.isfinite(best_score)
        cost = np.where(finite, -best_score, _BIG)
        cost = np.concatenate([cost, np.full((n, n), _DUMMY)], axis=1)
        rows, cols = linear_sum_assignment(cost)
        chosen = np.full(n, -1, dtype=np.int64)
        assigned = np.zeros(n, dtype=bool)
        conf = np.zeros(n)
        det_out = np.full(n, -1, dtype=np.int64)
        for k, t in zip(rows.tolist(), cols.tolist(), strict=True):
            if t < n_tgt and finite[k, t]:
                chosen[k] = best_hyp[k, t]
                assigned[k] = True
                row = best_score[k, finite[k]]
                top = row.max()
                conf[k] = math.exp(best_score[k, t] - top) / float(np.exp(row - top).sum())
                if t < n_det:
                    det_out[k] = det_index[t]
        # Unassigned identities fall back to their best hypothesis anywhere.
        for k in np.nonzero(chosen < 0)[0].tolist():
            mine = alive_idx[ident == k]
            if mine.size:
                chosen[k] = mine[np.argmax(self.score[mine])]
        self._leads = chosen.copy()
        have = chosen >= 0
        pose_mean = np.zeros((n, 3))
        pose_cov = np.tile(np.diag([1e4, 1e4, np.pi**2]), (n, 1, 1))
        if have.any():
            idx = chosen[have]
            pose_mean[have] = self.mean[idx]
            pose_cov[have] = ekf.point_b_covariance(self.mean[idx], self.cov[idx], self.b)
        pos = ekf.point_b(pose_mean, self.b)
        pos[~have] = 0.0
        if math.isfinite(height) and height > 0:
            s_pred, z_pred = project_yaw_frame(pos, height, roll, pitch)
            u_pix = self._f * s_pred[:, 0] + self._cu
            v_pix = self._f * s_pred[:, 1] + self._cv
            in_view = (z_pred > 0) & (u_pix >= 0) & (u_pix <= self._w) & (v_pix >= 0) & (v_pix <= self._h)
            s_pred = np.where((z_pred > 0)[:, None], s_pred, np.nan)
        else:
            s_pred = np.full((n, 2), np.nan)
            in_view = np.zeros(n, dtype=bool)
        return LocalizationEstimate(
            position_m=pos,
            heading_rad=pose_mean[:, 2].copy(),
            covariance=pose_cov,
            confidence=conf,
            assigned=assigned,
            detection_index=det_out,
            features=s_pred,
            in_view=in_view & have,
            uav_roll_rad=float(roll),
            uav_pitch_rad=float(pitch),
            uav_yaw_rad=float(self.uav.yaw),
            uav_height_m=float(height),
        )
