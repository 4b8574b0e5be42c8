"""Safe checkpoints: tensors plus JSON load without running code; pickles are refused."""

from __future__ import annotations

import base64
import copy
import json
import pathlib
import pickle
import zipfile

import numpy as np
import pytest
import torch
from _rl_helpers import ROOT, run_script
from stable_baselines3 import PPO, SAC

import uavugv_env  # noqa: F401  (registers UavUgv-v0)
from uavugv_env.envs import UavUgvParallelEnv
from uavugv_env.envs.gym_env import UavUgvEnv
from uavugv_env.rl.checkpoints import (
    PickleRefusedError,
    load_checkpoint,
    load_resume_state,
    read_run,
    save_networks,
    save_resume_state,
    write_run,
)
from uavugv_env.rl.extractors import (
    FlatWorldExtractor,
    SetExtractor,
    set_extractor_kwargs,
    world_task_kwargs,
)

ENV = {"num_ugvs": 2, "observation_mode": "anonymous", "max_cycles": 20}


class _WritesMarker:
    """Unpickling this object creates a file: the stand-in for arbitrary code."""

    def __init__(self, path) -> None:
        self.path = pathlib.Path(path)

    def __reduce__(self):
        return (pathlib.Path.touch, (self.path,))


def crafted_checkpoint(directory, marker) -> pathlib.Path:
    """A checkpoint whose SB3 ``model.zip`` runs code (writes ``marker``) when loaded."""
    d = pathlib.Path(directory)
    write_run(d, {"kind": "sb3", "algo": "ppo", "env_kwargs": ENV})
    payload = base64.b64encode(pickle.dumps(_WritesMarker(marker))).decode()
    data = {"observation_space": {":type:": "<class 'x'>", ":serialized:": payload}}
    with zipfile.ZipFile(d / "model.zip", "w") as z:
        z.writestr("data", json.dumps(data))
    return d


def test_a_crafted_pickle_is_refused_and_runs_nothing(tmp_path):
    marker = tmp_path / "marker"
    d = crafted_checkpoint(tmp_path / "ckpt", marker)
    with pytest.raises(PickleRefusedError, match="trust_pickle"):
        load_checkpoint(d)
    with pytest.raises(PickleRefusedError):
        load_checkpoint(d / "model.zip")
    assert not marker.exists()
    # The file is really dangerous: trusting it runs its code (so the test can fail).
    with pytest.raises(Exception):  # noqa: B017  (the rest of the zip is junk)
        load_checkpoint(d, trust_pickle=True)
    assert marker.exists()


def test_evaluate_refuses_a_crafted_pickle_without_the_flag(tmp_path):
    marker = tmp_path / "marker"
    d = crafted_checkpoint(tmp_path / "ckpt", marker)
    with pytest.raises(AssertionError, match="refused: .*--trust-pickle"):
        run_script("evaluate.py", "--checkpoint", d / "model.zip", "--episodes", 1)
    assert not marker.exists()


def _model(algo: str, extractor: str):
    env = UavUgvEnv(**ENV)
    if extractor == "set":
        kw = {
            "features_extractor_class": SetExtractor,
            "features_extractor_kwargs": {
                **set_extractor_kwargs(env),
                "world_task": world_task_kwargs(env),
            },
        }
    else:
        kw = {
            "features_extractor_class": FlatWorldExtractor,
            "features_extractor_kwargs": {"world_task": world_task_kwargs(env)},
        }
    kw.update(net_arch=[32, 32], log_std_init=-1.0)
    cls = {"ppo": PPO, "sac": SAC}[algo]
    extra = (
        {"learning_starts": 0, "buffer_size": 100}
        if algo == "sac"
        else {"n_steps": 16, "batch_size": 16}
    )
    return cls("MlpPolicy", env, policy_kwargs=kw, seed=3, device="cpu", **extra), env


@pytest.mark.parametrize(("algo", "extractor"), [("ppo", "set"), ("sac", "mlp")])
def test_safe_round_trip_gives_identical_actions(tmp_path, algo, extractor):
    model, genv = _model(algo, extractor)
    save_networks(tmp_path, {"kind": "sb3", "algo": algo, "env_kwargs": ENV}, {"policy": model})
    assert sorted(p.name for p in tmp_path.iterdir()) == ["policy.safetensors", "run.json"]
    torch.manual_seed(123)  # the rebuilt policy starts from other weights than the model
    make_policy, env_kwargs, run = load_checkpoint(tmp_path)
    assert run["networks"]["policy"]["policy_kwargs"]["net_arch"] == [32, 32]
    env = UavUgvParallelEnv(**env_kwargs)
    team = make_policy(env)
    obs, _ = env.reset(seed=5)
    flat, _ = genv.reset(seed=5)
    for _ in range(10):
        np.testing.assert_array_equal(team.flatten(obs), flat)
        want = model.predict(flat, deterministic=True)[0]
        got = team.act(obs)
        np.testing.assert_array_equal(np.concatenate(list(got.values())), want)
        obs, *_ = env.step(got)
        flat, *_ = genv.step(want)


def _valid_run(tmp_path) -> dict:
    model, _ = _model("ppo", "mlp")
    save_networks(tmp_path, {"kind": "sb3", "algo": "ppo", "env_kwargs": ENV}, {"policy": model})
    return json.loads((tmp_path / "run.json").read_text())


@pytest.fixture(scope="module")
def valid_run(tmp_path_factory) -> dict:
    """A valid run.json dict (built once for the validation cases)."""
    return _valid_run(tmp_path_factory.mktemp("valid"))


def _set(run: dict, dotted: str, value) -> dict:
    node = run
    *path, last = dotted.split(".")
    for key in path:
        node = node[key]
    node[last] = value
    return run


@pytest.mark.parametrize(
    ("field", "value", "match"),
    [
        ("kind", "pickle", r"kind = 'pickle'.*one of"),
        ("env_kwargs", [1, 2], r"env_kwargs = \[1, 2\]"),
        ("format", 7, r"format = 7"),
        ("networks.policy.file", "../evil.safetensors", r"networks\.policy\.file"),
        ("networks.policy.policy_class", "os.system", r"policy_class"),
        (
            "networks.policy.policy_kwargs.features_extractor_class",
            "builtins.eval",
            r"features_extractor_class = 'builtins\.eval'.*one of",
        ),
        ("networks.policy.policy_kwargs.net_arch", [64, -1], r"net_arch = \[64, -1\]"),
        ("networks.policy.policy_kwargs.activation_fn", "Exec", r"activation_fn = 'Exec'"),
        ("networks.policy.policy_kwargs.lr", 0.1, r"policy_kwargs\.lr = 0\.1.*unknown key"),
        ("networks.policy.observation_space.low", [0.0], r"observation_space\.low.*list of"),
        ("networks.policy.action_space.dtype", "object", r"action_space\.dtype"),
    ],
)
def test_run_json_is_validated_with_clear_errors(valid_run, tmp_path, field, value, match):
    run = _set(copy.deepcopy(valid_run), field, value)
    (tmp_path / "run.json").write_text(json.dumps(run))
    with pytest.raises(ValueError, match=match):
        read_run(tmp_path)


def test_not_json_and_mismatched_tensors_are_clear_errors(tmp_path):
    run = _valid_run(tmp_path)
    (tmp_path / "run.json").write_text("{not json")
    with pytest.raises(ValueError, match="not valid JSON"):
        read_run(tmp_path)
    run["networks"]["policy"]["policy_kwargs"]["net_arch"] = [16]  # not the stored net
    (tmp_path / "run.json").write_text(json.dumps(run))
    with pytest.raises(ValueError, match="do not fit networks.policy"):
        load_checkpoint(tmp_path)


def test_resume_state_restores_optimizer_and_counters(tmp_path):
    model, _ = _model("ppo", "mlp")
    model.learn(32)
    save_resume_state(model, tmp_path / "resume.pt")
    fresh, _ = _model("ppo", "mlp")
    load_resume_state(fresh, tmp_path / "resume.pt")
    assert fresh.num_timesteps == model.num_timesteps == 32
    a, b = model.get_parameters(), fresh.get_parameters()
    for key in a["policy"]:
        torch.testing.assert_close(a["policy"][key], b["policy"][key], rtol=0, atol=0)
    sa, sb = a["policy.optimizer"]["state"], b["policy.optimizer"]["state"]
    assert sa.keys() == sb.keys() and sa
    for i in sa:
        torch.testing.assert_close(sa[i]["exp_avg_sq"], sb[i]["exp_avg_sq"], rtol=0, atol=0)


def _train_fast():
    """``baselines/train_fast.py`` as a module, through the benchmark's loader of it."""
    import importlib.util

    spec = importlib.util.spec_from_file_location(
        "learned_vs_analytic", ROOT / "benchmarks" / "learned_vs_analytic.py"
    )
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    return bench._train_fast()


def test_shipped_checkpoints_are_tensors_and_json_only():
    """Every shipped checkpoint is tensors plus JSON (no pickle, no zip), and one of each
    kind (the fast trainer's and SB3's) loads and acts."""
    root = ROOT / "baselines" / "checkpoints"
    dirs = sorted(p.parent for p in root.glob("*/*/run.json"))
    assert len(dirs) >= 4
    kinds = {}
    for d in dirs:
        assert not list(d.glob("*.zip")) and not list(d.glob("*.pkl")), d
        run = json.loads((d / "run.json").read_text())
        if run.get("kind") == "fast":
            assert (d / "policy.safetensors").exists(), d
        else:
            assert (d / read_run(d)["networks"]["policy"]["file"]).exists(), d
        kinds.setdefault(run.get("kind"), d)
    assert "fast" in kinds, "no train_fast checkpoint is shipped"
    for kind, d in kinds.items():
        if kind == "fast":
            make_policy, env_kwargs, _ = _train_fast().load_team_policy(d)
        else:
            make_policy, env_kwargs, _ = load_checkpoint(d)
        env = UavUgvParallelEnv(**{**env_kwargs, "max_cycles": 5})
        obs, _ = env.reset(seed=0)
        action = make_policy(env).act(obs)
        assert set(action) == set(env.possible_agents), d


def test_an_env_that_does_not_fit_the_network_is_a_clear_error(tmp_path):
    _valid_run(tmp_path)
    make_policy, env_kwargs, _ = load_checkpoint(tmp_path, {"num_ugvs": 3})
    with pytest.raises(ValueError, match=r"trained on observations of shape \(\d+,\)"):
        make_policy(UavUgvParallelEnv(**env_kwargs))
