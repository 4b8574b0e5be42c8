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

Which camera
------------
``centroid_error_px`` and ``variance_error_px2`` (the CSV columns, the figures' solid
lines and criteria 1) are the image errors of the **virtual level camera**: the UAV's
camera de-rotated by its roll and pitch (same position and yaw, ``R_c = Rz(ψ) diag(1, -1,
-1)``), computed without noise from the true state (:func:`level_camera_errors`). The
paper's controller assumes a level camera and treats ω_c as a drift; a quadrotor tilts by
about its acceleration over g, and on the tilted features the image error is coupled to
the acceleration (the loop oscillates). So the controller servos, as is standard for
image-based visual servoing on quadrotors, on features de-rotated by the IMU attitude
(:class:`~uavugv_env.policies.AnalyticPolicy`, ``level_features``), and these are the
errors it regulates; the criteria are judged on their ground truth. The real (tilted)
camera's errors are kept as ``centroid_error_real_px`` and ``variance_error_real_px2``
and reported in ``summary.json`` under ``real_camera`` (not criteria): a tilt of δ moves
the centroid by about f·δ, 4.8 px per degree, and holding position in the default gusts
takes tilts of a few tenths of a degree, so the real-camera centroid error stays at a few
pixels however well the UAV holds its place. ``ugvs_in_fov`` (criterion 3) is the real
camera's: a UGV must be in the image actually taken. With the kinematic UAV (level, no
drift by default) the two cameras coincide.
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
from .sim.camera import image_moments
from .sim.geometry import camera_rotation

__all__ = [
    "COLUMNS",
    "COLUMN_DOC",
    "CRITERIA_CAMERA",
    "PaperRun",
    "evaluate",
    "level_camera_errors",
    "real_camera_report",
    "ring_min_gap_deg",
    "run_paper",
    "write_paper",
]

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
    "centroid_error_real_px",
    "variance_error_real_px2",
    "ugv_contacts",
    "min_ugv_distance_m",
    "ring_min_gap_deg",
)

#: What each CSV column holds (also written to ``summary.json`` as ``csv_columns``).
COLUMN_DOC = {
    "t_s": "time at the end of the camera frame (s)",
    "phase": "'random' (random UGV motion, Scheme 1) or 'control' (Scheme 2 + formation)",
    "centroid_error_px": "|σ_d − σ| · f in the virtual level camera, true state (criteria)",
    "variance_error_px2": "|γ_d − γ| · f² in the virtual level camera, true state (criteria)",
    "formation_error_m2": "rms over the UGVs of R²/2 − |p_k − p̄|²/2 (m²)",
    "uav_height_m": "true UAV height (m)",
    "ugvs_in_fov": "UGVs in the real camera's image",
    "num_ugvs": "N",
    "id_accuracy": "fraction of identities whose estimate is nearest their UGV (1 if known)",
    "obstacle_active": "1 while any UGV's avoidance term acts",
    "collisions": "contacts in the frame",
    "centroid_error_real_px": "|σ_d − σ| · f in the real (tilted) camera, true state",
    "variance_error_real_px2": "|γ_d − γ| · f² in the real (tilted) camera, true state",
    "ugv_contacts": "UGV–UGV contacts begun in the frame (env metric)",
    "min_ugv_distance_m": "smallest centre distance between two UGVs (m, env metric)",
    "ring_min_gap_deg": "smallest angle between angular neighbours about the centroid (deg; "
    "360/N when evenly spread)",
}

#: The camera whose image errors ``centroid_error_px`` / ``variance_error_px2`` (and the
#: criteria) use: the virtual level camera (module docstring, *Which camera*).
CRITERIA_CAMERA = "virtual level camera (real camera de-rotated by the true roll and pitch)"


@dataclass
class PaperRun:
    """One run: a column (array) per name of :data:`COLUMNS`, and the rendered frames."""

    mode: str
    scenario: PaperScenario
    columns: dict[str, np.ndarray] = field(default_factory=dict)
    frames: list = field(default_factory=list)

    def __getitem__(self, key: str) -> np.ndarray:
        return self.columns[key]


def level_camera_errors(core) -> tuple[float, float]:
    """Centroid error (px) and variance error (px²) in the virtual level camera.

    The level camera sits at the UAV's true position with its true yaw and zero roll and
    pitch (``R_c = Rz(ψ) diag(1, -1, -1)``); the points B are projected into it without
    noise, and the errors are taken against the env's σ_d, γ_d exactly as the env's own
    (real-camera) metrics are. ``core`` is the env's
    :class:`~uavugv_env.envs.core.UavUgvCore`.
    """
    sim, cfg = core.sim, core.config
    yaw = float(sim.uav.attitude[2])
    level = camera_rotation(0.0, 0.0, yaw)
    p = sim.ground.point_positions
    x = np.concatenate([p, np.zeros((p.shape[0], 1))], axis=1) - sim.uav.position
    xc = x @ level  # rows: R_cᵀ (x_k - x_c)
    sigma, gamma, _ = image_moments((xc[:, :2] / xc[:, 2:3])[None])
    f = core.f
    centroid = float(np.linalg.norm(np.asarray(cfg.sigma_d) - sigma[0]) * f)
    return centroid, float(abs(cfg.gamma_d - float(gamma[0])) * f**2)


def ring_min_gap_deg(points) -> float:
    """Smallest angle (deg) between angular neighbours of the points about their centroid
    (360/N for N points evenly spread on a circle; 0 for two at the same angle)."""
    d = np.asarray(points, dtype=float)
    d = d - d.mean(axis=0)
    theta = np.sort(np.arctan2(d[:, 1], d[:, 0]))
    gaps = np.diff(np.concatenate([theta, theta[:1] + 2.0 * np.pi]))
    return float(np.degrees(gaps.min()))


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
    # The random phase's UGV commands are the scenario's (replaced below): the policy
    # gives them no separation term, so the UAV compensates nothing that is not applied.
    random_phase = AnalyticPolicy(
        env,
        scheme=1,
        formation=False,
        variance_target_px2=scenario.random_phase_variance_px2,
        **{**gains, "separation_margin_m": None},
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
            if step == scenario.random_steps:
                control.continue_from(random_phase)  # one vehicle, one attitude filter
            actions = control.act(obs)
            out = control.last_output
            active = bool(out is not None and np.any(out.avoiding))
        obs, _, _, _, infos = env.step(actions)
        step += 1
        m = infos["uav"]["metrics"]
        rows["t_s"].append(step * dt)
        rows["phase"].append(phase)
        c_level, v_level = level_camera_errors(env.core)
        rows["centroid_error_px"].append(c_level)
        rows["variance_error_px2"].append(v_level)
        rows["centroid_error_real_px"].append(m["centroid_error_px"])
        rows["variance_error_real_px2"].append(m["variance_error_px2"])
        for key in (
            "formation_error_m2",
            "uav_height_m",
            "ugvs_in_fov",
            "num_ugvs",
            "collisions",
            "ugv_contacts",
            "min_ugv_distance_m",
        ):
            rows[key].append(m[key])
        rows["ring_min_gap_deg"].append(ring_min_gap_deg(env.core.sim.ground.point_positions))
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
    # Robots kept apart (ours: the paper assumes collision-free motion). From t₀ + 5 s:
    # the random phase's motion is the scenario's, without avoidance, and the first
    # seconds of the control phase take the robots out of wherever it left them.
    after = t > t0 + 5.0
    contacts = int(run["ugv_contacts"][after].sum())
    out["no_ugv_contact_after_t0_plus_5s"] = {
        "value": contacts,
        "threshold": 0,
        "pass": bool(contacts == 0),
    }
    clearance = 2.0 * sc.sim_config().ugv.radius_m + 0.05
    dmin = float(np.min(run["min_ugv_distance_m"][after])) if after.any() else float("nan")
    out["ugv_distance_over_2r_plus_5cm_after_t0_plus_5s"] = {
        "value": dmin,
        "threshold": clearance,
        "pass": bool(dmin >= clearance),
    }
    # The formation ends as a ring, the robots spread around it (ours): at the end the
    # smallest angular gap is at least 3/4 of the even spacing 360°/N.
    gap_end = _median_at(t, run["ring_min_gap_deg"], float(t[-1]))
    even = 360.0 / sc.num_ugvs
    out["ring_spread_at_end"] = {
        "value": gap_end,
        "reference": even,
        "threshold": 0.75 * even,
        "pass": bool(gap_end >= 0.75 * even),
    }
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


def real_camera_report(run: PaperRun) -> dict:
    """The real (tilted) camera's image errors (module docstring, *Which camera*): not
    criteria, reported beside them so nothing is hidden.

    ``centroid_error_px_at_t0_plus_20s`` / ``variance_error_px2_at_t0_plus_20s`` are the
    same 1-s medians as criterion 1's; ``*_median_after_t0_plus_20s`` and
    ``centroid_error_px_p95_after_t0_plus_20s`` summarize the rest of the run; the same
    for the level camera (``level_*``) for comparison.
    """
    t = run["t_s"]
    t20 = run.scenario.random_phase_s + 20.0
    after = t > t20
    out: dict = {"camera": "real (tilted) camera"}
    for prefix, c, v in (
        ("", run["centroid_error_real_px"], run["variance_error_real_px2"]),
        ("level_", run["centroid_error_px"], run["variance_error_px2"]),
    ):
        out[f"{prefix}centroid_error_px_at_t0_plus_20s"] = _median_at(t, c, t20)
        out[f"{prefix}variance_error_px2_at_t0_plus_20s"] = _median_at(t, v, t20)
        if after.any():
            out[f"{prefix}centroid_error_px_median_after_t0_plus_20s"] = float(np.median(c[after]))
            out[f"{prefix}centroid_error_px_p95_after_t0_plus_20s"] = float(
                np.percentile(c[after], 95)
            )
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
                    f"{run['centroid_error_real_px'][i]:.4f}",
                    f"{run['variance_error_real_px2'][i]:.3f}",
                    int(run["ugv_contacts"][i]),
                    f"{run['min_ugv_distance_m'][i]:.4f}",
                    f"{run['ring_min_gap_deg'][i]:.2f}",
                ]
            )
    return p


def plot_errors(run: PaperRun, path, title: str) -> Path:
    """The paper's layout: centroid and variance on top, formation error below."""
    import_optional("matplotlib", "render").use("Agg")
    plt = import_optional("matplotlib.pyplot", "render")
    t = run["t_s"]
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(8, 5.5), sharex=True)
    top.plot(
        t,
        run["centroid_error_real_px"],
        color="tab:blue",
        lw=0.6,
        alpha=0.35,
        label="centroid error, real camera [px]",
    )
    top.plot(
        t, run["centroid_error_px"], color="tab:blue", label="centroid error, level camera [px]"
    )
    top.set_ylabel("centroid error [px]", color="tab:blue")
    top.legend(loc="upper right", fontsize=8)
    twin = top.twinx()
    twin.plot(
        t, run["variance_error_px2"], color="tab:red", label="variance error, level camera [px²]"
    )
    twin.set_ylabel("variance error [px²]", color="tab:red")
    bottom.plot(t, run["formation_error_m2"], color="tab:green")
    bottom.set_ylabel("formation error [m²]")
    bottom.set_xlabel("t [s]")
    act = run["obstacle_active"].astype(bool)
    for ax in (top, bottom):
        ax.axvline(run.scenario.random_phase_s, color="k", ls="--", lw=1)
        if act.any():
            ax.axvspan(t[act][0], t[act][-1], color="0.85", zorder=0)
    top.set_title(f"{title} ({run.scenario.uav_model} UAV)")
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
    summary = {
        "scenario": _scenario_dict(sc),
        "criteria_camera": CRITERIA_CAMERA,
        "csv_columns": COLUMN_DOC,
        "known_ids": evaluate(known),
    }
    real = {"known_ids": real_camera_report(known)}
    cases = ["known_ids"]
    if reconstructed_mode is not None:
        rec = run_paper(sc, reconstructed_mode, on_step=on_step)
        runs.append(rec)
        write_csv(rec, out / "reconstructed_ids.csv")
        plot_errors(rec, out / "fig5.png", "Fig. 5 — reconstructed UGV identities")
        summary["reconstructed_ids"] = evaluate(rec)
        real["reconstructed_ids"] = real_camera_report(rec)
        cases.append("reconstructed_ids")
    summary["real_camera"] = real
    plot_height(runs, out / "height.png")
    if gif and known.frames:
        from .rollout import write_video

        write_video(out / "paper_run.gif", known.frames, fps=12)
    summary["all_pass"] = bool(all(summary[c]["all_pass"] for c in cases))
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    return summary


def _scenario_dict(sc: PaperScenario) -> dict:
    d = {}
    for f in sc.__dataclass_fields__:
        v = getattr(sc, f)
        d[f] = {"center": list(v.center), "radius": v.radius} if hasattr(v, "radius") else v
    return d
