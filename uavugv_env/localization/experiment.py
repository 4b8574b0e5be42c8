"""Seeded localization experiments on the real simulator: random UGV motion under the UAV.

:func:`run_random_motion` builds a :class:`~uavugv_env.sim.Simulator`, places N UGVs inside
the camera footprint, drives them with
:class:`~uavugv_env.scenarios.SmoothRandomVelocities` (pulled towards the point below the
UAV's start), moves the UAV along a scripted path, and feeds every
:class:`~uavugv_env.sim.SensorFrame` to a :class:`RelativeLocalizer` (anonymous detections)
and optionally to a :class:`KnownIdentityEstimator` (tagged). It records ground truth and
estimates in frame Y and the filter's compute time; :func:`summarize` turns a run into the
metrics of :mod:`.metrics`.

Random streams: one ``np.random.SeedSequence(seed)`` is split into independent generators
for the simulator, the placement and motion, the filter, and the UAV-velocity noise, so a
seed fixes the run bit for bit and changing the filter does not change the world.

UAV paths (``uav_path``, from ``uav_path_start_s`` on; hover before): ``"hover"``;
``"circle"`` (radius ``uav_path_radius_m``, period ``uav_path_period_s``, yaw rate
``uav_yaw_rate_radps``); ``"excursion"`` (out along +x by ``2 · uav_path_radius_m`` and
back in one period, then hover, so robots leave the view and re-enter it).
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..scenarios import SmoothRandomVelocities, sample_poses_in_polygon
from ..sim import PinholeCamera, SimConfig, Simulator
from ..sim.geometry import camera_rotation, wrap_angle
from .filter import LocalizationEstimate, RelativeLocalizer
from .geometry import heading_to_yaw_frame, to_yaw_frame
from .metrics import (
    identity_accuracy,
    identity_switches,
    matched_identity,
    ospa,
    position_rmse,
    time_to_lock,
)
from .params import LocalizerParams
from .tagged import KnownIdentityEstimator

__all__ = ["RandomMotionScenario", "RunResult", "run_random_motion", "summarize"]

_PATHS = ("hover", "circle", "excursion")


@dataclass(frozen=True)
class RandomMotionScenario:
    """One localization experiment (units in the names).

    Attributes:
        num_ugvs: N.
        height_m: UAV height.
        duration_s: simulated time.
        detection_prob, clutter_rate, pixel_noise_var_px2: the camera's detector.
        imu_attitude_noise_var_deg2: IMU attitude noise (deg²).
        speed_std_mps, time_constant_s, max_speed_mps, k_home: the UGVs' random motion.
        placement_margin_m: the UGVs start this far inside the footprint.
        uav_path, uav_path_radius_m, uav_path_period_s, uav_yaw_rate_radps: the UAV path,
            which starts at ``uav_path_start_s`` (hover before).
        uav_velocity_noise_std_mps: noise added to the UAV velocity the filter is given.
    """

    num_ugvs: int = 4
    height_m: float = 4.0
    duration_s: float = 30.0
    detection_prob: float = 1.0
    clutter_rate: float = 0.0
    pixel_noise_var_px2: float = 10.0
    imu_attitude_noise_var_deg2: float = 5.0
    speed_std_mps: float = 0.25
    time_constant_s: float = 2.0
    max_speed_mps: float = 0.5
    k_home: float = 0.3
    placement_margin_m: float = 0.4
    uav_path: str = "hover"
    uav_path_radius_m: float = 0.0
    uav_path_period_s: float = 20.0
    uav_path_start_s: float = 0.0
    uav_yaw_rate_radps: float = 0.0
    uav_velocity_noise_std_mps: float = 0.0

    def __post_init__(self) -> None:
        if self.uav_path not in _PATHS:
            raise ValueError(f"uav_path={self.uav_path!r} is not one of {_PATHS}")
        for name in ("height_m", "duration_s", "uav_path_period_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name}={v!r} must be finite and > 0")

    def sim_config(self) -> SimConfig:
        base = SimConfig()
        cam = dataclasses.replace(
            base.camera,
            detection_prob=self.detection_prob,
            clutter_rate=self.clutter_rate,
            pixel_noise_var_px2=self.pixel_noise_var_px2,
        )
        sensors = dataclasses.replace(
            base.sensors, imu_attitude_noise_var_deg2=self.imu_attitude_noise_var_deg2
        )
        return dataclasses.replace(base, num_ugvs=self.num_ugvs, camera=cam, sensors=sensors)

    def uav_command(self, t: float) -> tuple[np.ndarray, float]:
        """UAV velocity (3,) in W and yaw rate at time t."""
        r, period = self.uav_path_radius_m, self.uav_path_period_s
        w = 2.0 * math.pi / period
        t = t - self.uav_path_start_s
        if t < 0.0 or (self.uav_path == "excursion" and t >= period):
            return np.zeros(3), (self.uav_yaw_rate_radps if t >= 0.0 else 0.0)
        if self.uav_path == "circle":
            v = np.array([-r * w * math.sin(w * t), r * w * math.cos(w * t), 0.0])
        elif self.uav_path == "excursion":
            v = np.array([r * w * math.sin(w * t), 0.0, 0.0])
        else:
            v = np.zeros(3)
        return v, self.uav_yaw_rate_radps


@dataclass
class RunResult:
    """Ground truth and estimates of one run, in frame Y, per frame (T frames).

    Attributes:
        times_s: (T,).
        truth_xy, truth_heading: (T, N, 2) true points B and (T, N) headings.
        truth_in_view: (T, N) whether each UGV's B is inside the image.
        est_xy, est_heading, confidence, assigned: the filter's (T, N, ...) outputs.
        tagged_xy, tagged_heading: the known-identity estimator's, if it ran.
        n_detections: (T,) number of detections (clutter included).
        detection_source: (T, N) ground-truth source of the detection the filter gave
            identity k (-1 clutter), -2 where it gave none.
        filter_time_s: wall time spent in the filter's update calls.
        sim_time_s: simulated time.
    """

    times_s: np.ndarray
    truth_xy: np.ndarray
    truth_heading: np.ndarray
    truth_in_view: np.ndarray
    est_xy: np.ndarray
    est_heading: np.ndarray
    confidence: np.ndarray
    assigned: np.ndarray
    n_detections: np.ndarray
    detection_source: np.ndarray
    filter_time_s: float
    sim_time_s: float
    tagged_xy: np.ndarray | None = None
    tagged_heading: np.ndarray | None = None


def _truth(sim: Simulator):
    pos, yaw = sim.uav.position, float(sim.uav.attitude[2])
    g = sim.ground
    xy = to_yaw_frame(g.point_positions, pos, yaw)
    th = heading_to_yaw_frame(g.poses[:, 2], yaw)
    _, _, vis = sim.true_features()
    return xy, th, vis


def run_random_motion(
    scenario: RandomMotionScenario,
    seed: int,
    params: LocalizerParams | None = None,
    tagged: bool = False,
    perturb: Callable[[int, Simulator, RelativeLocalizer], None] | None = None,
) -> RunResult:
    """Run one seeded experiment (module docstring).

    Args:
        scenario: the experiment.
        seed: fixes every random stream.
        params: filter parameters; default :meth:`LocalizerParams.from_sim_config`.
        tagged: also run the known-identity estimator.
        perturb: called as ``perturb(frame_index, sim, localizer)`` before each filter
            update (e.g. to force a wrong lock with ``localizer.permute_identities``).
    """
    cfg = scenario.sim_config()
    ss = np.random.SeedSequence(seed)
    rng_sim, rng_world, rng_filter, rng_vel = (np.random.default_rng(s) for s in ss.spawn(4))
    sim = Simulator(cfg)
    cam_pos = np.array([0.0, 0.0, scenario.height_m])
    footprint = PinholeCamera(cfg.camera).footprint(cam_pos, camera_rotation(0.0, 0.0, 0.0))
    poses = sample_poses_in_polygon(
        rng_world, cfg.num_ugvs, footprint, cfg.ugv.radius_m, margin_m=scenario.placement_margin_m
    )
    # The placement is of the points B; turn it into axle poses.
    poses[:, :2] -= cfg.ugv.offset_b_m * np.stack([np.cos(poses[:, 2]), np.sin(poses[:, 2])], 1)
    sim.reset(rng_sim, cam_pos, 0.0, poses)
    motion = SmoothRandomVelocities(
        cfg.num_ugvs,
        speed_std_mps=scenario.speed_std_mps,
        time_constant_s=scenario.time_constant_s,
        max_speed_mps=scenario.max_speed_mps,
        k_home=scenario.k_home,
        home=(0.0, 0.0),
    )
    motion.reset(rng_world)
    params = params if params is not None else LocalizerParams.from_sim_config(cfg)
    loc = RelativeLocalizer.from_sim_config(cfg, rng_filter, params=params)
    known = KnownIdentityEstimator.from_sim_config(cfg, params=params) if tagged else None
    steps = int(round(scenario.duration_s / sim.dt))
    n = cfg.num_ugvs
    out = {
        "times": np.empty(steps),
        "txy": np.empty((steps, n, 2)),
        "th": np.empty((steps, n)),
        "vis": np.empty((steps, n), dtype=bool),
        "exy": np.empty((steps, n, 2)),
        "eh": np.empty((steps, n)),
        "conf": np.empty((steps, n)),
        "asg": np.empty((steps, n), dtype=bool),
        "ndet": np.empty(steps, dtype=np.int64),
        "src": np.empty((steps, n), dtype=np.int64),
    }
    kxy = np.empty((steps, n, 2)) if tagged else None
    kh = np.empty((steps, n)) if tagged else None
    spent = 0.0
    vel_noise = scenario.uav_velocity_noise_std_mps
    for i in range(steps):
        v_cmd, yaw_rate = scenario.uav_command(sim.time_s)
        u = motion(sim.ground.point_positions, sim.dt, rng_world)
        sim.step(v_cmd, yaw_rate, u)
        frame = sim.sense()
        v_meas = sim.uav.velocity
        if vel_noise > 0:
            v_meas = v_meas + rng_vel.standard_normal(3) * vel_noise
        if perturb is not None:
            perturb(i, sim, loc)
        t0 = time.perf_counter()
        est: LocalizationEstimate = loc.step(frame, v_meas)
        spent += time.perf_counter() - t0
        if known is not None:
            k_est = known.step(frame, v_meas)
            kxy[i] = k_est.position_m
            kh[i] = k_est.heading_rad
        xy, th, vis = _truth(sim)
        out["times"][i] = sim.time_s
        out["txy"][i], out["th"][i], out["vis"][i] = xy, th, vis
        out["exy"][i], out["eh"][i] = est.position_m, est.heading_rad
        out["conf"][i], out["asg"][i] = est.confidence, est.assigned
        out["ndet"][i] = len(frame.detections)
        src = frame.detections.source
        di = est.detection_index
        out["src"][i] = np.where(di >= 0, src[np.maximum(di, 0)] if src.size else -2, -2)
    return RunResult(
        times_s=out["times"],
        truth_xy=out["txy"],
        truth_heading=out["th"],
        truth_in_view=out["vis"],
        est_xy=out["exy"],
        est_heading=out["eh"],
        confidence=out["conf"],
        assigned=out["asg"],
        n_detections=out["ndet"],
        detection_source=out["src"],
        filter_time_s=spent,
        sim_time_s=steps * sim.dt,
        tagged_xy=kxy,
        tagged_heading=kh,
    )


def summarize(
    run: RunResult,
    ospa_cutoff_m: float = 0.5,
    ospa_order: float = 2.0,
    method: str = "assignment",
    gate_m: float | None = 0.3,
    dwell_s: float = 2.0,
) -> dict:
    """Metrics of a run; identities are judged by ``method`` and ``gate_m`` (see
    :func:`.metrics.matched_identity`).

    Keys: ``time_to_lock_s`` (first time all identities are right for ``dwell_s``
    seconds, ``inf`` if never), ``time_to_lasting_lock_s`` (first time after which they
    stay right to the end), ``accuracy`` (whole run), ``accuracy_after_lock`` (from
    ``time_to_lock_s`` on), ``rmse_m`` and ``heading_rmse_rad`` after the lock (UGVs in
    view), ``ospa_m`` (mean over the frames after the lock, estimates of the UGVs in view
    against their true points B, cutoff ``ospa_cutoff_m``, order ``ospa_order``),
    ``switches_total`` (changes of matched identity over the run),
    ``detection_accuracy_after_lock`` (fraction of the detections the filter gave an
    identity that really came from that UGV), ``realtime_factor`` (simulated time /
    filter time) and ``filter_ms_per_frame``; with the tagged estimator also
    ``tagged_rmse_m`` and ``tagged_heading_rmse_rad`` over the same frames.
    """
    matched = matched_identity(run.est_xy, run.truth_xy, method, gate_m)
    correct = matched == np.arange(matched.shape[1])[None, :]
    t_lock = time_to_lock(run.times_s, correct, dwell_s)
    after = run.times_s >= t_lock
    vis = run.truth_in_view & after[:, None]
    herr = wrap_angle(run.est_heading - run.truth_heading)
    o = [
        ospa(
            run.est_xy[i][run.truth_in_view[i]],
            run.truth_xy[i][run.truth_in_view[i]],
            ospa_cutoff_m,
            ospa_order,
        )
        for i in np.nonzero(after)[0]
    ]
    frames = run.times_s.size
    res = {
        "time_to_lock_s": t_lock,
        "time_to_lasting_lock_s": time_to_lock(run.times_s, correct),
        "accuracy": identity_accuracy(correct),
        "accuracy_after_lock": identity_accuracy(correct[after]) if after.any() else float("nan"),
        "rmse_m": position_rmse(run.est_xy, run.truth_xy, vis),
        "heading_rmse_rad": float(np.sqrt(np.mean(herr[vis] ** 2))) if vis.any() else float("nan"),
        "ospa_m": float(np.mean(o)) if o else float("nan"),
        "switches_total": identity_switches(matched),
        "detection_accuracy_after_lock": identity_accuracy(
            run.detection_source[after] == np.arange(matched.shape[1])[None, :],
            run.detection_source[after] >= -1,
        ),
        "realtime_factor": run.sim_time_s / max(run.filter_time_s, 1e-12),
        "filter_ms_per_frame": 1e3 * run.filter_time_s / max(frames, 1),
    }
    if run.tagged_xy is not None:  # over the same frames as the filter's errors
        res["tagged_rmse_m"] = position_rmse(run.tagged_xy, run.truth_xy, vis)
        th = wrap_angle(run.tagged_heading - run.truth_heading)
        res["tagged_heading_rmse_rad"] = (
            float(np.sqrt(np.mean(th[vis] ** 2))) if vis.any() else float("nan")
        )
    return res
