"""The `bounded-force` command line: the parser, the dispatch to each command's handler
(app/commands/, app/link/commands.py), and the one line and exit code of every error.

Nothing heavy is imported here: `--version` and `--help` never load Drake, and the signal
handlers are installed before anything else, so that a SIGINT, SIGTERM or SIGHUP at any
moment (Drake's import included) ends the command with one line and 128 + the signal.
Each subcommand imports what it needs when it runs.
"""

from __future__ import annotations

import argparse
import errno
import math
import os
import signal
import sys

from bounded_force.app.cli_support import (ENGINE_MODULES, UsageError, interrupt_note, kept_runs, progress_bar,
                                           runs_progress, scenario_from_args)
from bounded_force.app.commands.demo import demo_command
from bounded_force.app.commands.run import run_command
from bounded_force.app.link.commands import controller_node_command, robot_link_command, robot_sim_command
from bounded_force.choices import ACTUATORS, NOISE_KINDS, TUNE_TIME_LIMIT_S
from bounded_force.signals import HANDLED_SIGNALS, Interrupted, import_held, raise_interrupted, set_forced_exit
from bounded_force.user_code import TRACEBACK_VARIABLE, print_traceback_if_wanted, real_exit

MAX_DEMO_S = 60.0
MAX_TUNING_SAMPLES = 20_000  # check-tuning's region: about 3 ms a sample on the Panda here (a minute)
MAX_OVERRIDES = 64  # --set options per command (a scenario list's longest, too)
MAX_AXES = 16  # --vary options per sweep
MAX_REALTIME_RATE = 100.0
MIN_REALTIME_RATE = 0.01
DRAKE_MODULES = ("bounded_force.diagrams.scenario", "bounded_force.app.experiment")


def controller_help() -> str:
    """--controller's help: the built-ins (their records; no Drake), then the other forms."""
    from bounded_force.diagrams.controllers import builtin_names

    return (f"{', '.join(builtin_names())}, an installed controller, package.module:factory or "
            f"path/to/file.py:factory (overrides the scenario's)")


def _scenario(args) -> int:
    from bounded_force.app.commands.scenario_template import scenario_fields_markdown, scenario_template

    scenario = scenario_from_args(args)
    print(scenario_fields_markdown(scenario) if args.markdown else scenario_template(scenario), end="")
    return 0


def _analyze(args) -> int:
    from bounded_force.app.output_paths import JSON, check_output_file, marked_json, write_file_atomic

    json_path = check_output_file(args.json, field="--json", kind=JSON) if args.json is not None else None
    scenario = scenario_from_args(args)
    from bounded_force.app.commands.analyze import analyze, format_report

    report = analyze(scenario)
    print(format_report(report))
    if json_path:
        write_file_atomic(json_path, marked_json(report), field="--json")
        print(f"wrote {args.json}")
    return 0


def _check_tuning(args) -> int:
    scenario = scenario_from_args(args)
    from bounded_force.app.commands.check_tuning import check_tuning

    with progress_bar(args, args.samples, "samples", stage="the task region's constants") as bar:
        from bounded_force.app.commands.check_tuning import scenario_targets

        report = check_tuning(scenario.gsf, q0=scenario.q0, x_d=scenario.x_d, targets=scenario_targets(scenario),
                              plane=scenario.plane.build(), torque_limits=scenario.T, robot=scenario.robot_model(),
                              margin_deg=args.margin_deg, samples=args.samples, seed=args.region_seed,
                              pose=scenario.target.orientation is not None,
                              friction=scenario.joint_friction.law(len(scenario.T)),
                              uncertainty=scenario.uncertainty, envelope=True,
                              progress=lambda done, total: bar.update(done - bar.n))
    print(report.format())
    return 1 if (args.strict and not report.all_hold) else 0


def _batch_scenario(args, command: str):
    """What a command writing one results folder on the engine checks before any run: the
    scheduler address, the folder (new, or one this command wrote), the scenario."""
    from bounded_force.app.batch import engine
    from bounded_force.app.output_paths import OutputFolder

    engine.check_scheduler(args.scheduler)
    OutputFolder(args.out, command=command)
    scenario = scenario_from_args(args)
    import_held(*ENGINE_MODULES)
    interrupt_note["text"] = f"{args.out} left as it was"
    return scenario


def _reproduce(args) -> int:
    scenario = _batch_scenario(args, "reproduce")
    from bounded_force.app.commands.reproduce import reproduce

    with progress_bar(args, 2 + 2 * args.seeds, "runs") as bar:
        def progress(done, total, line):
            bar.update(done - bar.n)
            if line and not args.quiet:
                bar.write(line, file=sys.stdout)
        result = reproduce(scenario=scenario, out=args.out, html=not args.no_html, workers=args.workers,
                           seeds=args.seeds, scheduler=args.scheduler, progress=progress)
    print(result["summary"])
    return 0


def _compare(args) -> int:
    from bounded_force.app.commands.compare import CONTROLLERS, STIFFNESS, check_arguments, compare, with_gains

    controllers = CONTROLLERS if args.controllers is None else tuple(c.strip() for c in args.controllers.split(","))
    if any(not c for c in controllers):
        raise UsageError(f"--controllers: a comma-separated list of controllers, none empty "
                         f"(e.g. {','.join(CONTROLLERS)}); got {args.controllers!r}")
    check_arguments(args.seeds, STIFFNESS if args.stiffness is None else args.stiffness, controllers)
    scenario = _batch_scenario(args, "compare")
    scenario, sources, configs = with_gains(scenario, args.gains or (), controllers)
    with progress_bar(args, 0, "runs", stage="starting the engine") as bar:
        result = compare(scenario=scenario, out=args.out, seeds=args.seeds,
                         stiffness=STIFFNESS if args.stiffness is None else args.stiffness, controllers=controllers,
                         workers=args.workers, scheduler=args.scheduler, progress=runs_progress(bar),
                         gains_source=sources, configs=configs)
    print(result["line"])
    return 0


def _tune_baselines(args) -> int:
    from bounded_force.app.commands.tune_baselines import GRID, load_grid

    grid = load_grid(args.grid) if args.grid else GRID
    scenario = _batch_scenario(args, "tune-baselines")
    from bounded_force.app.commands.tune_baselines import tune_baselines

    with progress_bar(args, 0, "runs", stage="starting the engine") as bar:
        result = tune_baselines(scenario=scenario, out=args.out, grid=grid, workers=args.workers,
                                scheduler=args.scheduler, progress=runs_progress(bar))
    for name, c in result["report"]["chosen"].items():
        g = c["gains"]
        print(f"{name}: " + (f"K_p {g['K_p'][0]:g}, K_d {g['K_d'][0]:g}, K_Pf {g['K_Pf']:g}, K_If {g['K_If']:g}: "
                             if g else "") + c["why"])
    print(result["line"])
    return 0


def _tune(args) -> int:
    from bounded_force.app.batch import engine
    from bounded_force.app.output_paths import ResumableFolder
    from bounded_force.app.commands.tune import TuneSettings
    from bounded_force.app.commands.tune_space import Margins

    engine.check_scheduler(args.scheduler)
    ResumableFolder(args.out, command="tune")  # checks the folder before any run
    scenario = scenario_from_args(args)  # tune() validates the settings and the controller before any run
    conditions, origin = tune_conditions(args, scenario)
    settings = TuneSettings(**conditions, seeds=args.seeds, trials=args.trials, time_limit_s=args.time_limit,
                            seed=args.optimizer_seed, origin=origin, reflex=args.reflex, pinned=pinned_keys(args),
                            stiffness_band=args.stiffness_band, start_refinement=not args.no_start_refinement,
                            margins=Margins(certificate=args.certificate_margin, period=args.period_margin,
                                            parameter=args.parameter_margin, stiffness=args.stiffness_margin))
    import_held(*ENGINE_MODULES, "optuna")
    from bounded_force.app.commands.tune import tune

    interrupt_note["text"] = lambda: kept_runs(args.out)
    with progress_bar(args, settings.trials, "trials", stage="starting the engine") as bar:
        def progress(done, total, feasible, stage="", runs=0):
            bar.set_postfix_str(f"{stage}; {runs} runs and linearizations; {feasible} feasible", refresh=False)
            bar.update(done - bar.n)
            bar.refresh()
        result = tune(scenario=scenario, out=args.out, settings=settings, workers=args.workers,
                      scheduler=args.scheduler, progress=progress)
    print(result["line"])
    return result["exit_code"]


def pinned_keys(args) -> tuple:
    """The controller_config keys a --set gives: a user controller's tune leaves them out of its search."""
    from bounded_force.diagrams.scenario import override_value

    paths = (override_value(text)[0] for text in getattr(args, "set", None) or ())
    return tuple(sorted({p.split(".")[1] for p in paths if p.startswith("controller_config.")}))


# tune's conditions: its flag, the scenario path it sets, tune's default
TUNE_CONDITIONS = {"sample_period": ("--sample-period", "control.sample_period", 0.001),
                   "delay_samples": ("--delay-samples", "control.delay_samples", 1),
                   "noise": ("--noise", "noise.kind", "white")}


def tune_conditions(args, scenario) -> tuple[dict, dict]:
    """The link and noise tune runs at, and where each comes from: its flag; else a --set of
    the same field; else the scenario file's link (control.sample_period > 0); else tune's
    default. A flag and a --set that disagree are one line (neither silently wins)."""
    from bounded_force.diagrams.scenario import override_value

    given = {}  # path -> (the --set text, its value)
    for text in getattr(args, "set", None) or ():
        path, value = override_value(text)
        given[path] = (text, value)
    values, origin = {}, {}
    for name, (flag, path, default) in TUNE_CONDITIONS.items():
        section, field_name = path.split(".")
        current = getattr(getattr(scenario, section), field_name)
        flag_value = getattr(args, name)
        if flag_value is not None:
            if path in given and given[path][1] != flag_value:
                raise UsageError(f"{flag} {flag_value} and --set {given[path][0]} disagree; give one of them")
            values[name], origin[name] = flag_value, flag
        elif path in given:
            values[name], origin[name] = current, f"--set {path}"
        elif path.startswith("control.") and scenario.control.sample_period > 0:
            values[name], origin[name] = current, f"the scenario's {path}"
        else:
            values[name], origin[name] = default, "tune's default"
    return values, origin


def _stiffness_list(text: str) -> tuple:
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be comma-separated numbers in [1, 1e6] N/m, got {text!r}") from None
    if not values or len(values) > 64 or not all(math.isfinite(v) and 1 <= v <= 1e6 for v in values):
        raise argparse.ArgumentTypeError(f"must be 1 to 64 comma-separated numbers in [1, 1e6] N/m, got {text!r}")
    return values


def study_from_args(args):
    """The study file (or an empty study) with the command line's axes and overrides."""
    from bounded_force.app.commands.sweep import Study, load_study, parse_vary
    from bounded_force.diagrams.scenario import override_value

    study = load_study(args.study) if args.study else Study()
    if args.scenario:
        study.scenario = args.scenario
    for text in args.set or ():
        path, value = override_value(text)
        study.set[path] = value
    axes = {a.key: a for a in study.axes}
    given = set()
    for text in args.vary or ():
        axis = parse_vary(text)
        if axis.key in given:
            raise UsageError(f"--vary {axis.key}: given twice; give each key once")
        given.add(axis.key)
        axes[axis.key] = axis
    study.axes = list(axes.values())
    if args.samples is not None:
        study.samples = args.samples
    if args.sample_seed is not None:
        study.seed = args.sample_seed
    return study.validate()


def _sweep(args) -> int:
    from bounded_force.app.batch import engine
    from bounded_force.app.output_paths import ResumableFolder

    study = study_from_args(args)
    engine.check_scheduler(args.scheduler)
    ResumableFolder(args.out, command="sweep")  # checks the folder before any run
    import_held(*ENGINE_MODULES)
    from bounded_force.app.commands.sweep import plan, sweep

    total = study.num_points()
    with progress_bar(args, total, "points planned") as bar:
        def planned(done):
            bar.update(done - bar.n)
        the_plan = plan(study, progress=planned)
    interrupt_note["text"] = lambda: kept_runs(args.out)
    with progress_bar(args, total, "runs") as bar:
        def progress(done, total, failed):
            bar.set_postfix_str(f"{failed} failed", refresh=False)
            bar.update(done - bar.n)
        frame = sweep(study, out=args.out, workers=args.workers, scheduler=args.scheduler,
                      progress=progress, planned=the_plan)
    c = frame.attrs["counts"]
    print(f"sweep: {c['runs_total']} runs, {c['runs_executed']} executed, {c['runs_skipped']} skipped "
          f"(finished before), {c['runs_failed']} failed; wrote {args.out}/ (runs.parquet, "
          f"summary.json, summary.md, figures)")
    return 0


def _whole_number(lo: int, hi: int):
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be a whole number in [{lo}, {hi}], got {text!r}") from None
        if not lo <= value <= hi:
            raise argparse.ArgumentTypeError(f"must be a whole number in [{lo}, {hi}], got {value}")
        return value
    return parse


def _number(lo: float, hi: float, *, open_low: bool = False):
    low = "(" if open_low else "["

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be a number in {low}{lo:g}, {hi:g}], got {text!r}") from None
        if not (math.isfinite(value) and (lo < value if open_low else lo <= value) and value <= hi):
            raise argparse.ArgumentTypeError(f"must be a number in {low}{lo:g}, {hi:g}], got {text}")
        return value
    return parse


def _add_engine_arguments(parser) -> None:
    where = parser.add_mutually_exclusive_group()
    where.add_argument("--workers", type=_whole_number(1, 2**31 - 1),
                       help="local worker processes (default and at most: one per core)")
    where.add_argument("--scheduler", help="run on an existing Dask cluster, e.g. tcp://HOST:8786")


def _realtime_rate(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (value == 0 or (math.isfinite(value) and MIN_REALTIME_RATE <= value <= MAX_REALTIME_RATE)):
        raise argparse.ArgumentTypeError(f"must be 0 or a number in [{MIN_REALTIME_RATE:g}, "
                                         f"{MAX_REALTIME_RATE:g}], got {text!r}")
    return value


def _version() -> str:
    from bounded_force.app.output_paths import tool_version

    return tool_version()


class _Parser(argparse.ArgumentParser):
    """Bad arguments: one line on stderr, exit 2 (argparse would print the usage too)."""
    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message}\n")


LOCKSTEP_HELP = ("no clock: each step waits for the answer to the status before it (every command of age 0): the "
                 "link's protocol without its timing, against the one-process run with no delay")


HOLD_HELP = "s: the robot's own hold, u = g(q) - M(q) qdot / S: joint speeds fall by e every S (default 0.05)"
SPIN_HELP = ("the node polls its bus without sleeping: a lower latency, at a whole core's CPU (a control PC's "
             "node on a core of its own)")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="bounded-force",
        description="Adaptive force/position control with bounded inputs (GSF), on Drake.")
    parser.add_argument("--version", action="version", version=f"bounded-force {_version()}")
    sub = parser.add_subparsers(dest="command", required=True)
    # Argument groups shared by several commands (argparse parents).
    scenario_args = argparse.ArgumentParser(add_help=False)
    scenario_args.add_argument("--scenario", help="scenario YAML (default: the paper's)")
    scenario_args.add_argument("--set", action="append", metavar="KEY=VALUE",
                               help="override any scenario field, e.g. gsf.K_P=[600,700,40] (repeatable)")
    scenario_args.add_argument("--traceback", action="store_true",
                               help=f"print the whole traceback of an error in a user's controller (or set "
                                    f"{TRACEBACK_VARIABLE}=1)")
    horizon_args = argparse.ArgumentParser(add_help=False)
    horizon_args.add_argument("--t-final", type=float, help="horizon in s (overrides the scenario's)")
    controller_args = argparse.ArgumentParser(add_help=False)
    controller_args.add_argument("--controller", metavar="NAME", help=controller_help())
    quiet_args = argparse.ArgumentParser(add_help=False)
    quiet_args.add_argument("--quiet", action="store_true", help="no progress output on stderr")

    demo = sub.add_parser("demo", description="The paper's GSF controller brings the arm from q(0) onto the "
                          "inclined plane and presses 10 N into it; the recording shows the force of the robot on "
                          "the surface (magenta) beside the desired force (amber). --free-fall shows instead the arm "
                          "falling with zero torque and bouncing on the undamped contact.",
                          help="the GSF controller pressing 10 N into the plane, as a Meshcat recording")
    demo.add_argument("--duration", type=_number(0, MAX_DEMO_S, open_low=True), default=3.0,
                      help=f"simulated seconds, in (0, {MAX_DEMO_S:g}] (3)")
    demo.add_argument("--html", default="demo.html", help="output HTML file (demo.html)")
    demo.add_argument("--free-fall", action="store_true", help="the arm falling with zero torque instead")
    demo.set_defaults(func=demo_command)

    run = sub.add_parser(
        "run", parents=[scenario_args, horizon_args, controller_args, quiet_args],
        description=("Simulates one closed-loop scenario (the paper's by default, or --scenario FILE with --set "
                     "overrides) and prints its Table 2 indices beside the paper's. --json writes the indices, --html "
                     'a Meshcat replay of the run.'),
        help='simulate one scenario and print its Table 2 indices')
    run.add_argument("--actuators", choices=ACTUATORS, help="overrides the scenario's")
    run.add_argument("--noise", choices=NOISE_KINDS, help="measurement noise (overrides the scenario's)")
    run.add_argument("--seed", type=_whole_number(0, 2**63 - 1), help="seed of the measurement noise")
    run.add_argument("--json", help="write the indices to this JSON file")
    run.add_argument("--html", help="write a Meshcat recording of the run to this HTML file")
    run.add_argument("--meshcat", action="store_true",
                     help="serve Meshcat and draw the run while it simulates (prints the URL); its publish "
                          "events change the integrator's steps slightly")
    run.add_argument("--realtime-rate", type=_realtime_rate, default=0.0,
                     help=f"with --meshcat: simulate at this multiple of real time, 0 (as fast as possible, "
                          f"the default) or in [{MIN_REALTIME_RATE:g}, {MAX_REALTIME_RATE:g}]")
    run.add_argument("--keep-open", action="store_true",
                     help="with --meshcat: keep serving the scene after the run, until Ctrl-C")
    run.add_argument("--wait-for-browser", action="store_true",
                     help="with --meshcat: start simulating only once a browser has opened the URL (default: at "
                          "once, so a short run may end before a browser connects)")
    run.add_argument("--timeseries", help="write t, q, qdot, x, f_e, f_measured, u, tau, theta_hat to this "
                                          ".csv, .parquet or .npz file (one column per component)")
    run.add_argument("--plot", help="write the run's figures into this folder (new, or one it wrote)")
    run.add_argument("--gravity-parameters", action="store_true",
                     help="list the GSF's estimated parameters (name, theta_hat(0), M_a) after the table")
    run.set_defaults(func=run_command)

    rep = sub.add_parser(
        "reproduce", parents=[scenario_args, horizon_args, quiet_args],
        description=("The paper's experiment: the GSF controller and Ref. [17], noise-free and with white noise over "
                     '--seeds noise seeds, on the Dask engine. Writes Table 2 (markdown and JSON), the conclusions '
                     'decided over the seeds, Figures 2-9, the scenarios and four Meshcat recordings into --out.'),
        help="the paper's four runs: Table 2, Figures 2-9, Meshcat HTML")
    rep.add_argument("--out", default="results", help="output folder (results)")
    rep.add_argument("--seed", type=_whole_number(0, 2**63 - 1), help="seed of the noise runs")
    rep.add_argument("--seeds", type=_whole_number(1, 1000), default=20,
                     help="noise seeds of each white-noise column, from --seed on (20)")
    _add_engine_arguments(rep)
    rep.add_argument("--no-html", action="store_true", help="skip the Meshcat recordings")
    rep.set_defaults(func=_reproduce)

    sw = sub.add_parser(
        "sweep", parents=[scenario_args, quiet_args],
        description=('Runs a scenario many times over axes (--vary KEY=VALUES or a --study file): a grid, or --samples'
                     ' random points. Rows go to DIR/runs.parquet as runs finish; a rerun skips finished runs. Writes '
                     'per-group summaries and figures.'),
        help='many runs over seeds and parameters, on Dask: runs.parquet, summaries, figures; resumable')
    sw.add_argument("--out", required=True, help="output folder (new, or one an earlier sweep wrote)")
    sw.add_argument("--study", help="study YAML: base scenario, set, axes, samples, seed, figures")
    sw.add_argument("--vary", action="append", metavar="KEY=VALUES",
                    help="an axis: KEY=[a, b, c], KEY=START:STOP (integers, STOP excluded), "
                         "KEY=uniform:LOW:HIGH[:COUNT] or KEY=log:LOW:HIGH[:COUNT] (repeatable; axes make a grid)")
    sw.add_argument("--samples", type=_whole_number(1, 100_000),
                    help="draw this many random points instead of the grid")
    sw.add_argument("--seed", dest="sample_seed", type=_whole_number(0, 2**63 - 1),
                    help="seed of the random points (0)")
    _add_engine_arguments(sw)
    sw.set_defaults(func=_sweep)

    cmp_ = sub.add_parser(
        "compare", parents=[scenario_args, horizon_args, quiet_args],
        description=("The GSF law beside Ref. [17] and today's baselines (osc, qp, qp_dir) on the same arm, measured "
                     'signals, nominal model and limits: noise-free, over --seeds white-noise seeds, and over the '
                     "plane's stiffness (noise-free), on the Dask engine. Writes compare.md, compare.json (per "
                     'controller and index: the noise-free value and mean, std, min, max over seeds), runs.parquet and'
                     ' the figures (pareto.png, stiffness.png) into --out.'),
        help='the GSF law against Ref. [17] and the baselines, over seeds and stiffness')
    cmp_.add_argument("--out", required=True, help="output folder (new, or one an earlier compare wrote)")
    cmp_.add_argument("--seeds", type=_whole_number(0, 1000), default=20,
                      help="white-noise seeds per controller, from the scenario's noise.seed on (20)")
    cmp_.add_argument("--stiffness", type=_stiffness_list,
                      help="plane stiffnesses of the study, N/m, comma-separated (500,1000,2000,5000,10000,20000)")
    cmp_.add_argument("--controllers", help="comma-separated controllers (gsf,ref17,osc,qp,qp_dir); any "
                                            "--controller form")
    cmp_.add_argument("--gains", action="append", metavar="FILE",
                      help="a scenario file whose controller's gains to use, e.g. a tuned.yaml of bounded-force tune "
                           "(repeatable, one per controller)")
    _add_engine_arguments(cmp_)
    cmp_.set_defaults(func=_compare)

    tb = sub.add_parser(
        "tune-baselines", parents=[scenario_args, quiet_args],
        description=('The written procedure that chose the gains of osc, qp and qp_dir: the same grid of the shared '
                     "law's gains (the same number of noise-free runs) for each, the admissible runs (settled within "
                     "0.1 N of f_d), and among those with peak contact force at most the GSF's the one whose first "
                     "contact is nearest the GSF's. Writes gains.yaml (a scenario file), tuning.md, tuning.json and "
                     'candidates.parquet into --out.'),
        help="the baselines' gain-tuning procedure, with an equal budget")
    tb.add_argument("--out", required=True, help="output folder (new, or one an earlier tune-baselines wrote)")
    tb.add_argument("--grid", help="YAML with lists K_p, K_d, K_Pf, K_If (default: the README's grid)")
    _add_engine_arguments(tb)
    tb.set_defaults(func=_tune_baselines)

    tu = sub.add_parser(
        "tune", parents=[scenario_args, horizon_args, controller_args, quiet_args],
        description=("The paper's tuning procedure automated for the scenario's arm at a controller rate, delay and "
                     "noise: steps 1-2 by rule, the GSF's bounds inside Eq. (38) by construction, the gains searched "
                     'by a seeded multi-objective optimizer (optuna) with constraints (the certificate, the linearized'
                     ' loop stable through the link with a margin, |u| < T, settling and the final force in every '
                     'seed), trials on the Dask engine. Writes tuned.yaml, report.md, trials.parquet, pareto.png and '
                     'tune.json into --out; a rerun resumes. Exit 1 when no trial meets every constraint (report.md '
                     'says so and names the best uncertified tuning).'),
        help='search certified gains for an arm, controller rate, delay and noise')
    tu.add_argument("--out", required=True, help="output folder (new, or one an earlier tune wrote: it resumes)")
    tu.add_argument("--sample-period", type=_number(0, 0.1, open_low=True),
                    help="control.sample_period, s, in (0, 0.1] (default: the scenario's, where it has a link; "
                         "else 0.001)")
    tu.add_argument("--delay-samples", type=_whole_number(0, 20),
                    help="control.delay_samples, in [0, 20] (default: the scenario's, where it has a link; else 1)")
    tu.add_argument("--noise", choices=("white", "none"),
                    help="measurement noise (default: a --set noise.kind, else white)")
    tu.add_argument("--seeds", type=_whole_number(1, 1000), default=20,
                    help="noise seeds every constraint must hold over, from the scenario's noise.seed on (20)")
    tu.add_argument("--trials", type=_whole_number(1, 10000), default=32,
                    help="optimizer trials, the same budget for every controller (32)")
    tu.add_argument("--time-limit", type=_number(0, 1e6, open_low=True), default=TUNE_TIME_LIMIT_S,
                    help="no batch of trials that would end after this many seconds of tune, step 9 included; "
                         "the runs in flight and the report's reference runs follow it "
                         f"({TUNE_TIME_LIMIT_S:g})")
    tu.add_argument("--optimizer-seed", type=_whole_number(0, 2**32 - 1), default=0, help="the sampler's seed (0)")
    tu.add_argument("--certificate-margin", type=_number(0, 0.5), default=0.02,
                    help="Eq. (38): LHS <= (1 - margin) u_M, in [0, 0.5] (0.02)")
    tu.add_argument("--period-margin", type=_number(1, 100), default=1.5,
                    help="the linearized loop stays stable up to this times the sample period, in [1, 100] (1.5)")
    tu.add_argument("--parameter-margin", type=_number(0, 10), default=0.2,
                    help="step 1: M_a = (1 + margin) |theta_g| of the robot model, in [0, 10] (0.2)")
    tu.add_argument("--stiffness-margin", type=_number(0, 10), default=0.2,
                    help="steps 1-2: the plane's stiffness within a factor (1 + margin), in [0, 10] (0.2)")
    tu.add_argument("--reflex", action="store_true",
                    help="the torque-rate reflex (reflex_torque_rate) among the reflexes no seed run may fire; "
                         "the scenario's `reflexes` always count (docs/arms.md)")
    tu.add_argument("--stiffness-band", action="store_true",
                    help="run the seeds in turn at the plane's stiffness k and at the ends of the band the "
                         "certificate covers, k / (1 + m) and k (1 + m) with m = 0.99 x --stiffness-margin "
                         "(docs/tune.md)")
    tu.add_argument("--no-start-refinement", action="store_true",
                    help="leave the start trials as designed: no step 9 (their stiffness adaptation set where the "
                         "first seed run's final force meets f_d, docs/tune.md)")
    _add_engine_arguments(tu)
    tu.set_defaults(func=_tune)

    link_args = argparse.ArgumentParser(add_help=False)
    link_args.add_argument("--lcm-url", help="an LCM URL of your own network (robot-sim and robot-link: default a "
                           "loopback hub of their own, tcpq://127.0.0.1)")
    link_args.add_argument("--stale", type=_number(0.001, 1.0), default=0.010, metavar="S",
                           help="s: a command this old is stale, and the robot holds the arm; a node takes no force "
                                "reading this old (default 0.010)")
    link_args.add_argument("--prefix", help="the channels' prefix: PREFIX + STATUS, COMMAND, FORCE (default: "
                           "one unique to the run; PANDA_ gives drake-franka-driver's PANDA_STATUS and PANDA_COMMAND)")
    rs = sub.add_parser("robot-sim", parents=[scenario_args, horizon_args, link_args, quiet_args],
                        description="The scenario's arm station as a simulated robot in real time: lcmt_panda_status "
                        "and lcmt_force_torque every 1 ms, lcmt_panda_command torques applied through Eq. (2) and the "
                        "scenario's limits; a command older than 10 ms makes it hold the arm (gravity plus damping) "
                        "and say so. The clock starts at the first command and runs t_final of wall time "
                        "(docs/link.md).", help="the arm as a simulated robot behind LCM, in real time")
    rs.add_argument("--out", help="a folder for timeseries.csv, steps.csv, indices.json, robot.json (new, or one "
                                  "robot-sim wrote)")
    rs.add_argument("--lockstep", action="store_true", help=LOCKSTEP_HELP)
    rs.add_argument("--hold-time", type=_number(0.001, 10.0), default=0.05, metavar="S", help=HOLD_HELP)
    rs.add_argument("--epoch-clock", action="store_true",
                    help="stamp Unix-epoch microseconds, as drake-franka-driver does (default: the clock's own time "
                         "from 0)")
    rs.add_argument("--record", help=argparse.SUPPRESS)  # robot-link's: the robot's record, streamed (record.py)
    rs.add_argument("--parent-pipe", action="store_true", help=argparse.SUPPRESS)  # robot-link's: its stdin
    rs.add_argument("--wait", type=_number(0.0, 3600.0, open_low=True), default=60.0,
                    help="s to wait for the first command (default 60)")
    rs.set_defaults(func=robot_sim_command)
    cn = sub.add_parser("controller-node", parents=[scenario_args, controller_args, link_args],
                        description="The scenario's controller (built-in or a user's) as a node in this process: "
                        "each lcmt_panda_status drives one computation and one lcmt_panda_command, stamped with the "
                        "status's time; it stops, in one line, when the robot goes quiet (docs/link.md).",
                        help="any controller as a node against robot-sim (or a real driver) over LCM")
    cn.add_argument("--ticks", help="a CSV of every tick (the status answered, its arrival, compute time, skipped), "
                                    "written as the node runs, and the node's counts beside it (.json)")
    cn.add_argument("--parent-pipe", action="store_true", help=argparse.SUPPRESS)  # robot-link's: its stdin
    cn.add_argument("--robot-timeout", type=_number(0.0, 60.0, open_low=True), default=0.5,
                    help="s without a status after which the node stops (default 0.5)")
    cn.add_argument("--spin", action="store_true", help=SPIN_HELP)
    cn.set_defaults(func=controller_node_command)
    rl = sub.add_parser("robot-link", parents=[scenario_args, horizon_args, controller_args, link_args, quiet_args],
                        description="robot-sim and controller-node together, each in its own process, on channels "
                        "unique to the run over a loopback LCM hub (tcpq://127.0.0.1), for t_final of wall time; "
                        "writes run's logs and indices, the loop's measured timing, and the agreement with the same "
                        "scenario in one process (docs/link.md).",
                        help="the controller in its own process against the simulated robot, timed and checked")
    rl.add_argument("--out", required=True, help="a folder for the logs, indices, timing and agreement (new, or one "
                                                 "robot-link wrote)")
    rl.add_argument("--lockstep", action="store_true", help=LOCKSTEP_HELP)
    rl.add_argument("--spin", action="store_true", help=SPIN_HELP)
    rl.add_argument("--hold-time", type=_number(0.001, 10.0), default=0.05, metavar="S", help=HOLD_HELP)
    rl.add_argument("--epoch-clock", action="store_true",
                    help="the robot stamps Unix-epoch microseconds, as drake-franka-driver does (default: its clock's "
                         "own time from 0)")
    rl.set_defaults(func=robot_link_command)

    sc = sub.add_parser(
        "scenario", parents=[scenario_args],
        description=('Prints every scenario field with its default (or the value from --scenario and --set) and its '
                     'unit, as commented YAML that --scenario reads back.'),
        help='print every scenario field, its default and unit, as YAML')
    sc.add_argument("--markdown", action="store_true", help="a markdown table instead (the README's)")
    sc.set_defaults(func=_scenario)

    an = sub.add_parser(
        "analyze", parents=[scenario_args, horizon_args, controller_args],
        description=('Runs the scenario noise-free and linearizes the closed loop at its final state by central '
                     'differences: eigenvalues, the fastest, least damped and slowest modes, the loop each mode '
                     'belongs to, and the largest sample period at which the GSF controller keeps the sampled loop '
                     'stable.'),
        help=('linearize the noise-free closed loop at its final state: modes, loops, the largest stable controller '
              'sample period'))
    an.add_argument("--json", help="write the report to this JSON file")
    an.set_defaults(func=_analyze)

    tuning = sub.add_parser(
        "check-tuning", parents=[scenario_args, quiet_args],
        description=("Evaluates the paper's sufficient tuning conditions, Eqs. (10), (11), (29) and (38)-(39), for the"
                     " scenario's GSF parameters and arm, with the margins of each; --strict exits 1 when one fails."),
        help="evaluate the paper's tuning conditions")
    tuning.add_argument("--strict", action="store_true", help="exit 1 when a condition fails")
    tuning.add_argument("--margin-deg", type=_number(0, 180), default=10.0,
                        help="widening of the task's joint box, deg, in [0, 180] (10)")
    tuning.add_argument("--samples", type=_whole_number(1, MAX_TUNING_SAMPLES), default=400,
                        help=f"random samples of the box, in [1, {MAX_TUNING_SAMPLES}] (400)")
    tuning.add_argument("--seed", dest="region_seed", type=_whole_number(0, 2**32 - 1), default=0,
                        help="seed of the region's samples (0)")
    tuning.set_defaults(func=_check_tuning)
    return parser


def _check_counts(args) -> None:
    """One rule for every command: at most MAX_OVERRIDES --set and MAX_AXES --vary."""
    if len(getattr(args, "set", None) or ()) > MAX_OVERRIDES:
        raise UsageError(f"--set: at most {MAX_OVERRIDES} overrides, got {len(args.set)}")
    if len(getattr(args, "vary", None) or ()) > MAX_AXES:
        raise UsageError(f"--vary: at most {MAX_AXES} axes, got {len(args.vary)}")


def _error_line(command: str, text: str) -> str:
    return f"bounded-force{' ' + command if command else ''}: error: {' '.join(str(text).split())}"


def _os_error_text(err: OSError) -> str:
    what = err.strerror or str(err)
    return f"{err.filename}: {what}" if err.filename else what


def _flush_stdout() -> None:
    """Flushes stdout; a full or closed one is pointed at /dev/null afterwards, so that
    Python's own flush at exit has nothing left to complain about."""
    try:
        sys.stdout.flush()
    except (OSError, ValueError):
        try:
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())
            os.close(devnull)
        except (OSError, ValueError):
            pass
        raise


EXIT_BAD_INPUT, EXIT_STOPPED, EXIT_REFUSED = 2, 3, 1  # docs/commands.md, "exit codes"


def _exit_code_for(err: BaseException) -> int | None:
    """2 for the user's input (InputError, a user's controller that raised), 3 for a run the
    project stopped (divergence, a singularity, a budget), 1 for what the machine, a cluster
    or the link refused; None for anything else: a bug (one line, exit 1, see _main)."""
    from bounded_force.errors import (EngineError, InputError, LinkError, MachineRefused, SimulationStopped,
                                      UserCodeError)

    if isinstance(err, LinkError):
        return err.exit_code
    if isinstance(err, (InputError, UserCodeError, FileNotFoundError)):
        return EXIT_BAD_INPUT
    if isinstance(err, SimulationStopped):
        return EXIT_STOPPED
    if isinstance(err, (OSError, EngineError, LinkError, MachineRefused, MemoryError)):
        return EXIT_REFUSED
    return None


def _interrupted_line(command: str, signum: int, how: str = "") -> str:
    note = interrupt_note["text"]
    return f"bounded-force{' ' + command if command else ''}: interrupted{how}; {note() if callable(note) else note}"


def _forced_exit(box: dict, signum: int) -> None:
    """A held signal that no safe point took in time, or a second one (signals._force):
    the line, then the process ends at once (from any thread)."""
    line = _interrupted_line(box["command"], signum, " (at once: the work did not reach a safe point, e.g. a "
                                                     "controller blocked in its calc)")
    try:
        os.write(2, (line + "\n").encode())
    finally:
        real_exit(128 + signum)


def _meshcats_made() -> int:
    visualization = sys.modules.get("bounded_force.diagrams.visualization")  # not loaded: none made
    return 0 if visualization is None else visualization.MESHCATS_MADE[0]


def _collect_garbage(box: dict) -> None:
    # A Meshcat left in a reference cycle must die on this (the main) thread: collected
    # on another (Dask's loop, tqdm's monitor) it aborts the process (drake meshcat.cc).
    # Only after a command that made one: a full collection of a large heap (a notebook's,
    # a test session's) takes a tenth of a second.
    if _meshcats_made() > box["meshcats"]:
        import gc

        gc.collect()
        box["meshcats"] = _meshcats_made()


def main(argv=None) -> int:
    """The command. As the program (argv None) it ends the process itself (os._exit, see
    _end_program): a signal that arrives once the work is done still ends it with 128 + the
    signal and its line, never by the signal's default action."""
    previous = {s: signal.signal(s, raise_interrupted) for s in HANDLED_SIGNALS}
    traceback_setting = os.environ.get(TRACEBACK_VARIABLE)
    box = {"command": "", "meshcats": _meshcats_made()}
    set_forced_exit(lambda signum: _forced_exit(box, signum))
    interrupt_note["text"] = "no file written"  # until a command makes a folder (main may run again)
    try:
        try:
            code = _main(argv, box)
            interrupt_note["text"] = "the command had finished: what it wrote is complete"
            if argv is None:  # inside the handlers: a signal meanwhile is said like any other
                _collect_garbage(box)
        except (KeyboardInterrupt, Interrupted) as err:
            code = _on_interrupt(err, box["command"])
        if argv is None:
            _end_program(code, box["command"])
        return code
    finally:
        set_forced_exit(None)
        if traceback_setting is None:  # --traceback sets it for this command only
            os.environ.pop(TRACEBACK_VARIABLE, None)
        else:
            os.environ[TRACEBACK_VARIABLE] = traceback_setting
        for s, handler in previous.items():
            signal.signal(s, handler)
        _collect_garbage(box)  # called as a library (the program has ended by now), on every way out


def _on_interrupt(err: BaseException, command: str) -> int:
    for s in HANDLED_SIGNALS:  # a second signal must not interrupt the message
        signal.signal(s, signal.SIG_IGN)
    signum = err.signum if isinstance(err, Interrupted) else signal.SIGINT
    print(_interrupted_line(command, signum), file=sys.stderr)
    return 128 + signum


def _end_program(code: int, command: str) -> None:
    """Ends the process (no atexit hooks of half-started libraries, Dask's, to race a
    signal). From here a handled signal only is noted (handlers run in the main thread, at
    the next bytecode), then said: 128 + it, and its line."""
    caught = []
    for s in HANDLED_SIGNALS:
        signal.signal(s, lambda signum, frame: caught.append(signum))
    _flush_streams()
    if caught and code < 128:
        print(_interrupted_line(command, caught[0]), file=sys.stderr)
        code = 128 + caught[0]
        _flush_streams()
    real_exit(code)


def _flush_streams() -> None:
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):
            pass


def _main(argv, box: dict) -> int:
    command = ""
    try:
        args = build_parser().parse_args(argv)
        command = box["command"] = args.command
        _check_counts(args)
        if getattr(args, "traceback", False):
            os.environ[TRACEBACK_VARIABLE] = "1"  # the user's code's whole traceback, in workers too
        import_held(*DRAKE_MODULES, *(["scipy.linalg"] if args.command == "analyze" else []))
        from bounded_force.diagrams.arm_plant import quiet_drake_logging

        quiet_drake_logging()
        code = args.func(args)
        _flush_stdout()
        return code
    except SystemExit as exit_:  # argparse: --help, --version and its one-line errors
        if isinstance(exit_.code, str):  # pydrake's DRAKE_DEMAND failure: a bug, never a silent exit
            raise RuntimeError(exit_.code) from None
        return exit_.code if isinstance(exit_.code, int) else 0
    except (KeyboardInterrupt, Interrupted):
        raise
    except BaseException as err:
        code = _exit_code_for(err)
        if code is None and not isinstance(err, Exception):
            raise  # SystemExit's kin (GeneratorExit): not an error of the work
        if code is None:  # a bug of this tool: one line, exit 1, the traceback with --traceback
            text = (f"internal error (a bug of bounded-force; --traceback shows where): {type(err).__name__}: "
                    f"{' '.join(str(err).split())[:300]}")
            code = EXIT_REFUSED
        elif isinstance(err, OSError) and err.errno in (errno.ENOSPC, errno.EPIPE, errno.EBADF) \
                and err.filename is None:
            text = f"cannot write to standard output: {err.strerror}"
        elif isinstance(err, OSError):
            text = _os_error_text(err)
        else:
            text = str(err)
        print_traceback_if_wanted(getattr(err, "original", None) or err)
        print(_error_line(command, text), file=sys.stderr)
        try:
            _flush_stdout()
        except (OSError, ValueError):
            pass
        return code


if __name__ == "__main__":
    sys.exit(main())
