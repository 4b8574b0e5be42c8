"""Checkpoints that cannot run code: tensors (safetensors) plus a JSON description.

A checkpoint is a directory holding ``run.json`` and one ``<name>.safetensors`` file per
network. ``run.json`` (``"format": 1``) describes the whole run:

- ``kind``: ``"sb3"`` (one centralized model of ``UavUgv-v0``, written by
  ``train_ppo.py``), ``"shared"`` (a shared UGV model and a UAV controller, written by
  ``train_shared.py``) or ``"rllib"`` (``train_rllib.py``);
- ``env_kwargs``: the keyword arguments of the env the policy was trained in;
- ``networks``: name → network description (``"policy"`` for ``sb3``; ``"ugv"`` and,
  when the UAV was learned, ``"uav"`` for ``shared``), each with

  | key | meaning |
  |---|---|
  | ``file`` | the weights, ``<name>.safetensors`` in the same directory |
  | ``algo`` | ``"ppo"`` or ``"sac"`` |
  | ``policy_class`` | ``ActorCriticPolicy``, ``MultiInputActorCriticPolicy`` (PPO); ``SACPolicy``, ``MultiInputPolicy`` (SAC) |
  | ``observation_space``, ``action_space`` | the spaces (``Box``: shape, dtype, low, high, a bound one number when uniform; ``Dict``: its ``spaces``) |
  | ``policy_kwargs`` | SB3 policy keyword arguments; classes by name from an allow-list (:data:`EXTRACTORS`, :data:`ACTIVATIONS`) |

- the scheme's options (``algo``, ``extractor``, ``uav``, ``agent_id``, ``command``, …).

:func:`load_checkpoint` rebuilds each SB3 policy from this description and loads its
tensors with ``safetensors`` (a format with no code in it): opening a checkpoint from an
untrusted source cannot execute anything. :func:`read_run` validates ``run.json`` and
names the offending field of a malformed one.

**Pickles are refused by default.** SB3's own ``model.zip`` stores its ``data`` entries
with cloudpickle, so loading a crafted zip runs whatever code it carries (so does an
RLlib checkpoint, whose module state and constructor are pickled). A directory with
only such files raises :class:`PickleRefusedError` unless ``trust_pickle=True``
(``baselines/evaluate.py --trust-pickle``), which you should pass only for files you
made yourself or whose source you trust. :func:`convert_pickled_checkpoint` turns a
trusted SB3 checkpoint into the safe format once and checks that the converted policy
acts bit-identically.

Training state for ``--resume`` (optimizer moments, step counters) is ``resume.pt`` in
``last/``: a dict of tensors and numbers written with ``torch.save`` and read with
``torch.load(weights_only=True)``, which refuses anything but tensors and plain
containers (:func:`save_resume_state`, :func:`load_resume_state`).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import torch
from gymnasium import spaces

from ..envs import UavUgvParallelEnv
from ..envs.gym_env import UavUgvEnv
from .evaluation import SB3TeamPolicy, SharedTeamPolicy

__all__ = [
    "ACTIVATIONS",
    "EXTRACTORS",
    "FORMAT_VERSION",
    "PickleRefusedError",
    "RESUME_FILE",
    "RLlibTeamPolicy",
    "build_policy",
    "convert_pickled_checkpoint",
    "load_checkpoint",
    "load_network",
    "load_resume_state",
    "network_policy_class",
    "network_spec",
    "policy_kwargs_from_spec",
    "read_run",
    "save_networks",
    "save_resume_state",
    "write_run",
]

RUN_FILE = "run.json"
RESUME_FILE = "resume.pt"
#: Version of the ``run.json`` layout written here.
FORMAT_VERSION = 1
KINDS = ("sb3", "shared", "rllib")


class PickleRefusedError(ValueError):
    """A checkpoint holds only pickled weights and ``trust_pickle`` was not given."""


def _extractors() -> dict:
    from stable_baselines3.common.torch_layers import (
        CombinedExtractor,
        FlattenExtractor,
        NatureCNN,
    )

    from .extractors import FlatWorldExtractor, SetExtractor, SmallImageExtractor

    classes = (
        FlatWorldExtractor,
        SetExtractor,
        SmallImageExtractor,
        CombinedExtractor,
        FlattenExtractor,
        NatureCNN,
    )
    return {c.__name__: c for c in classes}


#: Features extractors a checkpoint may name (``policy_kwargs.features_extractor_class``).
EXTRACTORS = (
    "FlatWorldExtractor",
    "SetExtractor",
    "SmallImageExtractor",
    "CombinedExtractor",
    "FlattenExtractor",
    "NatureCNN",
)
#: Activation functions a checkpoint may name (``policy_kwargs.activation_fn``).
ACTIVATIONS = {"Tanh": torch.nn.Tanh, "ReLU": torch.nn.ReLU, "ELU": torch.nn.ELU}

#: (algo, policy_class) pairs a checkpoint may name.
_POLICY_CLASSES = {
    ("ppo", "ActorCriticPolicy"),
    ("ppo", "MultiInputActorCriticPolicy"),
    ("sac", "SACPolicy"),
    ("sac", "MultiInputPolicy"),
}
#: policy_kwargs keys a checkpoint may hold (each checked in policy_kwargs_from_spec).
_KWARG_KEYS = (
    "net_arch",
    "log_std_init",
    "features_extractor_class",
    "features_extractor_kwargs",
    "activation_fn",
    "ortho_init",
    "use_sde",
    "share_features_extractor",
    "normalize_images",
    "n_critics",
)


# --- run.json ---------------------------------------------------------------------------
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
    """The validated ``run.json`` of a checkpoint directory (or of a file's directory).

    Raises ``FileNotFoundError`` without one and ``ValueError`` naming the field of a
    malformed one (not JSON, an unknown ``kind``, a bad network description).
    """
    d = _checkpoint_dir(path)
    f = d / RUN_FILE
    if not f.exists():
        raise FileNotFoundError(f"{str(d)!r} has no {RUN_FILE}; is it a baselines checkpoint?")
    try:
        run = json.loads(f.read_text())
    except json.JSONDecodeError as e:
        raise ValueError(f"{f}: not valid JSON ({e})") from None
    validate_run(run, str(f))
    return run


def _fail(where: str, field: str, value, allowed: str):
    raise ValueError(f"{where}: {field} = {value!r} is invalid; {allowed}")


def validate_run(run, where: str = RUN_FILE) -> None:
    """Check a ``run.json`` dict (module docstring); ``ValueError`` names the bad field."""
    if not isinstance(run, dict):
        _fail(where, "the top level", type(run).__name__, "expected a JSON object")
    if run.get("kind") not in KINDS:
        _fail(where, "kind", run.get("kind"), f"expected one of {KINDS}")
    env_kwargs = run.get("env_kwargs")
    if not isinstance(env_kwargs, dict) or not all(isinstance(k, str) for k in env_kwargs):
        _fail(where, "env_kwargs", env_kwargs, "expected an object of env keyword arguments")
    if "format" in run and run["format"] != FORMAT_VERSION:
        _fail(where, "format", run["format"], f"this version reads format {FORMAT_VERSION}")
    networks = run.get("networks")
    if networks is None:
        return
    if not isinstance(networks, dict) or not networks:
        _fail(where, "networks", networks, "expected an object of name → network")
    for name, spec in networks.items():
        _validate_network(spec, where, f"networks.{name}")


def _validate_network(spec, where: str, at: str) -> None:
    if not isinstance(spec, dict):
        _fail(where, at, spec, "expected an object")
    for key in ("file", "algo", "policy_class", "observation_space", "action_space"):
        if key not in spec:
            raise ValueError(f"{where}: {at} has no {key!r}")
    file = spec["file"]
    if not isinstance(file, str) or Path(file).name != file or not file.endswith(".safetensors"):
        _fail(where, f"{at}.file", file, "expected a file name ending in .safetensors")
    if (spec["algo"], spec["policy_class"]) not in _POLICY_CLASSES:
        _fail(
            where,
            f"{at}.(algo, policy_class)",
            (spec["algo"], spec["policy_class"]),
            f"expected one of {sorted(_POLICY_CLASSES)}",
        )
    space_from_json(spec["observation_space"], where, f"{at}.observation_space")
    space_from_json(spec["action_space"], where, f"{at}.action_space")
    policy_kwargs_from_spec(spec, where, at)


# --- spaces and policy keyword arguments as JSON ----------------------------------------
def space_to_json(space) -> dict:
    """A ``Box`` or ``Dict`` of boxes as JSON (exact float32 bounds)."""
    if isinstance(space, spaces.Dict):
        return {"type": "Dict", "spaces": {k: space_to_json(s) for k, s in space.spaces.items()}}
    if isinstance(space, spaces.Box):

        def bound(b: np.ndarray):  # one number when every entry is the same
            flat = b.ravel()
            return flat[0].item() if np.all(flat == flat[0]) else flat.tolist()

        return {
            "type": "Box",
            "shape": list(space.shape),
            "dtype": np.dtype(space.dtype).name,
            "low": bound(space.low),
            "high": bound(space.high),
        }
    raise ValueError(f"space {space!r} is not a Box or a Dict of boxes")


def space_from_json(d, where: str = RUN_FILE, at: str = "space"):
    """Inverse of :func:`space_to_json`, validated."""
    if not isinstance(d, dict) or d.get("type") not in ("Box", "Dict"):
        _fail(where, f"{at}.type", d.get("type") if isinstance(d, dict) else d, "Box or Dict")
    if d["type"] == "Dict":
        subs = d.get("spaces")
        if not isinstance(subs, dict) or not subs:
            _fail(where, f"{at}.spaces", subs, "expected an object of name → space")
        return spaces.Dict(
            {k: space_from_json(v, where, f"{at}.spaces.{k}") for k, v in subs.items()}
        )
    shape = d.get("shape")
    if not isinstance(shape, list) or not all(isinstance(n, int) and n > 0 for n in shape):
        _fail(where, f"{at}.shape", shape, "expected a list of positive ints")
    if d.get("dtype") not in ("float32", "float64", "uint8"):
        _fail(where, f"{at}.dtype", d.get("dtype"), "expected float32, float64 or uint8")
    size = math.prod(shape)
    bounds = []
    for key in ("low", "high"):
        v = d.get(key)
        if isinstance(v, int | float) and not isinstance(v, bool):
            v = [v] * size
        ok = isinstance(v, list) and len(v) == size
        ok = ok and all(isinstance(x, int | float) and not isinstance(x, bool) for x in v)
        if not ok:
            _fail(where, f"{at}.{key}", v, f"expected a number or a list of {size} numbers")
        bounds.append(np.asarray(v, dtype=d["dtype"]).reshape(shape))
    if np.any(bounds[0] > bounds[1]):
        raise ValueError(f"{where}: {at} has low > high")
    return spaces.Box(bounds[0], bounds[1], dtype=d["dtype"])


def _kwargs_to_json(policy_kwargs: dict, use_sde: bool) -> dict:
    out = {"use_sde": bool(use_sde)}
    for key, value in policy_kwargs.items():
        if key not in _KWARG_KEYS:
            raise ValueError(f"policy_kwargs[{key!r}] cannot be written (allowed: {_KWARG_KEYS})")
        if key == "features_extractor_class":
            if value.__name__ not in EXTRACTORS:
                raise ValueError(f"features extractor {value.__name__} is not one of {EXTRACTORS}")
            value = value.__name__
        elif key == "activation_fn":
            names = {c: n for n, c in ACTIVATIONS.items()}
            if value not in names:
                raise ValueError(f"activation {value!r} is not one of {sorted(ACTIVATIONS)}")
            value = names[value]
        out[key] = value
    json.dumps(out)  # raises TypeError for anything JSON cannot hold
    return out


def policy_kwargs_from_spec(spec: dict, where: str = RUN_FILE, at: str = "network") -> dict:
    """The SB3 ``policy_kwargs`` of a network description, classes resolved and checked."""
    kw = spec.get("policy_kwargs", {})
    if not isinstance(kw, dict):
        _fail(where, f"{at}.policy_kwargs", kw, "expected an object")
    out = {}
    for key, value in kw.items():
        field = f"{at}.policy_kwargs.{key}"
        if key not in _KWARG_KEYS:
            _fail(where, field, value, f"unknown key; allowed: {_KWARG_KEYS}")
        if key == "net_arch":
            ok = isinstance(value, list) and all(isinstance(n, int) and n > 0 for n in value)
            if isinstance(value, dict):
                ok = set(value) <= {"pi", "vf", "qf"} and all(
                    isinstance(v, list) and all(isinstance(n, int) and n > 0 for n in v)
                    for v in value.values()
                )
            if not ok:
                _fail(where, field, value, "expected a list of positive ints (or pi/vf/qf lists)")
        elif key == "log_std_init":
            if not isinstance(value, int | float) or not math.isfinite(value):
                _fail(where, field, value, "expected a finite number")
        elif key == "features_extractor_class":
            if value not in EXTRACTORS:
                _fail(where, field, value, f"expected one of {EXTRACTORS}")
            value = _extractors()[value]
        elif key == "features_extractor_kwargs":
            if not isinstance(value, dict):
                _fail(where, field, value, "expected an object")
        elif key == "activation_fn":
            if value not in ACTIVATIONS:
                _fail(where, field, value, f"expected one of {sorted(ACTIVATIONS)}")
            value = ACTIVATIONS[value]
        elif key == "n_critics":
            if not isinstance(value, int) or value < 1:
                _fail(where, field, value, "expected a positive int")
        elif not isinstance(value, bool):
            _fail(where, field, value, "expected true or false")
        out[key] = value
    return out


def _policy_class(algo: str, name: str):
    if algo == "ppo":
        from stable_baselines3.common.policies import (
            ActorCriticPolicy,
            MultiInputActorCriticPolicy,
        )

        return {
            "ActorCriticPolicy": ActorCriticPolicy,
            "MultiInputActorCriticPolicy": MultiInputActorCriticPolicy,
        }[name]
    from stable_baselines3.sac.policies import MultiInputPolicy, SACPolicy

    return {"SACPolicy": SACPolicy, "MultiInputPolicy": MultiInputPolicy}[name]


def network_policy_class(spec: dict):
    """The SB3 policy class a (validated) network description names."""
    return _policy_class(spec["algo"], spec["policy_class"])


# --- writing and reading networks -------------------------------------------------------
def network_spec(model, name: str) -> dict:
    """The JSON description of an SB3 PPO or SAC model's policy (its weights in ``name``)."""
    from stable_baselines3 import PPO, SAC

    if isinstance(model, PPO):
        algo = "ppo"
    elif isinstance(model, SAC):
        algo = "sac"
    else:
        raise ValueError(f"model {type(model).__name__} is not an SB3 PPO or SAC")
    return {
        "file": f"{name}.safetensors",
        "algo": algo,
        "policy_class": type(model.policy).__name__,
        "observation_space": space_to_json(model.observation_space),
        "action_space": space_to_json(model.action_space),
        "policy_kwargs": _kwargs_to_json(model.policy_kwargs, model.use_sde),
    }


def save_networks(directory, run: dict, models: dict) -> Path:
    """Write ``<name>.safetensors`` for every ``name → SB3 model`` and ``run.json``.

    ``run`` (kind, env_kwargs, options) is written with ``format`` and ``networks`` added.
    Returns the path of ``run.json``.
    """
    from safetensors.torch import save_model

    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    networks = {}
    for name, model in models.items():
        spec = network_spec(model, name)
        save_model(model.policy, str(d / spec["file"]))
        networks[name] = spec
    full = {**run, "format": FORMAT_VERSION, "networks": networks}
    validate_run(full, str(d / RUN_FILE))
    return write_run(d, full)


def build_policy(spec: dict, where: str = RUN_FILE, at: str = "network"):
    """A fresh SB3 policy (untrained weights, eval mode) from a network description."""
    _validate_network(spec, where, at)
    cls = _policy_class(spec["algo"], spec["policy_class"])
    kwargs = policy_kwargs_from_spec(spec, where, at)
    try:
        policy = cls(
            space_from_json(spec["observation_space"]),
            space_from_json(spec["action_space"]),
            lambda _: 0.0,
            **kwargs,
        )
    except (TypeError, ValueError, KeyError, IndexError, RuntimeError) as e:
        raise ValueError(f"{where}: {at} does not build an SB3 policy: {e}") from e
    policy.set_training_mode(False)
    return policy


def load_network(directory, spec: dict, at: str = "network"):
    """The SB3 policy of a network description with its weights from ``spec["file"]``."""
    from safetensors import SafetensorError
    from safetensors.torch import load_model

    d = Path(directory)
    policy = build_policy(spec, str(d / RUN_FILE), at)
    path = d / spec["file"]
    if not path.exists():
        raise FileNotFoundError(f"{at}: weights {str(path)!r} do not exist")
    try:
        load_model(policy, str(path), strict=True, device="cpu")
    except (RuntimeError, SafetensorError, OSError) as e:
        raise ValueError(f"{path}: the tensors do not fit {at} in {RUN_FILE}: {e}") from e
    policy.set_training_mode(False)
    return policy


def _check_obs_shape(policy, expected, at: str) -> None:
    """The policy's observation shape matches the env's (vector part of a Dict)."""
    got = policy.observation_space
    if isinstance(got, spaces.Dict):
        got, expected = got["vector"], expected["vector"]
    if got.shape != expected.shape:
        raise ValueError(
            f"{at} was trained on observations of shape {got.shape}; the env in "
            f"run.json's env_kwargs gives {expected.shape}"
        )


# --- resume state (tensors and numbers, weights_only) ----------------------------------
def save_resume_state(model, path) -> None:
    """Optimizer state, torch variables and counters of an SB3 model (``torch.save``)."""
    _, variables = model._get_torch_save_params()
    state = {
        "parameters": model.get_parameters(),
        "variables": {name: _getattr(model, name).detach().clone() for name in variables},
        "num_timesteps": int(model.num_timesteps),
        "n_updates": int(getattr(model, "_n_updates", 0)),
    }
    torch.save(state, str(path))


def load_resume_state(model, path) -> None:
    """Restore :func:`save_resume_state`'s file into a model built with the same settings.

    Read with ``torch.load(weights_only=True)``: tensors and plain containers only.
    """
    state = torch.load(str(path), map_location="cpu", weights_only=True)
    model.set_parameters(state["parameters"], exact_match=True, device="cpu")
    for name, value in state["variables"].items():
        _getattr(model, name).data.copy_(value)
    model.num_timesteps = int(state["num_timesteps"])
    if hasattr(model, "_n_updates"):
        model._n_updates = int(state["n_updates"])


def _getattr(obj, dotted: str):
    for part in dotted.split("."):
        obj = getattr(obj, part)
    return obj


# --- team policies ----------------------------------------------------------------------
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
    """The ``uav`` and ``ugv`` RLModules of an RLlib algorithm checkpoint (no Ray needed).

    RLlib checkpoints are pickles: call this only on checkpoints you trust.
    """
    from ray.rllib.core.rl_module.rl_module import RLModule

    root = Path(directory) / "learner_group" / "learner" / "rl_module"
    return {name: RLModule.from_checkpoint(str(root / name)) for name in ("uav", "ugv")}


def _refuse(d: Path, what: str) -> PickleRefusedError:
    return PickleRefusedError(
        f"{d} holds {what}, a pickle: loading it runs any code the file carries. "
        "Load it only if you trust its source, with trust_pickle=True "
        "(baselines/evaluate.py --trust-pickle); convert a trusted SB3 checkpoint to the "
        "safe format once with uavugv_env.rl.checkpoints.convert_pickled_checkpoint"
    )


def _pickled_sb3(d: Path, run: dict, file: str):
    from stable_baselines3 import PPO, SAC

    algo = run.get("algo", "ppo") if file == "model.zip" else "ppo"
    return {"ppo": PPO, "sac": SAC}[algo].load(d / file, device="cpu")


def load_checkpoint(path, env_overrides: dict | None = None, *, trust_pickle: bool = False):
    """``(make_policy, env_kwargs, run)`` for a baselines checkpoint.

    ``make_policy(env)`` builds the team policy for a parallel env made with
    ``env_kwargs`` (the training env's, updated by ``env_overrides``, e.g. another
    ``max_cycles``). ``path`` is the checkpoint directory or a file in it.

    Safe checkpoints (``run.json`` with ``networks``, module docstring) load their
    tensors only. A checkpoint with only pickled weights (SB3 ``model.zip``/``ugv.zip``,
    RLlib) raises :class:`PickleRefusedError` unless ``trust_pickle=True``: unpickling
    runs arbitrary code, so pass it only for files whose source you trust.
    """
    d = _checkpoint_dir(path)
    run = read_run(d)
    env_kwargs = dict(run["env_kwargs"], **(env_overrides or {}))
    kind = run["kind"]
    networks = run.get("networks")
    if kind == "rllib":
        if not trust_pickle:
            raise _refuse(d, "an RLlib checkpoint")
        modules = load_rllib_modules(d)
        return (lambda env: RLlibTeamPolicy(modules, env)), env_kwargs, run
    if networks is None:
        file = "model.zip" if kind == "sb3" else "ugv.zip"
        if not trust_pickle:
            raise _refuse(d, f"only SB3's {file}")
        models = {"policy" if kind == "sb3" else "ugv": _pickled_sb3(d, run, file)}
        if kind == "shared" and run.get("uav") == "ppo":
            models["uav"] = _pickled_sb3(d, run, "uav.zip")
    else:
        models = {
            name: load_network(d, spec, f"networks.{name}") for name, spec in networks.items()
        }
    if kind == "sb3":
        if "policy" not in models:
            raise ValueError(f"{d / RUN_FILE}: an sb3 checkpoint needs networks.policy")
        model = models["policy"]

        def make_sb3(env):
            policy = model.policy if hasattr(model, "policy") else model
            expected = UavUgvEnv(config=env.config).observation_space
            _check_obs_shape(policy, expected, "networks.policy")
            return SB3TeamPolicy(model, env)

        return make_sb3, env_kwargs, run
    if "ugv" not in models:
        raise ValueError(f"{d / RUN_FILE}: a shared checkpoint needs networks.ugv")
    uav = run.get("uav", "analytic1")
    if uav == "ppo":
        if "uav" not in models:
            raise ValueError(f"{d / RUN_FILE}: uav = 'ppo' needs networks.uav")
        uav = models["uav"]
    agent_id = bool(run.get("agent_id", False))
    ugv = models["ugv"]
    return (lambda env: SharedTeamPolicy(ugv, uav, env, agent_id)), env_kwargs, run


# --- one-off conversion of trusted SB3 zips ---------------------------------------------
def convert_pickled_checkpoint(
    path, *, trust_pickle: bool = False, delete_zips: bool = False, check_steps: int = 20
) -> dict:
    """Rewrite a trusted SB3 checkpoint (``model.zip``/``ugv.zip``/``uav.zip``) safely.

    Loads the zips (a pickle: ``trust_pickle=True`` is required), writes their policies as
    ``<name>.safetensors`` plus ``networks`` in ``run.json``, rebuilds the policies from
    that description and checks that they give bit-identical deterministic actions to
    the originals on the observations of ``check_steps`` steps of two seeded episodes
    (``ValueError`` otherwise). ``delete_zips`` removes the zips afterwards. Returns the
    new ``run.json`` dict.
    """
    d = _checkpoint_dir(path)
    if not trust_pickle:
        raise _refuse(d, "SB3 zips")
    run = read_run(d)
    if run["kind"] not in ("sb3", "shared"):
        raise ValueError(f"{d}: only sb3 and shared checkpoints can be converted")
    files = {"policy": "model.zip"} if run["kind"] == "sb3" else {"ugv": "ugv.zip"}
    if run["kind"] == "shared" and run.get("uav") == "ppo":
        files["uav"] = "uav.zip"
    models = {name: _pickled_sb3(d, run, f) for name, f in files.items()}
    base = {k: v for k, v in run.items() if k not in ("networks", "format")}
    save_networks(d, base, models)
    new = read_run(d)
    # Bit-identical actions on real observations.
    rebuilt = {n: load_network(d, s, f"networks.{n}") for n, s in new["networks"].items()}
    env = UavUgvParallelEnv(**run["env_kwargs"])
    genv = UavUgvEnv(**run["env_kwargs"])
    for seed in (0, 1):
        if run["kind"] == "sb3":
            obs, _ = genv.reset(seed=seed)
        else:
            par_obs, _ = env.reset(seed=seed)
        for _ in range(check_steps):
            for name, model in models.items():
                if run["kind"] == "sb3":
                    o = obs
                elif name == "ugv":
                    from .shared import ugv_matrix

                    o = ugv_matrix(par_obs, env.num_ugvs, bool(run.get("agent_id", False)))
                else:
                    o = par_obs["uav"]
                a, _ = model.predict(o, deterministic=True)
                b, _ = rebuilt[name].predict(o, deterministic=True)
                if not np.array_equal(a, b):
                    raise ValueError(f"{d}: converted {name} acts differently from its zip")
            if run["kind"] == "sb3":
                obs, _, term, trunc, _ = genv.step(
                    models["policy"].predict(obs, deterministic=True)[0]
                )
                if term or trunc:
                    break
            else:
                par_obs, _, terms, truncs, _ = env.step(
                    {a: env.action_space(a).sample() * 0 for a in env.agents}
                )
                if not env.agents:
                    break
    if delete_zips:
        for f in files.values():
            (d / f).unlink()
    return new
