"""Figures and tables of the documentation site, made from the package at build time.

Called by the ``uavugv_docs`` Sphinx extension (``builder-inited``) and runnable alone::

    python docs/_ext/figures.py --out docs/_generated [--quick] [--paper-dir runs/demo]

- :func:`env_figures` — a rendered frame and a GIF of the analytic policy (Scheme 2,
  known identities) on ``uavugv_env.parallel_env``;
- :func:`paper_results` — the paper reproduction: Fig. 4, Fig. 5, the height plot and the
  criteria table of ``summary.json``, from a ``uavugv paper`` run (``make demo`` writes one
  to ``runs/demo``; without one the build runs ``uavugv paper`` itself).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PAPER_FIGURES = ("fig4.png", "fig5.png", "height.png")


def env_figures(out: Path, frames: int = 120, every: int = 3, seed: int = 0) -> list[Path]:
    """Write ``env_frame.png`` (the last frame) and ``env_analytic.gif`` into ``out``.

    The GIF holds ``frames`` env steps, one rendered frame every ``every`` steps, shown at
    30 / ``every`` frames per second (real time) and downscaled by 2.
    """
    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    import imageio.v2 as imageio
    import numpy as np

    import uavugv_env
    from uavugv_env.policies import AnalyticPolicy

    if frames < 1 or every < 1:
        raise ValueError(f"frames and every must be >= 1, got frames={frames}, every={every}")
    out.mkdir(parents=True, exist_ok=True)
    env = uavugv_env.parallel_env(
        num_ugvs=4, observation_mode="known_ids", render_mode="rgb_array", max_cycles=frames
    )
    obs, _ = env.reset(seed=seed)
    policy = AnalyticPolicy(env, scheme=2)
    images = [env.render()]
    step = 0
    while env.agents:
        obs, *_ = env.step(policy.act(obs))
        step += 1
        if step % every == 0:
            images.append(env.render())
    last = env.render()
    env.close()
    frame_path, gif_path = out / "env_frame.png", out / "env_analytic.gif"
    imageio.imwrite(frame_path, last)
    small = [np.ascontiguousarray(im[::2, ::2]) for im in images]
    imageio.mimsave(gif_path, small, duration=1000 * every / 30, loop=0)
    return [frame_path, gif_path]


def find_paper_run(explicit: str | None = None) -> Path | None:
    """The folder of a finished ``uavugv paper`` run: ``explicit``, else ``runs/demo``."""
    if explicit:
        path = Path(explicit)
        if not (path / "summary.json").is_file():
            raise FileNotFoundError(f"no summary.json in the paper run folder {path}")
        return path
    demo = ROOT / "runs" / "demo"
    return demo if (demo / "summary.json").is_file() else None


def run_paper(out: Path, quick: bool) -> tuple[Path, list[str]]:
    """Run ``uavugv paper`` into ``out`` (no GIF; if ``quick``, 40 s with the kinematic UAV)."""
    cmd = [sys.executable, "-m", "uavugv_env.cli", "paper", "--out", str(out), "--no-gif"]
    if quick:
        cmd += ["--duration", "40", "--uav-model", "kinematic"]
    env = dict(os.environ, MPLBACKEND="Agg", SDL_VIDEODRIVER="dummy")
    subprocess.run(cmd, check=True, cwd=ROOT, env=env, stdout=subprocess.DEVNULL)
    shown = ["uavugv", *cmd[3:]]
    return out, shown


def _fmt(v) -> str:
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def criteria_table(summary: dict) -> str:
    """Markdown table of the criteria of both cases in ``summary.json``."""
    cases = [c for c in ("known_ids", "reconstructed_ids") if isinstance(summary.get(c), dict)]
    names: list[str] = []
    for c in cases:
        names += [k for k, v in summary[c].items() if isinstance(v, dict) and k not in names]
    head = "| criterion | " + " | ".join(f"{c}: value (threshold) | pass" for c in cases) + " |"
    rows = [head, "|---|" + "---|---|" * len(cases)]
    for name in names:
        cells = []
        for c in cases:
            crit = summary[c].get(name)
            if crit is None:
                cells += ["–", "–"]
                continue
            value = _fmt(crit.get("value"))
            if "threshold" in crit:
                value += f" ({_fmt(crit['threshold'])})"
            cells += [value, "**PASS**" if crit.get("pass") else "FAIL"]
        rows.append(f"| `{name}` | " + " | ".join(cells) + " |")
    totals = []
    for c in cases:
        crits = [v for v in summary[c].values() if isinstance(v, dict)]
        totals.append(f"{c}: {sum(bool(v.get('pass')) for v in crits)}/{len(crits)} pass")
    return "\n".join(rows) + "\n\n" + "; ".join(totals) + ".\n"


def real_camera_table(summary: dict) -> str:
    """Markdown table of the level vs real camera errors (``summary["real_camera"]``)."""
    real = summary.get("real_camera") or {}
    keys = (
        ("centroid_error_px_at_t0_plus_20s", "centroid error at t₀ + 20 s (px)"),
        (
            "centroid_error_px_median_after_t0_plus_20s",
            "median centroid error after t₀ + 20 s (px)",
        ),
        ("centroid_error_px_p95_after_t0_plus_20s", "95th percentile after t₀ + 20 s (px)"),
        ("variance_error_px2_at_t0_plus_20s", "variance error at t₀ + 20 s (px²)"),
    )
    rows = ["| case | quantity | level camera | real camera |", "|---|---|---|---|"]
    for case, rep in real.items():
        for key, label in keys:
            if key in rep and f"level_{key}" in rep:
                rows.append(
                    f"| {case} | {label} | {_fmt(rep[f'level_{key}'])} | {_fmt(rep[key])} |"
                )
    return "\n".join(rows) + "\n" if len(rows) > 2 else ""


def paper_results(out: Path, paper_dir: str | None = None, quick: bool = False) -> Path:
    """Copy the paper figures into ``out`` and write ``out/paper_results.md`` (the tables)."""
    out.mkdir(parents=True, exist_ok=True)
    run = find_paper_run(paper_dir)
    if run is not None:
        source = f"read from the `uavugv paper` run in `{_shown_path(run)}`"
        if run == ROOT / "runs" / "demo":
            source += " (written by `make demo`)"
    else:
        run, cmd = run_paper(out / "run", quick)
        source = f"from `{' '.join(cmd[:3])} …{' '.join(cmd[5:])}`, run by this build"
        if quick:
            source += (
                " (**a quick build: shortened to 40 s with the kinematic UAV, so the criteria"
                " after 40 s cannot pass**)"
            )
    for name in PAPER_FIGURES:
        src = run / name
        if not src.is_file():
            raise FileNotFoundError(f"the paper run in {run} has no {name}")
        shutil.copyfile(src, out / name)
    summary = json.loads((run / "summary.json").read_text())
    scen = summary.get("scenario", {})
    text = [
        f"The figures and tables below are {source}.",
        "",
        f"Scenario: N = {scen.get('num_ugvs')}, UAV model `{scen.get('uav_model')}`, "
        f"{_fmt(scen.get('duration_s'))} s with {_fmt(scen.get('random_phase_s'))} s of random motion, "
        f"formation radius {_fmt(scen.get('formation_radius_m'))} m, navigation "
        f"{scen.get('nav_velocity_mps')} m/s, seed {scen.get('seed')}. The criteria are judged "
        f"on the {summary.get('criteria_camera', 'level camera')}.",
        "",
        "### Criteria",
        "",
        criteria_table(summary),
    ]
    real = real_camera_table(summary)
    if real:
        text += ["### Level camera and real camera", "", real]
    (out / "paper_results.md").write_text("\n".join(text))
    return out / "paper_results.md"


def _shown_path(path: Path) -> str:
    try:
        return str(path.resolve().relative_to(ROOT))
    except ValueError:
        return str(path)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=str(ROOT / "docs" / "_generated"))
    parser.add_argument("--quick", action="store_true", help="short GIF and paper run")
    parser.add_argument("--paper-dir", default=None, help="a finished `uavugv paper` run")
    args = parser.parse_args(argv)
    out = Path(args.out)
    env_figures(out, frames=30 if args.quick else 120)
    paper_results(out / "paper", args.paper_dir, args.quick)


if __name__ == "__main__":
    main()
