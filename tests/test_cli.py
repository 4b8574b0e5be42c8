"""The `uavugv` command line: rollout prints a summary and writes a video."""

import subprocess
import sys

import pytest

from uavugv_env.cli import main


def test_rollout_prints_summary(capsys):
    assert (
        main(
            [
                "rollout",
                "--policy",
                "analytic",
                "--episodes",
                "2",
                "--max-cycles",
                "60",
                "--num-ugvs",
                "3",
            ]
        )
        == 0
    )
    out = capsys.readouterr().out
    assert "policy=analytic mode=known_ids num_ugvs=3" in out
    rows = dict(line.split() for line in out.splitlines()[1:] if len(line.split()) == 2)
    assert float(rows["episodes"]) == 2 and float(rows["length"]) == 60
    assert float(rows["all_in_view_frac"]) == 1.0


def test_rollout_random_anonymous_with_gif(tmp_path, capsys):
    pytest.importorskip("pygame")
    gif = tmp_path / "run.gif"
    assert (
        main(
            [
                "rollout",
                "--policy",
                "random",
                "--mode",
                "anonymous",
                "--episodes",
                "1",
                "--max-cycles",
                "20",
                "--video",
                str(gif),
            ]
        )
        == 0
    )
    assert gif.read_bytes()[:6] in (b"GIF87a", b"GIF89a")
    assert "video:" in capsys.readouterr().out


def test_console_script_entry_point_runs():
    res = subprocess.run(
        [
            sys.executable,
            "-m",
            "uavugv_env.cli",
            "rollout",
            "--episodes",
            "1",
            "--max-cycles",
            "10",
            "--policy",
            "analytic1",
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert res.returncode == 0, res.stderr
    assert "centroid_error_px" in res.stdout


def test_bad_choice_exits_with_usage():
    with pytest.raises(SystemExit) as exc:
        main(["rollout", "--mode", "pixels"])
    assert exc.value.code == 2
