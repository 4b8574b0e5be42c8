"""Every UGV kept in view while identities are reconstructed (``observation_mode="estimated"``).

:class:`~uavugv_env.policies.AnalyticPolicy` on the estimated-identity env, N = 4, full
60-s episodes (1800 steps at 30 Hz), over seeds F..F+S-1 (default 0..49) and the grid

- scheme: 1 (the UAV alone) and 2 (cooperative, J†);
- detector: clean (p_D = 1, κ = 0) and p_D = 0.9 with κ = 1 false detection per frame;
- UGV motion: ``policy`` (the policy's own commands: its random exploration until the
  identities are trusted, then formation) or ``external`` (the UGVs' actions replaced by
  smooth random velocities from outside the policy,
  :class:`~uavugv_env.scenarios.SmoothRandomVelocities`, speed std 0.15 m/s, correlation
  time 2 s, reverting towards each robot's start with k_home = 0.2 1/s; the UAV still
  runs the policy).

Per cell: early terminations (a UGV lost longer than the env's ``lost_timeout_s``, or the
UAV out of its height envelope), the fraction of steps with every UGV inside the image
(pooled over the seeds, and the worst seed), the lowest UAV height, and the fraction of
steps the policy acted on trusted identities. Targets (issue 14, item 1): no early
termination and all UGVs in view in >= 0.99 of the steps, in every cell.

Usage::

    python benchmarks/estimated_in_view.py                 # 50 seeds, the full grid
    python benchmarks/estimated_in_view.py --seeds 3 --duration 20
    python benchmarks/estimated_in_view.py --schemes 1 --detectors noisy --motions external
    python benchmarks/estimated_in_view.py --first-seed 40 --seeds 1 --schemes 1 \
        --detectors noisy --motions policy      # one episode
"""

from __future__ import annotations

import argparse
import itertools
import json
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np

import uavugv_env
from uavugv_env.policies import AnalyticPolicy
from uavugv_env.scenarios import SmoothRandomVelocities

DETECTORS = {"clean": (1.0, 0.0), "noisy": (0.9, 1.0)}
TARGET_IN_VIEW = 0.99


def run_episode(job: tuple) -> dict:
    """One episode; returns its counters."""
    scheme, detector, motion, seed, duration_s, num_ugvs = job
    pd, clutter = DETECTORS[detector]
    env = uavugv_env.parallel_env(
        num_ugvs=num_ugvs,
        observation_mode="estimated",
        detection_prob=pd,
        clutter_rate=clutter,
        max_cycles=int(round(duration_s * 30.0)),
    )
    obs, _ = env.reset(seed=seed)
    pol = AnalyticPolicy(env, scheme=scheme, seed=seed)
    pol.reset()
    dt = env.config.sim.control_dt_s
    ext = SmoothRandomVelocities(num_ugvs, speed_std_mps=0.15, time_constant_s=2.0, k_home=0.2)
    rng = np.random.default_rng(10_000 + seed)
    ext.reset(rng)
    start = env.core.sim.ground.point_positions.copy()
    speed = env.config.ugv_speed
    steps = in_view = trusted = 0
    min_h = np.inf
    terminated = False
    while env.agents:
        act = pol.act(obs)
        if motion == "external":
            v = ext(env.core.sim.ground.point_positions - start, dt, rng)
            for k in range(num_ugvs):
                act[f"ugv_{k}"] = np.clip(v[k] / speed, -1, 1).astype(np.float32)
        obs, _, term, trunc, infos = env.step(act)
        m = infos["uav"]["metrics"]
        steps += 1
        in_view += m["ugvs_in_fov"] == num_ugvs
        trusted += bool(pol.identities_trusted)
        min_h = min(min_h, m["uav_height_m"])
        terminated = terminated or bool(term["uav"])
    return dict(
        scheme=scheme,
        detector=detector,
        motion=motion,
        seed=seed,
        steps=steps,
        in_view=in_view,
        trusted=trusted,
        min_height_m=float(min_h),
        terminated=terminated,
    )


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=50, help="seeds F..F+S-1 per cell")
    parser.add_argument("--first-seed", type=int, default=0, help="F, the first seed")
    parser.add_argument("--duration", type=float, default=60.0, help="episode length (s)")
    parser.add_argument("--num-ugvs", type=int, default=4)
    parser.add_argument("--schemes", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--detectors", nargs="+", default=list(DETECTORS))
    parser.add_argument("--motions", nargs="+", default=["policy", "external"])
    parser.add_argument("--jobs", type=int, default=1, help="worker processes")
    parser.add_argument(
        "--rows", help="append each finished episode to this JSON-lines file as it ends"
    )
    parser.add_argument(
        "--from-rows", help="only print the table of the episodes in this JSON-lines file"
    )
    args = parser.parse_args(argv)
    cells = list(itertools.product(args.schemes, args.detectors, args.motions))
    # seed-major order: a run stopped early has about as many seeds in every cell
    jobs = [
        (sc, de, mo, s, args.duration, args.num_ugvs)
        for s in range(args.first_seed, args.first_seed + args.seeds)
        for (sc, de, mo) in cells
    ]
    t0 = time.perf_counter()
    if args.from_rows:
        with open(args.from_rows) as fh:
            rows = [json.loads(line) for line in fh if line.strip()]
        cells = [
            c for c in cells if any((r["scheme"], r["detector"], r["motion"]) == c for r in rows)
        ]
    else:
        sink = open(args.rows, "a") if args.rows else None  # noqa: SIM115
        rows = []
        pool = ProcessPoolExecutor(args.jobs) if args.jobs > 1 else None
        results = pool.map(run_episode, jobs, chunksize=1) if pool else map(run_episode, jobs)
        for row in results:
            rows.append(row)
            if sink:
                sink.write(json.dumps(row) + "\n")
                sink.flush()
        if pool:
            pool.shutdown()
        if sink:
            sink.close()
    wall = time.perf_counter() - t0
    seeds = sorted({r["seed"] for r in rows})
    print(
        f"Estimated identities, all UGVs in view: N = {args.num_ugvs}, {len(seeds)} seeds × "
        f"{args.duration:g} s per cell (wall time {wall:.0f} s)\n"
    )
    print(
        "| scheme | detector | UGV motion | seeds | early ends | all in view (pooled) | worst seed "
        "| min height (m) | trusted steps | pass |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    ok_all = True
    for sc, de, mo in cells:
        sel = [r for r in rows if (r["scheme"], r["detector"], r["motion"]) == (sc, de, mo)]
        if not sel:
            continue
        steps = sum(r["steps"] for r in sel)
        frac = sum(r["in_view"] for r in sel) / steps
        worst = min(r["in_view"] / r["steps"] for r in sel)
        ends = sum(r["terminated"] for r in sel)
        bad = [r["seed"] for r in sel if r["terminated"]]
        ok = ends == 0 and frac >= TARGET_IN_VIEW
        ok_all &= ok
        pd, cl = DETECTORS[de]
        label = "clean" if de == "clean" else f"p_D {pd:g}, κ {cl:g}"
        print(
            f"| {sc} | {label} | {mo} | {len(sel)} | {ends}"
            + (f" (seeds {bad[:6]})" if bad else "")
            + f" | {frac:.4f} | {worst:.3f} | {min(r['min_height_m'] for r in sel):.2f} "
            f"| {sum(r['trusted'] for r in sel) / steps:.2f} | {'pass' if ok else 'FAIL'} |"
        )
    print(
        f"\nTarget: no early termination and all UGVs in view >= {TARGET_IN_VIEW} of the steps "
        f"in every cell: {'pass' if ok_all else 'FAIL'}"
    )


if __name__ == "__main__":
    main()
