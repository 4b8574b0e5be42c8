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

    where the sum runs over the detections inside the gate (Mahalanobis² < ``gate_chi2``;
    outside it the density is below e⁻⁸ of its peak and counts as zero): an exact k-d
    tree gate (:func:`.ekf.gated_innovation_stats`) keeps the cost of a frame at
    ``O((K + M) log M)`` for K hypotheses and M detections instead of ``O(K M)``, and
    ``clutter_slots`` caps K, so a dense clutter slows the filter down only gently;
    and the evidence is ``ℓ ← β ℓ + log LR`` with ``β = exp(-Δt / evidence_time_s)``: a
    sliding (exponential) window of log-likelihood ratios. A hypothesis on the right robot
    gains about ``log(p_D g / λ)`` per frame; one on another robot drifts off that robot's
    track as soon as the two robots' motions differ (its odometry is the wrong one, and
    heading and position noise are small), and loses evidence.

Association:
    The identities' reported hypotheses of the previous frame ("leads") share the
    detections one-to-one (global nearest neighbour: ``linear_sum_assignment`` on
    Mahalanobis², a miss costing the gate ``gate_chi2``), so two locked identities do not
    both follow one robot when robots meet; every other hypothesis takes its most likely
    detection inside the gate. A hypothesis with a detection is EKF-updated with it,
    otherwise it coasts on odometry. A doubtful association (Mahalanobis² above
    ``branch_chi2``: it may be a neighbour's detection while its own robot was missed)
    splits the hypothesis (multi-hypothesis style): the updated branch gets the evidence
    ``log(p_D g_m / λ)``, a coasting copy the evidence ``log(1 - p_D v)``.

Hypothesis management (recovery):
    - Seeding: every detection that no hypothesis of identity k is associated with is
      seeded for k with ``seed_headings`` headings (evenly spaced, a random offset from
      the generator), evidence 0, point B at the detection; seeds take free slots or
      replace hypotheses with negative evidence. So a robot entering the view, or the
      right robot after a wrong lock, always has a fresh hypothesis that can win.
    - Pruning: a tentative hypothesis (age ≤ ``confirm_frames``) dies after
      ``tentative_misses`` consecutive misses in view, a confirmed one after
      ``max_misses``, any one whose evidence falls below ``min_score``; the hypothesis an
      identity reports is exempt, so every identity always has an estimate. Out of view
      nothing is missed (v = 0): hypotheses coast on odometry and keep their evidence (only
      the forgetting acts), so a robot that leaves and comes back is found where its
      odometry says.
    - Duplicates (two hypotheses of one identity on the same detection whose headings
      differ by less than ``merge_heading_rad``): the one with less evidence is dropped.

Assignment:
    Targets are this frame's detections plus clusters (radius ``same_target_radius_m``) of
    each identity's three best coasting hypotheses. The score of identity k for target t is
    the best evidence among k's hypotheses on t; ``scipy.optimize.linear_sum_assignment``
    maximizes the total evidence with one target per identity (i.e. it minimizes the
    summed negative log-likelihoods). The reported pose of k is its best hypothesis on its
    target ("best-hypothesis selection": the max-evidence mode, never a mean over modes).
    Its confidence is the log-odds margin of the joint assignment: with S* the best total
    evidence and S*₋ₖ the best total when k may not take its target,
    ``1 / (1 + exp(−(S* − S*₋ₖ)))``.

Contacts: two robots in contact push each other, and a blocked robot's wheels slip, which
their odometry cannot see, so the reported hypothesis of an identity can fall behind its
robot, lose its detection to a neighbour and coast away. The reported hypothesis of an
identity whose reported axle position is within ``2 · radius + contact_margin_m`` of
another's, or that has missed ``lost_track_misses`` consecutive frames in view within
``2 · radius + lost_track_margin_m`` of another's, is
predicted with the extra position and heading random walks ``contact_slip_std_mps`` and
``contact_heading_slip_std_radps``: its gate widens so it stays on (or catches up with) its
robot, instead of coasting until a fresh hypothesis outweighs it. The other hypotheses keep
the tight model, so the evidence still tells identities apart. Known limitation: during a
long contact two identities can still swap; the evidence swaps them back once the robots
move apart (within a few ``evidence_time_s``).

Output (:class:`LocalizationEstimate`): per identity the point **B**'s position and the
heading θ in frame Y, the covariance of (B_x, B_y, θ), the confidence, whether the identity
holds a target of its own, the index of its detection in this frame, and its predicted
image feature.

Randomness: only the seed headings' offsets, from the ``np.random.Generator`` given to the
constructor or :meth:`RelativeLocalizer.reset`; the same inputs and seed give bit-identical
outputs.

Implementations: :class:`RelativeLocalizer` is the readable one (one world, numpy and
scipy), the specification and the test oracle; the env runs
:class:`~uavugv_env.localization.batch.BatchRelativeLocalizer`, the same filter for B
worlds in compiled kernels (:mod:`._filter_kernels`), equal to this one in every
decision and to rounding in every value (``tests/localization/test_batch_filter.py``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.spatial import cKDTree

from ..sim.config import CameraConfig, SimConfig, UGVConfig
from . import ekf
from .geometry import (
    UAVStateFilter,
    back_project_yaw_frame,
    ground_noise_var,
    predicted_view,
    project_yaw_frame,
)
from .params import LocalizerParams

__all__ = ["LocalizationEstimate", "RelativeLocalizer", "model_constants"]

_BIG = 1e12
_DUMMY = 1e11


@dataclass(frozen=True)
class LocalizationEstimate:
    """The filter's output for one frame (all in frame Y of the UAV; identity order).

    Attributes:
        position_m: (N, 2) position of each UGV's representative point B (m).
        heading_rad: (N,) heading θ^Y of each UGV (rad, CCW from Y's x axis).
        covariance: (N, 3, 3) covariance of (B_x, B_y, θ) of the selected hypothesis.
        confidence: (N,) probability in [0, 1] that the identity's target is right, from
            the evidence margin of the joint assignment (0 when unassigned).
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


def model_constants(n: int, params: LocalizerParams, camera: CameraConfig, ugv: UGVConfig) -> dict:
    """The filter's derived constants (one definition for the reference and the compiled
    filter): frame time ``dt``, offset ``b``, slots ``m``, the camera's ``_cu, _cv, _f,
    _w, _h`` and footprint ``_area_per_h2`` (m² per m² of height), the process variances
    per frame (``_q_travel``, ``_q_pos``, ``_q_heading``, ``_q_pos_contact``,
    ``_q_heading_contact``), the robot ``_radius``, the forgetting ``_beta``,
    ``_log_miss_floor``, the measurement variances ``_feature_var``, ``_tilt_var``,
    ``_height_var`` and the seeds' heading variance ``_heading_seed_var``."""
    p, cam, u = params, camera, ugv
    dt = 1.0 / cam.rate_hz
    cu, cv = cam.principal_point_px
    f = float(cam.focal_px)
    w, h = float(cam.width_px), float(cam.height_px)
    wheel = p.encoder_noise_std_rad * u.wheel_radius_m  # m per wheel per frame
    return dict(
        dt=dt,
        b=float(u.offset_b_m),
        m=p.slots(n),
        _cu=cu,
        _cv=cv,
        _f=f,
        _w=w,
        _h=h,
        _area_per_h2=w * h / (f * f),
        _q_travel=0.5 * wheel * wheel,
        _q_pos=p.slip_std_mps**2 * dt + (p.uav_velocity_noise_std_mps * dt) ** 2,
        _q_heading=(
            p.heading_slip_std_radps**2 * dt
            + 2.0 * (wheel / u.wheel_base_m) ** 2
            + (p.gyro_noise_std_radps * dt) ** 2
        ),
        _radius=float(u.radius_m),
        _q_pos_contact=p.contact_slip_std_mps**2 * dt,
        _q_heading_contact=p.contact_heading_slip_std_radps**2 * dt,
        _beta=math.exp(-dt / p.evidence_time_s),
        _log_miss_floor=math.log(1.0 - p.detection_prob),
        _feature_var=p.pixel_noise_var_px2 / (p.focal_px * p.focal_px),
        _tilt_var=p.filtered_attitude_std_rad**2,
        _height_var=p.filtered_height_std_m**2,
        _heading_seed_var=(math.pi / p.seed_headings) ** 2,
    )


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
        for name, value in model_constants(self.n, self.params, self.camera, self.ugv).items():
            setattr(self, name, value)
        p = self.params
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
        #: (hypothesis, detection) likelihoods evaluated in the last frame (the gate's
        #: candidates; see :func:`.ekf.gated_innovation_stats`)
        self.likelihood_evaluations = 0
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
            raise ValueError(f"odometry_increments has shape {odo.shape}; expected ({self.n}, 3)")
        vel = np.asarray(uav_velocity_mps, dtype=float).reshape(-1)
        if vel.shape != (3,):
            raise ValueError(f"uav_velocity_mps has shape {vel.shape}; expected (3,)")
        for name, arr in (
            ("features", feats),
            ("odometry_increments", odo),
            ("uav_velocity_mps", vel),
        ):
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
            q_pos, q_heading = self._contact_noise()
            self.mean, self.cov = ekf.predict(
                self.mean,
                self.cov,
                odo_k,
                shift,
                dpsi,
                q_pos,
                q_heading,
                self._q_travel,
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
            d2, log_g, evaluated = ekf.gated_innovation_stats(
                self.mean, self.cov, b, pts, rvar, p.gate_chi2
            )
            self.likelihood_evaluations = evaluated
            gated = (d2 < p.gate_chi2) & alive[:, None]
            best = np.argmax(log_g, axis=1)
            rows = np.arange(k_all)
            hit = gated[rows, best]
            self._associate_leads(d2, best, hit)
            lam = (p.clutter_rate + p.detection_prob * (self.n - 1) + 0.1) / area
            lik = np.exp(log_g).sum(axis=1) / lam
            log_lr = np.log(1.0 - p_d + p_d * lik)
        else:
            self.likelihood_evaluations = 0
            gated = np.zeros((k_all, n_det), dtype=bool)
            best = np.zeros(k_all, dtype=np.int64)
            hit = np.zeros(k_all, dtype=bool)
            log_lr = np.log(1.0 - p_d)
        prior_score = self._beta * self.score
        self.score = np.where(alive, prior_score + log_lr, self.score)

        # 4. Doubtful associations branch: a coasting copy keeps the "it was missed" case,
        # and each branch gets its own evidence.
        src = np.empty(0, dtype=np.int64)
        if hit.any() and p.branch_chi2 < p.gate_chi2:
            d2_best = d2[np.arange(k_all), best]
            src = np.nonzero(hit & (d2_best > p.branch_chi2))[0]
            if src.size:
                log_hit = math.log(p.detection_prob) + log_g[src, best[src]] - math.log(lam)
                self.score[src] = prior_score[src] + log_hit
                branch = (
                    self.mean[src].copy(),
                    self.cov[src].copy(),
                    prior_score[src] + np.log(1.0 - p_d[src]),
                    self.age[src] + 1,
                    self.misses[src] + in_view[src],
                )

        # 5. EKF update of the hypotheses that gate a detection.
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
        if src.size:
            self._branch(src, *branch)

        # 6. Prune, then drop duplicates.
        tentative = self.age <= p.confirm_frames
        kill = (
            (tentative & (self.misses >= p.tentative_misses))
            | (self.misses > p.max_misses)
            | (self.score < p.min_score)
        )
        kill[self._leads[self._leads >= 0]] = False  # an identity never loses its estimate
        self.alive = alive & ~kill
        self._drop_duplicates()

        # 7. Seed unexplained detections.
        if n_det:
            explained = np.zeros((self.n, n_det), dtype=bool)
            on = np.nonzero(self.alive & (self.assoc >= 0))[0]
            explained[on // self.m, self.assoc[on]] = True
            self._seed(~explained, pts, rvar)

        # 8. Assign identities and report.
        self.frames += 1
        est = self._assign(pts, det_index, height, roll, pitch)
        self._estimate = est
        return est

    # --- hypothesis management ------------------------------------------------------------
    def in_contact(self, margin_m: float | None = None) -> np.ndarray:
        """(N,) True where an identity's reported axle position is within contact
        distance ``2 · radius + margin_m`` (default ``contact_margin_m``) of another
        identity's."""
        leads = self._leads
        have = (leads >= 0) & self.alive[np.maximum(leads, 0)]
        out = np.zeros(self.n, dtype=bool)
        idx = np.nonzero(have)[0]
        if idx.size < 2:
            return out
        margin = self.params.contact_margin_m if margin_m is None else margin_m
        # A k-d tree: O(N log N) per frame, not O(N²) (the strict "<" of the distance
        # is kept by shrinking the radius by one ulp).
        tree = cKDTree(self.mean[leads[idx], :2])
        pairs = tree.query_pairs(
            np.nextafter(2.0 * self._radius + margin, 0.0), output_type="ndarray"
        )
        out[idx[pairs.reshape(-1)]] = True
        return out

    def _contact_noise(self):
        """Process variances of this frame's prediction: scalars, or (K,) arrays where
        the reported hypothesis of an identity in contact (:meth:`in_contact`), or with
        ``lost_track_misses`` consecutive misses in view within ``lost_track_margin_m``
        contact margin of another, gets the contact slip on top."""
        if self._q_pos_contact == 0.0 and self._q_heading_contact == 0.0:
            return self._q_pos, self._q_heading
        touch = np.zeros(self.n * self.m, dtype=bool)
        c = self.in_contact()
        touch[self._leads[c]] = True
        lost = self.in_contact(self.params.lost_track_margin_m) & (
            self.misses[np.maximum(self._leads, 0)] >= self.params.lost_track_misses
        )
        touch[self._leads[lost]] = True
        if not touch.any():
            return self._q_pos, self._q_heading
        return (
            self._q_pos + self._q_pos_contact * touch,
            self._q_heading + self._q_heading_contact * touch,
        )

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
        """Of two hypotheses of one identity on the same detection whose headings are
        neighbours closer than ``merge_heading_rad``, drop the one with less evidence."""
        idx = np.nonzero(self.alive & (self.assoc >= 0))[0]
        if idx.size < 2:
            return
        th = self.mean[idx, 2]
        key = (idx // self.m) * (int(self.assoc.max()) + 1) + self.assoc[idx]
        order = np.lexsort((th, key))  # by group, then by heading
        idx, key, th = idx[order], key[order], th[order]
        score = self.score[idx]
        # Neighbours in heading order within a group, and the wrap-around pair
        # (last, first) of each group.
        start = np.r_[True, key[1:] != key[:-1]]
        first = np.maximum.accumulate(np.where(start, np.arange(idx.size), 0))
        nxt = np.arange(1, idx.size + 1)
        end = np.r_[key[1:] != key[:-1], True]
        nxt[end] = first[end]
        i = np.nonzero(nxt != np.arange(idx.size))[0]
        j = nxt[i]
        d = np.abs((th[j] - th[i] + np.pi) % (2.0 * np.pi) - np.pi)
        dup = d < self.params.merge_heading_rad
        i, j = i[dup], j[dup]
        loser = np.where(score[i] >= score[j], j, i)
        self.alive[idx[loser]] = False

    def _allocate(self, want: np.ndarray, protect: np.ndarray | None = None):
        """Slots for new hypotheses: ``want`` (N, X) marks the requests of each identity.

        Requests are served in column order, into dead slots first and then into live ones
        with negative evidence (weakest first); slots in ``protect`` (flat) are not used.
        Returns (identity, column, flat slot) of the served requests.
        """
        n, m = self.n, self.m
        rank = np.cumsum(want, axis=1) - 1
        prio = np.where(self.alive, self.score, -np.inf)
        prio[self._leads[self._leads >= 0]] = np.inf
        if protect is not None:
            prio[protect] = np.inf
        prio = prio.reshape(n, m)
        order = np.argsort(prio, axis=1, kind="stable")  # weakest slots first
        kk, cols = np.nonzero(want & (rank < m))
        slot = order[kk, rank[kk, cols]]
        free = prio[kk, slot] < 0.0
        kk, cols, slot = kk[free], cols[free], slot[free]
        flat = kk * m + slot
        return kk, cols, flat

    def _branch(self, src, mean, cov, score, age, misses) -> None:
        """Add coasting copies of hypotheses ``src`` (flat) with the given state."""
        n, m = self.n, self.m
        want = np.zeros(n * m, dtype=bool)
        want[src] = True
        kk, cols, flat = self._allocate(want.reshape(n, m), protect=src)
        if flat.size == 0:
            return
        pos = np.searchsorted(src, kk * m + cols)
        self.mean[flat] = mean[pos]
        self.cov[flat] = cov[pos]
        self.score[flat] = score[pos]
        self.alive[flat] = True
        self.age[flat] = age[pos]
        self.misses[flat] = misses[pos]
        self.assoc[flat] = -1

    def _seed(self, want: np.ndarray, pts: np.ndarray, rvar: np.ndarray) -> None:
        """Seed detection j for identity k where ``want[k, j]`` (N, D)."""
        if not want.any():
            return
        n, h = self.n, self.params.seed_headings
        n_det = pts.shape[0]
        offsets = self.rng.random((n, n_det)) * (2.0 * math.pi / h)
        # Seeds in a row-major (identity, detection, heading) order.
        kk, cols, flat = self._allocate(np.repeat(want, h, axis=1))
        if flat.size == 0:
            return
        det = cols // h
        head = offsets[kk, det] + (cols % h) * (2.0 * math.pi / h)
        mean, cov = ekf.seed(pts[det], rvar[det], head, self._heading_seed_var, self.b)
        self.mean[flat] = mean
        self.cov[flat] = cov
        self.score[flat] = 0.0
        self.alive[flat] = True
        self.age[flat] = 0
        self.misses[flat] = 0
        self.assoc[flat] = det

    # --- assignment -------------------------------------------------------------------------
    @staticmethod
    def _assignment_confidence(cost, rows, cols, assigned, t_of) -> np.ndarray:
        """Confidence of each identity in its target, given the *joint* assignment.

        With S* the total evidence of the best one-to-one assignment and S*₋ₖ that of the
        best one where identity k may not take its target, the margin ``S* − S*₋ₖ`` (nats,
        ≥ 0) is the log-odds of k's target against every alternative that stays one to
        one: ``confidence_k = 1 / (1 + exp(−margin))`` (the target's own evidence against
        the best other assignment). Per-identity odds would not do: when two robots move
        alike, identity k's best hypothesis may sit on robot j's track while the joint
        assignment (j holds it with more evidence) is right. One extra assignment per
        identity, on the same (N, T + N) cost matrix.
        """
        n = cost.shape[0]
        conf = np.zeros(n)
        total = float(cost[rows, cols].sum())
        for k in np.nonzero(assigned)[0].tolist():
            alt = cost.copy()
            alt[k, t_of[k]] = _BIG
            r2, c2 = linear_sum_assignment(alt)
            margin = float(alt[r2, c2].sum()) - total
            conf[k] = 1.0 / (1.0 + math.exp(-min(margin, 700.0)))
        return conf

    def _assign(self, pts, det_index, height, roll, pitch) -> LocalizationEstimate:
        n, m, p = self.n, self.m, self.params
        n_det = pts.shape[0]
        alive_idx = np.nonzero(self.alive)[0]
        ident = alive_idx // m
        score = self.score[alive_idx]
        tgt = self.assoc[alive_idx].copy()
        keep = tgt >= 0
        n_tgt = n_det
        coast = np.nonzero(~keep)[0]
        if coast.size:
            # Each identity's three best coasting hypotheses, best first overall.
            order = coast[np.lexsort((-score[coast], ident[coast]))]
            grp = ident[order]
            rank = np.arange(order.size) - np.searchsorted(grp, grp, side="left")
            order = order[rank < 3]
            order = order[np.argsort(-score[order], kind="stable")]
            # Coasting hypotheses are clustered only among themselves: one that coasts next
            # to a detection lost it to another identity's lead (or is outside its gate),
            # so it is a different target.
            hb = ekf.point_b(self.mean[alive_idx[order]], self.b)
            near = (
                ((hb[:, None, :] - hb[None, :, :]) ** 2).sum(axis=2) < p.same_target_radius_m**2
            ).tolist()
            label = [-1] * order.size
            heads: list[int] = []
            for i in range(order.size):
                row = near[i]
                for h in heads:
                    if row[h]:
                        label[i] = label[h]
                        break
                else:
                    label[i] = n_tgt
                    heads.append(i)
                    n_tgt += 1
            tgt[order] = label
            keep[order] = True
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
        t_of = np.empty(n, dtype=np.int64)
        t_of[rows] = cols
        real = t_of < n_tgt
        tk = np.minimum(t_of, n_tgt - 1) if n_tgt else np.zeros(n, dtype=np.int64)
        ar = np.arange(n)
        assigned = real & finite[ar, tk] if n_tgt else np.zeros(n, dtype=bool)
        chosen = np.where(assigned, best_hyp[ar, tk], -1)
        conf = self._assignment_confidence(cost, rows, cols, assigned, t_of)
        det_out = np.where(
            assigned & (tk < n_det),
            det_index[np.minimum(tk, max(n_det - 1, 0))] if n_det else -1,
            -1,
        )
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
        s_pred, in_view = predicted_view(pos, height, roll, pitch, self.camera)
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
