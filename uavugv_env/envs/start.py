"""The episode's starting state, drawn from one world's generator.

Shared by the single envs (:class:`~uavugv_env.envs.core.UavUgvCore`) and the batched
vector env (:class:`~uavugv_env.envs.vector.UavUgvVectorEnv`), so that a world of the
vector env and a single env given the same seed start from the same state. The draws
are made in a fixed order: the localization filter's seed (drawn in every observation
mode so that the world's stream does not depend on the mode), the UAV's height, its yaw,
the random obstacles, the UGVs' poses.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..scenarios import sample_poses_in_polygon
from ..sim import CircleObstacle, PinholeCamera
from ..sim.geometry import camera_rotation
from .config import EnvConfig

__all__ = ["Start", "draw_start"]


@dataclass(frozen=True)
class Start:
    """A drawn starting state.

    Attributes:
        filter_seed: seed of the localization filter's own generator.
        uav_position: (3,) m, world frame.
        uav_yaw: rad.
        ugv_poses: (N, 3) axle poses (x, y, θ).
        obstacles: the run's obstacles (the config's, then the random circles).
    """

    filter_seed: int
    uav_position: np.ndarray
    uav_yaw: float
    ugv_poses: np.ndarray
    obstacles: tuple


def draw_start(
    config: EnvConfig, camera: PinholeCamera, rng: np.random.Generator, options: dict | None = None
) -> Start:
    """Draw a start (see the env docstring's *Starting State*).

    ``options`` may set ``"uav_position"`` (3,), ``"uav_yaw"``, ``"ugv_poses"`` (N, 3)
    and ``"obstacles"`` to fix parts of the start (their values are validated by the
    simulator). Other keys are ignored: wrappers and checkers pass options of their own
    (PettingZoo's API test passes ``{"options": 1}``).
    """
    cfg = config
    opts = dict(options or {})
    filter_seed = int(rng.integers(2**63))
    lo, hi = cfg.init_height_m
    height = float(rng.uniform(lo, hi))
    yaw = float(rng.uniform(-np.pi, np.pi)) if cfg.random_yaw else 0.0
    uav_pos = np.array([0.0, 0.0, height])
    if "uav_position" in opts:
        uav_pos = np.asarray(opts["uav_position"], dtype=float)
    if "uav_yaw" in opts:
        yaw = float(opts["uav_yaw"])
    footprint = camera.footprint(uav_pos, camera_rotation(0.0, 0.0, yaw))
    centre = footprint.mean(axis=0)
    region = centre + cfg.init_spread * (footprint - centre)
    obstacles = tuple(cfg.sim.world.obstacles)
    if "obstacles" in opts:
        obstacles = tuple(opts["obstacles"])
    elif cfg.num_random_obstacles:
        obstacles = obstacles + _random_obstacles(cfg, rng, footprint)
    if "ugv_poses" in opts:
        poses = np.asarray(opts["ugv_poses"], dtype=float)
    else:
        poses = sample_poses_in_polygon(
            rng, cfg.num_ugvs, region, cfg.sim.ugv.radius_m, obstacles=obstacles
        )
    return Start(filter_seed, uav_pos, yaw, poses, obstacles)


def _random_obstacles(cfg: EnvConfig, rng: np.random.Generator, footprint) -> tuple:
    """``cfg.num_random_obstacles`` circles, each outside the starting footprint's reach."""
    a = cfg.sim.world.arena_half_size_m
    reach = float(np.max(np.linalg.norm(footprint, axis=1)))
    out = []
    for _ in range(cfg.num_random_obstacles):
        r = float(rng.uniform(*cfg.obstacle_radius_m))
        for _try in range(100):
            c = rng.uniform(-a + r, a - r, size=2)
            if np.linalg.norm(c) > reach + r + 0.3:
                break
        out.append(CircleObstacle(center=(float(c[0]), float(c[1])), radius=r))
    return tuple(out)
