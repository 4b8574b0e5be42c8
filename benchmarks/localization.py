"""Identity reconstruction and relative localization over seeds, team sizes and detectors.

Each run is :func:`uavugv_env.localization.experiment.run_random_motion`: N UGVs in smooth
random motion (``SmoothRandomVelocities``, pulled towards the point below the UAV) for
``--duration`` seconds under a UAV hovering at ``--height`` metres, at the paper's sensor
noise (pixel variance 10 px², IMU attitude variance 5 deg², sonar quantum 2.56 cm, encoder
noise), with detection probability p_D and Poisson clutter κ per frame; every sensor frame
goes to :class:`~uavugv_env.localization.RelativeLocalizer`.

Per configuration (over the seeds):

- lock: first time all identities are right for 2 s (one-to-one match with a 0.3 m gate);
  median, worst, and the fraction of seeds locked within 10 s (``inf``: never);
- lasting lock: first time after which they stay right to the end (median);
- accuracy after the lock: fraction of (frame, UGV) entries right from the lock on (mean);
- RMSE of the points B (m) and OSPA (c = 0.5 m, p = 2) after the lock, UGVs in view
  (median over seeds);
- real-time factor: simulated time / time spent in the filter's ``update`` (median; one
  process per core).

The targets row checks N = 4, p_D = 1, κ = 0 at the paper's noise: lock within 10 s in
≥ 90 % of the seeds, accuracy after lock ≥ 99 %, RMSE ≤ 5 cm, real-time factor ≥ 20.

``--targets`` instead runs the conditions of issue 14 (item 2) with a lock that must last
3 s (all identities right at the lock time and for the next 3 s): N = 4 clean, N = 4 with
p_D = 0.9 and κ = 1, N = 8 with p_D = 0.9; targets lock ≤ 10 s in ≥ 90 % of the seeds and
identity accuracy after the lock ≥ 0.99, with pass/fail per row.

``--timing`` prints the cost of the estimated-identity env against the clutter rate κ
(issue 15, item 7): ms per env step and for the reset, the filter's hypothesis slots and
the likelihoods it evaluated per frame against the ungated count (hypotheses ×
detections).

Usage::

    python benchmarks/localization.py                  # full grid: 20 seeds, 27 configs
    python benchmarks/localization.py --quick          # a small subset, under a minute
    python benchmarks/localization.py --sizes 4 --seeds 20 --jobs 2
    python benchmarks/localization.py --targets --seeds 50 --jobs 2
    python benchmarks/localization.py --timing
"""

from __future__ import annotations

import itertools
import math
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from uavugv_env.cli import (
    OneLineParser,
    nonnegative_float,
    positive_float,
    positive_int,
    probability,
)
from uavugv_env.localization.experiment import RandomMotionScenario, run_random_motion, summarize

TARGET = dict(num_ugvs=4, detection_prob=1.0, clutter_rate=0.0)
#: issue 14, item 2: (N, p_D, κ) conditions of the lock targets
LOCK_CONDITIONS = [(4, 1.0, 0.0), (4, 0.9, 1.0), (8, 0.9, 0.0)]
LOCK_DWELL_S = 3.0


def run_one(job: tuple) -> dict:
    n, pd, clutter, height, duration, seed = job[:6]
    dwell = job[6] if len(job) > 6 else 2.0
    scn = RandomMotionScenario(
        num_ugvs=n,
        detection_prob=pd,
        clutter_rate=clutter,
        height_m=height,
        duration_s=duration,
    )
    res = summarize(run_random_motion(scn, seed), dwell_s=dwell)
    res.update(num_ugvs=n, detection_prob=pd, clutter_rate=clutter, seed=seed)
    return res


def aggregate(rows: list[dict]) -> dict:
    lock = np.array([r["time_to_lock_s"] for r in rows])
    lasting = np.array([r["time_to_lasting_lock_s"] for r in rows])
    locked = np.isfinite(lock)

    def med(key):
        v = np.array([r[key] for r in rows], dtype=float)
        v = v[np.isfinite(v)]
        return float(np.median(v)) if v.size else math.nan

    acc = [r["accuracy_after_lock"] for r in rows if math.isfinite(r["time_to_lock_s"])]
    return {
        "lock_median_s": float(np.median(lock)),
        "lock_worst_s": float(np.max(lock)),
        "locked_10s": float(np.mean(lock <= 10.0)),
        "lasting_median_s": float(np.median(lasting)),
        "accuracy_after_lock": float(np.mean(acc)) if acc else math.nan,
        "rmse_m": med("rmse_m"),
        "ospa_m": med("ospa_m"),
        "rtf": med("realtime_factor"),
        "ms": med("filter_ms_per_frame"),
        "locked": int(locked.sum()),
    }


def fmt_s(v: float) -> str:
    return "∞" if not math.isfinite(v) else f"{v:.1f}"


def run_jobs(jobs: list, n_jobs: int) -> list[dict]:
    if n_jobs > 1:
        with ProcessPoolExecutor(n_jobs) as pool:
            return list(pool.map(run_one, jobs, chunksize=1))
    return [run_one(j) for j in jobs]


def lock_targets(seeds: int, duration: float, height: float, n_jobs: int) -> None:
    """The lock table of issue 14, item 2 (module docstring)."""
    jobs = [
        (n, pd, cl, height, duration, s, LOCK_DWELL_S)
        for (n, pd, cl) in LOCK_CONDITIONS
        for s in range(seeds)
    ]
    t0 = time.perf_counter()
    rows = run_jobs(jobs, n_jobs)
    print(
        f"Identity lock (all right at the lock and for the next {LOCK_DWELL_S:g} s): {seeds} "
        f"seeds, {duration:g} s of smooth random motion, UAV at {height:g} m, paper noise "
        f"(wall time {time.perf_counter() - t0:.0f} s)\n"
    )
    print(
        "| N | p_D | κ | locked ≤ 10 s | lock median (s) | lock worst (s) | accuracy after lock "
        "| target: ≥ 90 % locked ≤ 10 s | target: accuracy ≥ 0.99 |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for n, pd, cl in LOCK_CONDITIONS:
        sel = [
            r
            for r in rows
            if (r["num_ugvs"], r["detection_prob"], r["clutter_rate"]) == (n, pd, cl)
        ]
        a = aggregate(sel)
        acc = a["accuracy_after_lock"]
        print(
            f"| {n} | {pd:g} | {cl:g} "
            f"| {round(a['locked_10s'] * len(sel))}/{len(sel)} ({100 * a['locked_10s']:.0f} %) "
            f"| {fmt_s(a['lock_median_s'])} | {fmt_s(a['lock_worst_s'])} | {acc:.4f} "
            f"| {'pass' if a['locked_10s'] >= 0.9 else 'FAIL'} "
            f"| {'pass' if acc >= 0.99 else 'FAIL'} |"
        )


def clutter_timing(rates: list[float], steps: int = 10) -> None:
    """Cost of the estimated-identity env against κ (module docstring)."""
    import uavugv_env

    print(
        f"Estimated-identity env, N = 4, against the clutter rate κ ({steps} steps after "
        "the reset; process time)\n"
    )
    print(
        "| κ | reset (ms) | ms / step | hypothesis slots | likelihoods / frame "
        "| hypotheses × detections |"
    )
    print("|---|---|---|---|---|---|")
    for k in rates:
        env = uavugv_env.parallel_env(num_ugvs=4, observation_mode="estimated", clutter_rate=k)
        t0 = time.process_time()
        env.reset(seed=0)
        t_reset = time.process_time() - t0
        zero = {a: np.zeros(env.action_space(a).shape, np.float32) for a in env.agents}
        evals = dense = 0
        loc = env.core.localizer
        t0 = time.process_time()
        for _ in range(steps):
            env.step(zero)
            evals += loc.likelihood_evaluations
            dense += loc.mean.shape[0] * env.core.det_features.shape[0]
        per_step = (time.process_time() - t0) / steps
        print(
            f"| {k:g} | {1e3 * t_reset:.1f} | {1e3 * per_step:.1f} | {loc.mean.shape[0]} "
            f"| {evals / steps:.0f} | {dense / steps:.0f} |"
        )


def main(argv: list[str] | None = None) -> None:
    parser = OneLineParser(prog=__file__.rsplit("/", 1)[-1], description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=positive_int, default=20, help="seeds per configuration")
    parser.add_argument("--sizes", type=positive_int, nargs="+", default=[2, 4, 8], help="N values")
    parser.add_argument("--clutter", type=nonnegative_float, nargs="+", default=[0.0, 1.0, 3.0])
    parser.add_argument("--pd", type=probability, nargs="+", default=[1.0, 0.9, 0.7])
    parser.add_argument("--duration", type=positive_float, default=30.0, help="seconds per run")
    parser.add_argument("--height", type=positive_float, default=4.0, help="UAV height (m)")
    parser.add_argument(
        "--jobs", type=positive_int, default=1, help="worker processes (1 per core)"
    )
    parser.add_argument(
        "--quick",
        action="store_true",
        help="N in {2, 4}, κ in {0, 3}, p_D in {1, 0.7}, 3 seeds, 20 s",
    )
    parser.add_argument(
        "--targets", action="store_true", help="the lock targets of issue 14 (item 2) only"
    )
    parser.add_argument(
        "--timing", action="store_true", help="the env's cost against the clutter rate only"
    )
    args = parser.parse_args(argv)
    if args.timing:
        clutter_timing([0.0, 1.0, 10.0, 50.0, 200.0, 1000.0])
        return
    if args.targets:
        lock_targets(args.seeds, args.duration, args.height, args.jobs)
        return
    if args.quick:
        args.sizes, args.clutter, args.pd = [2, 4], [0.0, 3.0], [1.0, 0.7]
        args.seeds, args.duration = 3, 20.0
    configs = list(itertools.product(args.sizes, args.pd, args.clutter))
    jobs = [
        (n, pd, cl, args.height, args.duration, s)
        for (n, pd, cl) in configs
        for s in range(args.seeds)
    ]
    t0 = time.perf_counter()
    rows = run_jobs(jobs, args.jobs)
    wall = time.perf_counter() - t0

    print(
        f"Localization benchmark: {args.seeds} seeds × {len(configs)} configs, "
        f"{args.duration:g} s of random motion each, UAV at {args.height:g} m, paper noise "
        f"(wall time {wall:.0f} s, {args.jobs} process(es))\n"
    )
    print(
        "| N | p_D | κ | lock median (s) | lock worst (s) | locked ≤ 10 s | lasting lock median (s) "
        "| accuracy after lock | RMSE (cm) | OSPA (cm) | real-time factor | ms / frame |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    summary = {}
    for n, pd, cl in configs:
        sel = [
            r
            for r in rows
            if (r["num_ugvs"], r["detection_prob"], r["clutter_rate"]) == (n, pd, cl)
        ]
        a = aggregate(sel)
        summary[(n, pd, cl)] = a
        print(
            f"| {n} | {pd:g} | {cl:g} | {fmt_s(a['lock_median_s'])} | {fmt_s(a['lock_worst_s'])} "
            f"| {100 * a['locked_10s']:.0f} % | {fmt_s(a['lasting_median_s'])} "
            f"| {100 * a['accuracy_after_lock']:.2f} % | {100 * a['rmse_m']:.1f} "
            f"| {100 * a['ospa_m']:.1f} | {a['rtf']:.0f}× | {a['ms']:.2f} |"
        )
    key = (TARGET["num_ugvs"], TARGET["detection_prob"], TARGET["clutter_rate"])
    if key in summary and args.height <= 4.0:
        a = summary[key]
        checks = [
            (
                "lock ≤ 10 s in ≥ 90 % of seeds",
                a["locked_10s"] >= 0.9,
                f"{100 * a['locked_10s']:.0f} %",
            ),
            (
                "accuracy after lock ≥ 99 %",
                a["accuracy_after_lock"] >= 0.99,
                f"{100 * a['accuracy_after_lock']:.2f} %",
            ),
            ("RMSE ≤ 5 cm", a["rmse_m"] <= 0.05, f"{100 * a['rmse_m']:.1f} cm"),
            ("real-time factor ≥ 20×", a["rtf"] >= 20.0, f"{a['rtf']:.0f}×"),
        ]
        print("\nTargets (N = 4, p_D = 1, κ = 0, paper noise):\n")
        print("| target | measured | pass |")
        print("|---|---|---|")
        for name, ok, val in checks:
            print(f"| {name} | {val} | {'pass' if ok else 'FAIL'} |")
    else:
        print("\n(targets row needs N = 4, p_D = 1, κ = 0 in the grid and --height ≤ 4)")


if __name__ == "__main__":
    main()
