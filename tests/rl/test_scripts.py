"""Every baselines script runs end to end on a tiny budget, resumes, and evaluates."""

from __future__ import annotations

import csv
import importlib.util
import json
import math

import pytest
from _rl_helpers import ROOT, TINY_PPO, run_script
from hypothesis import given
from hypothesis import strategies as st

from uavugv_env.envs import UavUgvParallelEnv
from uavugv_env.rl.checkpoints import load_checkpoint
from uavugv_env.rl.evaluation import run_episodes


def rows(path):
    with open(path) as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def ppo_run(tmp_path_factory):
    """A tiny anonymous-mode PPO run with the set extractor (shared by several tests)."""
    out = tmp_path_factory.mktemp("ppo_anonymous_set")
    run_script(
        "train_ppo.py",
        "--observation-mode",
        "anonymous",
        "--extractor",
        "set",
        "--total-timesteps",
        128,
        "--eval-every",
        64,
        "--out",
        out,
        *TINY_PPO,
    )
    return out


def test_train_ppo_writes_checkpoints_logs_and_curves(ppo_run):
    for tag in ("best", "last"):
        assert (ppo_run / tag / "policy.safetensors").exists()
        assert not list((ppo_run / tag).glob("*.zip"))  # no pickles written
        assert json.loads((ppo_run / tag / "run.json").read_text())["extractor"] == "set"
    assert [int(r["timesteps"]) for r in rows(ppo_run / "eval.csv")] == [64, 128]
    assert any((ppo_run / "tb").rglob("events.out.tfevents.*"))
    assert "train_ppo.py" in (ppo_run / "COMMAND.txt").read_text()


@pytest.mark.slow
def test_train_ppo_resumes_and_evaluation_is_reproducible(ppo_run, tmp_path):
    run_script(
        "train_ppo.py",
        "--resume",
        ppo_run / "last",
        "--total-timesteps",
        192,
        "--eval-every",
        64,
        "--out",
        ppo_run,
        *TINY_PPO,
    )
    steps = [int(r["timesteps"]) for r in rows(ppo_run / "eval.csv")]
    assert steps == [64, 128, 192]
    # evaluate.py in a subprocess and the same evaluation in-process agree seed by seed.
    out = tmp_path / "eval.json"
    run_script(
        "evaluate.py",
        "--checkpoint",
        ppo_run / "last",
        "--episodes",
        2,
        "--max-cycles",
        30,
        "--seed",
        7,
        "--json",
        out,
    )
    script = json.loads(out.read_text())["episodes"]
    make_policy, env_kwargs, _ = load_checkpoint(ppo_run / "last", {"max_cycles": 30})
    env = UavUgvParallelEnv(**env_kwargs)
    here = run_episodes(env, make_policy(env), [7, 8])
    for a, b in zip(script, here, strict=True):
        a.pop("decision_time_ms"), b.values.pop("decision_time_ms")
        assert a["seed"] == b.seed
        assert {k: a[k] for k in b.values} == pytest.approx(b.values, rel=1e-9)


def test_train_ppo_image_mode(tmp_path):
    run_script(
        "train_ppo.py",
        "--observation-mode",
        "image",
        "--num-ugvs",
        2,
        "--total-timesteps",
        64,
        "--eval-every",
        64,
        "--eval-episodes",
        1,
        "--out",
        tmp_path,
        *TINY_PPO,
    )
    assert (tmp_path / "last" / "policy.safetensors").exists()


def test_train_ppo_on_the_batched_vector_env(tmp_path):
    """--vec-env batched trains on one batched env (kinematic ground) and evaluates."""
    run_script(
        "train_ppo.py",
        "--vec-env",
        "batched",
        "--ground-backend",
        "kinematic",
        "--n-envs",
        8,
        "--num-ugvs",
        2,
        "--total-timesteps",
        256,
        "--eval-every",
        128,
        "--eval-episodes",
        1,
        "--max-cycles",
        40,
        "--n-steps",
        16,
        "--batch-size",
        64,
        "--n-epochs",
        1,
        "--no-progress",
        "--out",
        tmp_path,
    )
    run = json.loads((tmp_path / "last" / "run.json").read_text())
    assert run["env_kwargs"]["ground_backend"] == "kinematic"
    assert [int(r["timesteps"]) for r in rows(tmp_path / "eval.csv")] == [128, 256]


def test_train_sac(tmp_path):
    run_script(
        "train_ppo.py",
        "--algo",
        "sac",
        "--num-ugvs",
        2,
        "--total-timesteps",
        96,
        "--learning-starts",
        32,
        "--batch-size",
        32,
        "--eval-every",
        1000,
        "--n-envs",
        1,
        "--eval-episodes",
        1,
        "--max-cycles",
        40,
        "--no-progress",
        "--out",
        tmp_path,
    )
    assert json.loads((tmp_path / "last" / "run.json").read_text())["algo"] == "sac"
    run_script(
        "evaluate.py", "--checkpoint", tmp_path / "last", "--episodes", 1, "--max-cycles", 20
    )


@pytest.mark.slow
def test_train_shared_with_analytic_uav(tmp_path):
    run_script(
        "train_shared.py",
        "--num-ugvs",
        2,
        "--total-timesteps",
        128,
        "--n-envs",
        1,
        "--n-steps",
        32,
        "--batch-size",
        64,
        "--n-epochs",
        1,
        "--eval-every",
        64,
        "--eval-episodes",
        2,
        "--max-cycles",
        40,
        "--no-progress",
        "--out",
        tmp_path,
    )
    assert (tmp_path / "best" / "ugv.safetensors").exists()
    assert not (tmp_path / "best" / "uav.safetensors").exists()
    proc = run_script(
        "evaluate.py", "--checkpoint", tmp_path / "best", "--episodes", 1, "--max-cycles", 20
    )
    assert "all_in_view_frac" in proc.stdout


@pytest.mark.slow
def test_train_shared_alternating_ppo_uav_and_resume(tmp_path):
    common = [
        "--n-envs",
        "1",
        "--n-steps",
        "16",
        "--batch-size",
        "32",
        "--n-epochs",
        "1",
        "--eval-episodes",
        "1",
        "--no-progress",
        "--out",
        tmp_path,
    ]
    run_script(
        "train_shared.py",
        "--uav",
        "ppo",
        "--observation-mode",
        "anonymous",
        "--extractor",
        "set",
        "--agent-id",
        "--num-ugvs",
        2,
        "--max-cycles",
        30,
        "--phase-steps",
        32,
        "--total-timesteps",
        96,
        "--eval-every",
        64,
        *common,
    )
    run = json.loads((tmp_path / "last" / "run.json").read_text())
    assert (run["uav"], run["agent_id"], run["extractor"]) == ("ppo", True, "set")
    assert (tmp_path / "last" / "uav.safetensors").exists()
    assert (tmp_path / "last" / "uav.resume.pt").exists()
    run_script(
        "train_shared.py",
        "--resume",
        tmp_path / "last",
        "--total-timesteps",
        160,
        "--eval-every",
        64,
        *common,
    )
    assert int(rows(tmp_path / "eval.csv")[-1]["timesteps"]) >= 160
    run_script(
        "evaluate.py", "--checkpoint", tmp_path / "last", "--episodes", 1, "--max-cycles", 20
    )


@pytest.mark.slow
def test_train_rllib_one_iteration_resume_and_evaluate(tmp_path):
    common = [
        "--train-batch-size",
        100,
        "--minibatch-size",
        50,
        "--num-epochs",
        1,
        "--eval-episodes",
        1,
        "--num-cpus",
        2,
        "--no-progress",
        "--out",
        tmp_path,
    ]
    run_script(
        "train_rllib.py",
        "--observation-mode",
        "anonymous",
        "--num-ugvs",
        2,
        "--max-cycles",
        30,
        "--total-timesteps",
        100,
        *common,
        timeout=300,
    )
    assert (tmp_path / "last" / "rllib_checkpoint.json").exists()
    assert json.loads((tmp_path / "last" / "run.json").read_text())["env_steps"] == 100
    run_script(
        "train_rllib.py",
        "--resume",
        tmp_path / "last",
        "--trust-pickle",
        "--total-timesteps",
        200,
        *common,
        timeout=300,
    )
    assert [int(r["timesteps"]) for r in rows(tmp_path / "eval.csv")] == [100, 200]
    # RLlib checkpoints are pickles (class_and_ctor_args.pkl): evaluating needs the flag.
    proc = run_script(
        "evaluate.py", "--checkpoint", tmp_path / "best", "--episodes", 1, "--trust-pickle"
    )
    assert "episode_return" in proc.stdout


def test_evaluate_reference_policy(tmp_path):
    out = tmp_path / "r.json"
    run_script(
        "evaluate.py",
        "--policy",
        "analytic1",
        "--observation-mode",
        "anonymous",
        "--episodes",
        2,
        "--max-cycles",
        20,
        "--json",
        out,
    )
    summary = json.loads(out.read_text())["summary"]
    m, lo, hi = summary["all_in_view_frac"]
    assert lo <= m <= hi


def test_benchmark_on_tiny_checkpoints(ppo_run, tmp_path):
    ckpts = tmp_path / "checkpoints"
    ckpts.mkdir()
    (ckpts / "ppo_anonymous_set").symlink_to(ppo_run, target_is_directory=True)
    spec = importlib.util.spec_from_file_location(
        "learned_vs_analytic", ROOT / "benchmarks" / "learned_vs_analytic.py"
    )
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    out = tmp_path / "bench"
    result = bench.main(
        ["--seeds", "2", "--max-cycles", "20", "--checkpoints", str(ckpts), "--out", str(out)]
    )
    names = [r["policy"] for r in result]
    assert "ppo_anonymous_set" in names and "analytic1 (known_ids)" in names
    table = (out / "table.md").read_text()
    assert "ppo_known_ids: no checkpoint" in table
    for f in ("table.csv", "error_curves.png", "training_curves.png"):
        assert (out / f).stat().st_size > 0


@pytest.mark.parametrize(
    "script", ["train_ppo.py", "train_shared.py", "train_rllib.py", "evaluate.py"]
)
def test_help_lists_every_field_with_its_docstring(script):
    proc = run_script(script, "--help", timeout=60)
    assert "--total-timesteps" in proc.stdout or "--episodes" in proc.stdout
    assert "--torch-threads" in proc.stdout and "intra-op" in proc.stdout


def _load_script(path):
    """Import a script file as a module (registered, as dataclasses need)."""
    import sys

    name = f"_script_{path.parent.name}_{path.stem}"
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["--policy", "zero", "--episodes", "0"], "--episodes 0 is not allowed"),
        (["--policy", "zero", "--episodes", "x"], "argument --episodes: invalid int value"),
        (["--policy", "zero", "--torch-threads", "0"], "--torch-threads 0"),
        (["--policy", "zero", "--max-cycles", "0"], "--max-cycles 0"),
        (["--policy", "zero", "--seed", "-4"], "--seed -4"),
        (["--policy", "dance"], "--policy 'dance' is not one of"),
        ([], "exactly one of --checkpoint PATH or --policy NAME"),
        (["--policy", "zero", "--json", "{file}/r.json"], "--json"),
        (["--policy", "zero", "--observation-mode", "pixels"], "observation_mode='pixels'"),
    ],
)
def test_evaluate_user_errors_are_one_line_before_any_episode(
    argv, needle, tmp_path, capsys, monkeypatch
):
    """Before: ``--episodes 0`` raised IndexError after the setup, an unwritable ``--json``
    failed after every episode had run."""
    import uavugv_env.rl.evaluation

    def ran(*args, **kwargs):
        raise AssertionError("episodes started")

    monkeypatch.setattr(uavugv_env.rl.evaluation, "run_episodes", ran)
    monkeypatch.setattr("sys.argv", ["evaluate.py"])  # argparse's prog, as when run
    file = tmp_path / "a_file"
    file.write_text("")
    evaluate = _load_script(ROOT / "baselines" / "evaluate.py")
    with pytest.raises(SystemExit) as exc:
        evaluate.main([a.replace("{file}", str(file)) for a in argv])
    assert exc.value.code == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("evaluate.py: error: ") and needle in lines[0]


@pytest.mark.parametrize(
    ("script", "argv", "needle"),
    [
        ("controller.py", ["--repeats", "0"], "--repeats: 0"),
        ("localization.py", ["--pd", "1.5"], "--pd: 1.5"),
        ("localization.py", ["--jobs", "0"], "--jobs: 0"),
        ("throughput.py", ["--seconds", "-1"], "--seconds: -1"),
        ("learned_vs_analytic.py", ["--seeds", "0"], "--seeds: 0"),
        ("soak.py", ["--steps", "0"], "--steps: 0"),
    ],
)
def test_benchmark_argument_errors_are_one_line(script, argv, needle, capsys):
    module = _load_script(ROOT / "benchmarks" / script)
    with pytest.raises(SystemExit) as exc:
        module.main(argv)
    assert exc.value.code == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"{script}: error: ") and needle in lines[0]


def _fake_runs(tmp_path):
    """Paths the training scripts' error tests refer to: a file, runs of each kind
    without the files a resume needs, a folder without run.json."""
    file = tmp_path / "a_file"
    file.write_text("")
    env = {"num_ugvs": 2, "observation_mode": "known_ids", "max_cycles": 40}
    for kind, extra in (("rllib", None), ("sb3", None), ("shared", None), ("sb3", "zip")):
        d = tmp_path / (kind + ("_zip" if extra else ""))
        d.mkdir()
        (d / "run.json").write_text(json.dumps({"kind": kind, "env_kwargs": env}))
        if extra:
            (d / "model.zip").write_bytes(b"")
    (tmp_path / "empty").mkdir()
    # an RLlib checkpoint's layout (a crafted one would carry code in its pickles)
    ckpt = tmp_path / "rllib_ckpt"
    (ckpt / "learner_group").mkdir(parents=True)
    (ckpt / "run.json").write_text(json.dumps({"kind": "rllib", "env_kwargs": env}))
    # train_fast runs: a run folder whose last/ lacks trainer.pt, one with another algo.
    fast = {
        "kind": "fast",
        "algo": "ppo",
        "env_kwargs": {"num_ugvs": 2, "observation_mode": "anonymous", "max_cycles": 40},
        "network": dict.fromkeys(("d_uav", "d_ugv", "d_state", "hidden"), 1)
        | {"log_std_init": -1.6, "norm_obs": True},
        "global_step": 0,
        "updates": 0,
    }
    for name, run in (("fast", fast), ("fast_algo", fast | {"algo": "sac"})):
        (tmp_path / name / "last").mkdir(parents=True)
        (tmp_path / name / "last" / "run.json").write_text(json.dumps(run))
        (tmp_path / name / "last" / "policy.safetensors").write_bytes(b"")
    return {"file": str(file), "tmp": str(tmp_path)}


_TRAIN_ERRORS = [
    # (script, argv, needle); {file} is an existing file, {tmp} the test's folder.
    ("train_ppo.py", ["--total-timesteps", "0"], "--total-timesteps 0 is not allowed"),
    ("train_ppo.py", ["--total-timesteps", "-5"], "--total-timesteps -5 is not allowed"),
    ("train_ppo.py", ["--n-envs", "0"], "--n-envs 0 is not allowed"),
    ("train_ppo.py", ["--learning-rate", "0"], "--learning-rate 0.0 is not allowed"),
    ("train_ppo.py", ["--learning-rate", "nan"], "--learning-rate nan is not allowed"),
    ("train_ppo.py", ["--learning-rate=-1e-3"], "--learning-rate -0.001 is not allowed"),
    ("train_ppo.py", ["--gamma", "1.5"], "--gamma 1.5 is not allowed: must be a finite"),
    ("train_ppo.py", ["--batch-size", "1"], "--batch-size 1 is not allowed"),
    ("train_ppo.py", ["--n-steps", "1", "--n-envs", "1"], "--n-steps times --n-envs"),
    ("train_ppo.py", ["--algo", "dqn"], "--algo 'dqn' is not one of ppo, sac"),
    ("train_ppo.py", ["--out", "{file}"], "--out"),
    ("train_ppo.py", ["--out", "{file}/sub"], "is not a writable folder"),
    ("train_ppo.py", ["--resume", "{tmp}/none"], "does not exist"),
    ("train_ppo.py", ["--resume", "{tmp}/empty"], "has no run.json"),
    ("train_ppo.py", ["--resume", "{tmp}/rllib"], "a 'rllib' run, not one of train_ppo.py"),
    ("train_ppo.py", ["--resume", "{tmp}/sb3"], "neither networks in run.json nor a model.zip"),
    ("train_ppo.py", ["--resume", "{tmp}/sb3_zip"], "add --trust-pickle"),
    ("train_ppo.py", ["--num-ugvs", "0"], "num_ugvs"),
    ("train_ppo.py", ["--observation-mode", "pixels"], "observation_mode='pixels'"),
    ("train_ppo.py", ["--observation-mode", "image", "--extractor", "set"], "Box observation"),
    ("train_ppo.py", ["--ground-backend", "box2d"], "ground_backend"),
    ("train_ppo.py", ["--extractor", "set"], "the set extractor needs 'detections'"),
    ("train_shared.py", ["--total-timesteps", "0"], "--total-timesteps 0 is not allowed"),
    ("train_shared.py", ["--n-envs", "0"], "--n-envs 0 is not allowed"),
    ("train_shared.py", ["--phase-steps", "0"], "--phase-steps 0 is not allowed"),
    ("train_shared.py", ["--learning-rate", "inf"], "--learning-rate inf is not allowed"),
    ("train_shared.py", ["--uav", "drone"], "--uav 'drone' is not one of"),
    ("train_shared.py", ["--out", "{file}"], "is not a writable folder"),
    ("train_shared.py", ["--resume", "{tmp}/none"], "does not exist"),
    ("train_shared.py", ["--resume", "{tmp}/sb3"], "a 'sb3' run, not one of train_shared.py"),
    ("train_shared.py", ["--resume", "{tmp}/shared"], "no safetensors networks"),
    ("train_shared.py", ["--observation-mode", "image"], "the analytic UAV needs detections"),
    ("train_shared.py", ["--max-cycles", "0"], "max_cycles"),
    ("train_shared.py", ["--extractor", "set"], "the set extractor needs 'detections'"),
    ("train_rllib.py", ["--total-timesteps", "0"], "--total-timesteps 0 is not allowed"),
    ("train_rllib.py", ["--learning-rate", "0"], "--learning-rate 0.0 is not allowed"),
    ("train_rllib.py", ["--num-env-runners", "-1"], "--num-env-runners -1 is not allowed"),
    ("train_rllib.py", ["--train-batch-size", "0"], "--train-batch-size 0 is not allowed"),
    ("train_rllib.py", ["--out", "{file}"], "is not a writable folder"),
    ("train_rllib.py", ["--resume", "{tmp}/empty"], "has no run.json"),
    ("train_rllib.py", ["--resume", "{tmp}/shared"], "a 'shared' run, not one of"),
    ("train_rllib.py", ["--resume", "{tmp}/rllib"], "not an RLlib checkpoint"),
    ("train_rllib.py", ["--resume", "{tmp}/rllib_ckpt"], "is a pickle, which runs any code"),
    ("train_rllib.py", ["--observation-mode", "image"], "not image"),
    ("train_rllib.py", ["--num-ugvs", "-1"], "num_ugvs"),
    ("train_fast.py", ["--num-envs", "0"], "--num-envs 0 is not allowed"),
    ("train_fast.py", ["--num-steps", "0"], "--num-steps 0 is not allowed"),
    ("train_fast.py", ["--total-timesteps", "0"], "--total-timesteps 0 is not allowed"),
    ("train_fast.py", ["--seed", "-1"], "--seed -1 is not allowed"),
    ("train_fast.py", ["--learning-rate", "nan"], "--learning-rate nan is not allowed"),
    ("train_fast.py", ["--learning-rate", "0"], "--learning-rate 0.0 is not allowed"),
    ("train_fast.py", ["--gamma", "1.5"], "--gamma 1.5 is not allowed: must be a finite"),
    ("train_fast.py", ["--gae-lambda=-0.1"], "--gae-lambda -0.1 is not allowed"),
    ("train_fast.py", ["--clip-coef", "0"], "--clip-coef 0.0 is not allowed"),
    ("train_fast.py", ["--clip-coef", "2"], "--clip-coef 2.0 is not allowed"),
    ("train_fast.py", ["--num-minibatches", "0"], "--num-minibatches 0 is not allowed"),
    ("train_fast.py", ["--update-epochs", "0"], "--update-epochs 0 is not allowed"),
    ("train_fast.py", ["--ent-coef=-1"], "--ent-coef -1.0 is not allowed"),
    ("train_fast.py", ["--vf-coef", "inf"], "--vf-coef inf is not allowed"),
    ("train_fast.py", ["--max-grad-norm", "0"], "--max-grad-norm 0.0 is not allowed"),
    ("train_fast.py", ["--hidden", "0"], "--hidden 0 is not allowed"),
    ("train_fast.py", ["--log-std-init", "nan"], "--log-std-init nan is not allowed"),
    ("train_fast.py", ["--eval-every=-1"], "--eval-every -1 is not allowed"),
    ("train_fast.py", ["--eval-episodes", "0"], "--eval-episodes 0 is not allowed"),
    ("train_fast.py", ["--eval-seed=-1"], "--eval-seed -1 is not allowed"),
    ("train_fast.py", ["--max-minutes=-1"], "--max-minutes -1.0 is not allowed"),
    ("train_fast.py", ["--torch-threads", "0"], "--torch-threads 0 is not allowed"),
    ("train_fast.py", ["--num-envs", "2", "--num-steps", "4"], "2 × --num-minibatches"),
    ("train_fast.py", ["--algo", "foo"], "--algo 'foo' is not one of ppo, ippo, mappo"),
    ("train_fast.py", ["--observation-mode", "image"], "--observation-mode 'image' is not"),
    ("train_fast.py", ["--ground-backend", "box2d"], "ground_backend"),
    ("train_fast.py", ["--num-ugvs", "0"], "num_ugvs"),
    ("train_fast.py", ["--max-cycles", "0"], "max_cycles"),
    ("train_fast.py", ["--out", "/proc/x"], "--out '/proc/x' is not a writable folder"),
    ("train_fast.py", ["--out", "{file}/sub"], "is not a writable folder"),
    ("train_fast.py", ["--resume", "{tmp}/none"], "does not exist"),
    ("train_fast.py", ["--resume", "{tmp}/empty"], "has no run.json"),
    ("train_fast.py", ["--resume", "{tmp}/sb3"], "a 'sb3' run, not one of train_fast.py"),
    ("train_fast.py", ["--resume", "{tmp}/fast_algo"], "algo 'sac' in run.json is not"),
    ("train_fast.py", ["--resume", "{tmp}/fast"], "no trainer.pt in"),
    ("train_fast.py", ["--network", "deepsets"], "--network 'deepsets' is not one of mlp, set"),
    ("train_fast.py", ["--network", "set", "--algo", "mappo"], "--network set is for --algo ppo"),
    (
        "train_fast.py",
        ["--network", "set", "--observation-mode", "known_ids"],
        "--network set needs the detection slots of the observation",
    ),
]


@pytest.mark.parametrize(("script", "argv", "needle"), _TRAIN_ERRORS)
def test_training_user_errors_are_one_line_before_any_work(
    script, argv, needle, tmp_path, capsys, monkeypatch
):
    """Before: a traceback (or a bare message with status 1), often after the output
    folder, the Ray cluster or the training envs had been set up. ``record_command`` is
    the first step of every run and the env's reset the first step of any rollout; both
    fail the test if reached."""
    import uavugv_env.dataclass_cli
    from uavugv_env.envs import UavUgvParallelEnv

    def ran(*args, **kwargs):
        raise AssertionError("the run started")

    from uavugv_env.envs.vector import UavUgvVectorEnv

    monkeypatch.setattr(uavugv_env.dataclass_cli, "record_command", ran)
    monkeypatch.setattr(UavUgvParallelEnv, "reset", ran)
    monkeypatch.setattr(UavUgvVectorEnv, "reset", ran)
    monkeypatch.setattr(UavUgvVectorEnv, "step", ran)
    monkeypatch.setattr("sys.argv", [script])
    paths = _fake_runs(tmp_path)
    module = _load_script(ROOT / "baselines" / script)
    if hasattr(module, "train"):  # train_fast: the training loop itself
        monkeypatch.setattr(module, "train", ran)
    argv = [a.format(**paths) for a in argv]
    out = [] if "--out" in argv else ["--out", str(tmp_path / "out")]
    with pytest.raises(SystemExit) as exc:
        module.main([*argv, *out, "--no-progress"])
    assert exc.value.code == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1, lines
    assert lines[0].startswith(f"{script}: error: ") and needle in lines[0], lines[0]
    assert not (tmp_path / "out").exists()  # nothing written before the refusal


def test_train_rllib_without_ray_is_one_line(tmp_path, capsys, monkeypatch):
    import uavugv_env.dataclass_cli

    def ran(*args, **kwargs):
        raise AssertionError("the run started")

    monkeypatch.setattr(uavugv_env.dataclass_cli, "record_command", ran)
    monkeypatch.setitem(__import__("sys").modules, "ray", None)  # as if not installed
    module = _load_script(ROOT / "baselines" / "train_rllib.py")
    with pytest.raises(SystemExit) as exc:
        module.main(["--out", str(tmp_path / "out")])
    assert exc.value.code == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert lines == [
        "train_rllib.py: error: 'ray' is needed but not installed; "
        "install it with: pip install 'uavugv-env[rllib]'"
    ]


@pytest.mark.parametrize(
    "script", ["train_ppo.py", "train_shared.py", "train_rllib.py", "train_fast.py"]
)
def test_training_checks_accept_the_defaults(script, tmp_path, monkeypatch):
    """The checks refuse only what cannot run: the defaults (and a fresh --out) pass,
    with the env settings the run will use."""
    monkeypatch.setattr("sys.argv", [script])
    module = _load_script(ROOT / "baselines" / script)
    args = module.parse_args(["--out", str(tmp_path / "new" / "out")])
    result = module.check_args(args)
    env_kwargs = result if script in ("train_rllib.py", "train_fast.py") else result[1]
    mode = "anonymous" if script == "train_fast.py" else "known_ids"
    assert env_kwargs["num_ugvs"] == 4 and env_kwargs["observation_mode"] == mode
    assert (tmp_path / "new" / "out").is_dir()


def test_train_fast_without_torch_is_one_line(tmp_path):
    """The script imports torch at the top: a missing one is refused before that import
    (as if not installed: ``sys.modules['torch'] = None``), one line naming the extra."""
    import subprocess
    import sys

    code = (
        "import runpy, sys; sys.modules['torch'] = None; "
        f"sys.argv = ['train_fast.py', '--out', {str(tmp_path / 'out')!r}]; "
        f"runpy.run_path({str(ROOT / 'baselines' / 'train_fast.py')!r}, run_name='__main__')"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.returncode == 2, done.stderr
    assert done.stderr.strip().splitlines() == [
        "train_fast.py: error: 'torch' is needed but not installed; "
        "install it with: pip install 'uavugv-env[rl]'"
    ]
    assert not (tmp_path / "out").exists()


def test_train_fast_without_tensorboard_is_one_line(tmp_path, capsys, monkeypatch):
    import uavugv_env.dataclass_cli

    def ran(*args, **kwargs):
        raise AssertionError("the run started")

    monkeypatch.setattr(uavugv_env.dataclass_cli, "record_command", ran)
    module = _load_script(ROOT / "baselines" / "train_fast.py")
    monkeypatch.setattr(module, "train", ran)
    monkeypatch.setitem(__import__("sys").modules, "tensorboard", None)  # not installed
    with pytest.raises(SystemExit) as exc:
        module.main(["--out", str(tmp_path / "out")])
    assert exc.value.code == 2
    assert capsys.readouterr().err.strip().splitlines() == [
        "train_fast.py: error: 'tensorboard' is needed but not installed; "
        "install it with: pip install 'uavugv-env[rl]'"
    ]
    assert not (tmp_path / "out").exists()


@given(
    value=st.one_of(st.integers(-10, 10), st.floats(allow_nan=True, allow_infinity=True)),
    low=st.one_of(st.none(), st.integers(-5, 5)),
    high=st.one_of(st.none(), st.integers(-5, 5)),
    strict=st.booleans(),
)
def test_check_number_accepts_exactly_the_finite_values_in_bounds(value, low, high, strict):
    from uavugv_env.cli import UsageError, check_number

    inside = math.isfinite(value) and (
        (low is None or value > low or (not strict and value == low))
        and (high is None or value <= high)
    )
    if inside:
        assert check_number("--x", value, low, high, strict=strict) == value
    else:
        with pytest.raises(UsageError, match=r"^--x .* is not allowed: must be "):
            check_number("--x", value, low, high, strict=strict)
