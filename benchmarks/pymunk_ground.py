"""The pymunk ground's step time: GroundWorld, PymunkGrounds and the single env.

Rows:

- ``GroundWorld.step`` at N ∈ {4, 16}, in an open arena and among 6 obstacles (random
  starts, random commands up to the saturation speed);
- :class:`~uavugv_env.sim.ground.PymunkGrounds` at B ∈ {1, 64, 256} (N = 4, open and
  with obstacles), per batch step and per world-step; the "before" of this row is the
  vector env's ``_PymunkGrounds`` (a loop over the baseline's GroundWorlds);
- the single env ``uavugv_env.parallel_env()`` (default config, pymunk ground), steps per
  second with random actions (episodes reset when they end).

``--baseline REV`` also times the GroundWorld of git revision REV (its
``uavugv_env/sim/ground.py``, loaded as a module next to the current one) in the same
process, alternating the two in rounds, and prints the ratio. Times are this process's
CPU time (steadier than wall time on a shared machine; the code is single-threaded).
Warm-up is excluded; the figure of a cell is the median over the rounds. Compare the
ratios of one run, not absolute numbers across runs (the load average is printed).

Usage::

    nice python benchmarks/pymunk_ground.py --baseline 96a71c8
    nice python benchmarks/pymunk_ground.py --rounds 3 --quick
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import uavugv_env  # noqa: E402
from uavugv_env.envs import vector  # noqa: E402
from uavugv_env.sim import ground, simulator  # noqa: E402
from uavugv_env.sim.config import (  # noqa: E402
    CircleObstacle,
    PolygonObstacle,
    SimConfig,
    WorldConfig,
)

OBSTACLES = (
    CircleObstacle((2.0, 2.0), 0.6),
    CircleObstacle((-2.5, 1.0), 0.4),
    CircleObstacle((0.5, -3.0), 0.5),
    PolygonObstacle(((-3.0, -3.0), (-1.8, -3.0), (-1.8, -1.8), (-3.0, -2.2))),
    PolygonObstacle(((3.0, -1.0), (4.0, -0.2), (3.0, 0.5))),
    PolygonObstacle(((-0.6, 3.0), (0.6, 3.0), (0.0, 4.0))),
)


def _clock() -> float:
    """This process's CPU time (s): on a shared machine far steadier than wall time."""
    return time.process_time()


def load_baseline(rev: str):
    """The GroundWorld module of git revision ``rev``, as ``uavugv_env.sim._ground_baseline``."""
    src = subprocess.run(
        ["git", "-C", str(ROOT), "show", f"{rev}:uavugv_env/sim/ground.py"],
        check=True,
        capture_output=True,
        text=True,
    ).stdout
    path = Path(tempfile.mkdtemp()) / "ground_baseline.py"
    path.write_text(src)
    spec = importlib.util.spec_from_file_location("uavugv_env.sim._ground_baseline", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


def sim_config(n: int, obstacles: bool) -> SimConfig:
    world = WorldConfig(obstacles=OBSTACLES if obstacles else ())
    return SimConfig(num_ugvs=n, world=world)


def starts(cfg: SimConfig, b: int, seed: int) -> np.ndarray:
    """(b, N, 3) random starts clear of the obstacles."""
    rng = np.random.default_rng(seed)
    lim = 0.8 * (cfg.world.arena_half_size_m - cfg.ugv.radius_m)
    out = np.empty((b, cfg.num_ugvs, 3))
    for i in range(b):
        for k in range(cfg.num_ugvs):
            while True:
                p = rng.uniform(-lim, lim, 2)
                clear = all(
                    ob.signed_distance(p[None])[0] > cfg.ugv.radius_m + 0.05
                    for ob in cfg.world.obstacles
                )
                if clear:
                    break
            out[i, k] = (*p, rng.uniform(-np.pi, np.pi))
    return out


def commands(cfg: SimConfig, steps: int, shape: tuple, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.uniform(-1.0, 1.0, (steps,) + shape + (2,)) * cfg.ugv.max_point_speed_mps


def time_world(cls, cfg: SimConfig, steps: int) -> float:
    """Seconds per GroundWorld.step (after 10 warm-up steps)."""
    w = cls(cfg)
    w.reset(starts(cfg, 1, 0)[0], cfg.world.obstacles)
    u = commands(cfg, steps + 10, (cfg.num_ugvs,), 1)
    for c in u[:10]:
        w.step(c)
    t = _clock()
    for c in u[10:]:
        w.step(c)
    return (_clock() - t) / steps


def time_batch(make, cfg: SimConfig, b: int, steps: int) -> float:
    """Seconds per batch step of ``make(cfg, b)`` (after 2 warm-up steps)."""
    g = make(cfg, b)
    g.reset(np.arange(b), starts(cfg, b, 0), [cfg.world.obstacles] * b)
    u = commands(cfg, steps + 2, (b, cfg.num_ugvs), 1)
    idx = np.arange(b)
    for c in u[:2]:
        g.step(c, idx)
    t = _clock()
    for c in u[2:]:
        g.step(c, idx)
    return (_clock() - t) / steps


def time_env(steps: int) -> float:
    """Steps per CPU-second of ``uavugv_env.parallel_env()`` with random actions."""
    env = uavugv_env.parallel_env()
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    agents = list(env.possible_agents)
    acts = [
        {a: rng.uniform(-1, 1, env.action_space(a).shape).astype(np.float32) for a in agents}
        for _ in range(steps + 20)
    ]
    seed = 1

    def run(batch):
        nonlocal seed
        for act in batch:
            _, _, term, trunc, _ = env.step({a: act[a] for a in env.agents})
            if not env.agents or any(term.values()) or any(trunc.values()):
                env.reset(seed=seed)
                seed += 1

    run(acts[:20])
    t = _clock()
    run(acts[20:])
    return steps / (_clock() - t)


def rounds(fns: dict, r: int) -> dict:
    """Median of ``r`` alternating rounds of each function."""
    got = {k: [] for k in fns}
    for _ in range(r):
        for k, f in fns.items():
            got[k].append(f())
    return {k: statistics.median(v) for k, v in got.items()}


class _OldGrounds:
    """The vector env's ``_PymunkGrounds`` over a given GroundWorld class."""

    def __init__(self, cls):
        self.cls = cls

    def __call__(self, cfg, b):
        saved = vector.GroundWorld
        vector.GroundWorld = self.cls
        try:
            return vector._PymunkGrounds(cfg, b)
        finally:
            vector.GroundWorld = saved


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--baseline", help="git revision whose GroundWorld is 'before'")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--quick", action="store_true", help="fewer steps, no B = 256")
    args = ap.parse_args(argv)
    old = load_baseline(args.baseline) if args.baseline else None
    scale = 0.3 if args.quick else 1.0
    print(f"load average {os.getloadavg()[0]:.2f}; baseline {args.baseline or '-'}")
    print()
    print("| what | before (CPU µs) | after (CPU µs) | after / before |")
    print("|---|---|---|---|")

    def row(name, fns, per=1.0, unit=1e6):
        res = rounds(fns, args.rounds)
        after = res["after"] * unit / per
        if "before" in res:
            before = res["before"] * unit / per
            print(f"| {name} | {before:.1f} | {after:.1f} | {after / before:.2f} |")
        else:
            print(f"| {name} | - | {after:.1f} | - |")

    for n in (4, 16):
        for obst in (False, True):
            cfg = sim_config(n, obst)
            steps = max(20, int(300 * scale))
            fns = {"after": lambda cfg=cfg, s=steps: time_world(ground.GroundWorld, cfg, s)}
            if old is not None:
                fns["before"] = lambda cfg=cfg, s=steps: time_world(old.GroundWorld, cfg, s)
            where = "obstacles" if obst else "open"
            row(f"GroundWorld.step N={n} {where}", fns)
    for obst in (False, True):
        cfg = sim_config(4, obst)
        for b in (1, 64) if args.quick else (1, 64, 256):
            steps = max(3, int(scale * 3000 / b))
            fns = {
                "after": lambda cfg=cfg, b=b, s=steps: time_batch(ground.PymunkGrounds, cfg, b, s)
            }
            if old is not None:
                fns["before"] = lambda cfg=cfg, b=b, s=steps: time_batch(
                    _OldGrounds(old.GroundWorld), cfg, b, s
                )
            where = "obstacles" if obst else "open"
            row(f"PymunkGrounds B={b} N=4 {where}, per world-step", fns, per=b)
    steps = max(200, int(1500 * scale))
    saved = simulator.GroundWorld
    fns = {"after": lambda: 1.0 / time_env(steps)}
    if old is not None:

        def before():
            simulator.GroundWorld = old.GroundWorld
            try:
                return 1.0 / time_env(steps)
            finally:
                simulator.GroundWorld = saved

        fns["before"] = before
    res = rounds(fns, args.rounds)
    after = 1.0 / res["after"]
    if old is not None:
        bef = 1.0 / res["before"]
        print(f"| parallel_env() steps per CPU-s | {bef:.0f} | {after:.0f} | {after / bef:.2f} |")
    else:
        print(f"| parallel_env() steps per CPU-s | - | {after:.0f} | - |")
    print(f"\nload average {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
