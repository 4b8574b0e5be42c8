"""benchmarks/soak.py on a tiny budget: every row runs, and the report shows no NaN and no
exception (the full 1e6-step figures are in the closing note of issue 15)."""

import importlib.util
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _soak():
    name = "_script_benchmarks_soak"
    spec = importlib.util.spec_from_file_location(name, ROOT / "benchmarks" / "soak.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


def test_soak_tiny_budget_reports_no_nan_and_no_exception(capsys):
    soak = _soak()
    results = soak.main(["--steps", "240", "--samples", "3"])
    out = capsys.readouterr().out
    assert [r.name for r in results] == list(soak.ROWS)
    assert sum(r.steps for r in results) >= 240
    for r in results:
        assert r.steps >= 1 and len(r.rss) == 3 and all(v > 0 for v in r.rss)
        assert (r.nan_obs, r.nan_reward, r.nan_state, r.exceptions) == (0, 0, 0, 0), r
    total = next(line for line in out.splitlines() if line.startswith("| **total**"))
    cells = [c.strip() for c in total.strip("|").split("|")]
    assert cells[3:7] == ["0", "0", "0", "0"]  # non-finite obs, rewards, state; exceptions
    assert "RSS over time" in out


def test_soak_budget_split_follows_the_weights():
    soak = _soak()
    split = soak.split_budget(1_000_000, list(soak.ROWS))
    assert abs(sum(split.values()) - 1_000_000) <= len(split)
    assert split["vector/kinematic"] == 300_000 and split["estimated/pymunk"] == 25_000
    assert soak.split_budget(3, ["image/kinematic", "known_ids/pymunk"]) == {
        "image/kinematic": 1,
        "known_ids/pymunk": 3,
    }
