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

Usage::

    python benchmarks/localization.py                  # full grid: 20 seeds, 27 configs
    python benchmarks/localization.py --quick          # a small subset, under a minute
    python benchmarks/localization.py --sizes 4 --seeds 20 --jobs 2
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


def run_one(job: tuple[int, float, float, float, float, int]) -> dict:
    n, pd, clutter, height, duration, seed = job
    scn = RandomMotionScenario(
        num_ugvs=n,
        detection_prob=pd,
        clutter_rate=clutter,
        height_m=height,
        duration_s=duration,
    )
    res = summarize(run_random_motion(scn, seed))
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
    args = parser.parse_args(argv)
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
    if args.jobs > 1:
        with ProcessPoolExecutor(args.jobs) as pool:
            rows = list(pool.map(run_one, jobs, chunksize=1))
    else:
        rows = [run_one(j) for j in jobs]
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
