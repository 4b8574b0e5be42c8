"""Parameters of the relative localization filter, with units and allowed ranges.

:class:`LocalizerParams` is frozen and validated in ``__post_init__``: a bad value raises
``ValueError`` naming the field, the value and the allowed range; an unknown keyword
raises ``TypeError`` (the dataclass constructor does). :meth:`LocalizerParams.from_sim_config`
derives the sensor-noise fields from a :class:`~uavugv_env.sim.config.SimConfig`, so the
filter's model matches the simulated sensors.

    >>> p = LocalizerParams()
    >>> p.detection_prob, p.evidence_time_s
    (0.95, 3.0)
    >>> LocalizerParams(detection_prob=1.5)
    Traceback (most recent call last):
    ...
    ValueError: detection_prob=1.5 is outside the allowed range (0.0, 0.999]
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..sim.config import SimConfig

__all__ = ["LocalizerParams"]


def _check(name: str, value: Any, low: float, high: float, *, low_open: bool = False) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name}={value!r} is not a number")
    v = float(value)
    lb = "(" if low_open else "["
    if not math.isfinite(v) or v < low or v > high or (low_open and v == low):
        raise ValueError(f"{name}={value!r} is outside the allowed range {lb}{low!r}, {high!r}]")


def _check_int(name: str, value: Any, low: int, high: int) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"{name}={value!r} must be an integer in [{low}, {high}]")
    _check(name, value, low, high)


@dataclass(frozen=True)
class LocalizerParams:
    """Model and tuning of :class:`~uavugv_env.localization.RelativeLocalizer`.

    Measurement model:
        detection_prob: p_D, probability (per frame) that a UGV inside the image is
            detected. Kept below 1 so that a miss never has zero likelihood.
        clutter_rate: κ, expected number of false detections per frame (Poisson, uniform
            over the image footprint).
        pixel_noise_var_px2: variance of the detector's pixel noise on each axis (px²).
        focal_px: focal length (px) that converts pixel noise into feature noise.
        attitude_noise_var_deg2: variance of the IMU's attitude noise per angle (deg²).
        height_noise_std_m: standard deviation of the sonar height (noise and
            quantization together, m).

    UAV state (the UAV's own estimator):
        attitude_filter_gain: gain α ∈ (0, 1] of the complementary attitude filter
            (gyro prediction corrected by α times the IMU error each frame; 1 = raw IMU).
        height_filter_gain: gain of the complementary height filter (known vertical
            velocity corrected by the sonar; 1 = raw sonar).
        uav_velocity_noise_std_mps: standard deviation of the error of the UAV velocity
            given to the filter, per component (m/s).
        gyro_noise_std_radps: standard deviation of the gyro noise (rad/s).

    UGV motion model:
        encoder_noise_std_rad: standard deviation of each wheel-angle increment (rad per
            frame), as in :class:`~uavugv_env.sim.config.SensorConfig`.
        slip_std_mps: position random-walk intensity that covers what odometry cannot
            see (contacts, lateral pushes), m/√s.
        heading_slip_std_radps: heading random-walk intensity, rad/√s.
        contact_margin_m: two identities whose reported axle positions are closer than
            ``2 · radius + contact_margin_m`` are taken to be in contact (they may push
            each other, which their odometry cannot see).
        contact_slip_std_mps: extra position random-walk intensity (m/√s) of the reported
            hypothesis of an identity in contact or lost (``lost_track_misses``), for the
            frames of the contact (0: off).
        contact_heading_slip_std_radps: extra heading random-walk intensity (rad/√s) in
            contact, likewise.
        lost_track_misses: the reported hypothesis of an identity with this many
            consecutive misses in view, within ``2 · radius + lost_track_margin_m`` of
            another identity's, gets the contact slip too (its robot was likely pushed or
            blocked and the estimate fell behind; p_D 0.9 misses two frames in a row 1 %
            of the time). Far from the others a lost track keeps the tight model, so a
            wrong lead drifts off and the evidence corrects it.
        lost_track_margin_m: see ``lost_track_misses`` (m).

    Hypotheses, evidence and assignment:
        hypotheses_per_ugv: slots per identity (``None``:
            ``seed_headings · (N + min(⌈2κ⌉, clutter_slots) + 2)``).
        clutter_slots: cap on the slots (per heading) reserved for clutter seeds. The
            cost of a frame is about (slots × N) × (detections): with the cap it grows
            linearly with κ instead of quadratically (a dense clutter then competes for
            a fixed number of slots; seeds replace only hypotheses with negative
            evidence, so the established ones survive).
        seed_headings: headings H seeded per unexplained detection (evenly spaced, random
            offset).
        evidence_time_s: time constant τ of the exponential forgetting of the evidence
            (log-likelihood ratio) of each hypothesis; the sliding window of evidence.
        gate_chi2: Mahalanobis² gate (2 degrees of freedom) for associating a detection.
        branch_chi2: an association beyond this Mahalanobis² is doubtful: the hypothesis
            is split into an updated and a coasting (missed) branch (≥ ``gate_chi2``
            disables branching).
        confirm_frames: frames a new hypothesis stays tentative.
        tentative_misses: consecutive in-view misses that prune a tentative hypothesis.
        max_misses: consecutive in-view misses after which a confirmed hypothesis is pruned.
        min_score: hypotheses whose evidence falls below this (nats) are pruned.
        merge_heading_rad: two hypotheses of one identity on the same detection with
            headings closer than this are duplicates; the weaker is dropped.
        same_target_radius_m: hypotheses not associated with a detection this frame are
            taken to be the same target when their points B are closer than this (m).
    """

    detection_prob: float = 0.95
    clutter_rate: float = 1.0
    pixel_noise_var_px2: float = 10.0
    focal_px: float = 272.94
    attitude_noise_var_deg2: float = 5.0
    height_noise_std_m: float = 0.013
    attitude_filter_gain: float = 0.05
    height_filter_gain: float = 0.2
    uav_velocity_noise_std_mps: float = 0.0
    gyro_noise_std_radps: float = 0.005
    encoder_noise_std_rad: float = 0.005
    slip_std_mps: float = 0.02
    heading_slip_std_radps: float = 0.03
    contact_margin_m: float = 0.0
    contact_slip_std_mps: float = 0.05
    contact_heading_slip_std_radps: float = 0.0
    lost_track_misses: int = 2
    lost_track_margin_m: float = 0.6
    hypotheses_per_ugv: int | None = None
    clutter_slots: int = 8
    seed_headings: int = 8
    evidence_time_s: float = 3.0
    gate_chi2: float = 16.0
    branch_chi2: float = 4.0
    confirm_frames: int = 5
    tentative_misses: int = 2
    max_misses: int = 10
    min_score: float = -30.0
    merge_heading_rad: float = 0.3
    same_target_radius_m: float = 0.08

    def __post_init__(self) -> None:
        _check("detection_prob", self.detection_prob, 0.0, 0.999, low_open=True)
        _check("clutter_rate", self.clutter_rate, 0.0, 1000.0)
        _check("pixel_noise_var_px2", self.pixel_noise_var_px2, 0.0, 1e4)
        _check("focal_px", self.focal_px, 0.0, 1e6, low_open=True)
        _check("attitude_noise_var_deg2", self.attitude_noise_var_deg2, 0.0, 1e3)
        _check("height_noise_std_m", self.height_noise_std_m, 0.0, 10.0)
        _check("attitude_filter_gain", self.attitude_filter_gain, 0.0, 1.0, low_open=True)
        _check("height_filter_gain", self.height_filter_gain, 0.0, 1.0, low_open=True)
        _check("uav_velocity_noise_std_mps", self.uav_velocity_noise_std_mps, 0.0, 100.0)
        _check("gyro_noise_std_radps", self.gyro_noise_std_radps, 0.0, 100.0)
        _check("encoder_noise_std_rad", self.encoder_noise_std_rad, 0.0, 100.0)
        _check("slip_std_mps", self.slip_std_mps, 0.0, 100.0, low_open=True)
        _check("heading_slip_std_radps", self.heading_slip_std_radps, 0.0, 100.0, low_open=True)
        _check("contact_margin_m", self.contact_margin_m, 0.0, 10.0)
        _check("contact_slip_std_mps", self.contact_slip_std_mps, 0.0, 100.0)
        _check("contact_heading_slip_std_radps", self.contact_heading_slip_std_radps, 0.0, 100.0)
        _check_int("lost_track_misses", self.lost_track_misses, 1, 100_000)
        _check("lost_track_margin_m", self.lost_track_margin_m, 0.0, 10.0)
        if self.hypotheses_per_ugv is not None:
            _check_int("hypotheses_per_ugv", self.hypotheses_per_ugv, 1, 100_000)
        _check_int("seed_headings", self.seed_headings, 1, 360)
        _check_int("clutter_slots", self.clutter_slots, 0, 100_000)
        _check("evidence_time_s", self.evidence_time_s, 0.0, 1e6, low_open=True)
        _check("gate_chi2", self.gate_chi2, 0.0, 1e4, low_open=True)
        _check("branch_chi2", self.branch_chi2, 0.0, 1e4)
        _check_int("confirm_frames", self.confirm_frames, 0, 100_000)
        _check_int("tentative_misses", self.tentative_misses, 1, 100_000)
        _check_int("max_misses", self.max_misses, 1, 100_000)
        _check("min_score", self.min_score, -1e9, 0.0)
        _check("merge_heading_rad", self.merge_heading_rad, 0.0, math.pi)
        _check("same_target_radius_m", self.same_target_radius_m, 0.0, 10.0)

    @property
    def pixel_noise_std_px(self) -> float:
        return math.sqrt(self.pixel_noise_var_px2)

    @property
    def attitude_noise_std_rad(self) -> float:
        return math.radians(math.sqrt(self.attitude_noise_var_deg2))

    @property
    def filtered_attitude_std_rad(self) -> float:
        """Steady-state error of the complementary attitude filter per angle (rad).

        The filter is ``e ← (1 - α) e + α n`` for white IMU noise n of std σ, so its
        error has variance ``σ² α / (2 - α)``.
        """
        a = self.attitude_filter_gain
        return self.attitude_noise_std_rad * math.sqrt(a / (2.0 - a))

    @property
    def filtered_height_std_m(self) -> float:
        """Steady-state error of the complementary height filter (m), as above."""
        a = self.height_filter_gain
        return self.height_noise_std_m * math.sqrt(a / (2.0 - a))

    def slots(self, num_ugvs: int) -> int:
        """Hypothesis slots per identity for N UGVs."""
        _check("contact_margin_m", self.contact_margin_m, 0.0, 10.0)
        _check("contact_slip_std_mps", self.contact_slip_std_mps, 0.0, 100.0)
        _check("contact_heading_slip_std_radps", self.contact_heading_slip_std_radps, 0.0, 100.0)
        if self.hypotheses_per_ugv is not None:
            return int(self.hypotheses_per_ugv)
        clutter = min(math.ceil(2.0 * self.clutter_rate), self.clutter_slots)
        return self.seed_headings * (int(num_ugvs) + clutter + 2)

    @classmethod
    def from_sim_config(cls, config: SimConfig, **overrides: Any) -> LocalizerParams:
        """Parameters whose sensor model matches a simulator configuration.

        p_D is capped at 0.98 and κ floored at 0.5 so that the model never calls a miss
        or a false positive impossible. Keyword ``overrides`` replace any field.
        """
        cam, sen = config.camera, config.sensors
        q = sen.sonar_quantum_m
        values: dict[str, Any] = dict(
            detection_prob=min(float(cam.detection_prob), 0.98) if cam.detection_prob > 0 else 0.5,
            clutter_rate=max(float(cam.clutter_rate), 0.5),
            pixel_noise_var_px2=float(cam.pixel_noise_var_px2),
            focal_px=float(cam.focal_px),
            attitude_noise_var_deg2=float(sen.imu_attitude_noise_var_deg2),
            height_noise_std_m=math.sqrt(sen.sonar_noise_std_m**2 + q * q / 12.0),
            gyro_noise_std_radps=float(sen.gyro_noise_std_radps),
            encoder_noise_std_rad=float(sen.encoder_noise_std_rad),
        )
        values.update(overrides)
        return cls(**values)
