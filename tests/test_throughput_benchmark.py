"""The throughput benchmark's measurements run (tiny budgets; the figures are its job)."""

import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def bench():
    spec = importlib.util.spec_from_file_location(
        "throughput", ROOT / "benchmarks" / "throughput.py"
    )
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.parametrize("backend", ["pymunk", "kinematic"])
def test_vector_and_single_rows_measure_positive_rates(bench, backend):
    rate, mb, _ = bench._vector(4, backend, 0.05)
    assert rate > 0 and mb > 0
    rate, _ = bench._single("gym", 4, backend, 0.05)
    assert rate > 0


def test_pymunk_cost_ratio_is_above_one(bench):
    """The vector env does the bare pymunk steps and more, so the ratio exceeds 1."""
    ratio, _ = bench._pymunk_cost(2, 0.05)
    assert ratio > 1.0


def test_ppo_row_trains(bench):
    pytest.importorskip("stable_baselines3")
    rate, _, warm, cpu = bench._ppo("batched", 2, "kinematic", 256)
    assert warm > 0 and cpu > 0
    assert rate > 0


def test_vector_rows_of_every_mode_report_warm_up(bench):
    rate, mb, warm = bench._vector(2, "kinematic", 0.05, "anonymous")
    assert rate > 0 and mb > 0 and warm > 0
    rate, _, warm = bench._vector(2, "kinematic", 0.05, "estimated", "sync")
    assert rate > 0 and warm > 0


def test_mpe_module_name_v4_then_v3(bench, monkeypatch):
    """mpe2 1.2.0 renamed simple_spread_v3 to simple_spread_v4: both are found."""
    import types

    found = {"mpe2.simple_spread_v3"}
    monkeypatch.setattr(
        bench.importlib.util, "find_spec", lambda name: object() if name in found else None
    )
    monkeypatch.setattr(
        bench.importlib, "import_module", lambda name: types.SimpleNamespace(n=name)
    )
    module, name = bench.mpe_spread()
    assert name == "simple_spread_v3" and module.n == "mpe2.simple_spread_v3"
    found.add("mpe2.simple_spread_v4")
    assert bench.mpe_spread()[1] == "simple_spread_v4"
    found.clear()
    assert bench.mpe_spread() == (None, None)


def test_vmas_row_measures(bench):
    pytest.importorskip("vmas")
    rate, mb, warm = bench._vmas(4, 0.05)
    assert rate > 0 and mb > 0 and warm > 0


def test_fast_trainer_row_trains(bench):
    rate, mb, warm, cpu = bench._fast("mappo", 4, "kinematic", 64, "anonymous", 8, 16, 1)
    assert rate > 0 and cpu > 0 and warm > 0 and mb > 0


def test_table_has_every_mode_size_and_trainer_row(bench, monkeypatch, capsys):
    """The table from fixed measurements: every mode at every B, the unbatched modes
    marked above the sync limit, the VMAS ratio of the same B, the training rows."""
    rates = {"_mpe": 1000.0, "_vmas": 2000.0, "_single": 3000.0, "_vector": 4000.0}

    def fake(fn, *args):
        name = fn.__name__
        if name in ("_ppo", "_fast"):
            return (5000.0, 10.0, 0.5, 9000.0)
        if name == "_pymunk_cost":
            return (1.5, 10.0)
        if name == "_interleaved":  # mpe2, parallel kinematic / pymunk, gym, vector B=1
            return (1000.0, 11000.0, 4000.0, 20000.0, 17000.0)
        if name in ("_mpe", "_single"):
            return (rates[name], 10.0)
        return (rates[name], 10.0, 0.25)

    monkeypatch.setattr(bench, "_measure", fake)
    monkeypatch.setattr(bench.os, "cpu_count", lambda: 2)
    monkeypatch.setattr(bench.os, "sched_getaffinity", lambda pid: {0, 1}, raising=False)
    monkeypatch.setattr(bench, "mpe_spread", lambda: (object(), "simple_spread_v4"))
    find_spec = bench.importlib.util.find_spec  # VMAS "installed" (the rows are faked)
    monkeypatch.setattr(
        bench.importlib.util,
        "find_spec",
        lambda name, *a: object() if name == "vmas" else find_spec(name, *a),
    )
    bench.main(["--seconds", "0.01"])
    out = capsys.readouterr().out
    lines = out.splitlines()
    for mode in ("known_ids", "anonymous"):
        for b in (1, 64, 1024, 4096):
            for backend in ("pymunk", "kinematic"):
                row = (
                    f"| vector env | B={b}, N=4 | {backend} | {mode} | 4,000 | 4.00 | 2.00 | 0.25 |"
                )
                assert any(line.startswith(row) for line in lines), row
    for mode, sizes in (("estimated", (1, 64, 256)), ("image", (1, 64, 256, 1024))):
        for b in sizes:  # every mode batched, up to its heaviest size
            for backend in ("pymunk", "kinematic"):
                row = f"| vector env | B={b}, N=4 | {backend} | {mode} |"
                assert any(line.startswith(row) for line in lines), row
    assert "not batched" not in out
    assert "| mpe2 simple_spread_v4 (parallel) |" in out
    for b in (1, 64, 1024, 4096):
        assert f"| VMAS simple_spread (CPU, 2 threads) | B={b}, N=4 |" in out
        assert f"| VMAS simple_spread (CPU, 1 thread) | B={b}, N=4 |" in out
    for name in (
        "SB3 PPO, dummy VecEnv",
        "SB3 PPO, batched VecEnv",
        "train_fast.py PPO",
        "train_fast.py IPPO",
        "train_fast.py MAPPO",
    ):
        assert f"| {name} |" in out, name
    assert "| train_fast.py PPO | 1024 envs, anonymous, 32 steps × 4 epochs, batch 1024 |" in out
    for b in (1024, 4096):  # the kernels on threads = cores, next to VMAS on as many
        row = f"| vector env (2 threads) | B={b}, N=4 | kinematic | anonymous | 4,000 |"
        assert any(line.startswith(row) for line in lines), row
    assert (
        "| vector env B=4096 kinematic anonymous ≥ 1.5× VMAS (B=4096), both on 2 threads "
        "| 2.00× | True |" in out
    )
    assert "| (same, both on 1 thread) | 2.00× | True |" in out
    assert "load average" in out
    # --targets-only: the target rows alone
    bench.main(["--seconds", "0.01", "--targets-only"])
    out = capsys.readouterr().out
    rows = [line for line in out.splitlines() if line.startswith("| vector env")]
    assert len([r for r in rows if r.startswith("| vector env |")]) == 4  # B=1, 4096, 256 x2
    assert "| vector env estimated B=256 (kinematic) ≥ 10k | 4,000 | False |" in out
    assert "SB3 PPO" not in out and "B=64" not in out
    # the single envs' targets also from the interleaved measurement
    assert "| parallel kinematic | 11,000 | 11.00 |" in out
    assert "| vector B=1 | 17,000 | 17.00 |" in out
    assert (
        "| single parallel env (kinematic), N=4 ≥ 10× mpe2 (interleaved) | 11.00× | True |" in out
    )
    assert "| single parallel env (pymunk), N=4 ≥ 5× mpe2 (interleaved) | 4.00× | False |" in out
    assert (
        "| vector env B=1 within 10 % of the single gym env (kinematic, interleaved) | 0.85× "
        "| False |" in out
    )
    # --repeats: every round's ratio, and their median, min and max
    calls = iter(range(1000))
    rates["_single"] = 3000.0

    def varying(fn, *args):  # the single envs' rate changes from round to round
        if fn.__name__ == "_single":
            return (1000.0 * (8 + next(calls) % 5), 10.0)
        return fake(fn, *args)

    monkeypatch.setattr(bench, "_measure", varying)
    bench.main(["--seconds", "0.01", "--targets-only", "--repeats", "3"])
    out = capsys.readouterr().out
    assert "3 rounds" in out
    summary = [
        line
        for line in out.splitlines()
        if line.startswith("| single parallel env (kin") and "interleaved" not in line
    ]
    # the per-round table's line, then the summary's: three rounds, median between min and max
    assert len(summary) == 2
    cells = summary[1].split(" | ")
    values = [float(v.rstrip("×")) for v in cells[1].split(", ")]
    assert len(values) == 3
    assert min(values) <= float(cells[2].rstrip("×")) <= max(values)
    with pytest.raises(SystemExit):
        bench.main(["--repeats", "2"])  # only with --targets-only
