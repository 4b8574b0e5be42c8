"""Steps per second of ``BatchKinematicGround.step`` alone: numpy reference vs numba.

A table printer, not a test: B ∈ {1, 64, 1024, 4096} worlds of N = 4 UGVs in a 10 m
arena without obstacles, at uniform random starts (a few worlds have contacts), random
point-velocity commands in [-1, 1]² · max_point_speed_mps, the numpy reference
(``step_reference`` of ``tests/sim/_kinematic_reference.py``, the test oracle) against the compiled step at 1 and 2 numba threads, measured side
by side in one process after a warm-up (the JIT compile excluded; it is printed),
as the best of five bursts per cell.
Also the pinned-robot case (a row of four pressed into a corner along a wall, which
makes the projection run to its iteration cap) at B = 1.

    nice python benchmarks/ground_kernels.py [--seconds 1.0]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from uavugv_env.sim.config import SimConfig, WorldConfig
from uavugv_env.sim.kinematic_ground import BatchKinematicGround
from uavugv_env.sim.threads import set_num_threads

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "sim"))
from _kinematic_reference import ReferenceKinematicGround  # noqa: E402


def make(b: int, n: int = 4, arena: float = 5.0, seed: int = 0, cls=BatchKinematicGround):
    cfg = SimConfig(
        num_ugvs=n, world=WorldConfig(arena_half_size_m=arena, ground_backend="kinematic")
    )
    g = cls(cfg, b)
    rng = np.random.default_rng(seed)
    xy = rng.uniform(-arena + 0.5, arena - 0.5, (b, n, 2))
    th = rng.uniform(-np.pi, np.pi, (b, n, 1))
    g.reset(np.arange(b), np.concatenate([xy, th], axis=2), [()] * b)
    return g, rng


def rate(step, commands, seconds: float, bursts: int = 5) -> float:
    """Steps per second of ``step`` cycling over ``commands``: the best of ``bursts``
    bursts of about ``seconds / bursts`` each (robust to a shared, loaded machine)."""
    step(commands[0])  # warm-up
    best, k = 0.0, 0
    for _ in range(bursts):
        m, t0 = 0, time.perf_counter()
        while True:
            step(commands[k % len(commands)])
            k += 1
            m += 1
            el = time.perf_counter() - t0
            if el >= seconds / bursts and m >= 2:
                break
        best = max(best, m / el)
    return best


def pinned(b: int = 1, cls=BatchKinematicGround):
    """A row of 4 along the top wall driven into the corner: the projection's worst
    case (it reaches its iteration cap in every step)."""
    cfg = SimConfig(
        num_ugvs=4, world=WorldConfig(arena_half_size_m=2.0, ground_backend="kinematic")
    )
    g = cls(cfg, b)
    h = 2.0 - cfg.ugv.radius_m
    poses = np.array([[h - 0.3 * i, h, 0.0] for i in range(4)])  # a row along the wall
    g.reset(np.arange(b), np.repeat(poses[None], b, 0), [()] * b)
    u = np.repeat(np.array([[0.5, 0.5]] * 4)[None], b, 0)
    return g, u


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=1.0, help="time per cell (s)")
    args = ap.parse_args()
    t0 = time.perf_counter()
    g, rng = make(1)
    g.step(np.zeros((1, 4, 2)))
    print(f"first compiled step (import + JIT or cache load): {time.perf_counter() - t0:.2f} s")
    speed = SimConfig().ugv.max_point_speed_mps
    print(
        f"{'B':>6} {'numpy':>10} {'numba 1t':>10} {'numba 2t':>10} {'x 1t':>6} {'x 2t':>6}  steps/s"
    )
    for b in (1, 64, 1024, 4096):
        cmds = [rng.uniform(-1, 1, (b, 4, 2)) * speed for _ in range(8)]
        ref, _ = make(b, cls=ReferenceKinematicGround)
        fast, _ = make(b)
        r_np = rate(ref.step_reference, cmds, args.seconds)
        set_num_threads(1)
        r_1 = rate(fast.step, cmds, args.seconds)
        set_num_threads(2)
        r_2 = rate(fast.step, cmds, args.seconds)
        print(
            f"{b:>6} {r_np:>10.0f} {r_1:>10.0f} {r_2:>10.0f} {r_1 / r_np:>6.1f} {r_2 / r_np:>6.1f}"
        )
    set_num_threads(1)
    ref, u = pinned(cls=ReferenceKinematicGround)
    fast, _ = pinned()
    r_np = rate(ref.step_reference, [u], args.seconds)
    r_1 = rate(fast.step, [u], args.seconds)
    print(f"pinned robot, B=1: numpy {1e3 / r_np:.2f} ms/step, numba {1e3 / r_1:.3f} ms/step")


if __name__ == "__main__":
    main()
