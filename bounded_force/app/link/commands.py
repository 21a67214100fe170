"""The robot link's commands: `robot-sim`, `controller-node` and `robot-link` (docs/link.md),
from their parsed arguments. Drake is imported when a command runs."""

from __future__ import annotations

import os
import re
import sys

from bounded_force.app.cli_support import UsageError, progress_bar, scenario_from_args

HUB_LINGER_S = 65.0  # s: robot-sim's own hub serves its nodes this long at most after the robot
# ends, so that they see the robot go quiet (controller-node's --robot-timeout is at most 60 s)


def lcm_arguments(args, *, required: bool = False) -> None:
    if args.lcm_url is None and required:
        raise UsageError("--lcm-url: name the robot's LCM bus (robot-sim prints it: tcpq://127.0.0.1:PORT)")
    if args.lcm_url is not None and args.lcm_url.startswith("memq://"):
        raise UsageError(f"--lcm-url {args.lcm_url}: memq:// is one process's own bus, and the link's ends are "
                         f"processes of their own; name a tcpq://HOST:PORT (or udpm://) bus")
    if args.lcm_url is not None and not re.fullmatch(r"(tcpq://[^\s/:]+:[0-9]{1,5}|udpm://[^\s/]+:[0-9]{1,5}"
                                                     r"(\?[\w=&.]*)?)", args.lcm_url):
        raise UsageError(f"--lcm-url must be an LCM URL (tcpq://HOST:PORT, udpm://GROUP:PORT?ttl=N), got "
                         f"{args.lcm_url[:80]!r}")
    if args.prefix is not None and not re.fullmatch(r"[A-Za-z0-9_]{1,48}", args.prefix):
        raise UsageError(f"--prefix must be 1 to 48 letters, digits or _, got {args.prefix[:60]!r}")


def _parent(args):
    """--parent-pipe: robot-link's pipe is this process's standard input (its end: robot-link went away)."""
    return sys.stdin.fileno() if getattr(args, "parent_pipe", False) else None


def robot_sim_command(args) -> int:
    from bounded_force.app.output_paths import OutputFolder

    folder = OutputFolder(args.out, command="robot-sim") if args.out is not None else None  # checked first
    if args.record is not None and (os.path.lexists(args.record) or not os.path.isdir(os.path.dirname(
            os.path.abspath(args.record)))):
        raise UsageError(f"--record {args.record}: a new folder in an existing one (robot-link's)")
    lcm_arguments(args)
    scenario = scenario_from_args(args)
    from bounded_force.app.link import nodes
    from bounded_force.app.link.robot_link import new_prefix, start_hub, stop_hub, write_robot_folder
    from bounded_force.errors import LinkError

    prefix = args.prefix or new_prefix()
    t_final = args.t_final or scenario.t_final
    nodes.check_link(scenario, t_final, args.stale)  # before any work
    nodes.filter_lcm_noise()
    hub, url = (None, args.lcm_url) if args.lcm_url else start_hub(linger_s=HUB_LINGER_S)
    try:
        if args.record is None:
            print(f"robot-sim: {scenario.robot_model().num_joints} joints on {url}, channels {prefix}STATUS, "
                  f"{prefix}COMMAND, {prefix}FORCE; the clock starts at the first command (bounded-force "
                  f"controller-node --lcm-url {url} --prefix {prefix})", flush=True)
        with progress_bar(args, t_final, "s of the clock") as bar:
            def progress(t):  # robot-link reads the clock from its stdout; a terminal sees a bar
                if args.record is not None:
                    print(f"clock {t:.3f}", flush=True)
                bar.update(t - bar.n)
            log = nodes.robot(scenario, url=url, prefix=prefix, t_final=t_final, first_command_s=args.wait,
                              lockstep=args.lockstep, progress=progress, stale_s=args.stale,
                              say=lambda text: bar.write(text, file=sys.stderr), hold_time_s=args.hold_time,
                              epoch_clock=args.epoch_clock, record=args.record, control=_parent(args))
    finally:
        stop_hub(hub, wait_s=HUB_LINGER_S + 1.0)  # its nodes see the robot go quiet first
    c = log.counts
    print(f"robot-sim: {c['steps']} steps of {log.period * 1e3:g} ms in {log.wall_s:.2f} s wall "
          f"({c['realtime_factor'] or 0:.2f}x real time); {c['commands']} commands taken, {c['stale_steps']} steps "
          f"held in {len(log.holds)} holds, {c['late_dropped']} late commands dropped, {c['foreign']} foreign "
          f"messages ignored")
    if folder is not None:
        from bounded_force.app.output_paths import marked_json

        with folder:
            indices = write_robot_folder(folder.path, scenario, log)
            reflex_line = indices.pop("reflex_line")
            if log.fault is not None:
                (folder.path / "fault.json").write_text(marked_json({"faulted": True, **log.fault}))
        print(f"final normal force {indices['final_normal_force']:.3f} N; wrote {args.out}/ (timeseries.csv, "
              f"steps.csv, indices.json, robot.json, scenario.yaml{', fault.json' if log.fault else ''})")
        if reflex_line:
            print(reflex_line)
    if log.fault is not None:
        raise LinkError(f"the robot stopped on a fault at t = {log.fault['t'] or 0:.3f} s: {log.fault['what']}")
    return 0


def controller_node_command(args) -> int:
    from pathlib import Path

    from bounded_force.app.output_paths import CSV, JSON, check_output_file, write_file_atomic

    lcm_arguments(args, required=True)
    if args.prefix is None:
        raise UsageError("--prefix: name the robot's channel prefix (robot-sim prints it)")
    ticks_path = counts_path = None
    if args.ticks is not None:
        ticks_path = check_output_file(args.ticks, field="--ticks", kind=CSV)
        counts_path = check_output_file(Path(ticks_path).with_suffix(".json"), field="--ticks (its counts, .json)",
                                        kind=JSON)
    scenario = scenario_from_args(args)
    from bounded_force.app.link import nodes
    from bounded_force.app.link.robot_link import ticks_csv
    from bounded_force.errors import LinkError

    name = scenario.controller
    nodes.filter_lcm_noise()

    def ready():
        print(f"controller-node {name}: ready on {args.lcm_url}, channels {args.prefix}STATUS -> "
              f"{args.prefix}COMMAND", flush=True)
    log = nodes.controller_node(scenario, url=args.lcm_url, prefix=args.prefix, ready=ready,
                                robot_timeout_s=args.robot_timeout, spin=args.spin, stale_s=args.stale,
                                ticks=ticks_path, counts=counts_path, parent=_parent(args))
    if ticks_path is not None:  # the streamed ticks again, whole, with each one's lateness
        write_file_atomic(ticks_path, ticks_csv(log), field="--ticks")
    c = log.counts
    kept = "" if c["kept"] == c["answered"] else f" (the first {c['kept']} kept in --ticks)"
    counts = (f"{c['answered']} commands{kept}, {int(log.skipped.sum())} statuses skipped, foreign {c['foreign']}, "
              f"off the robot's clock {c['clock_jumps']}, unforced {c['unforced']}")
    ended = {"no_status": f"no status from the robot on {args.prefix}STATUS within {nodes.FIRST_STATUS_S:g} s",
             "two_robots": "",
             "clock_jump": f"no status on the robot's clock for {args.robot_timeout:g} s, and statuses off it came: "
                           f"its clock jumped (or another robot publishes there)",
             "parent_gone": "robot-link went away: stopped"}
    if log.ended in ended:
        detail = nodes_detail(log, ended[log.ended])
        raise LinkError(f"{detail} ({counts})")
    print(f"controller-node {name}: no status for {args.robot_timeout:g} s after the one stamped "
          f"{log.last_stamp_s:.3f} s (on its clock): the robot stopped or went away; stopped ({counts})",
          file=sys.stderr)
    return 0


def nodes_detail(log, said: str) -> str:
    """What ended a node early, in words (its own detail first where it has one)."""
    detail = getattr(log, "detail", "")
    return "; ".join(x for x in (said, detail) if x)


def robot_link_command(args) -> int:
    from bounded_force.app.output_paths import OutputFolder

    OutputFolder(args.out, command="robot-link")  # checked before any work
    lcm_arguments(args)
    scenario = scenario_from_args(args)
    from bounded_force.app.link.robot_link import pace, run_link

    with progress_bar(args, args.t_final or scenario.t_final, "s of the clock") as bar:
        result = run_link(scenario, out=args.out, t_final=args.t_final, lcm_url=args.lcm_url, prefix=args.prefix,
                          say=lambda text: bar.write(text, file=sys.stderr), lockstep=args.lockstep,
                          spin=args.spin, progress=lambda t: bar.update(t - bar.n), stale_s=args.stale,
                          hold_time_s=args.hold_time, epoch_clock=args.epoch_clock)
    t, agree = result["timing"], result["agreement"]
    print(f"robot-link {scenario.controller}: {t['robot_steps']} steps of {t['period_s'] * 1e3:g} ms, "
          f"{t['node_ticks']} commands, latency p50 {t['latency_status_to_command']['p50_us']:.0f} us, "
          f"median command age {t['median_age_steps']} steps, {t['held_steps']} steps held; final normal force "
          f"{result['indices']['final_normal_force']:.3f} N")
    print(pace(t))
    disagree = [r["index"] for r in agree["rows"] if not r["agree"]]
    if agree["agree"] is None:
        print(f"against one process: none to compare ({agree['missing']})")
    else:
        print(f"against one process (delay_samples = {agree['delay_samples']}): "
              + ("every index agrees within its tolerance" if not disagree else f"{', '.join(disagree)} disagree "
                 f"(agreement.md says by how much, and timing.md why)"))
    print(f"wrote {args.out}/ (timeseries.csv, steps.csv, ticks.csv, ticks.json, indices.json, timing.json, "
          f"timing.md, agreement.json, agreement.md, robot.json, scenario.yaml)")
    if result.get("reflex_line"):
        print(result["reflex_line"])
    return 0
