"""Throughput of the environments: steps per second, next to mpe2's simple_spread_v3.

For each observation mode and team size, the PettingZoo parallel env and the Gymnasium
env are stepped with pre-sampled random actions (episodes reset when they end; the
reset's cost is included). When mpe2 is installed (``pip install --no-deps mpe2``, since
its pygame-ce dependency would replace pygame), its ``simple_spread_v3`` parallel env
(N = 4, continuous actions) is measured in the same run and every row gets the ratio.

Usage::

    python benchmarks/throughput.py                 # full table
    python benchmarks/throughput.py --steps 500     # quicker

Prints a markdown table.
"""

from __future__ import annotations

import argparse
import time


def _time_parallel(make, steps: int, seed: int = 0) -> float:
    env = make()
    obs, _ = env.reset(seed=seed)
    for i, a in enumerate(env.possible_agents):
        env.action_space(a).seed(seed + i)
    acts = [{a: env.action_space(a).sample() for a in env.possible_agents} for _ in range(64)]
    # warm-up
    for i in range(20):
        if not env.agents:
            env.reset()
        env.step({a: acts[i % 64][a] for a in env.agents})
    t0 = time.perf_counter()
    for i in range(steps):
        if not env.agents:
            env.reset()
        env.step({a: acts[i % 64][a] for a in env.agents})
    return steps / (time.perf_counter() - t0)


def _time_gym(make, steps: int, seed: int = 0) -> float:
    env = make()
    env.reset(seed=seed)
    env.action_space.seed(seed)
    acts = [env.action_space.sample() for _ in range(64)]
    for i in range(20):
        _, _, term, trunc, _ = env.step(acts[i % 64])
        if term or trunc:
            env.reset()
    t0 = time.perf_counter()
    for i in range(steps):
        _, _, term, trunc, _ = env.step(acts[i % 64])
        if term or trunc:
            env.reset()
    return steps / (time.perf_counter() - t0)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=2000, help="timed steps per row")
    parser.add_argument("--sizes", type=int, nargs="+", default=[4, 16], help="team sizes N")
    parser.add_argument("--modes", nargs="+", default=["known_ids", "anonymous", "image"])
    args = parser.parse_args(argv)

    import gymnasium as gym

    import uavugv_env

    rows = []
    mpe = None
    try:
        from mpe2 import simple_spread_v3

        mpe = _time_parallel(
            lambda: simple_spread_v3.parallel_env(N=4, continuous_actions=True, max_cycles=25),
            args.steps,
        )
        rows.append(("mpe2 simple_spread_v3 (parallel)", 4, "-", mpe))
    except ImportError:
        pass
    for mode in args.modes:
        for n in args.sizes:
            kw = dict(num_ugvs=n, observation_mode=mode)
            sps = _time_parallel(lambda kw=kw: uavugv_env.parallel_env(**kw), args.steps)
            rows.append(("uavugv parallel_env", n, mode, sps))
            sps = _time_gym(lambda kw=kw: gym.make("UavUgv-v0", **kw), args.steps)
            rows.append(("uavugv UavUgv-v0 (gym)", n, mode, sps))

    print("| env | N | observation_mode | steps/s | × mpe2 simple_spread |")
    print("|---|---|---|---|---|")
    for name, n, mode, sps in rows:
        ratio = f"{sps / mpe:.2f}" if mpe else "n/a"
        print(f"| {name} | {n} | {mode} | {sps:,.0f} | {ratio} |")
    if mpe is None:
        print("\n(mpe2 not installed: `pip install --no-deps mpe2` to measure the comparison)")


if __name__ == "__main__":
    main()
