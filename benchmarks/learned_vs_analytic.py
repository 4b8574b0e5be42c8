"""Learned vs analytic: every policy on the same fixed seeds, with 95 % intervals.

Policies: the paper's controller (Scheme 1 and 2 on ``known_ids``, Scheme 1 on
``anonymous``, and on ``estimated`` when the env has that mode), a random policy, the
do-nothing policy (every action zero: the UAV hovers, the UGVs stand still), and
the trained checkpoints under ``--checkpoints`` (default ``baselines/checkpoints/``):
``ppo_known_ids``, ``ppo_anonymous_mlp``, ``ppo_anonymous_set``, ``ppo_image`` and any
other folder there holding a ``run.json`` (e.g. shared-policy or RLlib runs, and the
PPO, IPPO and MAPPO runs of ``baselines/train_fast.py``, ``kind: "fast"``). A missing
checkpoint is skipped with a note, and so is a pickled one (an SB3 ``model.zip`` of an
older run, an RLlib checkpoint) unless ``--trust-pickle`` is given: checkpoints are read
as tensors plus JSON, which cannot run code. Each checkpoint runs in the env it was trained in;
every policy gets the same seeds (``--seed`` … ``--seed + --seeds - 1``).

Writes to ``--out``:

- ``table.md`` and ``table.csv`` — mean and 95 % interval of the centroid error (px),
  variance error (px²), formation error (m²), fraction of time with all UGVs in view,
  collisions per episode, control effort (mean squared action), episode return and
  decision time per step (ms);
- ``error_curves.png`` — the three errors vs time, mean over seeds;
- ``training_curves.png`` — evaluation return and all-in-view fraction vs environment
  steps, from each checkpoint run's ``eval.csv`` (written by the training scripts).

    python benchmarks/learned_vs_analytic.py               # 50 seeds, full episodes
    python benchmarks/learned_vs_analytic.py --seeds 5 --max-cycles 300
"""

from __future__ import annotations

import argparse
import csv
import json
import os
from pathlib import Path

import numpy as np

from uavugv_env.cli import OneLineParser, nonnegative_int, positive_int

ROOT = Path(__file__).resolve().parents[1]
LEARNED = ("ppo_known_ids", "ppo_anonymous_mlp", "ppo_anonymous_set", "ppo_image")
COLUMNS = {
    "centroid_error_px": "centroid err (px)",
    "variance_error_px2": "variance err (px²)",
    "formation_error_m2": "formation err (m²)",
    "all_in_view_frac": "all in view",
    "collisions": "collisions",
    "control_effort": "effort",
    "episode_return": "return",
    "decision_time_ms": "decision (ms)",
}


def parse_args(argv=None) -> argparse.Namespace:
    p = OneLineParser(prog=__file__.rsplit("/", 1)[-1], description=__doc__.split("\n")[0])
    p.add_argument("--seeds", type=positive_int, default=50, help="number of evaluation seeds")
    p.add_argument("--seed", type=nonnegative_int, default=2_000_000, help="first evaluation seed")
    p.add_argument(
        "--num-ugvs", type=positive_int, default=4, help="N for the analytic/random rows"
    )
    p.add_argument("--max-cycles", type=positive_int, default=None, help="episode length override")
    p.add_argument(
        "--checkpoints",
        default=str(ROOT / "baselines" / "checkpoints"),
        help="folder of checkpoint runs",
    )
    p.add_argument(
        "--out",
        default=str(ROOT / "benchmarks" / "results" / "learned_vs_analytic"),
        help="output folder",
    )
    p.add_argument("--no-plots", action="store_true", help="skip the figures")
    p.add_argument(
        "--trust-pickle",
        action="store_true",
        help="also load pickled checkpoints (SB3 zips, RLlib): they run any code they "
        "carry, so only for files whose source you trust",
    )
    return p.parse_args(argv)


def checkpoint_of(run_dir: Path) -> Path | None:
    """The checkpoint to evaluate in a run folder: ``best``, else ``last``, else itself."""
    for sub in ("best", "last", "."):
        if (run_dir / sub / "run.json").exists():
            return (run_dir / sub).resolve()
    return None


def _train_fast():
    """``baselines/train_fast.py`` as a module (its checkpoints' loader)."""
    import importlib.util
    import sys

    if "train_fast" not in sys.modules:
        spec = importlib.util.spec_from_file_location(
            "train_fast", ROOT / "baselines" / "train_fast.py"
        )
        module = importlib.util.module_from_spec(spec)
        sys.modules["train_fast"] = module
        spec.loader.exec_module(module)
    return sys.modules["train_fast"]


def main(argv=None) -> list[dict]:
    args = parse_args(argv)
    os.environ.setdefault("MPLBACKEND", "Agg")
    import torch

    from uavugv_env.envs import UavUgvParallelEnv
    from uavugv_env.envs.config import OBSERVATION_MODES
    from uavugv_env.rl.checkpoints import PickleRefusedError, load_checkpoint
    from uavugv_env.rl.evaluation import library_policy, run_episodes, summarize

    torch.set_num_threads(1)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    seeds = list(range(args.seed, args.seed + args.seeds))
    cycles = {} if args.max_cycles is None else {"max_cycles": args.max_cycles}
    base = {"num_ugvs": args.num_ugvs, **cycles}

    # 1. The entries: (name, env kwargs, policy factory, training-curve CSV or None).
    entries = []
    for mode, name in [
        ("known_ids", "analytic1"),
        ("known_ids", "analytic2"),
        ("anonymous", "analytic1"),
        ("estimated", "analytic1"),
        ("estimated", "analytic2"),
        ("known_ids", "random"),
        ("known_ids", "zero"),
    ]:
        if mode not in OBSERVATION_MODES:
            continue
        factory = (lambda n: lambda env: library_policy(n, env))(name)
        entries.append((f"{name} ({mode})", {**base, "observation_mode": mode}, factory, None))
    notes = []
    root = Path(args.checkpoints)
    extra = sorted(p.name for p in root.iterdir() if p.is_dir()) if root.exists() else []
    for run_name in [*LEARNED, *(n for n in extra if n not in LEARNED)]:
        ckpt = checkpoint_of(root / run_name)
        if ckpt is None:
            notes.append(f"{run_name}: no checkpoint under {root / run_name} (skipped)")
            continue
        try:
            if json.loads((ckpt / "run.json").read_text()).get("kind") == "fast":
                make_policy, env_kwargs, _ = _train_fast().load_team_policy(ckpt)
                env_kwargs.update(cycles)
            else:
                make_policy, env_kwargs, _ = load_checkpoint(
                    ckpt, cycles, trust_pickle=args.trust_pickle
                )
        except PickleRefusedError as e:
            notes.append(f"{run_name}: skipped, {e}")
            continue
        curve = root / run_name / "eval.csv"
        entries.append((run_name, env_kwargs, make_policy, curve if curve.exists() else None))

    # 2. Evaluate every entry on the same seeds.
    rows, curves = [], {}
    for name, env_kwargs, make_policy, _ in entries:
        env = UavUgvParallelEnv(**env_kwargs)
        episodes = run_episodes(env, make_policy(env), seeds, traces=True)
        summary = summarize(episodes)
        rows.append({"policy": name, "mode": env_kwargs["observation_mode"], **summary})
        length = max(e.length for e in episodes)
        curves[name] = {}
        for key in ("centroid_error_px", "variance_error_px2", "formation_error_m2"):
            mat = np.full((len(episodes), length), np.nan)
            for i, e in enumerate(episodes):
                mat[i, : e.length] = e.traces[key]
            curves[name][key] = np.nanmean(mat, axis=0)
        print(
            f"{name}: centroid {summary['centroid_error_px'][0]:.2f} px, all-in-view "
            f"{summary['all_in_view_frac'][0]:.3f}"
        )

    # 3. Tables.
    header = "| policy | mode | " + " | ".join(COLUMNS.values()) + " |"
    lines = [
        f"Mean [95% interval] over {len(seeds)} seeds ({seeds[0]}..{seeds[-1]}).",
        "",
        header,
        "|" + "---|" * (len(COLUMNS) + 2),
    ]
    for r in rows:
        cells = [f"{r[k][0]:.3g} [{r[k][1]:.3g}, {r[k][2]:.3g}]" for k in COLUMNS]
        lines.append(f"| {r['policy']} | {r['mode']} | " + " | ".join(cells) + " |")
    if notes:
        lines += ["", *(f"- {n}" for n in notes)]
    (out / "table.md").write_text("\n".join(lines) + "\n")
    with (out / "table.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["policy", "mode", *(f"{k}_{s}" for k in COLUMNS for s in ("mean", "lo", "hi"))])
        for r in rows:
            w.writerow([r["policy"], r["mode"], *(v for k in COLUMNS for v in r[k])])
    print("\n".join(lines))

    # 4. Figures.
    if not args.no_plots:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, axes = plt.subplots(1, 3, figsize=(15, 4))
        for name, c in curves.items():
            for ax, key in zip(axes, c, strict=True):
                t = np.arange(c[key].size) / 30.0
                ax.plot(t, c[key], label=name)
                ax.set_xlabel("time (s)")
                ax.set_ylabel(key)
                ax.set_yscale("log")
        axes[0].legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(out / "error_curves.png", dpi=100)
        plt.close(fig)
        fig, axes = plt.subplots(1, 2, figsize=(11, 4))
        for name, _, _, curve in entries:
            if curve is None:
                continue
            with curve.open() as f:
                data = list(csv.DictReader(f))
            x = [int(d["timesteps"]) for d in data]
            axes[0].plot(x, [float(d["episode_return"]) for d in data], marker=".", label=name)
            axes[1].plot(x, [float(d["all_in_view_frac"]) for d in data], marker=".", label=name)
        for ax, lab in zip(axes, ("eval return", "all UGVs in view (fraction)"), strict=True):
            ax.set_xlabel("environment steps")
            ax.set_ylabel(lab)
        axes[0].legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(out / "training_curves.png", dpi=100)
        plt.close(fig)
    return rows


if __name__ == "__main__":
    main()
