"""The `bounded-force` command line."""

from __future__ import annotations

import argparse
import sys


def _demo(args) -> int:
    from bounded_force.diagrams.free_fall_demo import run_free_fall

    path = run_free_fall(duration=args.duration, html=args.html)
    print(f"wrote {path}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="bounded-force",
        description="Adaptive force/position control with bounded inputs (GSF), on Drake.")
    sub = parser.add_subparsers(dest="command", required=True)

    demo = sub.add_parser("demo", help="the arm falls with zero torque onto the plane; "
                                       "writes a Meshcat HTML recording")
    demo.add_argument("--duration", type=float, default=2.0, help="simulated seconds (2)")
    demo.add_argument("--html", default="results/free_fall.html", help="output HTML file")
    demo.set_defaults(func=_demo)
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (ValueError, FileNotFoundError) as err:
        print(f"bounded-force {args.command}: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
