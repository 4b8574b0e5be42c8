"""The sensing demo: a UAV hovers over N UGVs that drive smooth random velocities among
obstacles; the camera, sonar, IMU and odometry are simulated and recorded.

:func:`run_sensing_demo` returns the time series; :func:`write_sensing_demo` also writes
``trajectory.png`` (top-down paths, obstacles, the camera footprint), ``camera_view.png``
(the anonymous detections in the image plane) and ``timeseries.csv`` to a folder.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ._optional import import_optional
from .scenarios import SmoothRandomVelocities, sample_poses_in_polygon
from .sim import CircleObstacle, PolygonObstacle, SimConfig, Simulator, WorldConfig

__all__ = ["DemoRecord", "run_sensing_demo", "write_sensing_demo", "demo_config"]


def demo_config(num_ugvs: int = 4) -> SimConfig:
    """The demo world: a 10 m arena with one round and one square obstacle."""
    world = WorldConfig(
        arena_half_size_m=5.0,
        obstacles=(
            CircleObstacle(center=(1.6, 1.0), radius=0.35),
            PolygonObstacle(vertices=((-1.9, -1.4), (-1.3, -1.4), (-1.3, -0.8), (-1.9, -0.8))),
        ),
    )
    return SimConfig(num_ugvs=num_ugvs, world=world)


@dataclass
class DemoRecord:
    """Time series of one demo run (arrays indexed by frame)."""

    config: SimConfig
    t_s: np.ndarray
    uav_position: np.ndarray  # (T, 3)
    sonar_range_m: np.ndarray  # (T,)
    ugv_poses: np.ndarray  # (T, N, 3)
    odometry_poses: np.ndarray  # (T, N, 3)
    ugvs_in_fov: np.ndarray  # (T,)
    detections: list = field(default_factory=list)  # per frame (M, 2) pixels
    collisions: np.ndarray | None = None  # (T,)
    footprint: np.ndarray | None = None  # (4, 2) at the last frame


def run_sensing_demo(
    duration_s: float = 20.0, num_ugvs: int = 4, seed: int = 0, height_m: float = 4.0
):
    """Simulate the demo and return a :class:`DemoRecord`."""
    cfg = demo_config(num_ugvs)
    sim = Simulator(cfg)
    rng = np.random.default_rng(seed)
    uav_pos = np.array([0.0, 0.0, height_m])
    footprint = sim.camera.footprint(uav_pos, np.diag([1.0, -1.0, -1.0]))
    poses = sample_poses_in_polygon(
        rng, num_ugvs, footprint * 0.6, cfg.ugv.radius_m, obstacles=cfg.world.obstacles
    )
    sim.reset(rng, uav_pos, 0.0, poses)
    motion = SmoothRandomVelocities(num_ugvs, speed_std_mps=0.25, k_home=0.15)
    motion.reset(rng)
    steps = int(round(duration_s * cfg.camera.rate_hz))
    rec = {k: [] for k in ("t", "uav", "sonar", "poses", "odo", "fov", "coll")}
    dets = []
    for _ in range(steps):
        u = motion(sim.ground.point_positions, sim.dt, rng)
        sim.step(np.zeros(3), 0.0, u)
        frame = sim.sense()
        _, _, vis = sim.true_features()
        rec["t"].append(sim.time_s)
        rec["uav"].append(sim.uav.position)
        rec["sonar"].append(frame.sonar.range_m)
        rec["poses"].append(sim.ground.poses)
        rec["odo"].append(frame.odometry_poses)
        rec["fov"].append(int(vis.sum()))
        rec["coll"].append(sum(sim.ground.step_collisions.values()))
        dets.append(frame.detections.pixels)
    return DemoRecord(
        config=cfg,
        t_s=np.array(rec["t"]),
        uav_position=np.array(rec["uav"]),
        sonar_range_m=np.array(rec["sonar"]),
        ugv_poses=np.array(rec["poses"]),
        odometry_poses=np.array(rec["odo"]),
        ugvs_in_fov=np.array(rec["fov"]),
        detections=dets,
        collisions=np.array(rec["coll"]),
        footprint=sim.camera.footprint(sim.uav.position, sim.uav.rotation),
    )


def _draw_obstacles(ax, obstacles) -> None:
    plt = import_optional("matplotlib.pyplot", "render")
    for ob in obstacles:
        if isinstance(ob, CircleObstacle):
            ax.add_patch(plt.Circle(ob.center, ob.radius, color="0.4"))
        else:
            ax.add_patch(plt.Polygon(np.asarray(ob.vertices), color="0.4"))


def write_sensing_demo(out_dir, record: DemoRecord | None = None, **kwargs) -> dict[str, Path]:
    """Run (unless ``record`` is given) and write the demo's figures and CSV.

    Returns the paths written, keyed by ``"trajectory"``, ``"camera_view"``, ``"csv"``.
    """
    import_optional("matplotlib", "render").use("Agg")
    plt = import_optional("matplotlib.pyplot", "render")
    rec = record if record is not None else run_sensing_demo(**kwargs)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    cfg = rec.config
    n = cfg.num_ugvs
    paths = {
        "trajectory": out / "trajectory.png",
        "camera_view": out / "camera_view.png",
        "csv": out / "timeseries.csv",
    }

    fig, ax = plt.subplots(figsize=(6, 6))
    a = cfg.world.arena_half_size_m
    ax.plot([-a, a, a, -a, -a], [-a, -a, a, a, -a], "k-", lw=1)
    _draw_obstacles(ax, cfg.world.obstacles)
    fp = np.vstack([rec.footprint, rec.footprint[:1]])
    ax.plot(fp[:, 0], fp[:, 1], "b--", lw=1, label="camera footprint")
    ax.plot(*rec.uav_position[-1, :2], "b^", ms=10, label="UAV")
    for k in range(n):
        (line,) = ax.plot(rec.ugv_poses[:, k, 0], rec.ugv_poses[:, k, 1], lw=1.2, label=f"ugv_{k}")
        ax.plot(
            rec.odometry_poses[:, k, 0],
            rec.odometry_poses[:, k, 1],
            ":",
            color=line.get_color(),
            lw=1,
        )
        ax.plot(*rec.ugv_poses[-1, k, :2], "o", color=line.get_color())
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title("UGV paths (solid: truth, dotted: odometry)")
    ax.legend(loc="upper right", fontsize=7)
    fig.tight_layout()
    fig.savefig(paths["trajectory"], dpi=120)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(6.4, 4.8))
    pts = [d for d in rec.detections if len(d)]
    times = [np.full(len(d), t) for d, t in zip(rec.detections, rec.t_s, strict=True) if len(d)]
    if pts:
        allp, allt = np.vstack(pts), np.concatenate(times)
        sc = ax.scatter(allp[:, 0], allp[:, 1], c=allt, s=2, cmap="viridis")
        fig.colorbar(sc, ax=ax, label="t [s]")
    w, h = cfg.camera.width_px, cfg.camera.height_px
    ax.plot([0, w, w, 0, 0], [0, 0, h, h, 0], "k-", lw=1)
    ax.set_xlim(-10, w + 10)
    ax.set_ylim(h + 10, -10)
    ax.set_aspect("equal")
    ax.set_xlabel("u [px]")
    ax.set_ylabel("v [px]")
    ax.set_title("Anonymous detections in the image (no identities)")
    fig.tight_layout()
    fig.savefig(paths["camera_view"], dpi=120)
    plt.close(fig)

    with open(paths["csv"], "w", newline="") as fh:
        wr = csv.writer(fh)
        head = [
            "t_s",
            "uav_x_m",
            "uav_y_m",
            "uav_z_m",
            "sonar_range_m",
            "ugvs_in_fov",
            "num_detections",
            "collisions",
        ]
        for k in range(n):
            head += [
                f"ugv_{k}_x_m",
                f"ugv_{k}_y_m",
                f"ugv_{k}_theta_rad",
                f"ugv_{k}_odo_x_m",
                f"ugv_{k}_odo_y_m",
                f"ugv_{k}_odo_theta_rad",
            ]
        wr.writerow(head)
        for i, t in enumerate(rec.t_s):
            row = [
                f"{t:.4f}",
                *(f"{v:.5f}" for v in rec.uav_position[i]),
                f"{rec.sonar_range_m[i]:.4f}",
                int(rec.ugvs_in_fov[i]),
                len(rec.detections[i]),
                int(rec.collisions[i]),
            ]
            for k in range(n):
                row += [f"{v:.5f}" for v in (*rec.ugv_poses[i, k], *rec.odometry_poses[i, k])]
            wr.writerow(row)
    return paths
