"""The ``uavugv`` command line.

Subcommands:
    demo     run the sensing demo and write its figures and CSV (``--out DIR``)
    rollout  run a policy (analytic or random) in the env and print a metrics summary
    paper    reproduce the paper's Sect. VII (Fig. 4, Fig. 5, summary.json) into ``--out DIR``
"""

from __future__ import annotations

import argparse
import sys

__all__ = ["main"]


def _cmd_demo(args: argparse.Namespace) -> int:
    from .demo import write_sensing_demo

    paths = write_sensing_demo(
        args.out, duration_s=args.duration, num_ugvs=args.num_ugvs, seed=args.seed
    )
    paths["policy_gif"] = _analytic_gif(args)
    print("uavugv demo wrote:")
    for name, p in paths.items():
        print(f"  {name:12s} {p}")
    return 0


def _analytic_gif(args: argparse.Namespace):
    """A GIF of the analytic policy (Scheme 2, known identities) on one episode."""
    from pathlib import Path

    from .envs import UavUgvParallelEnv
    from .rollout import make_policy, rollout, write_video

    steps = int(round(args.duration * 30))
    env = UavUgvParallelEnv(
        render_mode="rgb_array", num_ugvs=args.num_ugvs, max_cycles=steps, num_random_obstacles=2
    )
    frames: list = []
    rollout(env, make_policy("analytic", env), [args.seed], frames=frames)
    env.close()
    return write_video(Path(args.out) / "analytic_policy.gif", frames[::2], fps=15)


def _progress(total: int, desc: str):
    """A tqdm bar if tqdm is installed, else a no-op."""
    try:
        from tqdm import tqdm
    except ImportError:  # pragma: no cover - tqdm is in the rl extra

        class _Null:
            def update(self, n=1):
                pass

            def close(self):
                pass

        return _Null()
    return tqdm(total=total, desc=desc, unit="step", file=sys.stderr)


def _cmd_rollout(args: argparse.Namespace) -> int:
    from .envs import UavUgvParallelEnv
    from .rollout import make_policy, rollout, summarize, write_video

    render_mode = "rgb_array" if args.video else None
    env = UavUgvParallelEnv(
        render_mode=render_mode,
        num_ugvs=args.num_ugvs,
        observation_mode=args.mode,
        max_cycles=args.max_cycles,
        detection_prob=args.detection_prob,
        clutter_rate=args.clutter_rate,
        num_random_obstacles=args.obstacles,
    )
    policy = make_policy(args.policy, env, seed=args.seed)
    bar = _progress(args.episodes * args.max_cycles, f"{args.policy}/{args.mode}")
    frames = [] if args.video else None
    seeds = range(args.seed, args.seed + args.episodes)
    results = rollout(env, policy, seeds, frames=frames, on_step=bar.update)
    bar.close()
    summary = summarize(results)
    print(f"policy={args.policy} mode={args.mode} num_ugvs={args.num_ugvs}")
    width = max(len(k) for k in summary)
    for key, value in summary.items():
        print(f"  {key:<{width}}  {value:.4g}")
    if args.video:
        path = write_video(args.video, frames, fps=env.metadata["render_fps"])
        print(f"video: {path}")
    return 0


def _cmd_paper(args: argparse.Namespace) -> int:
    import dataclasses

    from .paper import write_paper
    from .scenarios.paper import PaperScenario

    scenario = PaperScenario(seed=args.seed)
    if args.duration is not None:
        scenario = dataclasses.replace(scenario, duration_s=args.duration)
    if args.uav_model is not None:
        scenario = dataclasses.replace(scenario, uav_model=args.uav_model)
    mode = _reconstructed_mode() if not args.known_only else None
    runs = 1 + (mode is not None)
    bar = _progress(runs * scenario.steps, "paper")
    summary = write_paper(
        args.out, scenario, reconstructed_mode=mode, gif=not args.no_gif, on_step=bar.update
    )
    bar.close()
    print(f"uavugv paper wrote to {args.out}/:")
    for name in (
        "fig4.png",
        "fig5.png",
        "height.png",
        "paper_run.gif",
        "known_ids.csv",
        "reconstructed_ids.csv",
        "summary.json",
    ):
        p = __import__("pathlib").Path(args.out) / name
        if p.exists():
            print(f"  {p}")
    for case in ("known_ids", "reconstructed_ids"):
        if case in summary:
            crit = summary[case]
            passed = sum(1 for v in crit.values() if isinstance(v, dict) and v["pass"])
            total = sum(1 for v in crit.values() if isinstance(v, dict))
            print(f"  {case}: {passed}/{total} criteria pass")
            for key, v in crit.items():
                if isinstance(v, dict) and not v["pass"]:
                    print(f"    FAIL {key}: {v}")
    return 0


def _reconstructed_mode() -> str | None:
    """``"estimated"`` when the localization system is available, else ``None``."""
    from .envs.config import OBSERVATION_MODES

    return "estimated" if "estimated" in OBSERVATION_MODES else None


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="uavugv", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("demo", help="run the sensing demo")
    p.add_argument("--out", default="runs/demo", help="output folder (default: runs/demo)")
    p.add_argument("--duration", type=float, default=20.0, help="simulated seconds")
    p.add_argument("--num-ugvs", type=int, default=4, help="number of UGVs")
    p.add_argument("--seed", type=int, default=0, help="random seed")
    p.set_defaults(func=_cmd_demo)

    p = sub.add_parser("rollout", help="run a policy and print a metrics summary")
    p.add_argument(
        "--policy",
        default="analytic",
        choices=["analytic", "analytic1", "analytic2", "random"],
        help="analytic = Scheme 2 with known ids, Scheme 1 otherwise",
    )
    p.add_argument(
        "--mode",
        default="known_ids",
        choices=["known_ids", "anonymous", "image", "estimated"],
        help="observation mode",
    )
    p.add_argument("--episodes", type=int, default=3, help="number of episodes")
    p.add_argument("--num-ugvs", type=int, default=4, help="number of UGVs")
    p.add_argument("--max-cycles", type=int, default=900, help="steps per episode")
    p.add_argument("--detection-prob", type=float, default=1.0, help="detection probability")
    p.add_argument("--clutter-rate", type=float, default=0.0, help="false positives per frame")
    p.add_argument("--obstacles", type=int, default=0, help="random obstacles per episode")
    p.add_argument("--seed", type=int, default=0, help="first episode's seed")
    p.add_argument("--video", default=None, help="write a video (.mp4 or .gif) of the episodes")
    p.set_defaults(func=_cmd_rollout)

    p = sub.add_parser("paper", help="reproduce the paper's Fig. 4 and Fig. 5")
    p.add_argument("--out", default="runs/paper", help="output folder (default: runs/paper)")
    p.add_argument("--seed", type=int, default=0, help="seed of the scenario")
    p.add_argument("--duration", type=float, default=None, help="shorten the run (s)")
    p.add_argument(
        "--uav-model",
        choices=["kinematic", "quadrotor"],
        default=None,
        help="UAV model (default: the scenario's, quadrotor)",
    )
    p.add_argument("--known-only", action="store_true", help="skip the reconstructed-ids run")
    p.add_argument("--no-gif", action="store_true", help="do not render the GIF")
    p.set_defaults(func=_cmd_paper)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return int(args.func(args))


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
