"""Reproduce the paper's Sect. VII: Fig. 4 (known identities) and Fig. 5 (reconstructed).

:func:`run_paper` plays the :class:`~uavugv_env.scenarios.paper.PaperScenario` once in a
given observation mode and returns a :class:`PaperRun` (one row per camera frame);
:func:`evaluate` checks the numeric criteria; :func:`write_paper` runs both cases and
writes ``known_ids.csv``, ``reconstructed_ids.csv``, ``fig4.png``, ``fig5.png``,
``height.png``, ``paper_run.gif`` and ``summary.json``. ``uavugv paper --out DIR`` calls it.

Criteria (``summary.json``), with t₀ the start of the control phase:

1. the centroid error is under 3 px and the variance error under 10 % of its value at t₀
   within 20 s of t₀ (medians over one second, to look through the pixel noise);
2. the formation error is under 10 % of its value at t₀ by t₀ + 20 s (t = 50 s);
3. while the obstacle is active the UAV climbs, and every UGV stays in view;
4. the formation error ends under 10 % of its peak during the obstacle;
5. with reconstructed identities, all identities are right by t₀ and stay right during
   at least 95 % of the control phase.
"""

from __future__ import annotations

import csv
import json
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ._optional import import_optional
from .envs import UavUgvParallelEnv
from .policies import AnalyticPolicy
from .scenarios import SumOfSinesVelocities, sample_poses_in_polygon
from .scenarios.paper import PaperScenario

__all__ = ["PaperRun", "run_paper", "evaluate", "write_paper", "COLUMNS"]

COLUMNS = (
    "t_s",
    "phase",
    "centroid_error_px",
    "variance_error_px2",
    "formation_error_m2",
    "uav_height_m",
    "ugvs_in_fov",
    "num_ugvs",
    "id_accuracy",
    "obstacle_active",
    "collisions",
)


@dataclass
class PaperRun:
    """One run: a column (array) per name of :data:`COLUMNS`, and the rendered frames."""

    mode: str
    scenario: PaperScenario
    columns: dict[str, np.ndarray] = field(default_factory=dict)
    frames: list = field(default_factory=list)

    def __getitem__(self, key: str) -> np.ndarray:
        return self.columns[key]


def _start_poses(scenario: PaperScenario) -> np.ndarray:
    rng = np.random.default_rng([scenario.seed, 1])
    a = scenario.start_spread_m
    square = np.array([(-a, -a), (a, -a), (a, a), (-a, a)])
    return sample_poses_in_polygon(rng, scenario.num_ugvs, square, 0.15, clearance_m=0.3)


def run_paper(
    scenario: PaperScenario,
    observation_mode: str = "known_ids",
    render_every: int = 0,
    on_step: Callable[[], None] | None = None,
) -> PaperRun:
    """Play the scenario once. ``render_every > 0`` keeps every k-th rendered frame."""
    env = UavUgvParallelEnv(
        render_mode="rgb_array" if render_every else None, **scenario.env_kwargs(observation_mode)
    )
    cfg = env.config
    options = dict(
        uav_position=[0.0, 0.0, scenario.uav_height_m],
        uav_yaw=0.0,
        ugv_poses=_start_poses(scenario),
    )
    obs, infos = env.reset(seed=scenario.seed, options=options)
    motion = SumOfSinesVelocities(
        scenario.num_ugvs,
        np.random.default_rng([scenario.seed, 2]),
        speed_mps=scenario.random_speed_mps,
    )
    gains = scenario.policy_gains()
    nav = gains.pop("nav_velocity")
    random_phase = AnalyticPolicy(
        env,
        scheme=1,
        formation=False,
        variance_target_px2=scenario.random_phase_variance_px2,
        **gains,
    )
    # The scenario's random phase has already let the filter reconstruct the identities:
    # from t₀ the controller uses them, as in the paper (no confidence gate of its own).
    control = AnalyticPolicy(
        env, scheme=2, nav_velocity=nav, min_confidence=0.0, min_explore_s=0.0, **gains
    )
    rows: dict[str, list] = {c: [] for c in COLUMNS}
    run = PaperRun(mode=observation_mode, scenario=scenario)
    dt = cfg.sim.control_dt_s
    step = 0
    while env.agents:
        t = step * dt
        if step < scenario.random_steps:
            phase = "random"
            actions = random_phase.act(obs)
            u = motion(t) / cfg.ugv_speed
            for k in range(scenario.num_ugvs):
                actions[f"ugv_{k}"] = np.clip(u[k], -1, 1).astype(np.float32)
            active = False
        else:
            phase = "control"
            actions = control.act(obs)
            out = control.last_output
            active = bool(out is not None and np.any(out.avoiding))
        obs, _, _, _, infos = env.step(actions)
        step += 1
        m = infos["uav"]["metrics"]
        rows["t_s"].append(step * dt)
        rows["phase"].append(phase)
        for key in (
            "centroid_error_px",
            "variance_error_px2",
            "formation_error_m2",
            "uav_height_m",
            "ugvs_in_fov",
            "num_ugvs",
            "collisions",
        ):
            rows[key].append(m[key])
        rows["id_accuracy"].append(m.get("id_accuracy", 1.0))
        rows["obstacle_active"].append(int(active))
        if render_every and step % render_every == 0:
            run.frames.append(env.render())
        if on_step is not None:
            on_step()
    env.close()
    run.columns = {k: np.asarray(v) for k, v in rows.items()}
    return run


def _median_at(t: np.ndarray, y: np.ndarray, t_at: float, window_s: float = 1.0) -> float:
    sel = (t > t_at - window_s) & (t <= t_at)
    return float(np.median(y[sel])) if sel.any() else float("nan")


def evaluate(run: PaperRun) -> dict:
    """The criteria of the module docstring: ``{name: {"value": ..., "pass": bool, ...}}``."""
    sc = run.scenario
    t, c, v, f = (
        run["t_s"],
        run["centroid_error_px"],
        run["variance_error_px2"],
        run["formation_error_m2"],
    )
    t0 = sc.random_phase_s
    out: dict = {}
    c20 = _median_at(t, c, t0 + 20.0)
    out["centroid_under_3px_within_20s"] = {"value": c20, "threshold": 3.0, "pass": bool(c20 < 3.0)}
    v0 = _median_at(t, v, t0)
    v20 = _median_at(t, v, t0 + 20.0)
    out["variance_under_10pct_within_20s"] = {
        "value": v20,
        "reference": v0,
        "threshold": 0.1 * v0,
        "pass": bool(v20 < 0.1 * v0),
    }
    f0 = _median_at(t, f, t0)
    f50 = _median_at(t, f, t0 + 20.0)
    out["formation_under_10pct_by_50s"] = {
        "value": f50,
        "reference": f0,
        "threshold": 0.1 * f0,
        "pass": bool(f50 < 0.1 * f0),
    }
    act = run["obstacle_active"].astype(bool)
    if act.any():
        i0 = int(np.argmax(act))
        i1 = len(act) - int(np.argmax(act[::-1]))
        h = run["uav_height_m"]
        climb = float(np.max(h[i0:i1]) - h[i0])
        out["obstacle_met_at_s"] = {"value": float(t[i0]), "pass": True}
        out["uav_climbs_during_obstacle"] = {
            "value": climb,
            "threshold": 0.02,
            "pass": bool(climb > 0.02),
        }
        in_view = bool(np.all(run["ugvs_in_fov"][i0:i1] == run["num_ugvs"][i0:i1]))
        out["all_in_view_during_obstacle"] = {"value": in_view, "pass": in_view}
        peak = float(np.max(f[i0 : i1 + 30]))
        end = _median_at(t, f, float(t[-1]))
        out["formation_recovers_after_obstacle"] = {
            "value": end,
            "reference": peak,
            "threshold": 0.1 * peak,
            "pass": bool(end < 0.1 * peak),
        }
    else:
        out["obstacle_met_at_s"] = {"value": None, "pass": False}
    if run.mode != "known_ids":
        acc = run["id_accuracy"]
        ctrl = t > t0
        at_t0 = float(acc[np.argmin(np.abs(t - t0))])
        frac = float(np.mean(acc[ctrl] == 1.0))
        out["ids_right_by_t0"] = {"value": at_t0, "pass": bool(at_t0 == 1.0)}
        out["ids_right_95pct_of_control"] = {
            "value": frac,
            "threshold": 0.95,
            "pass": bool(frac >= 0.95),
        }
    out["all_pass"] = bool(all(v["pass"] for v in out.values() if isinstance(v, dict)))
    return out


def write_csv(run: PaperRun, path) -> Path:
    p = Path(path)
    with open(p, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(COLUMNS)
        for i in range(len(run["t_s"])):
            w.writerow(
                [
                    f"{run['t_s'][i]:.4f}",
                    run["phase"][i],
                    f"{run['centroid_error_px'][i]:.4f}",
                    f"{run['variance_error_px2'][i]:.3f}",
                    f"{run['formation_error_m2'][i]:.5f}",
                    f"{run['uav_height_m'][i]:.4f}",
                    int(run["ugvs_in_fov"][i]),
                    int(run["num_ugvs"][i]),
                    f"{run['id_accuracy'][i]:.3f}",
                    int(run["obstacle_active"][i]),
                    int(run["collisions"][i]),
                ]
            )
    return p


def plot_errors(run: PaperRun, path, title: str) -> Path:
    """The paper's layout: centroid and variance on top, formation error below."""
    import_optional("matplotlib", "render").use("Agg")
    plt = import_optional("matplotlib.pyplot", "render")
    t = run["t_s"]
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(8, 5.5), sharex=True)
    top.plot(t, run["centroid_error_px"], color="tab:blue", label="centroid error [px]")
    top.set_ylabel("centroid error [px]", color="tab:blue")
    twin = top.twinx()
    twin.plot(t, run["variance_error_px2"], color="tab:red", label="variance error [px²]")
    twin.set_ylabel("variance error [px²]", color="tab:red")
    bottom.plot(t, run["formation_error_m2"], color="tab:green")
    bottom.set_ylabel("formation error [m²]")
    bottom.set_xlabel("t [s]")
    act = run["obstacle_active"].astype(bool)
    for ax in (top, bottom):
        ax.axvline(run.scenario.random_phase_s, color="k", ls="--", lw=1)
        if act.any():
            ax.axvspan(t[act][0], t[act][-1], color="0.85", zorder=0)
    top.set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return Path(path)


def plot_height(runs: list[PaperRun], path) -> Path:
    import_optional("matplotlib", "render").use("Agg")
    plt = import_optional("matplotlib.pyplot", "render")
    fig, ax = plt.subplots(figsize=(8, 3))
    for run in runs:
        ax.plot(run["t_s"], run["uav_height_m"], label=run.mode)
    ax.axvline(runs[0].scenario.random_phase_s, color="k", ls="--", lw=1)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("UAV height [m]")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return Path(path)


def write_paper(
    out_dir,
    scenario: PaperScenario | None = None,
    reconstructed_mode: str | None = None,
    gif: bool = True,
    on_step: Callable[[], None] | None = None,
) -> dict:
    """Run both cases and write every output; returns the summary dict.

    ``reconstructed_mode`` is the observation mode of the Fig. 5 run (``"estimated"``
    when the localization system is available); ``None`` skips that run.
    """
    sc = scenario if scenario is not None else PaperScenario()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    known = run_paper(sc, "known_ids", render_every=5 if gif else 0, on_step=on_step)
    runs = [known]
    write_csv(known, out / "known_ids.csv")
    plot_errors(known, out / "fig4.png", "Fig. 4 — known UGV identities")
    summary = {"scenario": _scenario_dict(sc), "known_ids": evaluate(known)}
    if reconstructed_mode is not None:
        rec = run_paper(sc, reconstructed_mode, on_step=on_step)
        runs.append(rec)
        write_csv(rec, out / "reconstructed_ids.csv")
        plot_errors(rec, out / "fig5.png", "Fig. 5 — reconstructed UGV identities")
        summary["reconstructed_ids"] = evaluate(rec)
    plot_height(runs, out / "height.png")
    if gif and known.frames:
        from .rollout import write_video

        write_video(out / "paper_run.gif", known.frames, fps=12)
    summary["all_pass"] = bool(
        all(v["all_pass"] for k, v in summary.items() if k not in ("scenario",))
    )
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    return summary


def _scenario_dict(sc: PaperScenario) -> dict:
    d = {}
    for f in sc.__dataclass_fields__:
        v = getattr(sc, f)
        d[f] = {"center": list(v.center), "radius": v.radius} if hasattr(v, "radius") else v
    return d
