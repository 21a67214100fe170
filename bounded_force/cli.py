"""The `bounded-force` command line."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def _demo(args) -> int:
    from bounded_force.diagrams.free_fall_demo import run_free_fall

    path = run_free_fall(duration=args.duration, html=args.html)
    print(f"wrote {path}")
    return 0


def scenario_from_args(args):
    """The scenario file (default: the paper's) with the command line's overrides."""
    import dataclasses

    from bounded_force.scenario import load_scenario, with_overrides

    scenario = load_scenario(args.scenario, overrides=getattr(args, "set", None) or ())
    noise = scenario.noise
    if getattr(args, "noise", None) is not None:
        noise = dataclasses.replace(noise, kind=args.noise)
    if getattr(args, "seed", None) is not None:
        noise = dataclasses.replace(noise, seed=args.seed)
    return with_overrides(scenario, controller=getattr(args, "controller", None),
                          t_final=getattr(args, "t_final", None),
                          actuators=getattr(args, "actuators", None), noise=noise)


def _run(args) -> int:
    from bounded_force.diagrams.closed_loop import run
    from bounded_force.metrics import format_against_paper

    scenario = scenario_from_args(args)
    meshcat = None
    if args.html:
        from pydrake.geometry import Meshcat

        meshcat = Meshcat()
    result = run(scenario=scenario, meshcat=meshcat, html=args.html)
    key = scenario.run_key
    print(f"run {key}: {result.sim_s:.2f} s simulated in {result.wall_s:.2f} s wall "
          f"(real-time factor {result.sim_s / result.wall_s:.2f})")
    print(format_against_paper(result.indices, key))
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(result.indices, indent=2) + "\n")
        print(f"wrote {args.json}")
    if args.html:
        print(f"wrote {args.html}")
    return 0


def _check_tuning(args) -> int:
    from bounded_force.tuning import check_tuning

    scenario = scenario_from_args(args)
    report = check_tuning(scenario.gsf, q0=scenario.q0, x_d=scenario.x_d,
                          plane=scenario.plane.build(), torque_limits=scenario.torque_limits,
                          margin_deg=args.margin_deg, samples=args.samples, seed=args.seed)
    print(report.format())
    return 1 if (args.strict and not report.all_hold) else 0


def _reproduce(args) -> int:
    from bounded_force.reproduce import reproduce

    scenario = scenario_from_args(args)
    reproduce(scenario=scenario, out=args.out, html=not args.no_html, workers=args.workers)
    return 0


def build_parser() -> argparse.ArgumentParser:
    from bounded_force.scenario import ACTUATORS, CONTROLLERS
    from bounded_force.systems.measurement_noise import NOISE_KINDS

    parser = argparse.ArgumentParser(
        prog="bounded-force",
        description="Adaptive force/position control with bounded inputs (GSF), on Drake.")
    sub = parser.add_subparsers(dest="command", required=True)

    demo = sub.add_parser("demo", help="the arm falls with zero torque onto the plane; "
                                       "writes a Meshcat HTML recording")
    demo.add_argument("--duration", type=float, default=2.0, help="simulated seconds (2)")
    demo.add_argument("--html", default="results/free_fall.html", help="output HTML file")
    demo.set_defaults(func=_demo)

    run = sub.add_parser("run", help="simulate one scenario and print its Table 2 indices")
    run.add_argument("--scenario", help="scenario YAML (default: the paper's)")
    run.add_argument("--controller", choices=CONTROLLERS, help="overrides the scenario's")
    run.add_argument("--actuators", choices=ACTUATORS, help="overrides the scenario's")
    run.add_argument("--noise", choices=NOISE_KINDS, help="measurement noise (overrides the scenario's)")
    run.add_argument("--seed", type=int, help="seed of the measurement noise")
    run.add_argument("--t-final", type=float, help="horizon in s (overrides the scenario's)")
    run.add_argument("--json", help="write the indices to this JSON file")
    run.add_argument("--html", help="write a Meshcat recording of the run to this HTML file")
    run.add_argument("--set", action="append", metavar="KEY=VALUE",
                        help="override any scenario field, e.g. gsf.K_P=[600,700,40] (repeatable)")
    run.set_defaults(func=_run)

    rep = sub.add_parser("reproduce", help="the paper's four runs: Table 2, Figures 2-9, Meshcat HTML")
    rep.add_argument("--out", default="results", help="output folder (results)")
    rep.add_argument("--scenario", help="base scenario YAML (default: the paper's)")
    rep.add_argument("--t-final", type=float, help="horizon in s (overrides the scenario's)")
    rep.add_argument("--seed", type=int, help="seed of the noise runs")
    rep.add_argument("--workers", type=int, help="parallel processes (default: one per core, at most 4)")
    rep.add_argument("--no-html", action="store_true", help="skip the Meshcat recordings")
    rep.add_argument("--set", action="append", metavar="KEY=VALUE",
                        help="override any scenario field, e.g. gsf.K_P=[600,700,40] (repeatable)")
    rep.set_defaults(func=_reproduce)

    tuning = sub.add_parser("check-tuning", help="evaluate the paper's tuning conditions")
    tuning.add_argument("--scenario", help="scenario YAML whose gsf parameters to check")
    tuning.add_argument("--strict", action="store_true", help="exit 1 when a condition fails")
    tuning.add_argument("--margin-deg", type=float, default=10.0,
                        help="widening of the task's joint box, deg (10)")
    tuning.add_argument("--samples", type=int, default=400, help="random samples of the box (400)")
    tuning.add_argument("--seed", type=int, default=0, help="seed of the region's samples")
    tuning.add_argument("--set", action="append", metavar="KEY=VALUE",
                        help="override any scenario field, e.g. gsf.K_P=[600,700,40] (repeatable)")
    tuning.set_defaults(func=_check_tuning)
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (ValueError, FileNotFoundError, RuntimeError) as err:
        print(f"bounded-force {args.command}: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
