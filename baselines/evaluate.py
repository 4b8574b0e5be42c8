"""Evaluate a trained checkpoint or a reference policy on fixed seeds: mean and 95 % interval.

Loads any checkpoint the baselines write (a directory of ``run.json`` and
``*.safetensors`` from ``train_ppo.py`` or ``train_shared.py``; see
:mod:`uavugv_env.rl.checkpoints`) with the env settings it was trained with, or the
package's policies (``--policy analytic1|analytic2|random|zero``). Seeds are ``--seed``,
``--seed`` + 1, … (held out from the training evaluations by default), so the numbers are
reproducible per seed.

Checkpoints hold tensors and JSON only, so evaluating one from anywhere runs no code
from it. A pickled checkpoint (an SB3 ``model.zip`` of an older run, an RLlib checkpoint)
is refused unless ``--trust-pickle`` is given: unpickling a crafted file runs arbitrary
code, so give the flag only for files you made or whose source you trust.

    python baselines/evaluate.py --checkpoint runs/ppo_anonymous_set/best --episodes 20
    python baselines/evaluate.py --policy analytic1 --observation-mode anonymous --episodes 20
    python baselines/evaluate.py --checkpoint old_run/best/model.zip --trust-pickle

A bad argument (no or two policy sources, fewer than one episode or thread, a negative
seed, an unwritable ``--json`` path, settings the env refuses) stops the script before any
episode with one line ``evaluate.py: error: ...`` and exit status 2.
"""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass

from uavugv_env.cli import usage_exit
from uavugv_env.dataclass_cli import parse_dataclass


@dataclass
class Args:
    checkpoint: str | None = None
    """checkpoint directory (or a file in it) written by a baselines training script"""
    trust_pickle: bool = False
    """allow loading pickled weights (SB3 model.zip, RLlib): unpickling runs any code
    the file carries, so only for checkpoints whose source you trust"""
    policy: str | None = None
    """instead of a checkpoint: analytic1, analytic2, random or zero (every action 0)"""
    observation_mode: str = "known_ids"
    """with --policy: the env's observation mode"""
    num_ugvs: int = 4
    """with --policy: number of UGVs"""
    max_cycles: int | None = None
    """episode length (default: the checkpoint's, or 900 with --policy)"""
    episodes: int = 20
    """evaluation episodes, one per seed"""
    seed: int = 2_000_000
    """first seed"""
    json: str | None = None
    """also write the summary (and per-episode values) to this JSON file"""
    torch_threads: int = 1
    """torch intra-op threads"""


def parse_args(argv=None) -> Args:
    """Command-line flags from the dataclass fields; help texts from their docstrings."""
    return parse_dataclass(Args, argv, __doc__.split("\n")[0])


def _fail(message) -> None:
    """One line on stderr and exit status 2 (a usage error)."""
    usage_exit("evaluate.py", message)


def check_args(args: Args) -> None:
    """Refuse unusable arguments before any work (see the module docstring)."""
    from uavugv_env.cli import UsageError, writable_file
    from uavugv_env.rl.evaluation import LIBRARY_POLICIES

    if (args.checkpoint is None) == (args.policy is None):
        _fail("give exactly one of --checkpoint PATH or --policy NAME")
    if args.policy is not None and args.policy not in LIBRARY_POLICIES:
        _fail(f"--policy {args.policy!r} is not one of {', '.join(LIBRARY_POLICIES)}")
    for flag, value, low in (
        ("--episodes", args.episodes, 1),
        ("--torch-threads", args.torch_threads, 1),
        ("--num-ugvs", args.num_ugvs, 1),
        ("--seed", args.seed, 0),
        ("--max-cycles", 1 if args.max_cycles is None else args.max_cycles, 1),
    ):
        if value < low:
            _fail(f"{flag} {value} is not allowed: must be an integer >= {low}")
    if args.json:
        try:
            writable_file(args.json, "--json")
        except UsageError as exc:
            _fail(exc)


def _is_fast_run(path) -> bool:
    """Whether ``path`` (a checkpoint folder or a run folder with ``last/``) holds a
    ``baselines/train_fast.py`` checkpoint (``run.json`` of kind ``"fast"``)."""
    from pathlib import Path

    for d in (Path(path) / "last", Path(path)):
        try:
            return json.loads((d / "run.json").read_text()).get("kind") == "fast"
        except (OSError, ValueError, AttributeError):
            continue
    return False


def _train_fast():
    """``baselines/train_fast.py`` (beside this script) as a module: its checkpoints'
    loader (tensors and JSON only)."""
    import importlib.util
    from pathlib import Path

    if "train_fast" not in sys.modules:
        spec = importlib.util.spec_from_file_location(
            "train_fast", Path(__file__).resolve().parent / "train_fast.py"
        )
        module = importlib.util.module_from_spec(spec)
        sys.modules["train_fast"] = module  # dataclasses look their module up
        spec.loader.exec_module(module)
    return sys.modules["train_fast"]


def main(argv=None) -> dict:
    args = parse_args(argv)
    check_args(args)

    import torch

    from uavugv_env.envs import UavUgvParallelEnv
    from uavugv_env.rl.checkpoints import PickleRefusedError, load_checkpoint
    from uavugv_env.rl.evaluation import METRICS, library_policy, run_episodes, summarize

    torch.set_num_threads(args.torch_threads)
    overrides = {} if args.max_cycles is None else {"max_cycles": args.max_cycles}

    # 1. The policy and the env it runs in.
    if args.checkpoint is not None:
        if _is_fast_run(args.checkpoint):  # baselines/train_fast.py's own format
            make_policy, env_kwargs, _ = _train_fast().load_team_policy(args.checkpoint)
            env_kwargs.update(overrides)
        else:
            try:
                make_policy, env_kwargs, _ = load_checkpoint(
                    args.checkpoint, overrides, trust_pickle=args.trust_pickle
                )
            except PickleRefusedError as e:
                raise SystemExit(f"refused: {e}") from None
        name = args.checkpoint
    else:
        env_kwargs = {
            "num_ugvs": args.num_ugvs,
            "observation_mode": args.observation_mode,
            **overrides,
        }
        name = args.policy
        make_policy = lambda env: library_policy(args.policy, env)  # noqa: E731
    try:
        env = UavUgvParallelEnv(**env_kwargs)
    except (ValueError, TypeError) as exc:
        _fail(exc)
    policy = make_policy(env)

    # 2. One episode per fixed seed.
    seeds = list(range(args.seed, args.seed + args.episodes))
    episodes = run_episodes(env, policy, seeds)
    summary = summarize(episodes)

    # 3. Report.
    print(f"{name}  env={env_kwargs}  seeds {seeds[0]}..{seeds[-1]}")
    print("| metric | mean | 95% interval |\n|---|---|---|")
    for key in [*METRICS, "length"]:
        m, lo, hi = summary[key]
        print(f"| {key} | {m:.4g} | [{lo:.4g}, {hi:.4g}] |")
    result = {
        "name": name,
        "env_kwargs": env_kwargs,
        "seeds": seeds,
        "summary": {k: list(v) for k, v in summary.items()},
        "episodes": [{"seed": e.seed, "length": e.length, **e.values} for e in episodes],
    }
    if args.json:
        with open(args.json, "w") as f:
            json.dump(result, f, indent=2)
    return result


if __name__ == "__main__":
    main()
