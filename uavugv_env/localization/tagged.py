"""Known-identity estimator (tagged robots), the comparison case of the paper's Fig. 4.

Every detection carries its UGV's identity, so there is no association problem: identity
k's detection (when visible) is back-projected into frame Y and fused with identity k's
odometry. The position comes from the back-projection; the heading, which one detection
cannot show, from the odometry fused with the motion of the detections. Because the
heading is unknown at first, each identity holds a small Gaussian sum: H EKFs (the pose
EKF of :mod:`.ekf`, same motion and measurement models as
:class:`~uavugv_env.localization.RelativeLocalizer`) seeded at evenly spaced headings,
weighted by their measurement likelihoods ``w_h ∝ w_h N(z; h(x_h), S_h)`` (floored at
``e^-30`` of the best); the reported pose is the highest-weight component. If even the best
component is far from a new detection (Mahalanobis² > ``reinit_chi2``, e.g. after a long
time out of view), the identity's bank is re-seeded at the detection.

:func:`tagged_detections` builds the identity-ordered detections from a frame's
:class:`~uavugv_env.sim.camera.Detections`; it reads their ground-truth ``source``, which
is what a tag would give, and is for this estimator and evaluation only.
"""

from __future__ import annotations

import math

import numpy as np

from ..sim.config import CameraConfig, SimConfig, UGVConfig
from . import ekf
from .filter import LocalizationEstimate
from .geometry import UAVStateFilter, back_project_yaw_frame, ground_noise_var, predicted_view
from .params import LocalizerParams

__all__ = ["KnownIdentityEstimator", "tagged_detections"]


def tagged_detections(detections, num_ugvs: int) -> tuple[np.ndarray, np.ndarray]:
    """Identity-ordered features (N, 2) (0 where missed) and visibility (N,) from the
    detections' ground truth ``source`` (clutter carries no tag and is dropped)."""
    src = np.asarray(detections.source)
    real = src >= 0
    feats = np.zeros((num_ugvs, 2))
    vis = np.zeros(num_ugvs, dtype=bool)
    feats[src[real]] = np.asarray(detections.features)[real]
    vis[src[real]] = True
    return feats, vis


class KnownIdentityEstimator:
    """Relative poses of tagged UGVs (module docstring).

    Args:
        num_ugvs: N.
        params: noise model (the evidence, gating and hypothesis fields are not used).
        camera, ugv: as for :class:`~uavugv_env.localization.RelativeLocalizer`.
        headings: H, components per identity.
        reinit_chi2: Mahalanobis² beyond which an identity is re-seeded.
    """

    def __init__(
        self,
        num_ugvs: int,
        params: LocalizerParams | None = None,
        camera: CameraConfig | None = None,
        ugv: UGVConfig | None = None,
        headings: int = 8,
        reinit_chi2: float = 100.0,
    ) -> None:
        if (
            isinstance(headings, bool)
            or not isinstance(headings, (int, np.integer))
            or headings < 1
        ):
            raise ValueError(f"headings={headings!r} must be an integer >= 1")
        if not (math.isfinite(reinit_chi2) and reinit_chi2 > 0):
            raise ValueError(f"reinit_chi2={reinit_chi2!r} must be finite and > 0")
        self.n = int(num_ugvs)
        self.h = int(headings)
        self.reinit_chi2 = float(reinit_chi2)
        self.params = params if params is not None else LocalizerParams()
        self.camera = camera if camera is not None else CameraConfig()
        self.ugv = ugv if ugv is not None else UGVConfig()
        p, cam, u = self.params, self.camera, self.ugv
        self.dt = 1.0 / cam.rate_hz
        self.b = float(u.offset_b_m)
        self._cu, self._cv = cam.principal_point_px
        self._f = float(cam.focal_px)
        self._w, self._h = float(cam.width_px), float(cam.height_px)
        wheel = p.encoder_noise_std_rad * u.wheel_radius_m
        self._q_travel = 0.5 * wheel * wheel
        self._q_pos = p.slip_std_mps**2 * self.dt + (p.uav_velocity_noise_std_mps * self.dt) ** 2
        self._q_heading = (
            p.heading_slip_std_radps**2 * self.dt
            + 2.0 * (wheel / u.wheel_base_m) ** 2
            + (p.gyro_noise_std_radps * self.dt) ** 2
        )
        self._feature_var = p.pixel_noise_var_px2 / (p.focal_px * p.focal_px)
        self._tilt_var = p.filtered_attitude_std_rad**2
        self._height_var = p.filtered_height_std_m**2
        self.uav = UAVStateFilter(p.attitude_filter_gain, p.height_filter_gain)
        self.reset()

    @classmethod
    def from_sim_config(cls, config: SimConfig, **kwargs) -> KnownIdentityEstimator:
        """An estimator whose noise model matches a simulator configuration."""
        params = kwargs.pop("params", None) or LocalizerParams.from_sim_config(config)
        return cls(config.num_ugvs, params, config.camera, config.ugv, **kwargs)

    def reset(self) -> None:
        k = self.n * self.h
        self.mean = np.zeros((k, 3))
        self.cov = np.tile(np.eye(3), (k, 1, 1))
        self.logw = np.zeros((self.n, self.h))
        self.initialized = np.zeros(self.n, dtype=bool)
        self.uav.reset()

    def step(self, frame, uav_velocity_mps) -> LocalizationEstimate:
        """:meth:`update` from a :class:`~uavugv_env.sim.SensorFrame` (tags from
        :func:`tagged_detections`) and the UAV velocity (3,) in W."""
        feats, vis = tagged_detections(frame.detections, self.n)
        return self.update(
            feats,
            vis,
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
        visible,
        sonar_range_m: float,
        sonar_valid: bool,
        attitude_rpy,
        gyro_radps,
        odometry_increments,
        uav_velocity_mps,
    ) -> LocalizationEstimate:
        """Fold in one frame: identity-ordered ``features`` (N, 2) with ``visible`` (N,);
        the other arguments as in :meth:`RelativeLocalizer.update`."""
        n, h, b = self.n, self.h, self.b
        feats = np.asarray(features, dtype=float).reshape(n, 2)
        vis = np.asarray(visible, dtype=bool).reshape(n)
        odo = np.asarray(odometry_increments, dtype=float).reshape(n, 3)
        vel = np.asarray(uav_velocity_mps, dtype=float).reshape(3)
        uav = self.uav
        yaw_prev = uav.yaw
        first = not uav.initialized
        dpsi = uav.update(attitude_rpy, gyro_radps, sonar_range_m, sonar_valid, vel[2], self.dt)
        height, roll, pitch = uav.height_m, uav.roll, uav.pitch
        if not first and self.initialized.any():
            cy, sy = math.cos(yaw_prev), math.sin(yaw_prev)
            shift = np.array([cy * vel[0] + sy * vel[1], -sy * vel[0] + cy * vel[1]]) * self.dt
            self.mean, self.cov = ekf.predict(
                self.mean,
                self.cov,
                np.repeat(odo, h, axis=0),
                shift,
                dpsi,
                self._q_pos,
                self._q_heading,
                self._q_travel,
            )
        have_height = math.isfinite(height) and height > 0
        if have_height and vis.any():
            pts = back_project_yaw_frame(feats, height, roll, pitch)
            ok = vis & np.all(np.isfinite(pts), axis=1)
            pts = np.where(ok[:, None], pts, 0.0)
            rvar = ground_noise_var(
                feats, pts, height, self._feature_var, self._tilt_var, self._height_var
            )
            ident = np.repeat(np.arange(n), h)
            d2_all, log_g_all = ekf.innovation_stats(self.mean, self.cov, b, pts, rvar)
            rows = np.arange(n * h)
            d2 = d2_all[rows, ident].reshape(n, h)
            log_g = log_g_all[rows, ident].reshape(n, h)
            reinit = ok & (~self.initialized | (d2.min(axis=1) > self.reinit_chi2))
            upd = ok & ~reinit
            if upd.any():
                lw = np.where(upd[:, None], self.logw + log_g, self.logw)
                lw = lw - lw.max(axis=1, keepdims=True)
                self.logw = np.maximum(lw, -30.0)
                sel = np.repeat(upd, h)
                self.mean[sel], self.cov[sel] = ekf.update(
                    self.mean[sel], self.cov[sel], b, pts[ident[sel]], rvar[ident[sel]]
                )
            if reinit.any():
                for k in np.nonzero(reinit)[0].tolist():
                    heads = np.arange(h) * (2.0 * math.pi / h)
                    m, c = ekf.seed(
                        np.repeat(pts[k : k + 1], h, axis=0),
                        np.full(h, rvar[k]),
                        heads,
                        (math.pi / h) ** 2,
                        b,
                    )
                    self.mean[k * h : (k + 1) * h] = m
                    self.cov[k * h : (k + 1) * h] = c
                    self.logw[k] = 0.0
                self.initialized |= reinit
        best = np.argmax(self.logw, axis=1) + np.arange(n) * h
        mean = self.mean[best]
        pos = ekf.point_b(mean, b)
        cov = ekf.point_b_covariance(mean, self.cov[best], b)
        w = np.exp(self.logw - self.logw.max(axis=1, keepdims=True))
        conf = np.where(self.initialized, w.max(axis=1) / w.sum(axis=1), 0.0)
        pos[~self.initialized] = 0.0
        cov[~self.initialized] = np.diag([1e4, 1e4, np.pi**2])
        s_pred, in_view = predicted_view(pos, height, roll, pitch, self.camera)
        return LocalizationEstimate(
            position_m=pos,
            heading_rad=np.where(self.initialized, mean[:, 2], 0.0),
            covariance=cov,
            confidence=conf,
            assigned=self.initialized.copy(),
            detection_index=np.full(n, -1, dtype=np.int64),
            features=s_pred,
            in_view=in_view & self.initialized,
            uav_roll_rad=float(roll),
            uav_pitch_rad=float(pitch),
            uav_yaw_rad=float(uav.yaw),
            uav_height_m=float(height),
        )
