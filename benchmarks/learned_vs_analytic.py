"""Learned vs analytic: every policy on the same fixed seeds, with 95 % intervals.

Policies: the paper's controller (Scheme 1 and 2 on ``known_ids``, Scheme 1 on
``anonymous``, and on ``estimated`` when the env has that mode), a random policy, the
do-nothing policy (every action zero: the UAV hovers, the UGVs stand still), and
the trained checkpoints under ``--checkpoints`` (default ``baselines/checkpoints/``):
``ppo_known_ids``, ``ppo_anonymous_mlp``, ``ppo_anonymous_set``, their ``_team`` runs
(``train_fast.py --ugv-command team``) and ``_zero`` runs (``--ugv-command zero``: the
UAV's policy, the UGVs standing still), ``ppo_image`` (each a folder, or several training seeds' folders ``<name>_s<k>``, below) and any other folder
there holding a ``run.json`` (e.g. shared-policy or RLlib runs, and the
PPO, IPPO and MAPPO runs of ``baselines/train_fast.py``, ``kind: "fast"``). A missing
checkpoint is skipped with a note, and so is a pickled one (an SB3 ``model.zip`` of an
older run, an RLlib checkpoint) unless ``--trust-pickle`` is given: checkpoints are read
as tensors plus JSON, which cannot run code. Each checkpoint runs in the env it was trained in
(the fast trainer's runs on the kinematic ground); the analytic, random and zero-action rows
run on ``--ground-backend`` (default the env's, pymunk: pass ``kinematic`` to put every row
in the learned policies' world); every policy gets the same seeds (``--seed`` …
``--seed + --seeds - 1``).

**Training seeds.** Runs of one policy family trained with different seeds make one row.
A run's family is its ``run.json``'s ``"family"`` (a string) if it has one, else its
folder name without a trailing ``_s<k>``: ``ppo_anonymous_mlp_s0``, ``_s1``, ``_s2`` are
the family ``ppo_anonymous_mlp`` (:func:`family_of`). A family of K ≥ 2 runs (with the
same env settings) is the row ``"ppo_anonymous_mlp (3 seeds)"``; a family of one run keeps
its folder's name as its row, as before. For a metric x with x_{k,e} the episode value of
training seed k on evaluation seed e (K runs, E evaluation seeds), such a row gives
(:func:`family_stats`):

- the mean ``x̄ = (1/K) Σ_k m_k`` of the per-run means ``m_k = (1/E) Σ_e x_{k,e}``;
- its 95 % interval over training seeds: the Student-t interval of the K values m_k,
  ``x̄ ± t_{0.975, K−1} · s_m / √K`` with s_m their sample standard deviation (the
  spread a new training seed would show; evaluation noise is inside each m_k);
- the evaluation-seed interval, shown beside it (``eval [lo, hi]``): the Student-t
  interval over the E evaluation seeds of ``(1/K) Σ_k x_{k,e}``, the team average's
  episode values (for a single run that is its only interval).

``table_seeds.csv`` lists every run of a family on its own (its mean and evaluation-seed
interval).

Writes to ``--out``:

- ``table.md`` and ``table.csv`` — mean and 95 % interval of the centroid error (px),
  variance error (px²), formation error (m²), fraction of time with all UGVs in view,
  collisions per episode, control effort (mean squared action), episode return and
  decision time per step (ms); ``table.csv`` has ``<metric>_mean``, ``_lo``, ``_hi``
  (the training-seed interval for a family, the evaluation-seed one for a single run),
  ``_eval_lo``, ``_eval_hi`` (evaluation-seed interval) and ``train_seeds`` (K, 1 for a
  single run);
- ``table_seeds.csv`` — the runs of each family, one row each (columns as above);
- ``error_curves.png`` — the three errors vs time, mean over seeds (a family: over all
  its runs' episodes);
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
import re
from pathlib import Path

import numpy as np

from uavugv_env.cli import OneLineParser, nonnegative_int, positive_int

ROOT = Path(__file__).resolve().parents[1]
LEARNED = (
    "ppo_known_ids",
    "ppo_anonymous_mlp",
    "ppo_anonymous_set",
    "ppo_anonymous_mlp_team",
    "ppo_anonymous_set_team",
    "ppo_anonymous_mlp_zero",
    "ppo_anonymous_set_zero",
    "ppo_image",
)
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
        "--ground-backend",
        choices=("pymunk", "kinematic"),
        default=None,
        help="ground physics of the analytic, random and zero-action rows (default: the "
        "env's default, pymunk); checkpoints always run on the ground they were trained on "
        "(the fast trainer's is kinematic), so pass kinematic to compare them in one world",
    )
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


_SEED_SUFFIX = re.compile(r"^(?P<family>.+)_s(?P<seed>\d+)$")


def family_of(name: str, run: dict | None = None) -> str:
    """The policy family of the run folder ``name`` (module docstring): ``run["family"]``
    when ``run`` (its ``run.json``) has a non-empty string there, else ``name`` without a
    trailing ``_s<digits>`` (``ppo_anonymous_mlp_s2`` → ``ppo_anonymous_mlp``), else
    ``name`` itself."""
    family = (run or {}).get("family")
    if isinstance(family, str) and family:
        return family
    match = _SEED_SUFFIX.match(name)
    return match.group("family") if match else name


def group_runs(runs: list[tuple[str, dict]]) -> list[tuple[str, list[int]]]:
    """Rows of runs ``(folder name, run.json)``: ``(row name, indices into runs)``.

    Runs of one family (:func:`family_of`) with equal ``env_kwargs`` make one row
    ``"<family> (K seeds)"`` (K ≥ 2), at the place of the family's first run; every
    other run is a row of its own under its folder name. Runs of one family whose env
    settings differ from its first run's are rows of their own.
    """
    keys: dict[tuple[str, str], list[int]] = {}
    order = []
    for i, (name, run) in enumerate(runs):
        env = json.dumps((run or {}).get("env_kwargs"), sort_keys=True)
        key = (family_of(name, run), env)
        if key not in keys:
            keys[key] = []
            order.append(key)
        keys[key].append(i)
    rows = []
    for key in order:
        members = keys[key]
        if len(members) == 1:
            rows.append((runs[members[0]][0], members))
        else:
            rows.append((f"{key[0]} ({len(members)} seeds)", members))
    return rows


def family_stats(values, confidence: float = 0.95) -> dict[str, float]:
    """One metric of a family of K runs on E evaluation seeds (module docstring).

    Args:
        values: (K, E) episode values x_{k,e} (run k, evaluation seed e).

    Returns ``{"mean", "lo", "hi", "eval_lo", "eval_hi"}``: the mean of the per-run means,
    the Student-t interval over the K per-run means, and the Student-t interval over the
    E evaluation seeds of the mean over the runs (an interval collapses to the mean with
    one value).
    """
    from uavugv_env.rl.evaluation import mean_ci

    x = np.asarray(values, dtype=float)
    if x.ndim != 2 or 0 in x.shape:
        raise ValueError(f"values has shape {x.shape}; expected (K runs, E seeds), both ≥ 1")
    mean, lo, hi = mean_ci(x.mean(axis=1), confidence)
    _, eval_lo, eval_hi = mean_ci(x.mean(axis=0), confidence)
    return {"mean": mean, "lo": lo, "hi": hi, "eval_lo": eval_lo, "eval_hi": eval_hi}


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
    if args.ground_backend is not None:
        base["ground_backend"] = args.ground_backend

    # 1. The entries: (row name, env kwargs, one policy factory per run, the runs'
    #    training-curve CSVs (None where missing), the runs' folder names).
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
        entries.append(
            (f"{name} ({mode})", {**base, "observation_mode": mode}, [factory], [None], [])
        )
    notes = []
    root = Path(args.checkpoints)
    extra = sorted(p.name for p in root.iterdir() if p.is_dir()) if root.exists() else []
    families = {family_of(n) for n in extra}
    runs = []  # (folder name, run.json, make_policy, env_kwargs, eval.csv or None)
    for run_name in [*LEARNED, *(n for n in extra if n not in LEARNED)]:
        ckpt = checkpoint_of(root / run_name)
        if ckpt is None:
            if run_name not in families:  # (a LEARNED name present as <name>_s<k> runs)
                notes.append(f"{run_name}: no checkpoint under {root / run_name} (skipped)")
            continue
        run = json.loads((ckpt / "run.json").read_text())
        try:
            if run.get("kind") == "fast":
                make_policy, env_kwargs, _ = _train_fast().load_team_policy(ckpt)
                env_kwargs.update(cycles)
            else:
                make_policy, env_kwargs, _ = load_checkpoint(
                    ckpt, cycles, trust_pickle=args.trust_pickle
                )
        except PickleRefusedError as e:
            notes.append(f"{run_name}: skipped, {e}")
            continue
        # Every row is scored on the env's default reward: a run trained on changed
        # weights (train_fast.py --reward-weights) is evaluated on the same env as the rest.
        weights = env_kwargs.pop("reward_weights", None)
        if weights is not None:
            notes.append(
                f"{run_name}: trained on reward weights {weights} (scored on the defaults "
                "here; its training curve's returns are on its training reward)"
            )
        curve = root / run_name / "eval.csv"
        runs.append((run_name, run, make_policy, env_kwargs, curve if curve.exists() else None))
    # Runs in LEARNED order, each family at its first member's place.
    rank = {n: i for i, n in enumerate(LEARNED)}
    runs.sort(key=lambda r: (rank.get(family_of(r[0], r[1]), len(LEARNED)), r[0]))
    for row_name, members in group_runs([(r[0], r[1]) for r in runs]):
        entries.append(
            (
                row_name,
                runs[members[0]][3],
                [runs[i][2] for i in members],
                [runs[i][4] for i in members],
                [runs[i][0] for i in members] if len(members) > 1 else [],
            )
        )

    # 2. Evaluate every run on the same seeds; a family's row from its runs' episodes.
    metrics = [*COLUMNS, "length"]
    rows, seed_rows, curves = [], [], {}
    for name, env_kwargs, factories, _, members in entries:
        env = UavUgvParallelEnv(**env_kwargs)
        mode = env_kwargs["observation_mode"]
        per_run = [run_episodes(env, make(env), seeds, traces=True) for make in factories]
        if len(per_run) == 1:
            summary = summarize(per_run[0])
            row = {"policy": name, "mode": mode, "train_seeds": 1, **summary}
            row["eval_ci"] = {k: summary[k][1:] for k in metrics}
        else:
            row = {"policy": name, "mode": mode, "train_seeds": len(per_run), "eval_ci": {}}
            for k in metrics:
                values = [
                    [e.length if k == "length" else e.values[k] for e in eps] for eps in per_run
                ]
                st = family_stats(values)
                row[k] = (st["mean"], st["lo"], st["hi"])
                row["eval_ci"][k] = (st["eval_lo"], st["eval_hi"])
            for member, eps in zip(members, per_run, strict=True):
                summary = summarize(eps)
                seed_rows.append(
                    {
                        "policy": member,
                        "mode": mode,
                        "train_seeds": 1,
                        **summary,
                        "eval_ci": {k: summary[k][1:] for k in metrics},
                        "family": name,
                    }
                )
        rows.append(row)
        episodes = [e for eps in per_run for e in eps]
        length = max(e.length for e in episodes)
        curves[name] = {}
        for key in ("centroid_error_px", "variance_error_px2", "formation_error_m2"):
            mat = np.full((len(episodes), length), np.nan)
            for i, e in enumerate(episodes):
                mat[i, : e.length] = e.traces[key]
            curves[name][key] = np.nanmean(mat, axis=0)
        print(
            f"{name}: centroid {row['centroid_error_px'][0]:.2f} px, all-in-view "
            f"{row['all_in_view_frac'][0]:.3f}"
        )

    # 3. Tables.
    header = "| policy | mode | " + " | ".join(COLUMNS.values()) + " |"
    lines = [
        f"Mean [95% interval] over {len(seeds)} evaluation seeds ({seeds[0]}..{seeds[-1]}). "
        "A row 'name (K seeds)' is a family of K training seeds: the mean of the K per-run "
        "means [Student-t interval over those K means]; eval [Student-t interval over the "
        "evaluation seeds of the K runs' average].",
        "",
        header,
        "|" + "---|" * (len(COLUMNS) + 2),
    ]
    for r in rows:
        cells = []
        for k in COLUMNS:
            cell = f"{r[k][0]:.3g} [{r[k][1]:.3g}, {r[k][2]:.3g}]"
            if r["train_seeds"] > 1:
                cell += f"; eval [{r['eval_ci'][k][0]:.3g}, {r['eval_ci'][k][1]:.3g}]"
            cells.append(cell)
        lines.append(f"| {r['policy']} | {r['mode']} | " + " | ".join(cells) + " |")
    if notes:
        lines += ["", *(f"- {n}" for n in notes)]
    (out / "table.md").write_text("\n".join(lines) + "\n")
    fields = [f"{k}_{s}" for k in COLUMNS for s in ("mean", "lo", "hi", "eval_lo", "eval_hi")]
    for file, table, extra_cols in (
        ("table.csv", rows, []),
        ("table_seeds.csv", seed_rows, ["family"]),
    ):
        with (out / file).open("w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["policy", "mode", "train_seeds", *extra_cols, *fields])
            for r in table:
                cells = [v for k in COLUMNS for v in (*r[k], *r["eval_ci"][k])]
                w.writerow(
                    [r["policy"], r["mode"], r["train_seeds"], *(r[c] for c in extra_cols), *cells]
                )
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
        for name, _, _, run_curves, members in entries:
            for j, curve in enumerate(run_curves):
                if curve is None:
                    continue
                label = members[j] if members else name
                with curve.open() as f:
                    data = list(csv.DictReader(f))
                x = [int(d["timesteps"]) for d in data]
                ret = [float(d["episode_return"]) for d in data]
                view = [float(d["all_in_view_frac"]) for d in data]
                axes[0].plot(x, ret, marker=".", label=label)
                axes[1].plot(x, view, marker=".", label=label)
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
