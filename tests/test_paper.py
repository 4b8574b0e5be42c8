"""The paper reproduction on a shortened timeline: every criterion holds.

The scenario flies the quadrotor (its default); the criteria's image errors are those of
the virtual level camera, and the real camera's are extra columns (uavugv_env.paper).
"""

import csv
import dataclasses
import json

import numpy as np
import pytest

from uavugv_env.paper import (
    COLUMN_DOC,
    COLUMNS,
    CRITERIA_CAMERA,
    evaluate,
    real_camera_report,
    run_paper,
    write_paper,
)
from uavugv_env.scenarios import SumOfSinesVelocities
from uavugv_env.scenarios.paper import PaperScenario
from uavugv_env.sim import CircleObstacle

# 10 s of random motion, then control; a faster team meets the obstacle at ~32 s.
SHORT = PaperScenario(
    duration_s=62.0,
    random_phase_s=10.0,
    nav_velocity_mps=(0.2, 0.0),
    obstacle=CircleObstacle(center=(6.5, 0.0), radius=0.45),
)


@pytest.fixture(scope="module")
def short_run():
    return run_paper(SHORT, "known_ids")


def test_the_paper_scenario_flies_the_quadrotor():
    assert PaperScenario().uav_model == "quadrotor" == SHORT.uav_model
    assert SHORT.sim_config().uav.model == "quadrotor"


ROBOTS_APART = (
    "no_ugv_contact_after_t0_plus_5s",
    "ugv_distance_over_2r_plus_5cm_after_t0_plus_5s",
    "ring_spread_at_end",
)


def test_shortened_run_meets_every_criterion(short_run):
    crit = evaluate(short_run)
    failed = {k: v for k, v in crit.items() if isinstance(v, dict) and not v["pass"]}
    assert not failed, failed
    assert crit["all_pass"]
    assert 30.0 < crit["obstacle_met_at_s"]["value"] < 40.0
    assert set(ROBOTS_APART) <= set(crit)
    assert crit["ugv_distance_over_2r_plus_5cm_after_t0_plus_5s"]["threshold"] == pytest.approx(
        2 * SHORT.sim_config().ugv.radius_m + 0.05
    )


def test_robots_kept_apart_and_spread_on_the_ring(short_run):
    """From t₀ + 5 s no UGV–UGV contact and every centre distance ≥ 2 r + 5 cm; the ring
    ends evenly spread (N = 4: every angular gap 90°, not two pairs)."""
    t = short_run["t_s"]
    after = t > SHORT.random_phase_s + 5.0
    assert short_run["ugv_contacts"][after].sum() == 0
    assert short_run["min_ugv_distance_m"][after].min() >= 2 * 0.15 + 0.05
    assert short_run["ring_min_gap_deg"][-30:].min() > 80.0
    # the formation's neighbours sit about R√2 apart at the end (the square of the ring)
    r = SHORT.formation_radius_m
    assert short_run["min_ugv_distance_m"][-1] == pytest.approx(r * np.sqrt(2), rel=0.1)


def test_robots_apart_criteria_can_fail(short_run):
    """A contact at t₀ + 6 s, a 0.32 m pass and a bunched end fail their criteria."""
    bad = dataclasses.replace(short_run, columns=dict(short_run.columns))
    t = bad["t_s"]
    i = int(np.argmin(np.abs(t - (SHORT.random_phase_s + 6.0))))
    contacts = bad["ugv_contacts"].copy()
    contacts[i] = 1
    dist = bad["min_ugv_distance_m"].copy()
    dist[i] = 0.32
    gaps = bad["ring_min_gap_deg"].copy()
    gaps[-60:] = 10.0
    bad.columns.update(ugv_contacts=contacts, min_ugv_distance_m=dist, ring_min_gap_deg=gaps)
    crit = evaluate(bad)
    assert crit["no_ugv_contact_after_t0_plus_5s"] == {"value": 1, "threshold": 0, "pass": False}
    assert crit["ugv_distance_over_2r_plus_5cm_after_t0_plus_5s"]["value"] == 0.32
    assert not crit["ugv_distance_over_2r_plus_5cm_after_t0_plus_5s"]["pass"]
    assert not crit["ring_spread_at_end"]["pass"] and not crit["all_pass"]
    # a contact during the random phase (the scenario's motion, no avoidance) is not judged
    early = dataclasses.replace(short_run, columns=dict(short_run.columns))
    c2 = early["ugv_contacts"].copy()
    c2[10] = 3
    early.columns["ugv_contacts"] = c2
    assert evaluate(early)["no_ugv_contact_after_t0_plus_5s"]["pass"]


def test_run_columns_and_phases(short_run):
    assert tuple(short_run.columns) == COLUMNS
    n = SHORT.steps
    assert all(len(v) == n for v in short_run.columns.values())
    phase = short_run["phase"]
    assert set(phase[: SHORT.random_steps]) == {"random"}
    assert set(phase[SHORT.random_steps :]) == {"control"}
    assert not short_run["obstacle_active"][: SHORT.random_steps].any()
    assert np.all(np.diff(short_run["t_s"]) > 0)


def test_level_and_real_camera_errors(short_run):
    """The criteria's level-camera errors and the real camera's are both recorded; the
    real camera tilts with the quadrotor, so its centroid error is the larger."""
    after = short_run["t_s"] > SHORT.random_phase_s + 20.0
    level, real = short_run["centroid_error_px"][after], short_run["centroid_error_real_px"][after]
    assert np.median(level) < 3.0
    assert np.median(real) > np.median(level)
    report = real_camera_report(short_run)
    assert report["camera"].startswith("real")
    assert report["centroid_error_px_median_after_t0_plus_20s"] == pytest.approx(np.median(real))
    assert report["level_centroid_error_px_median_after_t0_plus_20s"] == pytest.approx(
        np.median(level)
    )


def test_kinematic_uav_is_still_available_and_its_cameras_coincide():
    kin = dataclasses.replace(SHORT, uav_model="kinematic")
    run = run_paper(kin, "known_ids")
    crit = evaluate(run)
    assert crit["all_pass"], {k: v for k, v in crit.items() if isinstance(v, dict)}
    np.testing.assert_allclose(run["centroid_error_px"], run["centroid_error_real_px"], atol=1e-9)
    np.testing.assert_allclose(run["variance_error_px2"], run["variance_error_real_px2"], atol=1e-6)


def test_criteria_can_fail():
    """Without formation gain the formation never converges: the criterion says so."""
    weak = dataclasses.replace(SHORT, k_formation=0.01)
    crit = evaluate(run_paper(weak, "known_ids"))
    assert not crit["formation_under_10pct_by_50s"]["pass"] and not crit["all_pass"]


def test_write_paper_outputs(tmp_path):
    short = dataclasses.replace(SHORT, duration_s=20.0)
    summary = write_paper(tmp_path, short, gif=False)
    for name in ("fig4.png", "height.png", "known_ids.csv", "summary.json"):
        assert (tmp_path / name).stat().st_size > 0
    assert (tmp_path / "fig4.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with open(tmp_path / "known_ids.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == short.steps and tuple(rows[0]) == COLUMNS
    written = json.loads((tmp_path / "summary.json").read_text())
    assert written["known_ids"] == json.loads(json.dumps(summary["known_ids"]))
    assert written["criteria_camera"] == CRITERIA_CAMERA
    assert set(written["csv_columns"]) == set(COLUMNS) == set(COLUMN_DOC)
    assert "level camera" in written["csv_columns"]["centroid_error_px"]
    assert {"ugv_contacts", "min_ugv_distance_m"} <= set(rows[0])
    assert set(ROBOTS_APART) <= set(written["known_ids"])
    assert set(written["real_camera"]) == {"known_ids"}


def test_random_velocities_are_fixed_by_the_seed():
    a = SumOfSinesVelocities(4, np.random.default_rng([0, 2]))
    b = SumOfSinesVelocities(4, np.random.default_rng([0, 2]))
    t = np.linspace(0, 30, 50)
    np.testing.assert_array_equal([a(x) for x in t], [b(x) for x in t])
    speeds = np.linalg.norm([a(x) for x in np.linspace(0, 100, 3000)], axis=2)
    assert speeds.max() <= 0.15 + 1e-12
    assert np.all(a.max_excursion_m < 1.0)


@pytest.mark.parametrize(
    ("field", "value"), [("num_ugvs", 1), ("uav_model", "blimp"), ("random_phase_s", 1e4)]
)
def test_scenario_validation(field, value):
    with pytest.raises(ValueError, match=field):
        dataclasses.replace(PaperScenario(), **{field: value})


def test_shortened_run_with_reconstructed_identities_meets_every_criterion():
    """Fig. 5's case: the filter reconstructs the identities during the random motion and
    the controller runs on them; identities right at t₀ and ≥ 95 % of the control phase."""
    crit = evaluate(run_paper(SHORT, "estimated"))
    failed = {k: v for k, v in crit.items() if isinstance(v, dict) and not v["pass"]}
    assert not failed, failed
    assert {"ids_right_by_t0", "ids_right_95pct_of_control", *ROBOTS_APART} <= set(crit)


def test_scenario_localizer_settings():
    params = PaperScenario().localizer_params()
    assert params.evidence_time_s == 5.0 and params.branch_chi2 >= params.gate_chi2
    assert "localizer_params" in PaperScenario().env_kwargs("estimated")
    assert "localizer_params" not in PaperScenario().env_kwargs("known_ids")
