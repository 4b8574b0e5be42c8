"""Time per control step of the task-priority controller against the number of UGVs N.

For each N the scene is a generic one (UGVs in a disc, UAV above them, slightly tilted
camera, a small rotational drift); one step is a full ``TaskPriorityController.command``
call including input validation. Reported: the median over ``--repeats`` timed calls
(``time.perf_counter``), in microseconds, and per controller the fitted growth exponent
``b`` of ``t ≈ a N^b`` (least squares on log t vs log N; b ≈ 1 means linear cost, b < 1
means the fixed per-call overhead still dominates), and the linear fit ``t ≈ a + c N``
(fixed cost a, per-robot cost c): the cost is O(N) when the points lie on that line.

Usage::

    python benchmarks/controller.py                 # N = 4, 16, 64, 256, 1000
    python benchmarks/controller.py --sizes 10 100 1000 10000 --repeats 500
"""

from __future__ import annotations

import time

import numpy as np

from uavugv_env.cli import OneLineParser, positive_int
from uavugv_env.control import TaskPriorityController
from uavugv_env.sim.camera import PinholeCamera
from uavugv_env.sim.geometry import camera_rotation


def scene(n: int, seed: int = 0):
    """Features, depths, rotation, drift and positions for N UGVs."""
    rng = np.random.default_rng(seed)
    ang = rng.uniform(0, 2 * np.pi, n)
    rad = 3.0 * np.sqrt(rng.uniform(0.05, 1.0, n))
    p = np.stack([rad * np.cos(ang), rad * np.sin(ang)], axis=1)
    rot = camera_rotation(0.05, -0.03, 0.4)
    s, z = PinholeCamera().project(p, np.array([0.1, -0.2, 8.0]), rot)
    return s, z, rot, np.array([0.01, -0.02, 0.05]), p


CONTROLLERS = {
    "Scheme 1": dict(scheme=1),
    "Scheme 2": dict(scheme=2),
    "Scheme 2 + formation": dict(scheme=2, formation_radius_m=2.0),
}


def time_step(ctrl: TaskPriorityController, args, kwargs, repeats: int) -> float:
    """Median seconds per ``command`` call."""
    for _ in range(max(10, repeats // 20)):  # warm-up
        ctrl.command(*args, **kwargs)
    samples = np.empty(repeats)
    for i in range(repeats):
        t0 = time.perf_counter()
        ctrl.command(*args, **kwargs)
        samples[i] = time.perf_counter() - t0
    return float(np.median(samples))


def main(argv: list[str] | None = None) -> None:
    parser = OneLineParser(prog=__file__.rsplit("/", 1)[-1], description=__doc__.splitlines()[0])
    parser.add_argument(
        "--sizes",
        type=positive_int,
        nargs="+",
        default=[4, 16, 64, 256, 1000],
        help="numbers of UGVs N",
    )
    parser.add_argument("--repeats", type=positive_int, default=2000, help="timed calls per cell")
    args = parser.parse_args(argv)

    times: dict[str, list[float]] = {name: [] for name in CONTROLLERS}
    for n in args.sizes:
        s, z, rot, w, p = scene(n)
        for name, kw in CONTROLLERS.items():
            ctrl = TaskPriorityController(gamma_d=0.02, **kw)
            extra = {"positions": p} if "formation_radius_m" in kw else {}
            times[name].append(time_step(ctrl, (s, z, rot, w), extra, args.repeats))

    names = list(CONTROLLERS)
    print("| N | " + " | ".join(f"{k} (µs)" for k in names) + " |")
    print("|---:|" + "---:|" * len(names))
    for i, n in enumerate(args.sizes):
        print(f"| {n} | " + " | ".join(f"{times[k][i] * 1e6:.1f}" for k in names) + " |")
    log_n = np.log(np.asarray(args.sizes, dtype=float))
    print()
    print(
        "| controller | growth exponent b (t ∝ N^b) | b over the two largest N "
        "| fixed cost a (µs) | per-robot cost c (ns) |"
    )
    print("|---|---:|---:|---:|---:|")
    sizes = np.asarray(args.sizes, dtype=float)
    for k in names:
        t = np.asarray(times[k])
        log_t = np.log(t)
        slope = np.polyfit(log_n, log_t, 1)[0]
        tail = (log_t[-1] - log_t[-2]) / (log_n[-1] - log_n[-2]) if len(log_n) > 1 else np.nan
        c, a = np.polyfit(sizes, t, 1)  # t ≈ a + c N
        print(f"| {k} | {slope:.2f} | {tail:.2f} | {a * 1e6:.1f} | {c * 1e9:.1f} |")


if __name__ == "__main__":
    main()
