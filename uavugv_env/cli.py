"""The ``uavugv`` command line.

Subcommands:
    demo     run the sensing demo and write its figures and CSV (``--out DIR``)
    rollout  run a policy (analytic or random) in the env and print a metrics summary
    paper    reproduce the paper's Sect. VII (Fig. 4, Fig. 5, summary.json) into ``--out DIR``

User errors (a bad number, an unknown choice, a setting the configs refuse, an output
path that cannot be written, a missing optional dependency) are found before any
simulation runs and reported as one line ``uavugv <command>: error: ...`` on stderr with
exit status 2. Each subcommand is a *prepare* step (parse, validate, build the env or
scenario, probe the outputs) that returns the *run* step; only the prepare step's
errors are turned into that line.

The argument types and path probes here (:class:`OneLineParser`, :func:`positive_int`,
:func:`writable_file`, ...) are shared by the scripts in ``baselines/`` and
``benchmarks/``.
"""

from __future__ import annotations

import argparse
import importlib.util
import math
import os
import sys
from pathlib import Path

__all__ = [
    "OneLineParser",
    "UsageError",
    "check_number",
    "main",
    "nonnegative_float",
    "nonnegative_int",
    "positive_float",
    "positive_int",
    "probability",
    "writable_dir",
    "writable_file",
]

#: Errors of the prepare step that are the user's (reported in one line, exit status 2).
USER_ERRORS = (ValueError, TypeError, ImportError, OSError)


class UsageError(ValueError):
    """A command-line value that cannot be used."""


class OneLineParser(argparse.ArgumentParser):
    """``argparse`` parser whose errors are one line ``prog: error: message`` (exit 2),
    without the usage block."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message}\n")


def usage_exit(prog: str, message) -> None:
    """Print ``prog: error: message`` (the message on one line) to stderr and exit with
    status 2: the scripts' usage errors, worded as :class:`OneLineParser`'s."""
    print(f"{prog}: error: {' '.join(str(message).split())}", file=sys.stderr)
    raise SystemExit(2)


def check_installed(modules) -> None:
    """Raise :class:`UsageError` for the first ``(module, extra)`` pair whose module is
    not installed (looked up, not imported), naming the extra that installs it."""
    for module, extra in modules:
        if importlib.util.find_spec(module) is None:
            raise UsageError(
                f"{module!r} is needed but not installed; install it with: "
                f"pip install 'uavugv-env[{extra}]'"
            )


def read_resume_run(path, kind: str, prog: str) -> dict:
    """The ``run.json`` of the run ``--resume path`` names; :class:`UsageError` when it
    cannot be read or is not a ``kind`` run (a run of ``prog``)."""
    from .rl.checkpoints import read_run

    try:
        run = read_run(path)
    except (OSError, ValueError) as exc:
        raise UsageError(f"--resume {path}: {exc}") from None
    if run["kind"] != kind:
        raise UsageError(f"--resume {path}: a {run['kind']!r} run, not one of {prog}")
    return run


def _number(kind, text: str, low: float, strict: bool):
    try:
        value = kind(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"{text!r} is not a{'n integer' if kind is int else ' number'}"
        ) from None
    if not math.isfinite(value) or value < low or (strict and value == low):
        bound = f"> {low:g}" if strict else f">= {low:g}"
        what = "an integer" if kind is int else "a finite number"
        raise argparse.ArgumentTypeError(f"{text} is not allowed: must be {what} {bound}")
    return value


def positive_int(text: str) -> int:
    """argparse type: an integer >= 1."""
    return _number(int, text, 1, False)


def nonnegative_int(text: str) -> int:
    """argparse type: an integer >= 0."""
    return _number(int, text, 0, False)


def positive_float(text: str) -> float:
    """argparse type: a finite number > 0."""
    return _number(float, text, 0.0, True)


def nonnegative_float(text: str) -> float:
    """argparse type: a finite number >= 0."""
    return _number(float, text, 0.0, False)


def check_number(
    flag: str, value, low: float | None = None, high: float | None = None, *, strict: bool = False
):
    """Check a parsed value (of a dataclass command line, say): finite, ``>= low`` (``> low``
    with ``strict``) and ``<= high``; raises :class:`UsageError` naming ``flag`` with the
    same words as the argparse types above. Returns ``value``."""
    ok = isinstance(value, int | float) and math.isfinite(value)
    ok = ok and (low is None or value > low or (not strict and value == low))
    ok = ok and (high is None or value <= high)
    if not ok:
        what = "an integer" if isinstance(value, int) else "a finite number"
        if low is not None and high is not None:
            bound = f"in {'(' if strict else '['}{low:g}, {high:g}]"
        elif low is not None:
            bound = f"> {low:g}" if strict else f">= {low:g}"
        else:
            bound = f"<= {high:g}" if high is not None else ""
        raise UsageError(f"{flag} {value} is not allowed: must be {what} {bound}".rstrip())
    return value


def _reason(exc: OSError) -> str:
    return f"{exc.strerror}: {exc.filename!r}" if exc.strerror and exc.filename else str(exc)


def probability(text: str) -> float:
    """argparse type: a number in [0, 1]."""
    value = _number(float, text, 0.0, False)
    if value > 1.0:
        raise argparse.ArgumentTypeError(f"{text} is not allowed: must be in [0, 1]")
    return value


def writable_dir(path, flag: str = "--out") -> Path:
    """Create ``path`` (and parents) if needed and check that a file can be written in it;
    raises :class:`UsageError` naming ``flag`` otherwise."""
    p = Path(path)
    try:
        p.mkdir(parents=True, exist_ok=True)
        probe = p / f".uavugv-write-test-{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise UsageError(
            f"{flag} {str(path)!r} is not a writable folder ({_reason(exc)})"
        ) from None
    return p


def writable_file(path, flag: str, suffixes: tuple[str, ...] | None = None) -> Path:
    """Check that ``path`` can be written (its folder is created if needed, the file is
    not), and that it ends in one of ``suffixes``; raises :class:`UsageError` naming
    ``flag`` otherwise."""
    p = Path(path)
    if suffixes is not None and p.suffix.lower() not in suffixes:
        raise UsageError(f"{flag} {str(path)!r} must end in one of {', '.join(suffixes)}")
    if p.is_dir():
        raise UsageError(f"{flag} {str(path)!r} is a folder, not a file")
    existed = p.exists()
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
        with p.open("ab"):
            pass
    except OSError as exc:
        raise UsageError(f"{flag} {str(path)!r} cannot be written ({_reason(exc)})") from None
    if not existed:
        p.unlink()
    return p


def _check_video(path) -> Path:
    """``--video``: a writable .mp4/.gif path and the packages that render and encode it."""
    from ._optional import import_optional

    p = writable_file(path, "--video", (".mp4", ".gif"))
    import_optional("pygame", "render")
    import_optional("imageio.v2", "render")
    if p.suffix.lower() == ".mp4":
        import_optional("imageio_ffmpeg", "render")
    return p


def _cmd_demo(args: argparse.Namespace):
    from ._optional import import_optional
    from .demo import write_sensing_demo
    from .envs import UavUgvParallelEnv

    writable_dir(args.out)
    import_optional("matplotlib", "render")
    import_optional("pygame", "render")
    import_optional("imageio.v2", "render")
    # every setting the run will use, built once here so a refused one stops it now
    UavUgvParallelEnv(num_ugvs=args.num_ugvs, max_cycles=max(1, int(round(args.duration * 30))))
    return lambda: _run_demo(args, write_sensing_demo)


def _run_demo(args: argparse.Namespace, write_sensing_demo) -> int:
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


def _cmd_rollout(args: argparse.Namespace):
    from .envs import UavUgvParallelEnv
    from .rollout import make_policy

    if args.video:
        _check_video(args.video)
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
    return lambda: _run_rollout(args, env, policy)


def _run_rollout(args: argparse.Namespace, env, policy) -> int:
    from .rollout import rollout, summarize, write_video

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


def _paper_scenario(args: argparse.Namespace):
    """The paper scenario with the command line's changes. A ``--duration`` shorter than
    the scenario's random-motion phase keeps the phases' proportions: the random phase
    becomes the same fraction of the run as in the full scenario (30 s of 100 s)."""
    import dataclasses

    from .scenarios.paper import PaperScenario

    scenario = PaperScenario(seed=args.seed)
    changes = {}
    if args.duration is not None:
        changes["duration_s"] = args.duration
        if args.duration <= scenario.random_phase_s:
            share = scenario.random_phase_s / scenario.duration_s
            changes["random_phase_s"] = share * args.duration
    if args.uav_model is not None:
        changes["uav_model"] = args.uav_model
    return dataclasses.replace(scenario, **changes)


def _cmd_paper(args: argparse.Namespace):
    from ._optional import import_optional

    scenario = _paper_scenario(args)
    writable_dir(args.out)
    import_optional("matplotlib", "render")
    if not args.no_gif:
        import_optional("pygame", "render")
        import_optional("imageio.v2", "render")
    return lambda: _run_paper(args, scenario)


def _run_paper(args: argparse.Namespace, scenario) -> int:
    from .paper import write_paper
    from .scenarios.paper import PaperScenario

    if scenario.random_phase_s != PaperScenario.random_phase_s:
        print(
            f"note: random-motion phase scaled to {scenario.random_phase_s:g} s "
            f"of the {scenario.duration_s:g} s run"
        )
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
    parser = OneLineParser(prog="uavugv", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("demo", help="run the sensing demo")
    p.add_argument("--out", default="runs/demo", help="output folder (default: runs/demo)")
    p.add_argument("--duration", type=positive_float, default=20.0, help="simulated seconds")
    p.add_argument("--num-ugvs", type=positive_int, default=4, help="number of UGVs")
    p.add_argument("--seed", type=nonnegative_int, default=0, help="random seed")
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
    p.add_argument("--episodes", type=positive_int, default=3, help="number of episodes")
    p.add_argument("--num-ugvs", type=positive_int, default=4, help="number of UGVs")
    p.add_argument("--max-cycles", type=positive_int, default=900, help="steps per episode")
    p.add_argument("--detection-prob", type=float, default=1.0, help="detection probability")
    p.add_argument("--clutter-rate", type=float, default=0.0, help="false positives per frame")
    p.add_argument(
        "--obstacles", type=nonnegative_int, default=0, help="random obstacles per episode"
    )
    p.add_argument("--seed", type=nonnegative_int, default=0, help="first episode's seed")
    p.add_argument("--video", default=None, help="write a video (.mp4 or .gif) of the episodes")
    p.set_defaults(func=_cmd_rollout)

    p = sub.add_parser("paper", help="reproduce the paper's Fig. 4 and Fig. 5")
    p.add_argument("--out", default="runs/paper", help="output folder (default: runs/paper)")
    p.add_argument("--seed", type=nonnegative_int, default=0, help="seed of the scenario")
    p.add_argument(
        "--duration",
        type=positive_float,
        default=None,
        help="run length (s, 1 to 3600); under 30 s the random phase is scaled with it",
    )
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
    """Run the command line; returns the exit status (2 for a user error, see above)."""
    args = build_parser().parse_args(argv)
    try:
        run = args.func(args)
    except USER_ERRORS as exc:
        message = " ".join(str(exc).split()) or type(exc).__name__
        print(f"uavugv {args.command}: error: {message}", file=sys.stderr)
        return 2
    return int(run())


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
