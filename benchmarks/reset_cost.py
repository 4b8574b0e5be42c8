"""Cost of the vector env's autoreset: the per-world draw of the starts as it was
(``draw_start_reference`` of ``tests/envs/_start_reference.py``, the test oracle) against
the batched :func:`~uavugv_env.envs.start.draw_starts`, side by side in one process.

A table printer, not a test. ``gym.make_vec("UavUgv-v0", num_envs=B,
vectorization_mode="vector_entry_point", observation_mode="anonymous",
ground_backend="kinematic")`` is stepped 120 times with random actions (the loop of
``benchmarks/throughput.py``'s ``_step_timed``), then:

- the reset of k = 20 worlds: the starts alone, and the starts plus
  ``Core.reset_worlds``, in µs per world (best of five bursts, each from the same
  generator states);
- ``env.step`` with random actions (about 20 worlds end per step at B = 4096), the
  autoreset drawing its starts one way or the other, alternating bursts of 10 steps
  after 3 warm-up steps; the median env-steps/s of the bursts;
- ``env.reset(seed=1)`` of every world.

    nice python benchmarks/reset_cost.py [--num-envs 4096] [--bursts 6]
"""

from __future__ import annotations

import argparse
import sys
import time
import timeit
from pathlib import Path

import gymnasium as gym
import numpy as np

import uavugv_env  # noqa: F401
from uavugv_env.envs import vector as vector_mod
from uavugv_env.envs.start import draw_starts

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "envs"))
from _start_reference import draw_start_reference  # noqa: E402


def per_world_starts(config, camera, gens, options=None) -> list:
    """The starts as the vector env drew them before: one reference draw per world."""
    return [draw_start_reference(config, camera, g, options) for g in gens]


DRAWS = {"per-world (before)": per_world_starts, "draw_starts (now)": draw_starts}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--num-envs", type=int, default=4096)
    ap.add_argument("--bursts", type=int, default=6)
    args = ap.parse_args()
    b = args.num_envs
    env = gym.make_vec(
        "UavUgv-v0",
        num_envs=b,
        vectorization_mode="vector_entry_point",
        observation_mode="anonymous",
        ground_backend="kinematic",
    )
    u = env.unwrapped
    rng = np.random.default_rng(0)
    acts = [
        rng.uniform(-1, 1, (b, env.single_action_space.shape[0])).astype(np.float32)
        for _ in range(8)
    ]
    env.reset(seed=0)
    for i in range(120):
        env.step(acts[i % 8])
    k = min(20, b)
    idx = np.linspace(0, b - 1, k).astype(np.int64)
    print(f"| reset of k = {k} worlds (B = {b}) | starts (µs/world) | + Core.reset_worlds |")
    print("|---|---|---|")
    for name, draw in DRAWS.items():
        gens = [u.gens[i] for i in idx]
        saved = [g.bit_generator.state for g in gens]

        def starts(gens=gens, saved=saved, draw=draw):
            for g, s in zip(gens, saved, strict=True):
                g.bit_generator.state = s
            return draw(u.config, u.camera, gens)

        def full(gens=gens, starts=starts):
            u.core.reset_worlds(idx, gens, starts())

        t_s = min(timeit.repeat(starts, number=5, repeat=5)) / 5
        t_f = min(timeit.repeat(full, number=5, repeat=5)) / 5
        print(f"| {name} | {t_s / k * 1e6:.1f} | {t_f / k * 1e6:.1f} |")
    env.reset(seed=0)
    for i in range(120):
        env.step(acts[i % 8])
    rates: dict[str, list] = {name: [] for name in DRAWS}
    ends = dict.fromkeys(DRAWS, 0)
    try:
        for _ in range(args.bursts):
            for name, draw in DRAWS.items():
                vector_mod.draw_starts = draw
                for i in range(3):
                    env.step(acts[i % 8])
                t0 = time.perf_counter()
                for i in range(10):
                    _, _, term, trunc, _ = env.step(acts[i % 8])
                    ends[name] += int((term | trunc).sum())
                rates[name].append(10 * b / (time.perf_counter() - t0))
    finally:
        vector_mod.draw_starts = draw_starts
    print()
    print(f"| env.step, B = {b} | env-steps/s (median) | ms/step | worlds ended per step |")
    print("|---|---|---|---|")
    for name, r in rates.items():
        med = float(np.median(r))
        per = ends[name] / (10 * args.bursts)
        print(f"| {name} | {med:,.0f} | {1e3 * b / med:.2f} | {per:.1f} |")
    names = list(DRAWS)
    print(f"\nratio: {np.median(rates[names[1]]) / np.median(rates[names[0]]):.2f}x")
    print()
    print(f"| env.reset(seed=1), B = {b} | s (best of 2) |")
    print("|---|---|")
    try:
        for name, draw in DRAWS.items():
            vector_mod.draw_starts = draw
            best = np.inf
            for _ in range(2):
                t0 = time.perf_counter()
                env.reset(seed=1)
                best = min(best, time.perf_counter() - t0)
            print(f"| {name} | {best:.3f} |")
    finally:
        vector_mod.draw_starts = draw_starts
    env.close()


if __name__ == "__main__":
    main()
