"""`bounded-force robot-link` (docs/link.md): robot-sim and controller-node in processes of
their own, over a loopback hub, supervised; the robot's record, the node's ticks, the loop's
timing and the agreement with the in-process run.

robot-link starts the hub (unless given --lcm-url), `bounded-force controller-node` and
`bounded-force robot-sim --record`, each a process of its own whose pipes it reads as they run
(their output is never left to fill a pipe), and watches them. A process of the link that
ends early, hangs or lies is a fault: robot-link sees it at once, tells the robot (which holds
the arm for FAULT_HOLD_CONSTANTS hold times, then stops), and writes the folder whole with
everything recorded, the fault in fault.json; then one line, exit 1 (the node's own 2 or 3
where its controller raised or was stopped). The folder is written hidden beside --out and
renamed at the end (output_paths.OutputFolder: one a SIGKILL left is cleared by the next run).
"""

from __future__ import annotations

import collections
import dataclasses
import json
import queue
import secrets
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

from bounded_force.app.link import nodes
from bounded_force.errors import LinkError

NODE_START_S = 120.0  # s: the node builds its controller (numba's cache warm) before the robot starts
ROBOT_SILENT_S = 10.0  # s: a robot whose clock reports nothing this long is hung (or stopped)
END_GRACE_S = 2.0  # s: after the robot's end, the node stops within its --robot-timeout and this
SUPERVISE_S = 0.02  # s: how often robot-link looks at its processes
TAIL_LINES = 20  # the last lines of each process's output kept, for a fault's report
TICK_COLUMNS = ("utime_us", "arrival_s", "sent_s", "compute_us", "lateness_us", "skipped")
STEP_COLUMNS = ("t", "held", "age_steps", "latency_us")
CLI = (sys.executable, "-m", "bounded_force.app.cli")


def new_prefix() -> str:
    return f"BF_{secrets.token_hex(4).upper()}_"


def start_hub(linger_s: float = 0.0):
    """The loopback hub in a process of its own (it stops when its stdin closes; with
    linger_s, once its clients have gone): (process, url). One that does not start is one
    line (LinkError) with what it said."""
    hub = subprocess.Popen([sys.executable, "-m", "bounded_force.app.link.hub", "--linger", repr(linger_s)],
                           stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    line = hub.stdout.readline().strip()
    if not line.isdigit():
        hub.kill()
        said = (hub.stderr.read().strip().splitlines() or ["(no message)"])[-1]
        raise LinkError(f"the loopback LCM hub did not start (exit {hub.wait()}): {said[:300]}")
    return hub, f"tcpq://127.0.0.1:{int(line)}"


def stop_hub(hub, wait_s: float = 2.0) -> None:
    """Closes the hub's stdin (it stops then, or lingers) and kills it if it has not stopped
    within wait_s."""
    if hub is None:
        return
    try:
        hub.stdin.close()
    except OSError:
        pass
    try:
        hub.wait(timeout=wait_s)
    except subprocess.TimeoutExpired:
        hub.kill()
        hub.wait()


def exit_text(code: int | None) -> str:
    if code is None:
        return "still running"
    return f"killed by signal {-code}" if code < 0 else f"exit {code}"


class Child:
    """A process of the link, its stdout and stderr read line by line by threads of their own
    as it runs (a process that prints every tick never blocks on a full pipe): each line goes
    to `events` (name, stream, line), and the last TAIL_LINES of each stream are kept. Its stdin
    is robot-link's pipe to it (its end tells the process that robot-link went away)."""

    def __init__(self, name: str, args: list, events: queue.Queue, cwd=None):
        self.name, self.events = name, events
        self.proc = subprocess.Popen(list(args), stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, text=True, errors="backslashreplace", cwd=cwd)
        self.tails = {"stdout": collections.deque(maxlen=TAIL_LINES), "stderr": collections.deque(maxlen=TAIL_LINES)}
        self.ended_at = None
        for stream in ("stdout", "stderr"):
            threading.Thread(target=self._drain, args=(stream,), daemon=True, name=f"{name}-{stream}").start()

    def _drain(self, stream: str) -> None:
        for line in getattr(self.proc, stream):
            line = line.rstrip("\n")
            self.tails[stream].append(line)
            self.events.put((self.name, stream, line))

    def poll(self) -> int | None:
        code = self.proc.poll()
        if code is not None and self.ended_at is None:
            self.ended_at = time.perf_counter()
        return code

    def tell(self, line: str) -> None:
        try:
            self.proc.stdin.write(line.replace("\n", " ") + "\n")
            self.proc.stdin.flush()
        except (OSError, ValueError):
            pass

    def last_error(self) -> str:
        """Its last error line on stderr (the tool's own one line), without the command's
        prefix; "(no message)" where it said none (killed)."""
        lines = [x for x in self.tails["stderr"] if ": error: " in x]
        return lines[-1].strip().split(": error: ", 1)[-1] if lines else "(no message)"

    def stop(self, wait_s: float = 2.0) -> None:
        if self.proc.poll() is None:
            try:
                self.proc.stdin.close()
            except OSError:
                pass
            try:
                self.proc.wait(timeout=wait_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self.poll()


def _csv(columns, rows) -> str:
    lines = [",".join(columns)]
    lines += [",".join("" if (isinstance(v, float) and not np.isfinite(v)) else f"{v:.15g}" if isinstance(v, float)
                       else str(v) for v in row) for row in rows]
    return "\n".join(lines) + "\n"


def lateness(utime_us, arrival_s) -> np.ndarray:
    """Each status's lateness at the node (us): its arrival after the schedule its stamps set, the
    earliest arrival (against its stamp) of the clock's run taken as on time; nan before it (the
    status at t = 0, repeated while the clock waits: the first tick)."""
    utime, arrival = np.asarray(utime_us, dtype=float), np.asarray(arrival_s, dtype=float)
    out = np.full(utime.shape, np.nan)
    running = utime > utime.min() if utime.size else utime > 0  # the clock runs
    if running.any():
        offset = arrival[running] - utime[running] * 1e-6
        out[running] = (offset - offset.min()) * 1e6
    return out


def ticks_csv(log: nodes.NodeLog) -> str:
    """The node's ticks: the status answered (its utime as stamped); its arrival and the
    command's publication (s on the host's monotonic clock, time.perf_counter); compute (us);
    its lateness (us); the statuses skipped before it."""
    return _csv(TICK_COLUMNS, zip(log.utime.tolist(), log.arrival.tolist(), log.sent.tolist(),
                                  (log.compute_s * 1e6).tolist(), lateness(log.utime, log.arrival).tolist(),
                                  log.skipped.tolist()))


def read_ticks(path: Path) -> dict:
    """A node's --ticks file, whole or as a killed node left it (then without lateness_us,
    computed here), with its counts (the JSON beside it) where the node wrote them."""
    empty = {name: np.array([]) for name in TICK_COLUMNS}
    if not Path(path).is_file():
        return {**empty, "counts": {}}
    import warnings

    with warnings.catch_warnings():  # a node killed before its first rows leaves the header alone
        warnings.simplefilter("ignore")
        data = np.genfromtxt(path, delimiter=",", names=True, ndmin=1, invalid_raise=False)
    if data.size == 0 or data.dtype.names is None:
        out = empty
    else:
        out = {name: np.atleast_1d(data[name]) for name in data.dtype.names}
        if "lateness_us" not in out:
            out["lateness_us"] = lateness(out["utime_us"], out["arrival_s"])
    beside = Path(path).with_suffix(".json")
    node = json.loads(beside.read_text()) if beside.is_file() else {}
    return {**out, "counts": node.get("counts", {}), "node": node}


def run_logs(scenario, log: nodes.RobotLog):
    """The robot's log as `run`'s RunLogs (its timeseries and indices)."""
    from bounded_force.diagrams.closed_loop import RunLogs, tool_positions

    n = scenario.robot_model().num_joints
    a = {"t": np.r_[0.0, log.arrays["t"]],  # the t = 0 sample first, as run's logs
         **{k: np.vstack([log.initial[k], log.arrays[k]]) for k in ("state", "f_e", "f_measured", "tau", "u")}}
    transient = a["t"] <= 1.0 + 1e-9

    def peaks(values):
        return {"run": np.abs(values).max(axis=0), "ts": np.abs(values[transient]).max(axis=0)}
    return RunLogs(scenario=scenario, t=a["t"], q=a["state"][:, :n], qdot=a["state"][:, n:],
                   x=tool_positions(scenario.robot_model(), a["state"][:, :n]), f_e=a["f_e"], u=a["u"],
                   tau=a["tau"], theta_hat=None, link_rates=log.rates, f_measured=a["f_measured"],
                   step_peaks={"torque_commanded": peaks(a["u"]), "torque_applied": peaks(a["tau"])},
                   sim_s=float(a["t"][-1]), wall_s=log.wall_s, num_steps=len(a["t"]))


def link_indices(scenario, logs, commands=None, events=None) -> dict:
    """`run`'s indices (Table 2's, and the pose task's) and the reflex rows of a link's RunLogs;
    the reflex rows missing (None, said in reflex_missing) where the robot was killed before it
    could write its link's account. commands: fresh_commands of the robot's steps (the
    missed-commands reflex); events: reflex_events's, where already taken."""
    from bounded_force.app.experiment import logs_indices, reflex_extras

    indices = logs_indices(scenario, logs, float(logs.t[-1]))
    if logs.link_rates is None:
        n = scenario.robot_model().num_joints
        return {**indices, **{f"torque_rate_{i}": None for i in range(1, n + 1)}, "peak_torque_rate": None,
                "peak_sent_torque_rate": None, "reflex_stop": None,
                "reflex_missing": "the robot's process was killed before it wrote its link's account"}
    return {**indices, **reflex_extras(logs, commands, events)}


def fresh_commands(arrays) -> tuple:
    """(t, fresh) per robot step: whether the command it applied is newer than the last step's
    (a held step, or the same command again, is a control sample the robot missed, as FCI counts
    a packet that did not arrive in time)."""
    held, age = np.asarray(arrays["held"], dtype=bool), np.asarray(arrays["age"], dtype=int)
    stamp = np.where(held, np.iinfo(np.int64).min, np.arange(len(age)) - age)  # the step it was stamped for
    newer = stamp > np.r_[np.iinfo(np.int64).min, np.maximum.accumulate(stamp)[:-1]]
    return np.asarray(arrays["t"], dtype=float), ~held & newer


def write_robot_folder(folder: Path, scenario, log: nodes.RobotLog) -> dict:
    """timeseries.csv (run's columns), steps.csv (held, the command's age, its latency),
    indices.json and robot.json (the counts, the holds, the pace, how it ended and the reflexes
    that fired) into `folder`; returns the indices, and under "reflex_line" the one line that
    says which reflex would have stopped the robot (None: none fired)."""
    from bounded_force.app.experiment import reflex_events
    from bounded_force.reflexes import first_line
    from bounded_force.app.output_paths import marked_json
    from bounded_force.app.reports.timeseries import write_timeseries
    from bounded_force.diagrams.scenario import dump_scenario

    logs = run_logs(scenario, log)
    commands = fresh_commands(log.arrays)
    events = reflex_events(logs, commands) if logs.link_rates is not None else {}
    indices = link_indices(scenario, logs, commands, events)
    write_timeseries(logs, folder / "timeseries.csv")
    a = log.arrays
    (folder / "steps.csv").write_text(_csv(STEP_COLUMNS, zip(a["t"].tolist(), a["held"].astype(int).tolist(),
                                                             a["age"].tolist(), (a["latency"] * 1e6).tolist())))
    (folder / "indices.json").write_text(marked_json(indices))
    (folder / "robot.json").write_text(marked_json({"counts": log.counts, "holds": log.holds, "wall_s": log.wall_s,
                                                    "period_s": log.period, "base_us": log.base_us,
                                                    "ended": log.ended, "fault": log.fault,
                                                    "reflex_events": {name: {"t": t, "what": what}
                                                                      for name, (t, what) in events.items()}}))
    (folder / "scenario.yaml").write_text(dump_scenario(scenario))
    return {**indices, "reflex_line": first_line(events) if events else None}


def _count(v) -> str:
    return "?" if v is None else str(v)


def pace(t: dict) -> str:
    """How the robot's clock kept to real time, in words."""
    if t.get("realtime_factor") is None:
        return "The robot's pace: not measured (its process was killed before it said)."
    if t.get("behind_s") is None:
        return (f"In lockstep: {t['clock_s']:.3f} s of steps in {t['wall_s']:.3f} s of wall time (no clock to keep: "
                f"each step waited for its answer).")
    line = (f"The robot's clock ran {t['clock_s']:.3f} s of steps in {t['wall_s']:.3f} s of wall time: "
            f"{t['realtime_factor']:.2f}x real time")
    if t["behind_s"] > 0.01:
        line += (f"; it fell {t['behind_s']:.3f} s behind its {t['period_s'] * 1e3:g} ms clock (at the worst "
                 f"{t['max_behind_s']:.3f} s): a real Panda stops on missed commands long before that "
                 f"(libfranka's communication constraints)")
    return line + "."


def _percentiles(values_us) -> dict:
    v = np.asarray(values_us, dtype=float)
    v = v[np.isfinite(v)]
    if not v.size:
        return {"n": 0, "p50_us": None, "p99_us": None, "max_us": None}
    return {"n": int(v.size), "p50_us": float(np.percentile(v, 50)), "p99_us": float(np.percentile(v, 99)),
            "max_us": float(v.max())}


def timing(log: nodes.RobotLog, ticks: dict) -> dict:
    """The loop's timing: the node's compute per tick; its tick period, jitter and missed deadlines
    (a tick that computed for longer than a period); the latency from a status's publication to
    its command's arrival at the robot; the command's age at its use (steps: 0 = it answered the
    status of that step's start); the held (stale) steps, skipped statuses and foreign messages."""
    a, period = log.arrays, log.period
    arrival = np.asarray(ticks["arrival_s"], dtype=float)
    stamps = np.asarray(ticks["utime_us"], dtype=np.int64) - log.base_us  # on the robot's clock
    # the legs of the round trip, on the host's one monotonic clock
    out_leg = [t - log.published[s] for s, t in zip(stamps.tolist(), arrival.tolist()) if s in log.published]
    back_leg = [log.arrived[s] - t for s, t in zip(stamps.tolist(), np.asarray(ticks["sent_s"]).tolist())
                if s in log.arrived]
    gaps = np.diff(arrival) * 1e6 if arrival.size > 1 else np.array([])
    ages = a["age"][~a["held"]]
    node = ticks.get("counts", {})
    robot_counts = log.counts
    return {
        "period_s": period,
        "clock_s": robot_counts.get("clock_s"),
        "wall_s": log.wall_s,
        "realtime_factor": robot_counts.get("realtime_factor"),
        "behind_s": robot_counts.get("behind_s"),
        "max_behind_s": robot_counts.get("max_behind_s"),
        "stale_s": log.stale_s,
        "hold_time_s": log.hold_time_s,
        "robot_steps": int(len(a["t"])),
        "node_ticks": int(arrival.size),
        "compute": _percentiles(ticks["compute_us"]),
        "lateness_at_the_node": _percentiles(ticks["lateness_us"]),
        "tick_period": _percentiles(gaps),
        "jitter_us": float(np.std(gaps)) if gaps.size else None,
        "missed_deadlines": int(np.sum(np.asarray(ticks["compute_us"]) > period * 1e6)),
        "latency_status_to_command": _percentiles(a["latency"] * 1e6),
        "status_to_node": _percentiles(np.asarray(out_leg) * 1e6),
        "command_to_robot": _percentiles(np.asarray(back_leg) * 1e6),
        "command_age_steps": {str(int(k)): int(c) for k, c in zip(*np.unique(ages, return_counts=True))},
        "median_age_steps": int(np.median(ages)) if ages.size else None,
        "held_steps": int(a["held"].sum()),
        "holds": [list(h) for h in log.holds],
        "statuses_skipped_by_the_node": int(np.sum(ticks["skipped"])),
        "commands_taken": int(robot_counts["commands"]),
        "late_commands_dropped": robot_counts["late_dropped"],
        "foreign": {"at_the_robot": robot_counts["foreign"],
                    "at_the_node": None if not node else node["foreign"] + node["clock_jumps"]},
        "node": node or None,
    }


def timing_markdown(t: dict) -> str:
    def row(name, p):
        cells = ("-" if p[k] is None else f"{p[k]:.0f}" for k in ("p50_us", "p99_us", "max_us"))
        return f"| {name} | {p['n']} | " + " | ".join(cells) + " |"
    ages = ", ".join(f"{k}: {v}" for k, v in t["command_age_steps"].items()) or "none"
    foreign = t["foreign"]
    return "\n".join([
        "# The loop's timing", "",
        f"* {t['robot_steps']} robot steps of {t['period_s'] * 1e3:g} ms; the node computed {t['node_ticks']} "
        f"commands and skipped {t['statuses_skipped_by_the_node']} statuses it was late for.",
        f"* {pace(t)}",
        f"* The command's age at its use, in steps (0: it answered the status of that step's start): {ages}; "
        f"median {t['median_age_steps']}.",
        f"* {t['held_steps']} steps held the arm for want of a command younger than {t['stale_s'] * 1e3:g} ms, in "
        f"{len(t['holds'])} holds.",
        f"* {t['missed_deadlines']} ticks computed for longer than a period; {_count(t['late_commands_dropped'])} "
        f"commands "
        f"arrived after a newer one and were dropped.",
        f"* Foreign or malformed messages ignored: {_count(foreign['at_the_robot'])} at the robot, "
        f"{_count(foreign['at_the_node'])} at the node (a status off the robot's clock included).", "",
        "| what | n | p50 (µs) | p99 (µs) | max (µs) |", "|---|---|---|---|---|",
        row("the node's compute per tick", t["compute"]),
        row("a status's lateness at the node (after its stamps' schedule)", t["lateness_at_the_node"]),
        row("status published to its command received", t["latency_status_to_command"]),
        row("  of which: status published to the node's receipt", t["status_to_node"]),
        row("  of which: command published to the robot's receipt", t["command_to_robot"]),
        row("the node's tick period", t["tick_period"]), ""])


# The agreement's tolerances (docs/link.md): |link - one process| <= abs + rel |one process|.
AGREEMENT = {
    "position_error_l2_ts": (1e-4, 0.10), "position_error_l2_ss": (1e-4, 0.20),
    "force_error_l2_ts": (0.02, 0.10), "force_error_l2_ss": (0.02, 0.20),
    "peak_contact_force": (0.1, 0.05), "final_normal_force": (0.1, 0.03),
    "time_to_first_contact": (0.005, 0.0), "force_settling_time": (0.05, 0.10),
    "commanded_torque_linf": (0.05, 0.10), "applied_torque_linf": (0.05, 0.10),
}


def agreement(scenario, link: dict, delay_samples: int, period: float) -> dict:
    """The same scenario in one process (`run` with control.sample_period = the link's period and
    delay_samples = the link's median command age), index by index against the link's."""
    from bounded_force.app.experiment import run

    t_final = round(link["sim_s"], 9)
    plant = scenario.plant
    if plant.discrete and delay_samples < 1 and round(period / plant.time_step) == 1:
        # run's own link reaches a discrete plant stepped at its period a sample late (its line is one
        # shorter: arm_station.link_delay_line), so it has no run without delay there
        return {"delay_samples": delay_samples, "period_s": period, "t_final": t_final, "rows": [], "agree": None,
                "missing": f"`run` has no discrete plant stepped at the link's period without delay (its own link "
                           f"reaches such a plant a sample late, so control.delay_samples >= 1 there), and this "
                           f"link's median command age is {delay_samples}"}
    local = dataclasses.replace(scenario, t_final=t_final,
                                control=dataclasses.replace(scenario.control, sample_period=period,
                                                            delay_samples=delay_samples))
    mine = run(scenario=local).indices
    rows = compared(link, mine, "one_process",
                    lambda key, a, b: AGREEMENT[key][0] + AGREEMENT[key][1] * np.abs(b))  # of the one process
    return {"delay_samples": delay_samples, "period_s": period, "t_final": t_final, "rows": rows,
            "agree": all(r["agree"] for r in rows)}


def replay(scenario, log: nodes.RobotLog, ticks: dict) -> nodes.RobotLog:
    """The link's run again in one process, with its measured timing and no transport: the node's
    controller answers exactly the statuses the node answered, in order, and each step applies
    what the robot applied there (the command of the age it measured, or its own hold). It
    equals the link up to round-off; what is left against the one-process run is the timing."""
    period = log.period
    step_us = int(round(period * 1e6))
    rs, nc = nodes.robot_station(scenario, period), nodes.node_controller(scenario, period)
    robot_model = scenario.robot_model()
    answered = set((np.asarray(ticks["utime_us"], dtype=np.int64) - log.base_us).tolist())
    commands = {}

    def answer(t_us: int) -> None:  # the node's tick for the status at t_us
        wrench = rs.ports["wrench_measured"].Eval(rs.context) if "wrench_measured" in rs.ports else None
        commands[t_us] = nc.command(rs.ports["state_measured"].Eval(rs.context),
                                    rs.ports["force_measured"].Eval(rs.context), t_us * 1e-6, wrench).copy()
    answer(0)
    a = log.arrays
    out = {k: [] for k in ("t", *nodes.LOGGED, "u")}
    initial = {**rs.signals(), "u": commands[0].copy()}
    for k, (held, age) in enumerate(zip(a["held"], a["age"])):
        u = (nodes.hold_torque(robot_model, rs.ports["state"].Eval(rs.context), log.hold_time_s) if held
             else commands[k * step_us - int(age) * step_us])
        rs.step(u, (k + 1) * period)
        out["t"].append((k + 1) * period)
        for name, value in rs.signals().items():
            out[name].append(value)
        out["u"].append(np.array(u, dtype=float))
        if (k + 1) * step_us in answered:
            answer((k + 1) * step_us)
    arrays = {**{k: np.asarray(v) for k, v in out.items()}, "held": a["held"], "age": a["age"],
              "latency": a["latency"]}
    return dataclasses.replace(log, arrays=arrays, initial=initial, rates=rs.rates())


REPLAY_RTOL = 1e-6  # the replay against the link: round-off (relative to 1 + |link|)


def replay_rows(link: dict, replayed: dict) -> list:
    """Every compared index of the replay against the link's, within REPLAY_RTOL."""
    return compared(link, replayed, "replay", lambda key, a, b: REPLAY_RTOL * (1 + np.abs(a)))  # of the link


def compared(link: dict, other: dict, name: str, tolerance) -> list:
    """Each index of AGREEMENT: the link's value, the other run's (under `name`), link - other,
    tolerance(key, link's, other's) and whether |link - other| is within it (both missing agree)."""
    rows = []
    for key in AGREEMENT:
        a, b = link.get(key), other.get(key)
        if a is None or b is None:
            rows.append({"index": key, "link": a, name: b, "difference": None, "tolerance": None,
                         "agree": a is None and b is None})
            continue
        a, b = np.atleast_1d(np.asarray(a, dtype=float)), np.atleast_1d(np.asarray(b, dtype=float))
        limit = tolerance(key, a, b)
        rows.append({"index": key, "link": a.tolist(), name: b.tolist(), "difference": (a - b).tolist(),
                     "tolerance": limit.tolist(), "agree": bool(np.all(np.abs(a - b) <= limit))})
    return rows


def agreement_markdown(report: dict, t: dict) -> str:
    def cell(v):
        if v is None:
            return "-"
        return ", ".join(f"{x:.4g}" for x in v) if isinstance(v, list) else f"{v:.4g}"
    if report["agree"] is None:
        lines = ["# The link against one process", "", f"No one-process run to compare: {report['missing']}.", ""]
        return "\n".join(lines + replay_markdown(report))
    lines = ["# The link against one process", "",
             f"The same scenario in one process: `run` with control.sample_period = {report['period_s'] * 1e3:g} ms "
             f"and delay_samples = {report['delay_samples']} (the link's median command age), "
             f"t_final = {report['t_final']:g} s. "
             + ("Every index agrees within its tolerance." if report["agree"]
                else "Some indices disagree; see the timing below."),
             "", "| index | link | one process | difference | tolerance | agrees |", "|---|---|---|---|---|---|"]
    lines += [f"| {r['index']} | {cell(r['link'])} | {cell(r['one_process'])} | {cell(r['difference'])} | "
              f"{cell(r['tolerance'])} | {'yes' if r['agree'] else 'NO'} |" for r in report["rows"]]
    lines += ["", "What the one-process run does not have: the link's "
              f"{t['held_steps']} held steps and its spread of command ages "
              f"({', '.join(f'{k}: {v}' for k, v in t['command_age_steps'].items())}; the one-process run uses "
              f"{report['delay_samples']} at every step).", ""]
    return "\n".join(lines + replay_markdown(report))


def replay_markdown(report: dict) -> list:
    """agreement.md's section on the link replayed in one process with its own timing."""
    lines = []
    replayed = report.get("replay")
    if report.get("replay_missing"):
        lines += ["## The link's own timing, replayed in one process", "",
                  f"Not replayed: {report['replay_missing']}.", ""]
    if replayed is not None:
        worst = max((abs(d) / (1 + abs(x)) for r in replayed if r["difference"] is not None
                     for d, x in zip(r["difference"], r["link"])), default=0.0)
        same = all(r["agree"] for r in replayed)
        lines += ["## The link's own timing, replayed in one process", "",
                  "The same run again in one process with no transport: each step applies what the robot applied "
                  "there (the command of the age it measured, or its own hold), and the controller answers "
                  "exactly the statuses the node answered. "
                  + (f"Every index equals the link's within {REPLAY_RTOL:g} (relative; the largest difference "
                     f"{worst:.1e}): what differs above is the timing, and only the timing."
                     if same else f"Some indices differ from the link's by more than {REPLAY_RTOL:g} (the largest "
                     f"{worst:.1e}): the link did something its timing report does not say."), ""]
    return lines




@dataclasses.dataclass
class LinkRun:
    """What the link's processes did: the robot's log, the node's ticks, the fault (None:
    the link ran its course), and the tails of the processes' output."""
    log: nodes.RobotLog
    ticks: dict
    fault: dict | None
    tails: dict


def _child_args(command: str, scenario_path: Path, url: str, prefix: str, stale_s: float, extra: list) -> list:
    return [*CLI, command, "--scenario", str(scenario_path), "--lcm-url", url, "--prefix", prefix,
            "--stale", repr(stale_s), "--parent-pipe", *extra]


def _events(events: queue.Queue, timeout: float):
    """The lines the processes said within `timeout` (all that are waiting, at least one wait)."""
    try:
        yield events.get(timeout=timeout)
        while True:
            yield events.get_nowait()
    except queue.Empty:
        return


def _ended(child: Child, process: str) -> dict:
    said = child.last_error()
    return {"what": f"the {child.name} ended ({exit_text(child.poll())})" + ("" if said == "(no message)" else
                                                                           f": {said}"),
            "process": process, "exit": child.poll()}


def supervise(scenario, folder: Path, *, url: str, prefix: str, t_final: float, lockstep: bool, spin: bool,
              stale_s: float, hold_time_s: float, epoch_clock: bool, say, progress, hub=None) -> LinkRun:
    """The node, then the robot, in processes of their own, watched until the robot ends (the
    module's docstring): their records and the fault, if any."""
    from bounded_force.app.link.record import read_record
    from bounded_force.diagrams.scenario import dump_scenario

    scenario_path = folder / "scenario.yaml"
    scenario_path.write_text(dump_scenario(scenario))
    events: queue.Queue = queue.Queue()
    fault = None
    node = Child("controller node", _child_args("controller-node", scenario_path, url, prefix, stale_s,
                                                ["--ticks", str(folder / "ticks.csv")] + (["--spin"] if spin else [])),
                 events)
    # the robot starts beside the node (each builds its own in a second or two); its clock waits
    # for the node's first command
    robot = Child("robot", _child_args("robot-sim", scenario_path, url, prefix, stale_s, [
        "--record", str(folder / "record"), "--t-final", repr(t_final), "--hold-time", repr(hold_time_s),
        "--quiet", *(["--lockstep"] if lockstep else []), *(["--epoch-clock"] if epoch_clock else [])]), events)
    try:
        give_up = time.perf_counter() + NODE_START_S
        heard, clock_started, ready = time.perf_counter(), False, False
        while robot.poll() is None:
            for name, stream, line in _events(events, SUPERVISE_S):
                if name != "robot":
                    ready = ready or (stream == "stdout" and "ready" in line)
                    continue  # the node's output: kept in its tail, shown with a fault
                heard = time.perf_counter()
                if stream == "stdout" and line.startswith("clock "):
                    progress(float(line.split()[1]))
                elif stream == "stderr" and ": error: " not in line:  # robot-link says the error its way
                    clock_started = clock_started or "the clock starts" in line
                    say(line)
            if fault is None and hub is not None and hub.poll() is not None:
                fault = {"what": f"the LCM hub ended ({exit_text(hub.poll())})", "process": "hub", "exit": hub.poll()}
                robot.tell(f"stop {fault['what']}")
            if not ready and node.poll() is not None:  # the node did not start: its line (and its code)
                said = node.last_error()
                raise LinkError(f"the controller node did not start ({exit_text(node.poll())}): {said}",
                                exit_code=node.poll() if node.poll() in (2, 3) else 1)
            if not ready and time.perf_counter() > give_up:
                raise LinkError(f"the controller node did not say it was ready within {NODE_START_S:g} s: "
                                f"{node.last_error()}")
            if fault is None and node.poll() is not None:
                fault = _ended(node, "controller-node")
                robot.tell(f"stop {fault['what']}")
            silent = time.perf_counter() - heard
            if silent > ROBOT_SILENT_S + (nodes.LOCKSTEP_TIMEOUT_S if lockstep else 0.0) + (
                    0.0 if clock_started else nodes.FIRST_COMMAND_S):
                if fault is None:
                    fault = {"what": f"the robot said nothing for {silent:.1f} s (stopped or hung): ended",
                             "process": "robot-sim", "exit": None}
                robot.stop(0.5)
        robot.stop(0.5)
        for name, stream, line in _events(events, 0.0):  # what the robot said last
            if name == "robot" and stream == "stderr" and ": error: " not in line:
                say(line)
        if robot.poll() != 0 and fault is None and robot.poll() != 1:  # 1: the robot's own fault, in its record
            fault = _ended(robot, "robot-sim")
        end = time.perf_counter() + nodes.ROBOT_TIMEOUT_S + END_GRACE_S
        while node.poll() is None and time.perf_counter() < end:
            time.sleep(SUPERVISE_S)
        after = None  # what the node did after the robot's end: a fault where nothing else was
        if node.poll() is None:
            node.stop(0.5)
            after = {"what": f"the controller node did not stop within {nodes.ROBOT_TIMEOUT_S + END_GRACE_S:g} s "
                             f"of the robot's end: killed", "process": "controller-node", "exit": None}
        elif node.poll() != 0:
            after = _ended(node, "controller-node")
    finally:
        for child in (robot, node):
            child.stop(0.5)
    if not (folder / "record" / "record.json").is_file():
        raise LinkError(f"the robot left no record: {robot.last_error()}")
    try:
        log = nodes.log_from_record(read_record(folder / "record"))
    except LinkError:
        if fault is not None and fault["process"] == "controller-node":  # the node's own end: its code
            raise LinkError(f"{fault['what']}, before the robot's clock started",
                            exit_code=fault["exit"] if fault["exit"] in (2, 3) else 1) from None
        raise LinkError(f"the robot ended before its clock started ({exit_text(robot.poll())}): "
                        f"{robot.last_error()}") from None
    if log.fault is not None:  # what the robot saw: the root cause where robot-link saw nothing
        fault = {**log.fault, "process": "robot-sim", "exit": robot.poll()} if fault is None else {
            **fault, "t": log.fault["t"]}
    if fault is None and robot.poll() != 0:
        fault = _ended(robot, "robot-sim")
    fault = fault or after
    tails = {child.name: {k: list(v) for k, v in child.tails.items()} for child in (node, robot)}
    return LinkRun(log=log, ticks=read_ticks(folder / "ticks.csv"), fault=fault, tails=tails)


def fault_report(run: LinkRun) -> dict:
    """fault.json: what ended the link, when (the robot's clock), and what the robot did
    meanwhile (its hold, its end); the processes' last lines."""
    log, fault = run.log, run.fault
    t_end = float(log.arrays["t"][-1]) if len(log.arrays["t"]) else 0.0
    last_hold = log.holds[-1] if log.holds else None
    held = (last_hold is not None and (last_hold[1] is None or last_hold[1] >= t_end - 1e-9))
    return {"faulted": True, **fault, "robot_time_s": fault.get("t"),
            "robot": {"ended": log.ended, "last_step_s": t_end, "held_to_the_end": bool(held),
                      "held_from_s": last_hold[0] if held else None,
                      "hold_s": (t_end - last_hold[0]) if held else 0.0,
                      "fault_hold_steps": log.counts.get("fault_hold_steps")},
            "tails": run.tails}


def fault_line(report: dict, out) -> str:
    robot = report["robot"]
    meanwhile = (f"the robot held the arm {robot['hold_s']:.2f} s and stopped at t = {robot['last_step_s']:.3f} s"
                 if robot["held_to_the_end"] else
                 f"the robot's record ends at t = {robot['last_step_s']:.3f} s ({robot['ended']})")
    return f"the link faulted: {report['what']}; {meanwhile}; wrote {out}/ with everything recorded (fault.json)"


def run_link(scenario, *, out: Path, t_final: float | None = None, lcm_url: str | None = None,
             prefix: str | None = None, say=None, lockstep: bool = False, spin: bool = False,
             progress=None, stale_s: float = nodes.STALE_S, hold_time_s: float = nodes.HOLD_TIME_S,
             epoch_clock: bool = False) -> dict:
    """The link for t_final (the scenario's) seconds of wall time; writes the robot's folder, the
    node's ticks, timing and agreement into `out` (new, or one robot-link wrote). A fault writes
    the folder too, fault.json in it, then raises LinkError (its exit_code: 1, or the node's)."""
    from bounded_force.app.output_paths import OutputFolder, OutputPathError, marked_json, write_error
    from bounded_force.errors import MachineRefused
    from bounded_force.diagrams.controllers import make_controller

    t_final = float(t_final or scenario.t_final)
    nodes.check_link(scenario, t_final, stale_s)  # before any work
    guarded = OutputFolder(out, command="robot-link")
    make_controller(scenario, scenario.robot_model())  # a controller that cannot be built: its line, exit 2
    prefix = prefix or new_prefix()
    say, progress = say or (lambda text: None), progress or (lambda t: None)
    hub = None
    with guarded as folder:
        try:
            if lcm_url is None:
                hub, lcm_url = start_hub()
            nodes.Bus(lcm_url).close()  # an unreachable bus is said before any process starts
            run = supervise(scenario, folder.path, url=lcm_url, prefix=prefix, t_final=t_final, lockstep=lockstep,
                            spin=spin, stale_s=stale_s, hold_time_s=hold_time_s, epoch_clock=epoch_clock, say=say,
                            progress=progress, hub=hub)
        finally:
            stop_hub(hub)
        try:
            report = write_link_folder(folder.path, scenario, run)
        except OSError as err:
            raise write_error(f"--out {out}", err) from None
        except (MachineRefused, OutputPathError) as err:  # a file of it (its own field): the folder's name
            raise type(err)(f"--out {out}: cannot write the link's folder: {str(err).rsplit(': ', 1)[-1]}") from None
        if run.fault is not None:
            (folder.path / "fault.json").write_text(marked_json(report["fault"]))
    if run.fault is not None:
        code = run.fault.get("exit") if run.fault.get("process") == "controller-node" else 1
        raise LinkError(fault_line(report["fault"], out), exit_code=code if code in (2, 3) else 1)
    return {**report, "out": Path(out)}


def write_link_folder(folder: Path, scenario, run: LinkRun) -> dict:
    """The link's files from its processes' records (the raw record removed once read): run's
    timeseries and indices, steps, ticks, timing; the agreement where the link ran its course;
    and the fault's report where it did not."""
    import shutil

    log, ticks = run.log, run.ticks
    indices = write_robot_folder(folder, scenario, log)
    reflex_line = indices.pop("reflex_line")
    shutil.rmtree(folder / "record", ignore_errors=True)  # its rows are in timeseries.csv and steps.csv now
    report = timing(log, ticks)
    (folder / "timing.json").write_text(json.dumps(report, indent=2) + "\n")
    (folder / "timing.md").write_text(timing_markdown(report))
    out = {"indices": indices, "timing": report, "agreement": None, "fault": None, "reflex_line": reflex_line}
    if run.fault is not None:
        out["fault"] = fault_report(run)
        return out
    if log.counts.get("steps", 0) and len(ticks["utime_us"]):
        (folder / "ticks.csv").write_text(_csv(TICK_COLUMNS, zip(
            ticks["utime_us"].astype(np.int64).tolist(), ticks["arrival_s"].tolist(), ticks["sent_s"].tolist(),
            ticks["compute_us"].tolist(), ticks["lateness_us"].tolist(), ticks["skipped"].astype(int).tolist())))
    agree = agreement(scenario, indices, report["median_age_steps"] or 0, log.period)
    try:
        replayed = replay(scenario, log, ticks)
        agree["replay"] = replay_rows(indices, link_indices(scenario, run_logs(scenario, replayed)))
    except KeyError as err:  # the robot took a command the node's ticks do not list
        agree["replay"] = None
        agree["replay_missing"] = f"the robot took a command stamped {err.args[0]} us that the node did not send"
    (folder / "agreement.json").write_text(json.dumps(agree, indent=2) + "\n")
    (folder / "agreement.md").write_text(agreement_markdown(agree, report))
    out["agreement"] = agree
    return out
