"""The per-world starting-state draw as it was before the batched one (the test oracle
of :func:`uavugv_env.envs.start.draw_start` and :func:`~uavugv_env.envs.start.draw_starts`).

The draws are made on a deep copy of the generator, which replaces the caller's state
only when the whole start is valid, and the UGV poses come from the readable rejection
sampler :func:`~uavugv_env.scenarios.placement.sample_poses_reference`.
"""

from __future__ import annotations

import copy

import numpy as np

from uavugv_env.envs.start import (
    Start,
    _check_capacity,
    _clip_to_square,
    _random_obstacles,
    _start_limit,
    check_start_options,
    check_ugv_poses,
)
from uavugv_env.scenarios.placement import sample_poses_reference
from uavugv_env.sim.geometry import camera_rotation


def draw_start_reference(config, camera, rng, options=None) -> Start:
    """One world's start, drawn step by step (see the module docstring)."""
    cfg = config
    opts = check_start_options(cfg, options)
    gen = copy.deepcopy(rng)
    filter_seed = int(gen.integers(2**63))
    lo, hi = cfg.init_height_m
    height = float(gen.uniform(lo, hi))
    yaw = float(gen.uniform(-np.pi, np.pi)) if cfg.random_yaw else 0.0
    uav_pos = opts.get("uav_position", np.array([0.0, 0.0, height]))
    yaw = opts.get("uav_yaw", yaw)
    footprint = camera.footprint(uav_pos, camera_rotation(0.0, 0.0, yaw))
    obstacles = tuple(cfg.sim.world.obstacles)
    if "obstacles" in opts:
        obstacles = opts["obstacles"]
    elif cfg.num_random_obstacles:
        obstacles = obstacles + _random_obstacles(cfg, gen, footprint)
    if "ugv_poses" in opts:
        poses = check_ugv_poses(cfg, opts["ugv_poses"], obstacles, name="options['ugv_poses']")
    else:
        centre = footprint.mean(axis=0)
        region = _clip_to_square(centre + cfg.init_spread * (footprint - centre), _start_limit(cfg))
        if region is None:
            raise ValueError(
                f"the starting region (camera footprint at {uav_pos.tolist()!r} shrunk by "
                f"init_spread={cfg.init_spread!r}) does not meet the arena "
                f"(arena_half_size_m={cfg.sim.world.arena_half_size_m!r})"
            )
        try:
            _check_capacity(cfg, region)
            poses = sample_poses_reference(
                gen, cfg.num_ugvs, region, cfg.sim.ugv.radius_m, obstacles=obstacles
            )
        except ValueError as exc:
            raise ValueError(
                f"no start found for num_ugvs={cfg.num_ugvs} at the UAV height "
                f"{float(uav_pos[2]):.3g} m (init_height_m={cfg.init_height_m!r}, "
                f"init_spread={cfg.init_spread!r}, {len(obstacles)} obstacles): {exc}; "
                "start higher, spread wider or use fewer robots"
            ) from None
    rng.bit_generator.state = gen.bit_generator.state
    return Start(filter_seed, uav_pos, yaw, poses, obstacles)
