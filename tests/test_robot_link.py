"""The robot link (issues 30 and 38, docs/link.md): robot-sim, controller-node and robot-link
over the loopback hub. Timing is reported, never asserted beyond sanity: the machines are shared
and noisy. What is asserted is the protocol: the agreement in lockstep on a driver's epoch
clock, the late-command rule, the hold, the node's clock and exit, foreign messages, two links
at once, and every fault: a process of the link that dies, hangs or lies ends the link in one
line with its record kept."""

import csv
import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from drake import lcmt_force_torque

from conftest import cli_in_process
from link_fakes import TIME_CONTROLLER, FakeRobot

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


def _no_partial_left(folder: Path):
    assert not [p for p in folder.parent.iterdir() if ".partial" in p.name], list(folder.parent.iterdir())


def test_the_link_in_lockstep_on_the_drivers_epoch_clock_agrees_with_one_process(tmp_path):
    """Lockstep: the same processes and messages, each step waiting for its answer, so every
    command is of age 0; and the robot stamps Unix-epoch microseconds, as drake-franka-driver
    does (its status's utime is the system clock's). The node's controller runs on its own clock
    from the first status answered, so with the sensors sampled on the link's 1 ms grid the link
    equals `run` with a 1 ms link and no delay up to the integrator (1e-5), far inside the
    tolerances (the node had asked its controller to integrate 1.8e9 s: issue 38, item 1)."""
    before_us = time.time() * 1e6
    r = cli_in_process("robot-link", "--out", tmp_path / "link", "--t-final", "1.0", "--lockstep", "--epoch-clock",
                       "--set", "noise.kind=white", "--set", "noise.sample_period=0.001",
                       "--set", "noise.force_sample_period=0.001")
    assert r.returncode == 0, r.stderr
    assert "every index agrees within its tolerance" in r.stdout
    folder = tmp_path / "link"
    timing = json.loads((folder / "timing.json").read_text())
    assert timing["command_age_steps"] == {"0": 1000} and timing["held_steps"] == 0
    base_us = json.loads((folder / "robot.json").read_text())["base_us"]
    assert before_us <= base_us <= time.time() * 1e6  # the epoch clock, as the driver's
    stamps = [int(t["utime_us"]) for t in _rows(folder / "ticks.csv")]
    assert stamps[0] == base_us and stamps[-1] == base_us + 1_000_000  # the statuses' own stamps echoed
    agreement = json.loads((folder / "agreement.json").read_text())
    assert agreement["delay_samples"] == 0 and agreement["agree"]
    compared = [row for row in agreement["rows"] if row["difference"] is not None]
    assert len(compared) >= 7  # the transient's indices (t_final = 1 s has no steady window)
    for row in compared:
        assert np.all(np.abs(row["difference"]) <= 1e-5 * (1 + np.abs(row["one_process"]))), row
    for name in ("timeseries.csv", "steps.csv", "ticks.csv", "ticks.json", "indices.json", "timing.md",
                 "agreement.md", ".bounded-force-manifest.json"):
        assert (folder / name).is_file(), name
    assert not (folder / "fault.json").exists() and not (folder / "record").exists()
    assert (folder / "timeseries.csv").read_text().startswith("t,q_1,")
    assert "In lockstep" in (folder / "timing.md").read_text()
    _no_partial_left(folder)


def _foreign(url, prefix, stop_event):
    """Garbage and a force message on the link's status and command channels; a command of
    another control mode (velocity: Drake's receiver would end the process on it); and once the
    robot's clock runs, a replayed command: well formed, stamped t = 0 (a status the robot did
    send), with torques far past the limits."""
    import lcm
    from drake import lcmt_panda_command

    from bounded_force.app.link.messages import NodeMessages

    bus = lcm.LCM(url)
    newest = {"t_us": 0}
    bus.subscribe(prefix + "STATUS", lambda channel, data: newest.update(t_us=int.from_bytes(data[8:16], "big")))
    wrong = lcmt_force_torque().encode()
    replay = NodeMessages(3).command(0, [1e3, 1e3, 1e3])
    velocity = lcmt_panda_command()
    velocity.control_mode_expected, velocity.num_joint_torque, velocity.joint_torque = 2, 3, [1.0, 1.0, 1.0]
    while not stop_event.is_set():
        for channel in (prefix + "STATUS", prefix + "COMMAND"):
            bus.publish(channel, b"\x00garbage")
            bus.publish(channel, wrong)
        while bus.handle_timeout(0) > 0:
            pass
        velocity.utime = newest["t_us"]
        bus.publish(prefix + "COMMAND", velocity.encode())
        if newest["t_us"] > 100_000:  # the clock runs (utime: the status's first field)
            bus.publish(prefix + "COMMAND", replay)
        time.sleep(0.02)


CHATTY = '''
from pydrake.systems.framework import LeafSystem


class Chatty(LeafSystem):
    """Gravity compensation that prints a long line every tick (a pipe fills in about a second)."""
    def __init__(self, scenario, robot):
        super().__init__()
        self.robot = robot
        self.DeclareVectorInputPort("state_measured", 2 * robot.num_joints)
        self.DeclareVectorInputPort("force_measured", 3)
        self.DeclareVectorOutputPort("torque_commanded", robot.num_joints, self._calc)

    def _calc(self, context, output):
        q = self.get_input_port(0).Eval(context)[:self.robot.num_joints]
        print("tick", context.get_time(), list(q), "x" * 300, flush=True)
        output.SetFromVector(self.robot.gravity(q))


def make(scenario, robot):
    return Chatty(scenario, robot)
'''


def test_a_sprayed_link_with_a_chatty_controller_takes_only_its_own_commands(tmp_path, hub):
    """One real-time robot-link, its channels sprayed with foreign messages, its controller
    printing 300 bytes every tick (robot-link reads its pipes as it runs: an unread pipe would
    block the node within a second, issue 38, item 3): the robot takes only its node's commands,
    counts the foreign ones, drops the replayed one by the late-command rule, and the link equals
    its own measured timing replayed in one process (the timing asserted for sanity only)."""
    (tmp_path / "chatty.py").write_text(CHATTY)
    stop_event = threading.Event()
    spray = threading.Thread(target=_foreign, args=(hub, "BF_SPRAY_", stop_event), daemon=True)
    spray.start()
    try:
        r = cli_in_process("robot-link", "--out", tmp_path / "link", "--t-final", "1.5", "--lcm-url", hub,
                           "--prefix", "BF_SPRAY_", "--controller", "chatty.py:make", cwd=tmp_path)
    finally:
        stop_event.set()
        spray.join(timeout=10)
    assert r.returncode == 0, r.stderr
    folder = tmp_path / "link"
    timing = json.loads((folder / "timing.json").read_text())
    # each command the robot took was its own node's: never more than the node sent; the last
    # few may land after the robot stopped
    assert timing["node_ticks"] - 5 <= timing["commands_taken"] <= timing["node_ticks"]
    assert timing["robot_steps"] == 1500
    assert sum(timing["command_age_steps"].values()) + timing["held_steps"] == 1500
    assert timing["latency_status_to_command"]["p50_us"] > 0 and timing["compute"]["p50_us"] > 0
    assert 0.2 < timing["realtime_factor"] <= 1.01
    assert timing["foreign"]["at_the_robot"] > 0 and timing["foreign"]["at_the_node"] > 0  # velocity commands too
    # the replayed command: older than the one in use, so dropped (the late-command rule), never applied
    assert timing["late_commands_dropped"] > 0
    assert max(json.loads((folder / "indices.json").read_text())["applied_torque_linf"]) < 200
    agreement = json.loads((folder / "agreement.json").read_text())
    assert agreement["delay_samples"] == timing["median_age_steps"]
    assert len(agreement["rows"]) == 10  # every Table 2 index, agreeing or not (agreement.md says which)
    # the link's own measured timing replayed in one process is the link, up to round-off
    assert all(row["agree"] for row in agreement["replay"]), agreement["replay"]
    assert "what differs above is the timing" in (folder / "agreement.md").read_text()
    text = (folder / "timing.md").read_text()
    assert "command's age at its use" in text and "The robot's clock ran 1.500 s of steps" in text
    assert "robot-link " in r.stdout and ": 1500 steps of 1 ms" in r.stdout


@pytest.mark.long
def test_two_links_at_once_never_cross_and_foreign_messages_are_ignored_and_counted(tmp_path, hub):
    """(make test-long) Two real-time robot-links on one hub, on their own channels, one of them
    sprayed with foreign messages, the other's controller printing 300 bytes every tick (the
    test above has both on one link): each robot takes exactly its own node's commands, both runs finish and write their
    timing and agreement (the timing asserted for sanity only: two links share 2 cores here),
    and each link equals its own measured timing replayed in one process."""
    (tmp_path / "chatty.py").write_text(CHATTY)
    stop_event = threading.Event()
    spray = threading.Thread(target=_foreign, args=(hub, "BF_TEST_A_", stop_event), daemon=True)
    runs = {name: subprocess.Popen(CLI + ["robot-link", "--out", str(tmp_path / name), "--t-final", "1.5",
                                          "--lcm-url", hub, "--prefix", f"BF_TEST_{name}_"]
                                   + (["--controller", "chatty.py:make"] if name == "B" else []),
                                   stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp_path)
            for name in "AB"}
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
        assert timing["robot_steps"] == 1500
        assert sum(timing["command_age_steps"].values()) + timing["held_steps"] == 1500
        assert timing["latency_status_to_command"]["p50_us"] > 0 and timing["compute"]["p50_us"] > 0
        assert 0.2 < timing["realtime_factor"] <= 1.01
        agreement = json.loads((tmp_path / name / "agreement.json").read_text())
        assert agreement["delay_samples"] == timing["median_age_steps"]
        assert len(agreement["rows"]) == 10  # every Table 2 index, agreeing or not (agreement.md says which)
        # the link's own measured timing replayed in one process is the link, up to round-off: what
        # differs from the one-process run is the timing and only the timing, however this host ran
        assert all(row["agree"] for row in agreement["replay"]), agreement["replay"]
        assert "what differs above is the timing" in (tmp_path / name / "agreement.md").read_text()
        text = (tmp_path / name / "timing.md").read_text()
        assert "command's age at its use" in text and "The robot's clock ran 1.500 s of steps" in text
        assert "robot-link " in results[name][0] and ": 1500 steps of 1 ms" in results[name][0]
    a = json.loads((tmp_path / "A" / "timing.json").read_text())["foreign"]
    b = json.loads((tmp_path / "B" / "timing.json").read_text())["foreign"]
    assert a["at_the_robot"] > 0 and a["at_the_node"] > 0  # the velocity commands among them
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


def test_a_hung_then_killed_controller_makes_the_robot_hold_the_arm_and_stop(tmp_path, hub):
    """The node stopped (SIGSTOP) for 150 ms, continued, then killed: the robot holds the arm
    exactly when the newest command is 10 ms old, says so each time, takes commands again after
    the hang; after the kill it holds 0.5 s (ten hold times: the arm comes to rest in its own
    hold, gravity plus damping, without sagging), then stops on that fault in one line, exit 1,
    its folder whole with fault.json."""
    robot = subprocess.Popen(CLI + ["robot-sim", "--lcm-url", hub, "--prefix", "BF_HOLD_", "--t-final", "5.0",
                                    "--out", str(tmp_path / "robot"), "--set", "reflexes.missed_commands=20"],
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
    assert robot.returncode == 1, err
    holding = [line for line in err.splitlines() if "holding the arm" in line]  # (after the clock's line)
    assert len(holding) >= 2 and "fresh commands again" in err  # the hang, then the kill
    last = err.strip().splitlines()[-1]
    assert "error: the robot stopped on a fault" in last and "no fresh command for 0.5 s" in last, err
    steps = _rows(tmp_path / "robot" / "steps.csv")
    held = np.array([int(s["held"]) for s in steps])
    age = np.array([int(s["age_steps"]) for s in steps])
    assert len(steps) < 4000  # it stopped early
    # libfranka's communication reflex: 20 control samples in a row with no newer command (a held
    # step, or the command's age grown by one), first during the 150 ms hang
    age_rows = [int(s["age_steps"]) for s in steps]
    missed, first = 0, None
    for k in range(1, len(steps)):
        newer = not held[k] and (held[k - 1] or age_rows[k] <= age_rows[k - 1])
        missed = 0 if newer else missed + 1
        if missed == 20:
            first = float(steps[k]["t"])
            break
    reflexes = json.loads((tmp_path / "robot" / "indices.json").read_text())
    assert first is not None and reflexes["reflex_communication"] == 1.0
    assert reflexes["reflex_communication_time"] == pytest.approx(first, abs=1e-9)
    assert age[held == 0].max() <= 9  # the rule: a command is used while younger than 10 ms
    for k in np.flatnonzero(np.diff(held) == 1) + 1:  # each hold starts when the newest is 10 ms old
        assert age[k - 1] == 9
    run = len(held) - 1 - np.flatnonzero(held == 0)[-1]  # the last hold, in steps
    assert run in (500, 501)  # the killed node: held 0.5 s (ten hold times), then stopped
    fault = json.loads((tmp_path / "robot" / "fault.json").read_text())
    assert fault["faulted"] and "stopped answering" in fault["what"]
    # coming to rest in the robot's own hold, u = g(q) - M(q) qdot / 50 ms. Off the surface the
    # arm's kinetic energy E = qdot' M qdot / 2 obeys dE/dt = -2 E / 50 ms - qdot' D qdot (D: the
    # joints' viscous damping; the Coriolis terms do no work), so it falls at least by e^2 every
    # 50 ms, and at most as fast as the damping adds (E and D from Pinocchio, not this code). Where
    # the kill leaves the arm pressing the plane (the clock's pace decides), the contact's spring
    # pushes it off first: the free part is the hold's trailing run of zero contact force.
    import pinocchio as pin

    from bounded_force.diagrams.scenario import load_scenario

    series = _rows(tmp_path / "robot" / "timeseries.csv")[-run:]
    force = np.array([max(abs(float(r[f"f_e_{i}"])) for i in (1, 2, 3)) for r in series])
    touching = np.flatnonzero(force > 0)
    free = series[touching[-1] + 1:] if touching.size else series
    assert len(free) >= 50, len(free)  # off the surface for one of the hold's time constants at least
    free = free[-150:]
    model = pin.buildModelFromUrdf(str(load_scenario().urdf_path))
    data = model.createData()

    def energy_and_damping_rate(row):
        q = np.array([float(row[f"q_{i}"]) for i in (1, 2, 3)])
        qdot = np.array([float(row[f"qdot_{i}"]) for i in (1, 2, 3)])
        M = pin.crba(model, data, pin.integrate(model, pin.neutral(model), q))
        M = np.triu(M) + np.triu(M, 1).T
        return qdot @ M @ qdot / 2, float(np.max(np.linalg.eigvals(np.linalg.solve(M, np.diag(model.damping))).real))

    (e0, _), (e1, _) = energy_and_damping_rate(free[0]), energy_and_damping_rate(free[-1])
    fastest = max(energy_and_damping_rate(row)[1] for row in free)
    span = (len(free) - 1) * 1e-3
    assert e0 > 0 and e1 <= e0 * np.exp(-2 * span / 0.05) * 1.02, (e0, e1)  # the hold's own damping at least
    assert e1 >= e0 * np.exp(-2 * span * (1 / 0.05 + fastest)) * 0.98, (e0, e1)  # and the joints' at most


def test_a_killed_robot_ends_the_node_in_one_line_on_the_robots_own_hub(readme_controller):
    """The README's own controller as the node (any controller runs there); the robot, on the
    hub it started itself, killed: its hub serves on until the node has seen the robot go quiet
    (issue 38, item 5: the node had said 'the bus went away', exit 1), then ends."""
    robot = subprocess.Popen(CLI + ["robot-sim", "--prefix", "BF_GONE_", "--t-final", "30"],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    node = None
    try:
        url = re.search(r"tcpq://127\.0\.0\.1:\d+", _wait_for_line(robot, "joints on")).group(0)
        node = subprocess.Popen(CLI + ["controller-node", "--lcm-url", url, "--prefix", "BF_GONE_",
                                       "--robot-timeout", "0.2", "--controller", f"{readme_controller.name}:make"],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                cwd=readme_controller.parent)
        _wait_for_line(robot, "the clock starts", stream="stderr")
        time.sleep(0.3)
        robot.terminate()
        _, err = node.communicate(timeout=30)
        robot.wait(timeout=30)
    finally:
        for proc in (robot, node):
            if proc is not None and proc.poll() is None:
                proc.kill()
    assert node.returncode == 0, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "no status for 0.2 s" in lines[0] and "went away" in lines[0], err
    assert int(re.search(r"\((\d+) commands", lines[0]).group(1)) > 0 and "my_controllers.py:make" in lines[0]


def test_bad_link_arguments_are_one_line(tmp_path):
    (tmp_path / "link").mkdir()
    (tmp_path / "ro").mkdir()
    (tmp_path / "ro").chmod(0o555)
    for args, code, field in (
            (["robot-link", "--out", tmp_path / "link"], 2, "did not write"),
            (["robot-link", "--out", "."], 2, "--out '.'"),
            (["robot-link", "--out", ""], 2, "--out ''"),
            (["robot-link", "--out", tmp_path / ("x" * 300)], 2, "longer than"),
            (["robot-link", "--out", tmp_path / "new", "--lcm-url", "http://x"], 2, "--lcm-url"),
            (["robot-link", "--out", tmp_path / "new", "--lcm-url", "memq://"], 2, "memq:// is one process's"),
            (["robot-link", "--out", tmp_path / "new", "--set", "noise.kind=white", "--set",
              "noise.force_sample_period=0.02"], 2, "faster than 100 Hz"),
            (["robot-sim", "--prefix", "a b"], 2, "--prefix"),
            (["controller-node", "--prefix", "P_"], 2, "--lcm-url"),
            (["controller-node", "--lcm-url", "tcpq://127.0.0.1:1"], 2, "--prefix"),
            (["robot-sim", "--t-final", "250", "--set", "log_period=0.1"], 2, "budget.max_log_samples"),
            (["robot-link", "--out", tmp_path / "new", "--t-final", "250", "--set", "log_period=0.1"], 2,
             "budget.max_log_samples"),
            (["robot-link", "--out", tmp_path / "new", "--lcm-url", "tcpq://127.0.0.1:1"], 1, "cannot reach"),
            (["robot-link", "--out", tmp_path / "new", "--controller", "nope.py:make"], 2, "no such file")):
        r = cli_in_process(*args)
        assert r.returncode == code and len(r.stderr.strip().splitlines()) == 1 and field in r.stderr, (args, r.stderr)
        assert not (tmp_path / "new").exists()
    if os.getuid() != 0:  # root writes anywhere
        r = cli_in_process("robot-link", "--out", tmp_path / "ro" / "x")
        assert r.returncode == 2 and "--out" in r.stderr and "not writable" in r.stderr, r.stderr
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
    """The user's exception ends the node (exit 2, as `run` gives); robot-link sees it at once,
    the robot holds the arm and stops, and the folder is written whole with the record and
    fault.json; the line names the user's file and line."""
    (tmp_path / "breaks.py").write_text(RAISING_CONTROLLER)
    r = cli_in_process("robot-link", "--out", tmp_path / "link", "--t-final", "2", "--controller",
                       "breaks.py:make", cwd=tmp_path)
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    last = r.stderr.strip().splitlines()[-1]
    assert "the link faulted: the controller node ended (exit 2)" in last
    assert "ZeroDivisionError at" in last and "breaks.py:16" in last and "the law broke" in last, last
    assert "the robot held the arm" in last and "fault.json" in last
    fault = json.loads((tmp_path / "link" / "fault.json").read_text())
    assert fault["process"] == "controller-node" and fault["exit"] == 2 and fault["robot"]["held_to_the_end"]
    assert 0.45 <= fault["robot"]["hold_s"] <= 0.7  # its hold, then the robot stopped
    steps = _rows(tmp_path / "link" / "steps.csv")
    assert 0.5 < float(steps[-1]["t"]) < 1.5  # stopped early, everything recorded up to then
    _no_partial_left(tmp_path / "link")


def _descendant(pid: int, needle: str) -> int:
    """The pid of a process below `pid` whose command line holds `needle`."""
    for _ in range(200):
        for entry in Path("/proc").iterdir():
            if not entry.name.isdigit():
                continue
            try:
                stat = (entry / "stat").read_text()
                cmdline = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode()
            except OSError:
                continue
            ppid = int(stat.rsplit(")", 1)[1].split()[1])
            if ppid == pid and needle in cmdline:
                return int(entry.name)
        time.sleep(0.05)
    raise AssertionError(f"no {needle!r} below {pid}")


@pytest.mark.parametrize("lockstep", [False, True], ids=["real-time", "lockstep"])
def test_a_link_whose_process_dies_keeps_its_record_and_says_what_ended(tmp_path, lockstep):
    """Issue 38, item 2: robot-link's node, hub and robot each SIGKILLed once the clock runs (one
    link each, at once). robot-link sees the death at once; where the robot lives, it holds the
    arm 0.5 s (ten hold times) and stops; the link ends within about a second, one line, exit 1,
    naming what ended, and its folder is written whole with everything recorded and fault.json
    (it had waited out the clock and written nothing; in lockstep each step had waited 5 s)."""
    victims = {"node": "controller-node", "hub": "link.hub", "robot": "robot-sim"}
    if lockstep:
        victims = {"node": "controller-node"}
    links = {name: subprocess.Popen(CLI + ["robot-link", "--out", str(tmp_path / name), "--t-final", "30"]
                                    + (["--lockstep"] if lockstep else []),
                                    stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for name in victims}
    killed, ended = {}, {}
    try:
        for proc in links.values():
            _wait_for_line(proc, "the clock starts", stream="stderr")
        time.sleep(0.6)
        for name, proc in links.items():
            os.kill(_descendant(proc.pid, victims[name]), signal.SIGKILL)
            killed[name] = time.monotonic()
        for name, proc in links.items():
            proc.wait(timeout=30)
            ended[name] = time.monotonic()
    finally:
        for proc in links.values():
            if proc.poll() is None:
                proc.kill()
    said = {"node": "the controller node ended (killed by signal 9)", "hub": "the LCM hub ended (killed by signal 9)",
            "robot": "the robot ended (killed by signal 9)"}
    for name, proc in links.items():
        err = proc.stderr.read()
        last = err.strip().splitlines()[-1]
        assert proc.returncode == 1 and "Traceback" not in err, err
        assert f"error: the link faulted: {said[name]}" in last and "with everything recorded" in last, last
        assert ended[name] - killed[name] < 4.0  # the hold's 0.5 s and the folder: not the 30 s clock
        folder = tmp_path / name
        fault = json.loads((folder / "fault.json").read_text())
        steps = _rows(folder / "steps.csv")
        assert 0.2 < float(steps[-1]["t"]) < 20 and (folder / "timeseries.csv").is_file()
        if name == "robot":
            assert fault["robot"]["ended"] == "killed"  # its record up to its last write (0.1 s of steps)
        else:
            assert fault["robot"]["held_to_the_end"] and 0.45 <= fault["robot"]["hold_s"] <= 0.7, fault["robot"]
        _no_partial_left(folder)


# -- the node, against a stand-in robot in this process ---------------------------------------

def _node(url, prefix, tmp_path, ready, how="time", robot_timeout=0.3):
    """controller-node's work in this process (its line and code by the CLI's rules)."""
    from bounded_force.diagrams.scenario import load_scenario

    (tmp_path / "clock.py").write_text(TIME_CONTROLLER)
    scenario = load_scenario(overrides=[f"controller={tmp_path / 'clock.py'}:make", f"controller_config.how={how}"])
    from bounded_force.app.link import nodes

    return nodes.controller_node(scenario, url=url, prefix=prefix, robot_timeout_s=robot_timeout, ready=ready.set,
                                 first_status_s=20.0, ticks=tmp_path / "ticks.csv", counts=tmp_path / "ticks.json")


def _threaded(target):
    """target(ready) in a thread; returns once it says it is ready (the node built and subscribed)."""
    box, ready = {}, threading.Event()

    def run():
        try:
            box["value"] = target(ready)
        except BaseException as err:  # the node's own stop, for the test to look at
            box["error"] = err
        finally:
            ready.set()
    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    assert ready.wait(60)
    time.sleep(0.1)  # its subscriptions reach the hub
    return thread, box


def test_the_node_keeps_its_own_clock_on_a_drivers_epoch_stamps_and_ignores_a_forged_status(hub, tmp_path):
    """drake-franka-driver stamps each status with the Unix-epoch microseconds it was sent at.
    The node's controller runs on its own clock from the first status answered (a command of
    the controller's own time t is t = stamp - first stamp, to the microsecond); a forged status
    3.6e9 us ahead, and one from the past, are off the robot's clock: counted, never answered
    (the node had taken the forgery as real and stalled: issue 38, item 20)."""
    epoch = int(time.time() * 1e6)

    def forge(k, bus):
        from bounded_force.app.link.messages import RobotMessages

        if k in (150, 151):
            zero = np.zeros(3)
            stamp = epoch + 3_600_000_000 if k == 150 else epoch - 5_000
            bus.publish("BF_CLOCK_STATUS", RobotMessages(3).status(stamp, np.ones(3), zero, zero, zero))
            time.sleep(0.03)  # the node takes it alone (a newer status would overtake it unread; CI is slow)
    thread, box = _threaded(lambda ready: _node(hub, "BF_CLOCK_", tmp_path, ready))
    with FakeRobot(hub, "BF_CLOCK_", steps=300, stamp=lambda k: epoch + k * 1000, extra=forge) as robot:
        robot.thread.join(timeout=30)
    thread.join(timeout=30)
    assert "value" in box, box
    log = box["value"]
    first = log.first_stamp_us  # the robot's first status, or a later one where a loaded host skipped some
    assert log.ended == "quiet" and log.counts["clock_jumps"] == 2 and epoch <= first < epoch + 150_000
    assert (first - epoch) % 1000 == 0  # one of the robot's own stamps
    assert log.counts["answered"] > 30  # (a loaded host skips statuses: the node answers the newest)
    for stamp, torque in robot.commands:
        assert torque[0] == pytest.approx((stamp - first) * 1e-6, abs=1.5e-6)  # the node's clock, not 1.8e9 s
    stamps = [stamp for stamp, _ in robot.commands]
    assert epoch <= min(stamps) and max(stamps) < epoch + 1_000_000  # neither forgery answered
    counts = json.loads((tmp_path / "ticks.json").read_text())
    assert counts["counts"]["clock_jumps"] == log.counts["clock_jumps"] and counts["ended"] == "quiet"


def test_two_robots_on_one_channel_stop_the_node(hub, tmp_path):
    """Two robot-sims on one prefix publish statuses of the same stamps and different states:
    the node stops in one line naming it (it had answered both, each robot taking commands
    computed from the other arm)."""
    thread, box = _threaded(lambda ready: _node(hub, "BF_TWO_", tmp_path, ready))
    other = np.deg2rad([-12.0, 105.0, -70.0])
    with FakeRobot(hub, "BF_TWO_", steps=300), FakeRobot(hub, "BF_TWO_", steps=300, state=lambda k: other):
        thread.join(timeout=30)
    assert box["value"].ended == "two_robots" and "two robots publish there" in box["value"].detail


@pytest.mark.parametrize("how, code, said", [
    ("exit", 2, "raised SystemExit at"),
    ("os_exit", 2, "raised os._exit(4) at"),
    ("nan", 3, "commanded a non-finite torque (NaN) at the status of t ="),
    ("block", 3, "blocked in its calc for over 0.3 s (--robot-timeout) at the status of t =")])
def test_a_users_calc_that_exits_turns_nan_or_blocks_ends_the_node_in_one_line(hub, tmp_path, how, code, said):
    """controller-node (a process of its own): sys.exit or os._exit in the user's calc is its file
    and line, exit 2 (as `run`); a NaN command is named, exit 3 (the robot would only have counted a
    foreign message); a calc that blocks is stopped after --robot-timeout, exit 3 (it had never
    ended), its counts written beside --ticks."""
    (tmp_path / "clock.py").write_text(TIME_CONTROLLER)
    node = subprocess.Popen(CLI + ["controller-node", "--lcm-url", hub, "--prefix", "BF_USER_",
                                   "--robot-timeout", "0.3", "--controller", "clock.py:make", "--set",
                                   f"controller_config.how={how}",
                                   "--ticks", str(tmp_path / "ticks.csv")],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp_path)
    try:
        _wait_for_line(node, "ready")
        with FakeRobot(hub, "BF_USER_", steps=2000):
            node.wait(timeout=30)
        err = node.stderr.read()
    finally:
        if node.poll() is None:
            node.kill()
    lines = err.strip().splitlines()
    assert node.returncode == code and len(lines) == 1 and said in lines[0] and "clock.py" in lines[0], err
    if how in ("exit", "os_exit"):
        assert re.search(r"clock\.py:\d+", lines[0])
    counts = json.loads((tmp_path / "ticks.json").read_text())
    assert counts["ended"] == "error" and said.split(" at")[0] in counts["line"]
    assert len(_rows(tmp_path / "ticks.csv")) == counts["counts"]["answered"] >= 1  # the ticks it had, streamed


def test_a_robot_that_falls_behind_real_time_says_how_far(hub, monkeypatch):
    """Each robot step made 3 ms long (a loaded host): the robot's clock runs 0.2 s of 1 ms steps
    in about 0.6 s, and its counts and the timing report say so (issue 38, item 4: a link at
    0.4x real time had said nothing)."""
    from bounded_force.app.link import nodes
    from bounded_force.app.link.robot_link import pace
    from bounded_force.diagrams.scenario import load_scenario

    step = nodes.RobotStation.step
    monkeypatch.setattr(nodes.RobotStation, "step", lambda self, u, t_end: (time.sleep(0.003), step(self, u, t_end)))
    import lcm

    answerer = lcm.LCM(hub)
    from bounded_force.app.link.messages import NodeMessages

    messages, stop = NodeMessages(3), threading.Event()

    def answer():  # a node that answers every status at once with zero torque
        answerer.subscribe("BF_SLOW_STATUS", lambda c, d: answerer.publish(
            "BF_SLOW_COMMAND", messages.command(messages.status(d)[0], np.zeros(3))))
        while not stop.is_set():
            answerer.handle_timeout(10)
    thread = threading.Thread(target=answer, daemon=True)
    thread.start()
    try:
        log = nodes.robot(load_scenario(), url=hub, prefix="BF_SLOW_", t_final=0.2, say=lambda text: None)
    finally:
        stop.set()
        thread.join(timeout=10)
    c = log.counts
    assert c["steps"] == 200 and c["clock_s"] == pytest.approx(0.2)
    assert c["realtime_factor"] < 0.5 and c["behind_s"] > 0.3 and c["max_behind_s"] >= c["behind_s"] - 0.01
    text = pace({"realtime_factor": c["realtime_factor"], "behind_s": c["behind_s"], "max_behind_s": c["max_behind_s"],
                 "clock_s": c["clock_s"], "wall_s": log.wall_s, "period_s": log.period})
    assert "x real time; it fell" in text and "behind its 1 ms clock" in text


def test_the_robot_publishes_the_f_t_sensors_six_fields_and_a_wrench_controller_reads_them(tmp_path):
    """With an F/T sensor at the flange, robot-sim publishes its reading on WRENCH, all six
    fields of lcmt_force_torque, and the node feeds it to a controller's wrench_measured input:
    docs/controllers.md's tip guard, told that its tip is 10 cm to the side, reads the first
    touch's moment and backs off (with zeros for the moments it would have pushed on), and the
    link agrees with one process."""
    import re as regex

    text = (Path(__file__).resolve().parents[1] / "docs" / "controllers.md").read_text()
    (tmp_path / "tip_guard.py").write_text(
        regex.search(r"<!-- wrench-example -->\n```python\n(.*?)```", text, regex.S).group(1))
    scenario = Path(__file__).resolve().parents[1] / "scenarios" / "panda_table.yaml"
    r = cli_in_process("robot-link", "--scenario", scenario, "--controller", tmp_path / "tip_guard.py:make",
                       "--set", "ft_sensor.kind=flange", "--set", "controller_config.tip=[0.1, 0.0, 0.1]",
                       "--t-final", "0.7", "--lockstep", "--out", tmp_path / "link")
    assert r.returncode == 0, r.stderr
    assert "every index agrees within its tolerance" in r.stdout
    indices = json.loads((tmp_path / "link" / "indices.json").read_text())
    assert indices["peak_contact_force"] > 5.0 and indices["final_normal_force"] < 1.0, indices
