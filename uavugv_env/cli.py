"""The ``uavugv`` command line.

Subcommands:
    demo     run the sensing demo and write its figures and CSV (``--out DIR``)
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
    print("uavugv demo wrote:")
    for name, p in paths.items():
        print(f"  {name:12s} {p}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="uavugv", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("demo", help="run the sensing demo")
    p.add_argument("--out", default="runs/demo", help="output folder (default: runs/demo)")
    p.add_argument("--duration", type=float, default=20.0, help="simulated seconds")
    p.add_argument("--num-ugvs", type=int, default=4, help="number of UGVs")
    p.add_argument("--seed", type=int, default=0, help="random seed")
    p.set_defaults(func=_cmd_demo)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return int(args.func(args))


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
