"""Load the checkpoints the ``baselines/`` scripts write, as team policies.

Every checkpoint is a directory holding ``run.json`` (``kind``, the env's keyword
arguments ``env_kwargs`` and the scheme's options) next to the weights:

| kind | files | written by |
|---|---|---|
| ``sb3`` | ``model.zip`` (PPO or SAC on ``UavUgv-v0``) | ``train_ppo.py`` |
| ``shared`` | ``ugv.zip`` (shared UGV PPO), ``uav.zip`` if the UAV was learned | ``train_shared.py`` |
| ``rllib`` | an RLlib ``Algorithm`` checkpoint (modules ``uav`` and ``ugv``) | ``train_rllib.py`` |

:func:`load_checkpoint` accepts the directory or a ``.zip`` inside it. RLlib is imported
only for ``rllib`` checkpoints, and no Ray cluster is needed to evaluate one (the
RLModules are loaded from the checkpoint's ``learner_group`` folder).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch

from ..envs import UavUgvParallelEnv
from .evaluation import SB3TeamPolicy, SharedTeamPolicy

__all__ = ["RLlibTeamPolicy", "load_checkpoint", "read_run", "write_run"]

RUN_FILE = "run.json"


def write_run(directory, run: dict) -> Path:
    """Write ``run.json`` (the checkpoint's description) into ``directory``."""
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    path = d / RUN_FILE
    path.write_text(json.dumps(run, indent=2, sort_keys=True))
    return path


def _checkpoint_dir(path) -> Path:
    p = Path(path)
    if not p.exists():
        raise FileNotFoundError(f"checkpoint {str(p)!r} does not exist")
    return p.parent if p.is_file() else p


def read_run(path) -> dict:
    """The ``run.json`` of a checkpoint directory (or of the directory of a file in it)."""
    d = _checkpoint_dir(path)
    f = d / RUN_FILE
    if not f.exists():
        raise FileNotFoundError(f"{str(d)!r} has no {RUN_FILE}; is it a baselines checkpoint?")
    return json.loads(f.read_text())


def _sb3_class(algo: str):
    from stable_baselines3 import PPO, SAC

    return {"ppo": PPO, "sac": SAC}[algo]


class RLlibTeamPolicy:
    """RLlib RLModules ``uav`` and ``ugv`` (shared) acting deterministically."""

    def __init__(self, modules: dict, env: UavUgvParallelEnv) -> None:
        self.modules = modules
        self.n = env.num_ugvs

    def reset(self, seed: int | None = None) -> None:
        pass

    def _act(self, module, obs: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            out = module.forward_inference({"obs": torch.as_tensor(obs, dtype=torch.float32)})
            dist = module.get_inference_action_dist_cls().from_logits(out["action_dist_inputs"])
            action = dist.to_deterministic().sample()
        return np.clip(action.numpy(), -1.0, 1.0).astype(np.float32)

    def act(self, obs: dict) -> dict:
        out = {"uav": self._act(self.modules["uav"], obs["uav"][None])[0]}
        rows = np.stack([obs[f"ugv_{k}"] for k in range(self.n)])
        ugv = self._act(self.modules["ugv"], rows)
        for k in range(self.n):
            out[f"ugv_{k}"] = ugv[k]
        return out


def load_rllib_modules(directory) -> dict:
    """The ``uav`` and ``ugv`` RLModules of an RLlib algorithm checkpoint (no Ray needed)."""
    from ray.rllib.core.rl_module.rl_module import RLModule

    root = Path(directory) / "learner_group" / "learner" / "rl_module"
    return {name: RLModule.from_checkpoint(str(root / name)) for name in ("uav", "ugv")}


def load_checkpoint(path, env_overrides: dict | None = None):
    """``(make_policy, env_kwargs, run)`` for a baselines checkpoint.

    ``make_policy(env)`` builds the team policy for a parallel env made with
    ``env_kwargs`` (the training env's, updated by ``env_overrides``, e.g. another
    ``max_cycles``).
    """
    d = _checkpoint_dir(path)
    run = read_run(d)
    env_kwargs = dict(run["env_kwargs"], **(env_overrides or {}))
    kind = run["kind"]
    if kind == "sb3":
        model = _sb3_class(run.get("algo", "ppo")).load(d / "model.zip", device="cpu")
        return (lambda env: SB3TeamPolicy(model, env)), env_kwargs, run
    if kind == "shared":
        from stable_baselines3 import PPO

        ugv = PPO.load(d / "ugv.zip", device="cpu")
        uav = run.get("uav", "analytic1")
        if uav == "ppo":
            uav = PPO.load(d / "uav.zip", device="cpu")
        agent_id = bool(run.get("agent_id", False))
        return (lambda env: SharedTeamPolicy(ugv, uav, env, agent_id)), env_kwargs, run
    if kind == "rllib":
        modules = load_rllib_modules(d)
        return (lambda env: RLlibTeamPolicy(modules, env)), env_kwargs, run
    raise ValueError(f"unknown checkpoint kind {kind!r} in {d / RUN_FILE}")
