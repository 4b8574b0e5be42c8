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


def _cli(argv, capsys) -> tuple[int, str]:
    """Exit status and stderr of ``uavugv argv`` run in-process."""
    try:
        code = main([str(a) for a in argv])
    except SystemExit as exc:
        code = exc.code
    return code, capsys.readouterr().err


@pytest.fixture
def no_runs(monkeypatch):
    """Make every long step fail loudly: the errors below must come before any of them."""

    def ran(*args, **kwargs):
        raise AssertionError("the long work started")

    import uavugv_env.demo
    import uavugv_env.paper
    import uavugv_env.rollout

    monkeypatch.setattr(uavugv_env.rollout, "rollout", ran)
    monkeypatch.setattr(uavugv_env.paper, "write_paper", ran)
    monkeypatch.setattr(uavugv_env.demo, "write_sensing_demo", ran)


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["rollout", "--episodes", "0"], "--episodes: 0"),
        (["rollout", "--episodes", "two"], "--episodes: 'two'"),
        (["rollout", "--max-cycles", "-5"], "--max-cycles: -5"),
        (["rollout", "--num-ugvs", "0"], "--num-ugvs: 0"),
        (["rollout", "--seed", "-1"], "--seed: -1"),
        (["rollout", "--detection-prob", "2"], "detection_prob=2.0 is outside the allowed range"),
        (["rollout", "--clutter-rate", "-1"], "clutter_rate=-1.0"),
        (["rollout", "--video", "run.avi"], "--video 'run.avi' must end in one of .mp4, .gif"),
        (["rollout", "--video", "{file}/run.gif"], "cannot be written"),
        (
            ["paper", "--duration", "0.5"],
            "duration_s=0.5 is outside the allowed range [1.0, 3600.0]",
        ),
        (["paper", "--duration", "inf"], "--duration: inf"),
        (["paper", "--out", "{file}/out"], "is not a writable folder"),
        (["demo", "--duration", "0"], "--duration: 0"),
        (["demo", "--out", "{file}/out"], "is not a writable folder"),
    ],
)
def test_user_errors_are_one_line_before_any_work(argv, needle, tmp_path, capsys, no_runs):
    file = tmp_path / "a_file"
    file.write_text("")
    argv = [a.replace("{file}", str(file)) for a in argv]
    code, err = _cli(argv, capsys)
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith(f"uavugv {argv[0]}: error: ") and needle in lines[0], lines[0]
    assert "Traceback" not in err
    assert file.read_text() == ""  # the probes never write into an existing file


def test_paper_short_duration_scales_the_random_phase(tmp_path, capsys, monkeypatch):
    """``--duration 10`` (shorter than the 30 s random phase) runs a 10 s scenario whose
    random phase keeps the paper's share (30 of 100 s), instead of a traceback."""
    import uavugv_env.paper

    seen = {}

    def fake_write_paper(out, scenario, **kwargs):
        seen["scenario"] = scenario
        return {}

    monkeypatch.setattr(uavugv_env.paper, "write_paper", fake_write_paper)
    code, err = _cli(["paper", "--duration", "10", "--out", tmp_path, "--no-gif"], capsys)
    assert code == 0, err
    sc = seen["scenario"]
    assert sc.duration_s == 10.0 and sc.random_phase_s == pytest.approx(3.0)
    # a duration longer than the phase keeps the paper's 30 s
    code, err = _cli(["paper", "--duration", "45", "--out", tmp_path, "--no-gif"], capsys)
    assert code == 0 and seen["scenario"].random_phase_s == 30.0


def test_summarize_refuses_no_episodes():
    from uavugv_env.rollout import EpisodeResult, summarize

    with pytest.raises(ValueError, match="at least one episode"):
        summarize([])
    with pytest.raises(ValueError, match="no steps"):
        summarize([EpisodeResult(seed=3)])
