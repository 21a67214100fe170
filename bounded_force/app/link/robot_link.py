"""`bounded-force robot-link`: the hub, the simulated robot and the controller node, each in its
own process on channels unique to the run, for t_final of wall time; then the run's indices and
the loop's timing (docs/link.md).

    python -m bounded_force.app.link.robot_link node SCENARIO URL PREFIX OUT   (the node's process)

The robot runs in this process (it owns the clock); the hub and the node are children, stopped
at the end whatever happens.
"""

from __future__ import annotations

import json
import pickle
import shutil
import secrets
import select
import subprocess
import sys
from pathlib import Path

import numpy as np

from bounded_force.app.link import nodes
from bounded_force.diagrams.closed_loop import tool_positions
from bounded_force.metrics import table2_indices

NODE_START_S = 60.0  # s: the node builds its controller (numba's cache warm) before the robot starts


def _percentiles(values_s) -> dict:
    v = np.asarray(values_s, dtype=float) * 1e6
    v = v[np.isfinite(v)]
    if not v.size:
        return {"n": 0, "p50_us": None, "p99_us": None, "max_us": None}
    return {"n": int(v.size), "p50_us": float(np.percentile(v, 50)), "p99_us": float(np.percentile(v, 99)),
            "max_us": float(v.max())}


def timing(robot_log: dict, node_log: dict) -> dict:
    """The loop's timing: the node's compute per tick, the robot's step period and its jitter,
    the latency from a status's publication to its command's arrival at the robot, and the
    commands that came too late (stale: the robot held the arm) or never."""
    period = robot_log["period"]
    arrival = np.asarray(node_log["arrival"])
    gaps = np.diff(arrival) if arrival.size > 1 else np.array([])
    steps = len(robot_log["t"])
    return {
        "period_s": period,
        "robot_steps": steps,
        "node_ticks": int(len(node_log["compute_s"])),
        "compute": _percentiles(node_log["compute_s"]),
        "latency_status_to_command": _percentiles(robot_log["latency"]),
        "tick_period": _percentiles(gaps),
        "jitter_us": float(np.std(gaps) * 1e6) if gaps.size else None,
        "missed_deadlines": int(np.sum(np.asarray(node_log["compute_s"]) > period)),
        "stale_steps": int(robot_log["counts"]["stale_steps"]),
        "statuses_skipped_by_the_node": int(node_log["skipped"]),
        "malformed": {"at_the_robot": int(robot_log["counts"]["malformed"]),
                      "at_the_node": int(node_log["malformed"])},
        "commands_received": int(robot_log["counts"]["commands"]),
    }


def timing_markdown(t: dict) -> str:
    def row(name, p):
        cells = ("-" if p[k] is None else f"{p[k]:.0f}" for k in ("p50_us", "p99_us", "max_us"))
        return f"| {name} | {p['n']} | " + " | ".join(cells) + " |"
    lines = ["# The loop's timing", "",
             f"{t['robot_steps']} robot steps of {t['period_s'] * 1e3:g} ms; the node computed {t['node_ticks']} "
             f"commands and skipped {t['statuses_skipped_by_the_node']} statuses it was late for; "
             f"{t['stale_steps']} steps held the arm for want of a fresh command (older than "
             f"{nodes.STALE_S * 1e3:g} ms); {t['missed_deadlines']} ticks computed for longer than a period; "
             f"malformed messages: {t['malformed']['at_the_robot']} at the robot, {t['malformed']['at_the_node']} at "
             f"the node.", "",
             "| what | n | p50 (µs) | p99 (µs) | max (µs) |", "|---|---|---|---|---|",
             row("the node's compute per tick", t["compute"]),
             row("status published to its command received", t["latency_status_to_command"]),
             row("the node's tick period", t["tick_period"]), ""]
    return "\n".join(lines)


def run_link(scenario, *, out: Path, t_final: float | None = None, lcm_url: str | None = None) -> dict:
    """The link for t_final (the scenario's) seconds of wall time; writes indices.json,
    timing.json and timing.md into `out` (created: it must not exist)."""
    final, out = Path(out), Path(out).with_name(Path(out).name + ".partial")
    out.mkdir()  # the folder appears, whole, only at the end (renamed)
    t_final = float(t_final or scenario.t_final)
    prefix = f"BF_{secrets.token_hex(4).upper()}_"
    hub = None
    if lcm_url is None:
        hub = subprocess.Popen([sys.executable, "-m", "bounded_force.app.link.broker"], stdin=subprocess.PIPE,
                               stdout=subprocess.PIPE, text=True)
        lcm_url = f"tcpq://127.0.0.1:{int(hub.stdout.readline())}"
    from bounded_force.diagrams.scenario import dump_scenario

    (out / "scenario.yaml").write_text(dump_scenario(scenario))
    node = subprocess.Popen([sys.executable, "-m", "bounded_force.app.link.robot_link", "node",
                             str(out / "scenario.yaml"), lcm_url, prefix, str(out / "node.pkl")],
                            stdout=subprocess.PIPE, text=True)
    try:
        # the node says "ready" once its controller is built; one that says nothing is stopped
        heard, _, _ = select.select([node.stdout], [], [], NODE_START_S)
        ready = node.stdout.readline() if heard else ""
        if ready.strip() != "ready":
            raise RuntimeError(f"the controller node did not start within {NODE_START_S:g} s (exit {node.poll()})")
        robot_log = nodes.robot(scenario, url=lcm_url, prefix=prefix, t_final=t_final)
        node.wait(timeout=nodes.NODE_TIMEOUT_S + 30)
    except BaseException:
        shutil.rmtree(out, ignore_errors=True)  # our own unfinished folder; the user's are never touched
        raise
    finally:
        for proc in (node, hub):
            if proc is not None and proc.poll() is None:
                proc.kill()
                proc.wait()
        if hub is not None:
            hub.stdin.close()
    node_log = pickle.loads((out / "node.pkl").read_bytes())
    (out / "node.pkl").unlink()
    robot_model = scenario.robot_model()
    x = tool_positions(robot_model, robot_log["state"][:, :robot_model.num_joints])
    indices = table2_indices(robot_log["t"], x, scenario.x_d, robot_log["f_e"], scenario.f_d,
                             scenario.plane.build().normal, t_final,
                             u_linf=np.abs(robot_log["tau"]).max(axis=0), tau_linf=np.abs(robot_log["tau"]).max(axis=0))
    report = timing(robot_log, node_log)
    (out / "indices.json").write_text(json.dumps(indices, indent=2) + "\n")
    (out / "timing.json").write_text(json.dumps(report, indent=2) + "\n")
    (out / "timing.md").write_text(timing_markdown(report))
    out.rename(final)
    return {"indices": indices, "timing": report, "out": final}


def _node_main(argv) -> int:
    from bounded_force.diagrams.scenario import load_scenario

    scenario_path, url, prefix, out = argv
    scenario = load_scenario(scenario_path)
    result = nodes.controller_node(scenario, url=url, prefix=prefix, ready=lambda: print("ready", flush=True))
    Path(out).write_bytes(pickle.dumps(result))
    return 0


if __name__ == "__main__":
    if sys.argv[1:2] == ["node"]:
        sys.exit(_node_main(sys.argv[2:]))
    sys.exit(2)
