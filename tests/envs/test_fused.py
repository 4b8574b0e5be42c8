"""The fused sensing kernel (envs/_fused.py) against the generic path of the core.

Two cores of the same config, one forced onto the generic path (``fused=False``), step
the same random worlds (circle obstacles, clutter, missed detections) with the same
actions, through partial steps and resets of some worlds; every observation bit, metric,
reward term and the derived state must agree.
"""

from __future__ import annotations

import numpy as np
import pytest

from uavugv_env.envs import core as core_mod
from uavugv_env.envs.config import make_env_config
from uavugv_env.envs.core import Core
from uavugv_env.envs.start import draw_start
from uavugv_env.sim.config import CircleObstacle, PolygonObstacle

STATE = (
    "rewards",
    "uav_state",
    "task",
    "est_height",
    "est_rot",
    "id_features",
    "id_visible",
    "true_visible",
    "out_of_view_steps",
    "steps",
)


def _assert_same(a: Core, b: Core, when: str) -> None:
    np.testing.assert_array_equal(a.obs.view(np.uint32), b.obs.view(np.uint32), err_msg=when)
    for k in a.metrics:
        np.testing.assert_array_equal(a.metrics[k], b.metrics[k], err_msg=f"{when}: {k}")
    for k in a.reward_terms:
        np.testing.assert_array_equal(a.reward_terms[k], b.reward_terms[k], err_msg=f"{when}: {k}")
    for k in STATE:
        np.testing.assert_array_equal(getattr(a, k), getattr(b, k), err_msg=f"{when}: {k}")
    np.testing.assert_array_equal(a.true_features, b.true_features, err_msg=when)
    np.testing.assert_array_equal(a.world.odometry_poses, b.world.odometry_poses, err_msg=when)


def _reset(core: Core, cfg, index, seeds) -> None:
    gens = [np.random.default_rng(s) for s in seeds]
    starts = [draw_start(cfg, core.camera, g) for g in gens]
    core.reset_worlds(np.asarray(index), gens, starts)


@pytest.mark.parametrize("mode", ["known_ids", "anonymous"])
@pytest.mark.parametrize("noise", ["per_world", "batched"])
def test_fused_equals_generic(mode, noise, monkeypatch):
    # Small chunks: the batched noise is drawn a chunk at a time on both paths.
    monkeypatch.setattr(core_mod, "CHUNK_WORLDS", 3)
    b = 7
    cfg = make_env_config(
        observation_mode=mode,
        ground_backend="kinematic",
        num_ugvs=4,
        num_random_obstacles=8,
        obstacle_radius_m=(0.3, 0.8),
        obstacle_sensing_m=5.0,
        clutter_rate=1.5,
        detection_prob=0.8,
    )
    generic, fused = Core(cfg, b, noise, fused=False), Core(cfg, b, noise, fused=True)
    assert fused.fused and not generic.fused
    for c in (generic, fused):
        c.world.seed_batch_noise(range(b))
        _reset(c, cfg, np.arange(b), range(100, 100 + b))
    _assert_same(generic, fused, "reset")
    assert generic.metrics["min_ugv_distance_m"].min() > 0
    rng = np.random.default_rng(5)
    seen_clutter = seen_obstacle = False
    for t in range(12):
        a = rng.uniform(-1, 1, (b, 3 + 2 * cfg.num_ugvs))
        index = None if t % 3 else np.sort(rng.choice(b, 4, replace=False))
        for c in (generic, fused):
            c.step(a, index)
        _assert_same(generic, fused, f"step {t}")
        if t % 4 == 3:  # reset some worlds, as an autoreset does
            idx = np.flatnonzero(rng.random(b) < 0.5)
            seeds = rng.integers(0, 2**31, idx.size)
            for c in (generic, fused):
                _reset(c, cfg, idx, seeds)
            _assert_same(generic, fused, f"reset after step {t}")
        uav, ugv = generic.split(generic.obs)
        seen_obstacle |= bool(np.any(ugv[..., generic.ugv_layout.slices["obstacle"]] != 0))
        if mode == "anonymous":
            mask = uav[:, generic.uav_layout.slices["mask"]]
            seen_clutter |= bool(np.any(mask.sum(axis=1) > cfg.num_ugvs))
    assert seen_obstacle  # the circles were in range at some point
    if mode == "anonymous":
        assert seen_clutter


def test_fused_falls_back_for_polygons():
    """A world with a polygon obstacle runs the generic path (same results)."""
    cfg = make_env_config(observation_mode="anonymous", ground_backend="kinematic")
    b = 2
    cores = [Core(cfg, b, "per_world", fused=f) for f in (False, True)]
    square = PolygonObstacle(((2.0, 2.0), (3.0, 2.0), (3.0, 3.0), (2.0, 3.0)))
    obstacles = ((CircleObstacle((1.0, 1.0), 0.3),), (square,))
    for c in cores:
        gens = [np.random.default_rng(s) for s in (1, 2)]
        starts = [
            draw_start(cfg, c.camera, g, {"obstacles": ob})
            for g, ob in zip(gens, obstacles, strict=True)
        ]
        c.reset_worlds(np.arange(b), gens, starts)
    assert cores[1]._has_polygon
    a = np.full((b, 3 + 2 * cfg.num_ugvs), 0.3)
    for c in cores:
        c.step(a)
    _assert_same(cores[0], cores[1], "polygon")


def test_fused_default_and_modes():
    cfg = make_env_config(observation_mode="anonymous", ground_backend="kinematic")
    assert Core(cfg, 2).fused and not Core(cfg, 1).fused
    assert not Core(cfg, 2, fused=False).fused
    est = make_env_config(observation_mode="image", ground_backend="kinematic")
    assert not Core(est, 2, fused=True).fused


def test_fused_copies_continue():
    """deepcopy and pickle of a fused core mid-run continue bit-identically."""
    import copy
    import pickle

    cfg = make_env_config(
        observation_mode="anonymous", ground_backend="kinematic", clutter_rate=1.0
    )
    b = 4
    core = Core(cfg, b, "batched", fused=True)
    core.world.seed_batch_noise(range(b))
    _reset(core, cfg, np.arange(b), range(b))
    rng = np.random.default_rng(0)
    core.step(rng.uniform(-1, 1, (b, 3 + 2 * cfg.num_ugvs)))
    copies = [copy.deepcopy(core), pickle.loads(pickle.dumps(core))]
    for t in range(3):
        a = rng.uniform(-1, 1, (b, 3 + 2 * cfg.num_ugvs))
        for c in (core, *copies):
            c.step(a)
        for c in copies:
            _assert_same(core, c, f"copy, step {t}")
