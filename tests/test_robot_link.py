"""The robot link (issue 30, docs/link.md): robot-sim, controller-node and robot-link over the
loopback hub. Timing is reported, never asserted beyond sanity: the machines are shared and
noisy. What is asserted is the protocol: the agreement in lockstep, the late-command rule, the
hold, the node's exit, foreign messages and two links at once."""

import csv
import json
import re
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
from drake import lcmt_force_torque

from conftest import cli_in_process

CLI = [sys.executable, "-m", "bounded_force.app.cli"]


@pytest.fixture
def hub():
    from bounded_force.app.link.robot_link import start_hub, stop_hub

    proc, url = start_hub()
    yield url
    stop_hub(proc)


def _rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_the_link_in_lockstep_agrees_with_one_process_on_every_table2_index(tmp_path):
    """Lockstep: the same processes and messages, each step waiting for its answer, so every
    command is of age 0. With the sensors sampled on the link's 1 ms grid (the paper's noise model
    at 1 kHz), the node's inputs are what the one-process controller holds, so the link equals
    `run` with a 1 ms link and no delay up to the integrator (1e-5), far inside the tolerances."""
    r = cli_in_process("robot-link", "--out", tmp_path / "link", "--t-final", "1.0", "--lockstep",
                       "--set", "noise.kind=white", "--set", "noise.sample_period=0.001",
                       "--set", "noise.force_sample_period=0.001")
    assert r.returncode == 0, r.stderr
    assert "every index agrees within its tolerance" in r.stdout
    timing = json.loads((tmp_path / "link" / "timing.json").read_text())
    assert timing["command_age_steps"] == {"0": 1000} and timing["held_steps"] == 0
    agreement = json.loads((tmp_path / "link" / "agreement.json").read_text())
    assert agreement["delay_samples"] == 0 and agreement["agree"]
    compared = [row for row in agreement["rows"] if row["difference"] is not None]
    assert len(compared) >= 7  # the transient's indices (t_final = 1 s has no steady window)
    for row in compared:
        assert np.all(np.abs(row["difference"]) <= 1e-5 * (1 + np.abs(row["one_process"]))), row
    for name in ("timeseries.csv", "steps.csv", "ticks.csv", "indices.json", "timing.md", "agreement.md"):
        assert (tmp_path / "link" / name).is_file()
    assert (tmp_path / "link" / "timeseries.csv").read_text().startswith("t,q_1,")
    assert not (tmp_path / "link.partial").exists()


def _foreign(url, prefix, stop_event):
    """Garbage and a force message on the link's status and command channels; and once the
    robot's clock runs, a replayed command: well formed, stamped t = 0 (a status the robot did
    send), with torques far past the limits."""
    import lcm

    from bounded_force.app.link.messages import NodeMessages

    bus = lcm.LCM(url)
    newest = {"t_us": 0}
    bus.subscribe(prefix + "STATUS", lambda channel, data: newest.update(t_us=int.from_bytes(data[8:16], "big")))
    wrong = lcmt_force_torque().encode()
    replay = NodeMessages(3).command(0, [1e3, 1e3, 1e3])
    while not stop_event.is_set():
        for channel in (prefix + "STATUS", prefix + "COMMAND"):
            bus.publish(channel, b"\x00garbage")
            bus.publish(channel, wrong)
        while bus.handle_timeout(0) > 0:
            pass
        if newest["t_us"] > 100_000:  # the clock runs (utime: the status's first field)
            bus.publish(prefix + "COMMAND", replay)
        time.sleep(0.02)


def test_two_links_at_once_never_cross_and_foreign_messages_are_ignored_and_counted(tmp_path, hub):
    """Two real-time robot-links on one hub, on their own channels, one of them sprayed with
    foreign messages: each robot takes exactly its own node's commands, both runs finish and
    write their timing and agreement (the timing asserted for sanity only: two links share 2
    cores here), and each link equals its own measured timing replayed in one process."""
    stop_event = threading.Event()
    spray = threading.Thread(target=_foreign, args=(hub, "BF_TEST_A_", stop_event), daemon=True)
    runs = {name: subprocess.Popen(CLI + ["robot-link", "--out", str(tmp_path / name), "--t-final", "0.6",
                                          "--lcm-url", hub, "--prefix", f"BF_TEST_{name}_"],
                                   stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for name in "AB"}
    spray.start()
    try:
        results = {name: proc.communicate(timeout=120) for name, proc in runs.items()}
    finally:
        stop_event.set()
        spray.join(timeout=10)
    for name, proc in runs.items():
        assert proc.returncode == 0, results[name][1]
    for name in "AB":
        timing = json.loads((tmp_path / name / "timing.json").read_text())
        # each command the robot took was its own node's: never more than the node sent (a
        # crossing would double them); the last few may land after the robot stopped
        assert timing["node_ticks"] - 5 <= timing["commands_taken"] <= timing["node_ticks"]
        assert timing["robot_steps"] == 600
        assert sum(timing["command_age_steps"].values()) + timing["held_steps"] == 600
        assert timing["latency_status_to_command"]["p50_us"] > 0 and timing["compute"]["p50_us"] > 0
        agreement = json.loads((tmp_path / name / "agreement.json").read_text())
        assert agreement["delay_samples"] == timing["median_age_steps"]
        assert len(agreement["rows"]) == 10  # every Table 2 index, agreeing or not (agreement.md says which)
        # the link's own measured timing replayed in one process is the link, up to round-off: what
        # differs from the one-process run is the timing and only the timing, however this host ran
        assert all(row["agree"] for row in agreement["replay"]), agreement["replay"]
        assert "what differs above is the timing" in (tmp_path / name / "agreement.md").read_text()
        assert "command's age at its use" in (tmp_path / name / "timing.md").read_text()
        assert "robot-link gsf: 600 steps of 1 ms" in results[name][0]
    a = json.loads((tmp_path / "A" / "timing.json").read_text())["foreign"]
    b = json.loads((tmp_path / "B" / "timing.json").read_text())["foreign"]
    assert a["at_the_robot"] > 0 and a["at_the_node"] > 0
    assert b == {"at_the_robot": 0, "at_the_node": 0}
    # the replayed command: older than the one in use, so dropped (the late-command rule), never applied
    assert json.loads((tmp_path / "A" / "timing.json").read_text())["late_commands_dropped"] > 0
    applied = json.loads((tmp_path / "A" / "indices.json").read_text())["applied_torque_linf"]
    assert max(applied) < 200  # the GSF's own torques, not the replay's 1000 N m


def _wait_for_line(proc, text, timeout=120.0, stream="stdout"):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        line = getattr(proc, stream).readline()
        if text in line:
            return line
        if not line and proc.poll() is not None:
            break
    raise AssertionError(f"no {text!r} from {proc.args}")


def test_a_hung_then_killed_controller_makes_the_robot_hold_the_arm_and_say_so(tmp_path, hub):
    """The node stopped (SIGSTOP) for 150 ms, continued, then killed: the robot holds the arm
    exactly when the newest command is 10 ms old, says so each time, takes commands again after
    the hang, and the arm comes to rest in its own hold (gravity plus damping), without sagging."""
    robot = subprocess.Popen(CLI + ["robot-sim", "--lcm-url", hub, "--prefix", "BF_HOLD_", "--t-final", "3.0",
                                    "--out", str(tmp_path / "robot")],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    node = subprocess.Popen(CLI + ["controller-node", "--lcm-url", hub, "--prefix", "BF_HOLD_"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        _wait_for_line(robot, "the clock starts", stream="stderr")
        time.sleep(0.5)
        node.send_signal(signal.SIGSTOP)
        time.sleep(0.15)
        node.send_signal(signal.SIGCONT)
        time.sleep(0.4)
        node.kill()
        out, err = robot.communicate(timeout=60)
    finally:
        for proc in (robot, node):
            if proc.poll() is None:
                proc.kill()
    assert robot.returncode == 0, err
    holding = [line for line in err.splitlines() if "holding the arm" in line]  # (after the clock's line)
    assert len(holding) >= 2 and "fresh commands again" in err  # the hang, then the kill
    steps = _rows(tmp_path / "robot" / "steps.csv")
    held = np.array([int(s["held"]) for s in steps])
    age = np.array([int(s["age_steps"]) for s in steps])
    assert age[held == 0].max() <= 9  # the rule: a command is used while younger than 10 ms
    for k in np.flatnonzero(np.diff(held) == 1) + 1:  # each hold starts when the newest is 10 ms old
        assert age[k - 1] == 9
    assert held[-300:].all()  # the killed node: held to the end
    # at rest in the robot's own hold (gravity plus M(q) qdot / 50 ms): still, and not sagging
    series = _rows(tmp_path / "robot" / "timeseries.csv")[-300:]
    q = np.array([[float(r[f"q_{i}"]) for i in (1, 2, 3)] for r in series])
    qdot = np.array([[float(r[f"qdot_{i}"]) for i in (1, 2, 3)] for r in series])
    assert np.abs(qdot).max() < 1e-3 and np.abs(q - q[-1]).max() < 1e-4


def test_a_killed_robot_ends_the_node_in_one_line(hub, readme_controller):
    """The README's own controller as the node (any controller runs there); the robot killed."""
    robot = subprocess.Popen(CLI + ["robot-sim", "--lcm-url", hub, "--prefix", "BF_GONE_", "--t-final", "30"],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    node = subprocess.Popen(CLI + ["controller-node", "--lcm-url", hub, "--prefix", "BF_GONE_",
                                   "--robot-timeout", "0.2", "--controller", f"{readme_controller.name}:make"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=readme_controller.parent)
    try:
        _wait_for_line(robot, "the clock starts", stream="stderr")
        time.sleep(0.3)
        robot.kill()
        _, err = node.communicate(timeout=30)
    finally:
        for proc in (robot, node):
            if proc.poll() is None:
                proc.kill()
    assert node.returncode == 0
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "no status for 0.2 s" in lines[0] and "went away" in lines[0], err
    assert int(re.search(r"\((\d+) commands", lines[0]).group(1)) > 0 and "my_controllers.py:make" in lines[0]


def test_bad_link_arguments_are_one_line(tmp_path):
    (tmp_path / "link").mkdir()
    for args, field in ((["robot-link", "--out", tmp_path / "link"], "exists"),
                        (["robot-link", "--out", tmp_path / "new", "--lcm-url", "http://x"], "--lcm-url"),
                        (["robot-sim", "--prefix", "a b"], "--prefix"),
                        (["controller-node", "--prefix", "P_"], "--lcm-url"),
                        (["controller-node", "--lcm-url", "tcpq://127.0.0.1:1"], "--prefix"),
                        (["robot-sim", "--t-final", "250", "--set", "log_period=0.1"], "budget.max_log_samples"),
                        (["robot-link", "--out", tmp_path / "new", "--t-final", "250", "--set", "log_period=0.1"],
                         "budget.max_log_samples")):
        r = cli_in_process(*args)
        assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and field in r.stderr, (args, r.stderr)
    for command in ("controller-node", "robot-sim"):  # nobody on that port: one line, exit 1
        r = cli_in_process(command, "--lcm-url", "tcpq://127.0.0.1:1", "--prefix", "P_")
        assert r.returncode == 1 and r.stderr.strip().splitlines()[-1].endswith("driver running?)"), r.stderr
        assert "Traceback" not in r.stderr


RAISING_CONTROLLER = '''
import numpy as np
from pydrake.systems.framework import LeafSystem


class Breaks(LeafSystem):
    def __init__(self, scenario, robot):
        super().__init__()
        self.robot = robot
        self.DeclareVectorInputPort("state_measured", 2 * robot.num_joints)
        self.DeclareVectorInputPort("force_measured", 3)
        self.DeclareVectorOutputPort("torque_commanded", robot.num_joints, self._calc)

    def _calc(self, context, output):
        if context.get_time() > 0.1:
            raise ZeroDivisionError("the law broke")
        output.SetFromVector(self.robot.gravity(self.get_input_port(0).Eval(context)[:self.robot.num_joints]))


def make(scenario, robot):
    return Breaks(scenario, robot)
'''


def test_a_users_controller_that_raises_in_the_node_is_one_line_with_its_file_and_line(tmp_path):
    (tmp_path / "breaks.py").write_text(RAISING_CONTROLLER)
    r = cli_in_process("robot-link", "--out", tmp_path / "link", "--t-final", "0.5", "--controller",
                       "breaks.py:make", cwd=tmp_path)
    assert r.returncode == 1 and "Traceback" not in r.stderr
    last = r.stderr.strip().splitlines()[-1]
    assert "ZeroDivisionError at" in last and "breaks.py:16" in last and "the law broke" in last, last
    assert "holding the arm" in r.stderr  # the robot held the arm once the node had stopped
    assert not (tmp_path / "link").exists() and not (tmp_path / "link.partial").exists()
