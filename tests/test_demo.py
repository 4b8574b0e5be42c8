"""The sensing demo and the ``uavugv demo`` command (uavugv_env.demo, uavugv_env.cli)."""

from __future__ import annotations

import csv
import math

import numpy as np
import pytest

pytest.importorskip("matplotlib")

from uavugv_env import cli  # noqa: E402
from uavugv_env.demo import run_sensing_demo, write_sensing_demo  # noqa: E402

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(autouse=True)
def _agg_backend(monkeypatch):
    monkeypatch.setenv("MPLBACKEND", "Agg")


def _check_png(path) -> None:
    data = path.read_bytes()
    assert len(data) > 1000
    assert data[:8] == PNG_SIGNATURE


def test_write_sensing_demo(tmp_path):
    paths = write_sensing_demo(tmp_path, duration_s=2.0)
    assert set(paths) == {"trajectory", "camera_view", "csv"}
    for key in ("trajectory", "camera_view"):
        assert paths[key].parent == tmp_path
        _check_png(paths[key])
    with open(paths["csv"], newline="") as fh:
        rows = list(csv.reader(fh))
    head, body = rows[0], rows[1:]
    assert head[0] == "t_s"
    for col in ("ugv_0_x_m", "ugv_3_theta_rad", "ugv_0_odo_x_m", "sonar_range_m", "uav_z_m"):
        assert col in head
    assert len(body) == 60  # 2 s at 30 Hz
    values = np.array(body, dtype=float)
    assert values.shape == (60, len(head))
    assert np.all(np.isfinite(values))
    col = {name: i for i, name in enumerate(head)}
    np.testing.assert_allclose(values[:, col["t_s"]], np.arange(1, 61) / 30.0, atol=1e-4)
    # the UAV hovers at 4 m; the sonar sees it (2.56 cm grid + 1 cm noise)
    np.testing.assert_allclose(values[:, col["uav_z_m"]], 4.0, atol=1e-5)
    np.testing.assert_allclose(values[:, col["sonar_range_m"]], 4.0, atol=0.06)
    # the UGVs move, and odometry follows them closely over 2 s
    xy = values[:, [col["ugv_0_x_m"], col["ugv_0_y_m"]]]
    assert np.linalg.norm(xy[-1] - xy[0]) > 0.01
    odo = values[:, [col["ugv_0_odo_x_m"], col["ugv_0_odo_y_m"]]]
    assert np.abs(odo - xy).max() < 0.05


def test_run_sensing_demo_record():
    rec = run_sensing_demo(duration_s=1.0, num_ugvs=3, seed=2)
    assert rec.t_s.shape == (30,)
    assert rec.ugv_poses.shape == rec.odometry_poses.shape == (30, 3, 3)
    assert rec.uav_position.shape == (30, 3)
    assert len(rec.detections) == 30
    assert rec.footprint.shape == (4, 2)
    assert np.all(rec.ugvs_in_fov <= 3)
    # all robots start inside the (shrunk) camera footprint, so they are seen
    assert rec.ugvs_in_fov[0] == 3
    assert all(d.shape[1] == 2 for d in rec.detections)
    # deterministic per seed
    rec2 = run_sensing_demo(duration_s=1.0, num_ugvs=3, seed=2)
    np.testing.assert_array_equal(rec.ugv_poses, rec2.ugv_poses)
    np.testing.assert_array_equal(rec.sonar_range_m, rec2.sonar_range_m)
    assert math.isfinite(float(rec.sonar_range_m.sum()))


def test_cli_demo(tmp_path, capsys):
    out = tmp_path / "demo"
    assert cli.main(["demo", "--out", str(out), "--duration", "1"]) == 0
    _check_png(out / "trajectory.png")
    _check_png(out / "camera_view.png")
    with open(out / "timeseries.csv", newline="") as fh:
        assert len(list(csv.reader(fh))) == 1 + 30
    assert "trajectory" in capsys.readouterr().out


def test_cli_requires_a_command():
    with pytest.raises(SystemExit):
        cli.main([])
