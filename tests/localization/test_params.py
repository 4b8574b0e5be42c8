"""LocalizerParams validation (uavugv_env.localization.params)."""

from __future__ import annotations

import dataclasses

import pytest

from uavugv_env.localization import LocalizerParams
from uavugv_env.sim.config import SimConfig


def test_defaults_are_valid_and_frozen():
    p = LocalizerParams()
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.detection_prob = 0.5  # type: ignore[misc]
    assert p.slots(4) == p.seed_headings * (4 + 2 + 2)
    assert LocalizerParams(hypotheses_per_ugv=10).slots(4) == 10
    assert 0 < p.filtered_attitude_std_rad < p.attitude_noise_std_rad


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("detection_prob", 0.0),
        ("detection_prob", 1.0),
        ("clutter_rate", -1.0),
        ("attitude_filter_gain", 0.0),
        ("slip_std_mps", 0.0),
        ("evidence_time_s", float("nan")),
        ("gate_chi2", -1.0),
        ("seed_headings", 0),
        ("seed_headings", 2.5),
        ("hypotheses_per_ugv", 0),
        ("min_score", 1.0),
        ("max_misses", True),
    ],
)
def test_invalid_values_name_the_field_value_and_range(field, value):
    with pytest.raises(ValueError, match=field) as info:
        LocalizerParams(**{field: value})
    assert repr(value) in str(info.value)


def test_unknown_keyword_is_a_type_error():
    with pytest.raises(TypeError):
        LocalizerParams(detection_probability=0.9)  # type: ignore[call-arg]


def test_from_sim_config_follows_the_sensors():
    cfg = SimConfig()
    cam = dataclasses.replace(cfg.camera, detection_prob=0.8, clutter_rate=2.0)
    p = LocalizerParams.from_sim_config(dataclasses.replace(cfg, camera=cam), gate_chi2=9.0)
    assert (p.detection_prob, p.clutter_rate, p.gate_chi2) == (0.8, 2.0, 9.0)
    assert p.pixel_noise_var_px2 == cfg.camera.pixel_noise_var_px2
    assert p.attitude_noise_var_deg2 == cfg.sensors.imu_attitude_noise_var_deg2
    perfect = LocalizerParams.from_sim_config(cfg)
    assert perfect.detection_prob == 0.98 and perfect.clutter_rate == 0.5  # never certain
