"""The robot link's two ends (docs/link.md): the simulated robot and the controller node.

    robot:  until the first command, its status at t = 0 every period (the clock waits). Then
            every period of wall time, the arm station advanced one period with the torque its
            rule picks; then lcmt_panda_status (the measured q, qdot; the torque commanded and
            applied; utime = the station's time in us, or with epoch_clock the Unix-epoch us of
            the clock's start plus it, as drake-franka-driver stamps) published, and
            lcmt_force_torque at the force sensor's own rate (stamped with its sample's time).
    node:   the newest status received (those it overtook are skipped and counted) fixes the
            controller's inputs (with the newest force reading not after its time), advances the
            controller's own Simulator to the status's time on the node's clock (the status's
            utime less the first answered one's: a driver's epoch stamps and robot-sim's alike),
            evaluates torque_commanded once and publishes lcmt_panda_command stamped with the
            status's utime. It stops when no status comes for robot_timeout_s. A status with no
            force reading within stale_s of its time gets no command (the robot then holds the
            arm): a node must never press on a force it does not have.

The robot's rule for commands (the late-command rule). A command's age at step k is
t_k - its stamp (the status it answers). Each step uses the newest command received while it
is younger than stale_s; a command with a stamp older than the one in use arrived out of order
and is dropped (counted late); one stamped with a time the robot never sent is foreign. With
none fresh the robot holds the arm itself (model gravity minus M(q) qdot / hold_time_s, like a
real arm's stop: drake-franka-driver engages gravity compensation and damping) and says so,
once per hold. Whatever it picks goes through the station's digital link at the period with no
delay of its own (the scenario's rate limit and reflex account: the link's delay is the real
one).

A fault ends the link: the bus gone, another robot on the status channel, the controller
silent for FAULT_HOLD_CONSTANTS hold times (a hold that long), no answer in lockstep, or
robot-link saying so (its node or hub ended) or going away. The robot then holds the arm for
FAULT_HOLD_CONSTANTS hold times (0.5 s by default: joint speeds fall by e^10) and ends, its
record whole, naming the fault.

Channels: <prefix>STATUS, <prefix>COMMAND, <prefix>FORCE, and with an F/T sensor at the flange
(ft_sensor.kind flange) <prefix>WRENCH: all six fields of lcmt_force_torque, the sensor's reading
in its frame at its own rate.
"""

from __future__ import annotations

import collections
import contextlib
import dataclasses
import os
import select
import sys
import threading
import time

import numpy as np

from bounded_force.app.link.messages import (NodeMessages, RobotMessages, force_from, force_message, set_fixed,
                                             wrench_from)
from bounded_force.errors import InputError, LinkError, SimulationStopped
from bounded_force.signals import signals_held
from bounded_force.user_code import exit_guarded, real_exit

PERIOD_S = 0.001  # the link's period (a Panda's 1 kHz)
STALE_S = 0.010  # s: a command this old is stale, and the robot holds the arm
HOLD_TIME_S = 0.05  # s: the robot's own hold, u = g(q) - M(q) qdot / HOLD_TIME_S: any arm's
# joint speeds fall by e every HOLD_TIME_S (the damping scaled by the arm's own inertia)
FAULT_HOLD_CONSTANTS = 10  # a fault: the robot holds the arm this many hold times, then ends
ROBOT_TIMEOUT_S = 0.5  # s: a node that hears no status for this long stops
FIRST_STATUS_S = 60.0  # s: how long a node waits for the robot's first status
LOCKSTEP_TIMEOUT_S = 5.0  # s: how long a lockstep robot waits for one answer
PROGRESS_STEPS = 100  # steps between two progress reports (and two writes of a record)
FORCE_HISTORY = 64  # force readings a node keeps, to find the one of a status's time
FIRST_COMMAND_S = 60.0  # s: how long the robot waits for the first command
RECENT_STATUSES = 512  # the robot's own statuses it keeps, to tell another robot's from them
OTHER_ROBOT_STATUSES = 20  # well-formed statuses not its own on its channel: another robot publishes there
# (one publishes 1000 a second: 20 ms); fewer are foreign (a stray or forged one, ignored and counted)
WATCHDOG_S = 0.05  # s: how often the node's watchdog looks at the tick in progress


def channels(prefix: str) -> dict:
    return {name: prefix + name for name in ("STATUS", "COMMAND", "FORCE", "WRENCH")}


def fault_hold_s(hold_time_s: float) -> float:
    return FAULT_HOLD_CONSTANTS * hold_time_s


class Bus:
    """LCM's own client on `url` (the C library DrakeLcm wraps), its 'connecting...' line kept
    off our stderr. fileno() is the socket to wait on: DrakeLcm has none, and its waiting
    HandleSubscriptions noticed a message about 2 ms late here (docs/link.md). close() ends its
    subscriptions while the hub is there (later, LCM would print a broken pipe)."""

    def __init__(self, url: str):
        import lcm as lcm_library

        with _quiet_stderr():
            try:
                self._lcm = lcm_library.LCM(url)
            except RuntimeError:
                raise LinkError(f"cannot reach the LCM bus {url} (is its hub, robot-sim or driver running?)") from None
        self._subscriptions, self._url = [], url

    def subscribe(self, channel: str, handler) -> None:
        self._subscriptions.append(self._lcm.subscribe(channel, handler))

    def publish(self, channel: str, data: bytes) -> None:
        try:
            self._lcm.publish(channel, data)
        except OSError as err:
            raise self._gone(err) from None

    def handle_timeout(self, timeout_ms: int) -> int:
        try:
            return self._lcm.handle_timeout(timeout_ms)
        except OSError as err:
            raise self._gone(err) from None

    def _gone(self, err: OSError) -> LinkError:
        return LinkError(f"the LCM bus {self._url} went away ({err.strerror or err}): its hub or driver stopped")

    def fileno(self) -> int:
        return self._lcm.fileno()

    def close(self) -> None:
        with _quiet_stderr():
            for subscription in self._subscriptions:
                try:
                    self._lcm.unsubscribe(subscription)
                except (OSError, ValueError, RuntimeError):
                    pass
        self._subscriptions.clear()
        self._lcm = None  # its socket closes now: a hub that waits for its clients sees it go


@contextlib.contextmanager
def _quiet_stderr():
    saved = os.dup(2)
    null = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(null, 2)
        yield
    finally:
        os.dup2(saved, 2)
        os.close(null)
        os.close(saved)


LCM_NOISE = (b"_send_fully", b"_recv_fully", b"LCM tcpq:", b"lcm_tcpq", b"Broken pipe", b"Connection reset")


def filter_lcm_noise() -> None:
    """LCM's C library prints its own lines (`_send_fully: Broken pipe`, ...) on file
    descriptor 2 when a bus goes away, before the tool says what happened in one line. From
    here on, what C code writes there passes a filter thread that drops those; Python's
    sys.stderr keeps the terminal itself (so a last line is never lost to the thread)."""
    if getattr(filter_lcm_noise, "on", False) or sys.stderr is not sys.__stderr__:
        return  # once; and only for the process's own stderr (not a caller's capture of it)
    filter_lcm_noise.on = True
    try:
        sys.stderr.flush()
        original = os.dup(2)
        read_end, write_end = os.pipe()
        os.dup2(write_end, 2)
        os.close(write_end)
        sys.stderr = os.fdopen(os.dup(original), "w", buffering=1, errors="backslashreplace")
    except OSError:
        return

    def forward():
        pending = b""
        while True:
            try:
                chunk = os.read(read_end, 4096)
            except OSError:
                return
            if not chunk:
                return
            pending += chunk
            *lines, pending = pending.split(b"\n")
            for line in lines:
                if not any(noise in line for noise in LCM_NOISE):
                    with contextlib.suppress(OSError):
                        os.write(original, line + b"\n")
    threading.Thread(target=forward, daemon=True, name="lcm-noise").start()


def _ready(bus, timeout_s: float, extra=()) -> list:
    """Waits up to timeout_s for the bus's socket or an `extra` file descriptor; handles every
    message that has come (select on the sockets: no polling); returns the extra ones ready."""
    fds = [bus.fileno(), *extra]
    ready, _, _ = select.select(fds, [], [], max(timeout_s, 0.0))
    if fds[0] in ready:
        while True:
            bus.handle_timeout(0)
            more, _, _ = select.select(fds[:1], [], [], 0.0)
            if not more:
                break
    return [fd for fd in ready if fd != fds[0]]


def warm(system, inputs: dict, period: float) -> None:
    """Two steps of `system` on a context of its own, thrown away: the first step in a process
    loads the compiled (numba) kernels it calls, about 0.5 s here, which must not fall into
    the clock's first period."""
    from pydrake.systems.analysis import Simulator

    context = system.CreateDefaultContext()
    for name, value in inputs.items():
        system.GetInputPort(name).FixValue(context, value)
    Simulator(system, context).AdvanceTo(2 * period)


def _say(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


def sample_stamp(t_us: int, period_us: int) -> int:
    """The stamp of a held sensor's reading published with the status of t_us: its last sample
    before t (period_us > 0), or t itself for a sensor that changes continuously (0)."""
    return max(t_us - 1, 0) // period_us * period_us if period_us else t_us


def force_sample_us(scenario) -> int:
    """The force sensor's sample period in us; 0 where its value changes continuously. The
    station holds its force between samples of noise.force_sample_period with noise or a
    non-ideal contact, unless a low-pass follows."""
    held = (scenario.noise.kind != "none" or not scenario.plane.ideal) and scenario.noise.force_filter_cutoff == 0
    return max(int(round(scenario.noise.force_sample_period * 1e6)), 1) if held else 0


def check_link(scenario, t_final: float, stale_s: float = STALE_S, period: float = PERIOD_S) -> int:
    """What the link refuses before any work, in one line (InputError): a discrete plant whose step does not
    divide the link's period; more robot steps than
    budget.max_log_samples (each is logged); a force sensor that samples no faster than the
    node takes a reading (a reading older than stale_s gets no command: every status between
    two samples would be held). Returns the robot's steps."""
    from bounded_force.diagrams.scenario import whole_divisor

    h = scenario.plant.time_step
    if h > 0 and not whole_divisor(h, period):
        raise InputError(f"plant.time_step must be the link's period ({period:g} s) or a whole divisor of it "
                         f"({period / 2:g}, {period / 3:g}, ... s), got {h:g} s")
    steps = int(round(t_final / period))
    limit = scenario.budget.max_log_samples
    if steps + 1 > limit:
        raise InputError(f"t_final = {t_final:g} s is {steps} robot steps of {period * 1e3:g} ms, each logged: over "
                         f"budget.max_log_samples = {limit}; shorten t_final or raise it with "
                         f"--set budget.max_log_samples=N")
    sample_us = force_sample_us(scenario)
    if sample_us and sample_us >= stale_s * 1e6:
        raise InputError(f"noise.force_sample_period = {scenario.noise.force_sample_period:g} s: the node takes no "
                         f"force reading {stale_s * 1e3:g} ms old or older (--stale), so the force sensor must sample "
                         f"faster than {1 / stale_s:g} Hz (a period below {stale_s:g} s)")
    if scenario.ft_sensor.kind == "flange" and scenario.ft_sensor.sample_period >= stale_s:
        raise InputError(f"ft_sensor.sample_period = {scenario.ft_sensor.sample_period:g} s: the node takes no "
                         f"reading {stale_s * 1e3:g} ms old or older (--stale), so the F/T sensor must sample faster "
                         f"than {1 / stale_s:g} Hz (a period below {stale_s:g} s)")
    return steps


def hold_torque(robot_model, state, hold_time_s: float = HOLD_TIME_S) -> np.ndarray:
    """The robot's own hold: u = g(q) - M(q) qdot / hold_time_s."""
    n = robot_model.num_joints
    q, qdot = state[:n], state[n:]
    return robot_model.gravity(q) - robot_model.mass_matrix(q) @ qdot / hold_time_s


LOGGED = {"state": "state", "f_e": "contact_force", "f_measured": "force_measured", "tau": "torque_applied"}


@dataclasses.dataclass
class RobotStation:
    """The robot's station, initialized at q0 and ready to step (robot_station)."""
    station: object
    simulator: object
    context: object
    torque_in: object  # its fixed torque input (messages.set_fixed)
    ports: dict
    link: object  # the link's sample (LinkSample): the rate limit and the reflexes' account

    def step(self, u, t_end: float) -> None:
        """u through the link's sample, held to t_end (and through Eq. 2)."""
        set_fixed(self.torque_in, self.link(u, self.context.get_time()))
        self.simulator.AdvanceTo(t_end)

    def signals(self) -> dict:
        """What the robot logs at each step's end: state, f_e, f_measured and tau (copies)."""
        return {name: self.ports[port].Eval(self.context).copy() for name, port in LOGGED.items()}

    def rates(self) -> dict:
        return self.link.rates()


def robot_station(scenario, period: float = PERIOD_S) -> RobotStation:
    """The scenario's station, its digital link sampled by the robot's loop at `period` with no
    delay (LinkSample: the rate limit and the reflex account as in `run`; the real link supplies
    the delay), warmed, at q0, and initialized (the sensors' first samples: the first status is
    theirs). The loop holds each period's torque on the station's input, so a discrete plant
    steps with it from the instant it is sent, as a continuous one integrates it (a sampler in
    the station would reach a discrete plant one step late: docs/link.md)."""
    from pydrake.systems.analysis import Simulator

    from bounded_force.diagrams.arm_station import link_rate_limit, make_arm_station, station_plant
    from bounded_force.systems.torque_sampler import LinkSample

    unlinked = dataclasses.replace(scenario, control=dataclasses.replace(scenario.control, sample_period=0.0,
                                                                         delay_samples=0))
    station = make_arm_station(unlinked)
    n = scenario.robot_model().num_joints
    warm(station, {"torque_commanded": np.zeros(n)}, period)
    simulator = Simulator(station)
    context = simulator.get_mutable_context()
    plant = station_plant(station)
    plant_context = plant.GetMyMutableContextFromRoot(context)
    plant.SetPositions(plant_context, scenario.q0)
    plant.SetVelocities(plant_context, scenario.qdot_initial)
    torque_in = station.GetInputPort("torque_commanded").FixValue(context, np.zeros(n))
    simulator.Initialize()
    ports = {name: station.GetOutputPort(name) for name in
             ("state", "state_measured", "force_measured", "contact_force", "torque_applied", "wrench_measured")
             if station.HasOutputPort(name)}
    def link():
        return LinkSample(period=period, size=n, rate_limit=link_rate_limit(scenario),
                          reflex_rate=scenario.reflex_torque_rate)
    link()(np.zeros(n), 0.0)  # warmed (numba) on a copy: the first step must not wait
    return RobotStation(station, simulator, context, torque_in, ports, link())


@dataclasses.dataclass
class NodeController:
    """The node's controller, warmed, its inputs at rest (node_controller)."""
    controller: object
    simulator: object
    context: object
    state_in: object  # its fixed inputs (messages.set_fixed)
    force_in: object
    torque_out: object
    wrench_in: object = None  # a controller that reads wrench_measured

    def command(self, state_measured, force_measured, t: float, wrench_measured=None) -> np.ndarray:
        """One tick: the inputs of the status of time t, the controller's own state (e.g. phi)
        advanced to t on them (held back to the last status: docs/link.md, the closer hold), and
        torque_commanded evaluated once."""
        set_fixed(self.state_in, state_measured)
        set_fixed(self.force_in, force_measured)
        if self.wrench_in is not None:
            set_fixed(self.wrench_in, wrench_measured)
        if t > self.context.get_time():
            self.simulator.AdvanceTo(t)
        return self.torque_out.Eval(self.context)


def node_controller(scenario, period: float = PERIOD_S) -> NodeController:
    """The scenario's controller (built-in or a user's) as the user built it, in a Simulator of
    its own, warmed, its inputs fixed at rest."""
    from pydrake.systems.analysis import Simulator

    from bounded_force.diagrams.controllers import make_controller

    controller = make_controller(scenario, scenario.robot_model())
    at_rest = {"state_measured": np.concatenate([scenario.q0, scenario.qdot_initial]), "force_measured": np.zeros(3)}
    if controller.HasInputPort("wrench_measured"):
        if scenario.ft_sensor.kind != "flange":
            raise InputError(f"controller {scenario.controller!r} reads wrench_measured: the scenario needs its F/T "
                             f"sensor (ft_sensor.kind: flange), whose reading the robot publishes on WRENCH")
        at_rest["wrench_measured"] = np.zeros(6)
    warm(controller, at_rest, period)
    simulator = Simulator(controller)
    context = simulator.get_mutable_context()
    fixed = {name: controller.GetInputPort(name).FixValue(context, value) for name, value in at_rest.items()}
    return NodeController(controller, simulator, context, fixed["state_measured"], fixed["force_measured"],
                          controller.GetOutputPort("torque_commanded"), fixed.get("wrench_measured"))


@dataclasses.dataclass
class RobotLog:
    """Per step k: t (the step's end), state, f_e, f_measured, tau (applied over the step), u (the
    torque the rule picked), held, age (the command's age in steps at its use; -1 held), latency (s, the
    command's arrival after its status's publication; nan held); and the counts."""
    arrays: dict
    initial: dict  # the signals at t = 0 (state, f_e, f_measured, tau; u: the first command)
    counts: dict
    rates: dict | None  # the link's torque rates and reflex (None: the robot was killed first)
    holds: list  # (t start, t end or None) of each hold
    wall_s: float
    period: float
    published: dict  # a status's time (us on the robot's clock) -> when it was published
    arrived: dict  # (time.perf_counter: the host's CLOCK_MONOTONIC, one clock for every process);
    # a command's stamp (us on the robot's clock) -> its arrival
    stale_s: float = STALE_S  # the rule's limit and the hold's time constant, as run
    hold_time_s: float = HOLD_TIME_S
    base_us: int = 0  # the stamps' base: 0, or the Unix-epoch us of the clock's start (epoch_clock)
    fault: dict | None = None  # what ended the link early: {"what", "t"} (None: it ran its course)
    ended: str = "done"  # done | fault | killed (the record ends where the process did)


class _Robot:
    """The simulated robot's loop (robot()): its station, messages, rule, fault and record."""

    def __init__(self, bus, scenario, *, prefix, t_final, period, stale_s, say, first_command_s, lockstep, url,
                 progress, hold_time_s, epoch_clock, record, control):
        self.bus, self.scenario, self.say, self.progress = bus, scenario, say, progress
        self.period, self.stale_s, self.hold_time_s, self.lockstep = period, stale_s, hold_time_s, lockstep
        self.first_command_s, self.url, self.prefix = first_command_s, url, prefix
        self.robot_model = scenario.robot_model()
        self.n = self.robot_model.num_joints
        self.rs = robot_station(scenario, period)
        self.messages = RobotMessages(self.n)
        self.status_check = NodeMessages(self.n)  # tells a well-formed status from foreign bytes
        self.names = channels(prefix)
        self.step_us = int(round(period * 1e6))
        self.steps = int(round(t_final / period))
        self.base_us = int(time.time() * 1e6) if epoch_clock else 0
        self.newest = {"stamp": -1, "u": None, "wall": 0.0}  # stamps here: us on the robot's clock
        self.counts = {"commands": 0, "foreign": 0, "late_dropped": 0, "stale_steps": 0, "fault_hold_steps": 0,
                       "statuses_not_ours": 0}
        self.sent_wall: dict[int, float] = {}
        self.arrived: dict[int, float] = {}
        self.recent: collections.OrderedDict = collections.OrderedDict()  # our statuses: stamp -> bytes
        self.force_us = force_sample_us(scenario)
        self.last_force = -1
        # the F/T sensor's reading, all six fields, at its own rate (held between its samples)
        self.wrench_us = max(int(round(scenario.ft_sensor.sample_period * 1e6)), 1) \
            if "wrench_measured" in self.rs.ports else 0
        self.last_wrench = -1
        self.fault, self.end_k, self.bus_ok = None, None, True
        self.control = control
        self.record = None
        if record is not None:
            from bounded_force.app.link.record import RecordWriter

            self.record = RecordWriter(record, n=self.n, period=period, base_us=self.base_us, stale_s=stale_s,
                                       hold_time_s=hold_time_s, flush_every=PROGRESS_STEPS)
        self.control_text = b""
        bus.subscribe(self.names["COMMAND"], self.on_command)
        bus.subscribe(self.names["STATUS"], self.on_status)

    # -- messages --------------------------------------------------------------------------
    def on_command(self, channel, data):
        got = self.messages.command(data)
        stamp = None if got is None else got[0] - self.base_us
        if stamp is None or stamp not in self.sent_wall:  # not a command, or not an answer to our status
            self.counts["foreign"] += 1
            return
        if stamp < self.newest["stamp"]:
            self.counts["late_dropped"] += 1  # overtaken by a newer one: dropped
            return
        self.counts["commands"] += 1
        wall = time.perf_counter()
        self.arrived[stamp] = wall
        if self.record is not None:
            self.record.arrival(stamp, wall)
        self.newest.update(stamp=stamp, u=got[1], wall=wall)

    def on_status(self, channel, data):
        """Our own statuses come back from the hub. A well-formed one we did not send is counted;
        OTHER_ROBOT_STATUSES of them are another robot on our channel (a fault); anything else
        there is foreign."""
        stamp = int.from_bytes(data[8:16], "big", signed=True) - self.base_us if len(data) >= 16 else None
        if self.recent.get(stamp) == data:
            return
        if self.status_check.status(data) is None:
            self.counts["foreign"] += 1
            return
        self.counts["statuses_not_ours"] += 1
        if self.counts["statuses_not_ours"] >= OTHER_ROBOT_STATUSES and self.fault is None:
            self.set_fault(f"another robot publishes on {self.names['STATUS']} ({self.counts['statuses_not_ours']} "
                           f"statuses this robot did not send, the last stamped {(stamp or 0) * 1e-6:.3f} s): two "
                           f"robots on one channel")

    def publish(self, t_us: int, u, tau, *, waiting: bool = False) -> None:
        if not self.bus_ok:
            return
        ports, context = self.rs.ports, self.rs.context
        measured = ports["state_measured"].Eval(context)
        # the force sensor at its own rate, stamped with its sample's time: a held sensor's value
        # at t is its last sample before t (the one at t is the next step's event); while the
        # clock waits, its sample at t = 0 is repeated with the status
        stamp = sample_stamp(t_us, self.force_us)
        data = self.messages.status(self.base_us + t_us, measured[:self.n], measured[self.n:], u, tau)
        self.recent[t_us] = data
        while len(self.recent) > RECENT_STATUSES:
            self.recent.popitem(last=False)
        try:
            if stamp != self.last_force or waiting:
                self.last_force = stamp
                self.bus.publish(self.names["FORCE"], force_message(self.base_us + stamp,
                                                                    ports["force_measured"].Eval(context)))
            wrench_stamp = sample_stamp(t_us, self.wrench_us)
            if self.wrench_us and (wrench_stamp != self.last_wrench or waiting):
                self.last_wrench = wrench_stamp
                w = ports["wrench_measured"].Eval(context)
                self.bus.publish(self.names["WRENCH"], force_message(self.base_us + wrench_stamp, w[:3], w[3:]))
            self.sent_wall[t_us] = time.perf_counter()
            self.bus.publish(self.names["STATUS"], data)
        except LinkError as err:
            self.bus_ok = False
            self.set_fault(str(err), t_us * 1e-6)

    def wait(self, deadline: float) -> None:
        """Handles what arrives until `deadline` (perf_counter): the bus and robot-link's word."""
        while True:
            left = deadline - time.perf_counter()
            self.listen(max(left, 0.0))
            if left <= 0:
                return

    def listen(self, timeout_s: float) -> None:
        if not self.bus_ok:
            if timeout_s > 0:
                time.sleep(timeout_s)
            return
        try:
            ready = _ready(self.bus, timeout_s, () if self.control is None else (self.control,))
        except LinkError as err:
            self.bus_ok = False
            self.set_fault(str(err))
            return
        if ready:
            self.read_control()

    def read_control(self) -> None:
        """robot-link's word on the robot's stdin: 'stop REASON' (its node or hub ended); its
        end (robot-link went away). Either is a fault."""
        try:
            chunk = os.read(self.control, 4096)
        except OSError:
            chunk = b""
        if not chunk:
            self.control = None
            self.set_fault("robot-link went away (its pipe to this robot closed)")
            return
        self.control_text += chunk
        *lines, self.control_text = self.control_text.split(b"\n")
        for line in lines:
            if line.startswith(b"stop "):
                self.set_fault(line[5:].decode(errors="replace").strip())

    def set_fault(self, what: str, t: float | None = None) -> None:
        if self.fault is not None:
            return
        self.fault = {"what": what, "t": t}
        self.say(f"robot-sim: fault: {what}; holding the arm for {fault_hold_s(self.hold_time_s):g} s, then stopping")

    # -- the loop --------------------------------------------------------------------------
    def wait_for_the_first_command(self) -> None:
        zero = np.zeros(self.n)
        give_up = time.perf_counter() + self.first_command_s
        while self.newest["u"] is None:
            if self.fault is not None:
                raise LinkError(f"before the first command: {self.fault['what']}")
            if time.perf_counter() > give_up:
                raise LinkError(f"no controller answered on {self.names['COMMAND']} within {self.first_command_s:g} s "
                                f"(start one with: bounded-force controller-node --lcm-url {self.url} --prefix "
                                f"{self.prefix})")
            self.publish(0, zero, zero, waiting=True)
            self.wait(time.perf_counter() + self.period)

    def run(self) -> RobotLog:
        rs, period, step_us = self.rs, self.period, self.step_us
        self.wait_for_the_first_command()
        self.say(f"robot-sim: the first command arrived: the clock starts ({self.steps * period:g} s"
                 f"{', in lockstep' if self.lockstep else ''}{', on the epoch clock' if self.base_us else ''})")
        initial = {**rs.signals(), "u": self.newest["u"].copy()}
        if self.record is not None:
            self.record.row(0.0, initial, initial["u"], False, 0, np.nan, self.sent_wall.get(0, np.nan))
        log = {k: [] for k in ("t", *LOGGED, "u", "held", "age", "latency")}
        holds: list = []
        hold_steps = int(round(fault_hold_s(self.hold_time_s) / period))
        start = time.perf_counter()
        behind = 0.0
        k = 0
        for k in range(self.steps):
            if self.fault is not None and self.end_k is None:
                self.fault["t"] = self.fault["t"] if self.fault["t"] is not None else k * period
                self.end_k = k + hold_steps
            if self.end_k is not None and k >= self.end_k:
                break
            t_us = k * step_us
            age_us = t_us - self.newest["stamp"]
            held = self.fault is not None or age_us >= self.stale_s * 1e6
            if held:  # the robot's own hold: gravity plus damping
                u = hold_torque(self.robot_model, rs.ports["state"].Eval(rs.context), self.hold_time_s)
                self.counts["stale_steps"] += 1
                self.counts["fault_hold_steps"] += self.fault is not None
                if not holds or holds[-1][1] is not None:
                    holds.append([t_us * 1e-6, None])
                    if self.fault is None:
                        self.say(f"robot-sim: t = {t_us * 1e-6:.3f} s: the newest command is {age_us * 1e-3:.1f} ms "
                                 f"old (the limit is {self.stale_s * 1e3:g} ms): holding the arm (gravity plus "
                                 f"damping, speeds falling by e every {self.hold_time_s * 1e3:g} ms)")
                if self.fault is None and t_us * 1e-6 - holds[-1][0] >= fault_hold_s(self.hold_time_s) - 1e-9:
                    self.set_fault(f"no fresh command for {fault_hold_s(self.hold_time_s):g} s (the newest is "
                                   f"{age_us * 1e-3:.0f} ms old): the controller stopped answering", t_us * 1e-6)
                    self.end_k = k  # it has held that long already
            else:
                u = self.newest["u"]
                if holds and holds[-1][1] is None:
                    holds[-1][1] = t_us * 1e-6
                    self.say(f"robot-sim: t = {t_us * 1e-6:.3f} s: fresh commands again: the controller's torques "
                             f"applied")
            with signals_held():  # a signal inside Drake's callbacks into Python is raised after them
                rs.step(u, (k + 1) * period)
            self.publish((k + 1) * step_us, u, rs.ports["torque_applied"].Eval(rs.context))  # first: the node
            signals = rs.signals()  # computes while the robot logs
            latency = np.nan if held else self.newest["wall"] - self.sent_wall[self.newest["stamp"]]
            age = -1 if held else age_us // step_us
            log["t"].append((k + 1) * period)
            for name, value in signals.items():
                log[name].append(value)
            log["u"].append(np.array(u, dtype=float))
            log["held"].append(held)
            log["age"].append(age)
            log["latency"].append(latency)
            if self.record is not None:
                self.record.row((k + 1) * period, signals, u, held, age, latency,
                                self.sent_wall.get((k + 1) * step_us, np.nan))
            if self.progress is not None and (k + 1) % PROGRESS_STEPS == 0:
                self.progress((k + 1) * period)
            behind = max(behind, time.perf_counter() - (start + (k + 1) * period))
            if self.lockstep and self.fault is None:  # the answer to this status before the next step
                give_up = time.perf_counter() + LOCKSTEP_TIMEOUT_S
                while self.newest["stamp"] < (k + 1) * step_us and self.fault is None:
                    if time.perf_counter() >= give_up:
                        self.set_fault(f"no answer to the status of t = {(k + 1) * period:.3f} s within "
                                       f"{LOCKSTEP_TIMEOUT_S:g} s (lockstep)", (k + 1) * period)
                        break
                    self.listen(give_up - time.perf_counter())
            elif self.lockstep:
                self.listen(0.0)
            else:
                self.wait(start + (k + 1) * period)
        else:
            k = self.steps
        wall = time.perf_counter() - start
        if holds and holds[-1][1] is None and self.fault is not None:
            holds[-1][1] = k * period
        arrays = {key: np.asarray(value) for key, value in log.items()}
        clock_s = k * period
        counts = {**self.counts, "steps": k, "clock_s": clock_s, "realtime_factor": clock_s / wall if wall else None,
                  "behind_s": max(wall - clock_s, 0.0) if not self.lockstep else None,
                  "max_behind_s": behind if not self.lockstep else None}
        log = RobotLog(arrays=arrays, initial=initial, counts=counts, rates=rs.rates(),
                       holds=[tuple(h) for h in holds], wall_s=wall, period=period, published=self.sent_wall,
                       arrived=self.arrived, stale_s=self.stale_s, hold_time_s=self.hold_time_s,
                       base_us=self.base_us, fault=self.fault, ended="fault" if self.fault else "done")
        if self.record is not None:
            self.record.close(robot_summary(log))
        return log


def robot(scenario, *, url: str, prefix: str, t_final: float, period: float = PERIOD_S, stale_s: float = STALE_S,
          say=_say, first_command_s: float = FIRST_COMMAND_S, lockstep: bool = False, progress=None,
          hold_time_s: float = HOLD_TIME_S, epoch_clock: bool = False, record=None, control=None) -> RobotLog:
    """The simulated robot for t_final of wall time from the first command. lockstep: each step
    waits for the answer to the status before it (no clock: every command is of age 0), the
    link's protocol without its timing (the agreement's exact check). progress(t): the clock's
    time, every PROGRESS_STEPS steps (in the step's slack, after its status). epoch_clock: stamp
    Unix-epoch microseconds, as drake-franka-driver does. record: a new folder the robot
    streams its rows into (record.RecordWriter; robot-link reads it). control: robot-link's
    pipe (a file descriptor: 'stop REASON' lines; its end is a fault). A fault ends the run early (RobotLog.fault)."""
    check_link(scenario, t_final, stale_s, period)
    bus = Bus(url)  # first: a bus that cannot be reached is said before any work
    loop = None
    try:
        loop = _Robot(bus, scenario, prefix=prefix, t_final=t_final, period=period, stale_s=stale_s, say=say,
                      first_command_s=first_command_s, lockstep=lockstep, url=url, progress=progress,
                      hold_time_s=hold_time_s, epoch_clock=epoch_clock, record=record, control=control)
        return loop.run()
    except BaseException:
        if loop is not None and loop.record is not None:
            loop.record.flush()  # the rows so far (no summary: the reader says how it ended)
        raise
    finally:
        bus.close()


def robot_summary(log: RobotLog) -> dict:
    """What a robot's record keeps beside its rows (record.SUMMARY)."""
    rates = None if log.rates is None else {k: (np.asarray(v).tolist() if v is not None and np.ndim(v) else v)
                                            for k, v in log.rates.items()}
    return {"counts": log.counts, "rates": rates, "holds": log.holds, "wall_s": log.wall_s, "fault": log.fault,
            "ended": log.ended}


def log_from_record(data: dict) -> RobotLog:
    """A RobotLog from a robot's record (record.read_record): the rows written; where the
    robot was killed before its summary, its counts from the rows and ended = killed."""
    header, c, summary = data["header"], data["columns"], data["summary"]
    period = header["period_s"]
    if not len(c["t"]):
        raise LinkError("the robot's record holds no step (it ended before its clock started)")
    step_us = int(round(period * 1e6))
    published = {int(round(t / period)) * step_us: w for t, w in zip(c["t"].tolist(), c["published"].tolist())
                 if np.isfinite(w)}
    rows = slice(1, None)
    arrays = {"t": c["t"][rows], **{k: c[k][rows] for k in ("state", "f_e", "f_measured", "tau", "u")},
              "held": c["held"][rows].astype(bool), "age": c["age"][rows].astype(int), "latency": c["latency"][rows]}
    initial = {k: c[k][0] for k in ("state", "f_e", "f_measured", "tau", "u")}
    if summary is not None:
        rates = summary["rates"]
        return RobotLog(arrays=arrays, initial=initial, counts=summary["counts"], rates=rates,
                        holds=[tuple(h) for h in summary["holds"]], wall_s=summary["wall_s"], period=period,
                        published=published, arrived=data["arrived"], stale_s=header["stale_s"],
                        hold_time_s=header["hold_time_s"], base_us=header["base_us"], fault=summary["fault"],
                        ended=summary["ended"])
    held, t = arrays["held"], arrays["t"]
    starts = np.flatnonzero(np.diff(np.r_[0, held.astype(int)]) == 1)
    ends = np.flatnonzero(np.diff(np.r_[held.astype(int), 0]) == -1)
    holds = [(float(t[a] - period), float(t[b])) for a, b in zip(starts, ends)]
    walls = [w for w in published.values()]
    counts = {"commands": len(data["arrived"]), "foreign": None, "late_dropped": None,
              "stale_steps": int(held.sum()), "fault_hold_steps": None, "steps": len(t), "clock_s": float(t[-1]),
              "realtime_factor": None, "behind_s": None, "max_behind_s": None}
    return RobotLog(arrays=arrays, initial=initial, counts=counts, rates=None, holds=holds,
                    wall_s=float(max(walls) - min(walls)) if walls else 0.0, period=period, published=published,
                    arrived=data["arrived"], stale_s=header["stale_s"], hold_time_s=header["hold_time_s"],
                    base_us=header["base_us"], fault=None, ended="killed")


# -- the controller node ---------------------------------------------------------------------

TICK_FIELDS = ("utime_us", "arrival_s", "sent_s", "compute_us", "skipped")


@dataclasses.dataclass
class NodeLog:
    """Per tick: utime (the status answered, as stamped), arrival and sent (s, time.perf_counter:
    the host's CLOCK_MONOTONIC), compute_s, skipped (the statuses it overtook); and the counts."""
    utime: np.ndarray
    arrival: np.ndarray
    sent: np.ndarray
    compute_s: np.ndarray
    skipped: np.ndarray
    counts: dict  # foreign, unforced, clock_jumps, duplicates, answered, kept
    first_stamp_us: int | None  # the first status answered (its utime: the node's clock's zero)
    last_stamp_s: float | None  # the newest answered, on the node's clock
    ended: str  # quiet (the robot stopped or went away) | no_status | two_robots | clock_jump | parent_gone
    detail: str = ""  # what it saw, where it ended early


class TickStream:
    """The node's ticks written as it runs (--ticks FILE.csv): the header, then every
    PROGRESS_STEPS ticks, so a killed node leaves what it had; rewritten at a clean end with
    each tick's lateness (robot_link.ticks_csv). The first max_ticks only: memory and disk stay
    bounded against a robot that runs for days."""

    def __init__(self, path, max_ticks: int):
        self.path, self.max_ticks = path, max_ticks
        self.rows: list = []
        self.kept = self._written = 0
        self._fd = None
        if path is not None:
            self._fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o666)
            os.write(self._fd, (",".join(TICK_FIELDS) + "\n").encode())

    def add(self, row: tuple) -> None:
        if self.kept < self.max_ticks:
            self.rows.append(row)
            self.kept += 1
            if self._fd is not None and len(self.rows) - self._written >= PROGRESS_STEPS:
                self.flush()

    def flush(self) -> None:
        if self._fd is not None and len(self.rows) > self._written:
            text = "".join(f"{u},{a:.9f},{s:.9f},{c * 1e6:.3f},{k}\n" for u, a, s, c, k in self.rows[self._written:])
            os.write(self._fd, text.encode())
            self._written = len(self.rows)

    def close(self) -> None:
        self.flush()
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None

    def arrays(self) -> dict:
        a = np.asarray(self.rows, dtype=float).reshape(-1, len(TICK_FIELDS))
        return {"utime": a[:, 0].astype(np.int64), "arrival": a[:, 1], "sent": a[:, 2], "compute_s": a[:, 3],
                "skipped": a[:, 4].astype(int)}


class _Watchdog:
    """A tick still computing after limit_s ends the node in one line (exit 3): a controller
    blocked or looping in its calc, which no signal can reach inside C code. The ticks written
    so far stay in --ticks; on_expire() writes the rest it can."""

    def __init__(self, limit_s: float, name: str, on_expire):
        self.limit_s, self.name, self.on_expire = limit_s, name, on_expire
        self.since = self.t = None
        self._stop = threading.Event()
        threading.Thread(target=self._watch, daemon=True, name="node-watchdog").start()

    def _watch(self) -> None:
        while not self._stop.wait(WATCHDOG_S):
            since = self.since
            if since is not None and time.perf_counter() - since > self.limit_s:
                line = (f"bounded-force controller-node: error: controller {self.name!r} blocked in its calc for over "
                        f"{self.limit_s:g} s (--robot-timeout) at the status of t = {self.t:.3f} s: stopped")
                with contextlib.suppress(Exception):
                    self.on_expire(line)
                with contextlib.suppress(OSError):
                    sys.stderr.write(line + "\n")
                    sys.stderr.flush()
                real_exit(3)

    def stop(self) -> None:
        self._stop.set()


class _Node:
    """The controller node's loop (controller_node())."""

    def __init__(self, bus, scenario, *, prefix, ready, period, robot_timeout_s, first_status_s, stale_s, spin,
                 ticks, parent, counts_path):
        self.bus, self.scenario, self.period, self.stale_s, self.spin = bus, scenario, period, stale_s, spin
        self.robot_timeout_s, self.first_status_s = robot_timeout_s, first_status_s
        self.n = scenario.robot_model().num_joints
        self.nc = node_controller(scenario, period)
        self.messages = NodeMessages(self.n)
        self.names = channels(prefix)
        self.pending: list = []
        self.forces: collections.deque = collections.deque(maxlen=FORCE_HISTORY)  # (stamp, force), oldest first
        self.wrenches: collections.deque = collections.deque(maxlen=FORCE_HISTORY)  # (stamp, wrench), the same
        self.counts = {"foreign": 0, "unforced": 0, "clock_jumps": 0, "duplicates": 0, "answered": 0}
        self.first_us = self.last_us = None
        self.jumps_since_answer = 0  # statuses off the robot's clock since the last one answered
        self.last_data = b""
        self.ticks = TickStream(ticks, scenario.budget.max_log_samples)
        self.parent, self.counts_path = parent, counts_path
        self.ended = "no_status"
        self.detail = ""
        bus.subscribe(self.names["FORCE"], self.on_force)
        if self.nc.wrench_in is not None:
            bus.subscribe(self.names["WRENCH"], self.on_wrench)
        bus.subscribe(self.names["STATUS"], self.on_status)
        if ready is not None:
            ready()

    def _reading(self, parse, readings, data) -> None:
        """A sensor message kept as (stamp, values), or counted as foreign."""
        got = parse(data)
        if got is None:
            self.counts["foreign"] += 1
        else:
            readings.append(got)

    def _reading_at(self, readings, utime: int):
        """The newest (stamp, values) not after utime, or None: none, or older than stale_s."""
        reading = next((r for r in reversed(readings) if r[0] <= utime), None)
        return None if reading is None or utime - reading[0] > self.stale_s * 1e6 else reading

    def on_force(self, channel, data):
        self._reading(force_from, self.forces, data)

    def on_wrench(self, channel, data):
        self._reading(wrench_from, self.wrenches, data)

    def on_status(self, channel, data):
        self.pending.append((time.perf_counter(), data))

    def newest_status(self, batch):
        """The newest well-formed status of `batch` on the robot's clock, and how many it
        overtook; a foreign one, one stamped back in time or jumping beyond robot_timeout_s, or a
        repeat, is skipped and counted. Two different statuses of one stamp: two robots (ended)."""
        while batch:
            arrival, data = batch.pop()
            status = self.messages.status(data)
            if status is None:
                self.counts["foreign"] += 1
                continue
            utime = status[0]
            if self.last_us is not None:
                if utime == self.last_us:
                    if data != self.last_data:
                        self.ended = "two_robots"
                        self.detail = (f"two different statuses stamped {utime} us on {self.names['STATUS']}: two "
                                       f"robots publish there")
                        return None, 0, arrival
                    self.counts["duplicates"] += 1
                    continue
                if utime < self.last_us or utime - self.last_us > self.robot_timeout_s * 1e6:
                    self.counts["clock_jumps"] += 1  # not the clock of the robot it answers
                    self.jumps_since_answer += 1
                    self.detail = (f"a status stamped {utime} us after {self.last_us} us on the robot's clock "
                                   f"({(utime - self.last_us) * 1e-6:+.3f} s)")
                    continue
            return (status, data), len(batch), arrival
        return None, 0, None

    def run(self) -> NodeLog:
        from bounded_force.diagrams.controllers import controller_raised

        nc, name = self.nc, self.scenario.controller
        watchdog = _Watchdog(self.robot_timeout_s, name, self.write_counts)
        heard, timeout = time.perf_counter(), self.first_status_s
        extra = () if self.parent is None else (self.parent,)
        try:
            while time.perf_counter() - heard < timeout:
                wait = 0.0 if self.spin else timeout - (time.perf_counter() - heard)
                if not self.pending:
                    if _ready(self.bus, wait, extra) and not os.read(self.parent, 4096):
                        self.ended, self.detail = "parent_gone", "robot-link went away (its pipe closed)"
                        break
                    if not self.pending:
                        continue
                _ready(self.bus, 0.0)  # the newest of what has come
                batch = self.pending[:]
                self.pending.clear()
                begin = time.perf_counter()
                found, overtaken, arrival = self.newest_status(batch)
                if self.ended == "two_robots":
                    break
                if found is None:
                    continue
                (utime, q, v), data = found
                heard, timeout = arrival, self.robot_timeout_s
                # the force of this status's time: the newest reading not after it (a reading of
                # the next step can arrive before that step's status)
                reading = self._reading_at(self.forces, utime)
                wrench = self._reading_at(self.wrenches, utime) if self.nc.wrench_in is not None else (utime, None)
                if reading is None or wrench is None:
                    self.counts["unforced"] += 1  # no force reading of this status's time: no command
                    continue
                if self.first_us is None:
                    self.first_us = utime
                self.last_us, self.last_data = utime, data
                self.jumps_since_answer = 0
                t = (utime - self.first_us) * 1e-6  # the node's clock: from the first status answered
                watchdog.t, watchdog.since = t, begin
                try:
                    with signals_held(), exit_guarded():  # a signal inside Drake's calls: raised after them
                        torque = nc.command(np.concatenate([q, v]), reading[1], t, wrench[1])
                except Exception as err:  # a user's controller that raised: its file and line, in one line
                    mine = controller_raised(err, name, f" (at the status of t = {t:.3f} s)")
                    if mine is None:
                        raise
                    raise mine from None
                except SystemExit as err:
                    raise controller_raised(err, name, f" (at the status of t = {t:.3f} s)") or err from None
                finally:
                    watchdog.since = None
                if not np.all(np.isfinite(torque)):
                    raise SimulationStopped(f"controller {name!r} commanded a non-finite torque "
                                            f"({'NaN' if np.any(np.isnan(torque)) else 'inf'}) at the status of "
                                            f"t = {t:.3f} s")
                self.bus.publish(self.names["COMMAND"], self.messages.command(utime, torque))
                sent = time.perf_counter()
                self.counts["answered"] += 1
                self.ticks.add((utime, arrival, sent, sent - begin, overtaken))
            else:
                self.ended = "quiet" if self.first_us is not None else "no_status"
                if self.ended == "quiet" and self.jumps_since_answer:
                    self.ended = "clock_jump"
        finally:
            watchdog.stop()
            self.ticks.close()
        return self.log()

    def log(self) -> NodeLog:
        return NodeLog(**self.ticks.arrays(), counts={**self.counts, "kept": self.ticks.kept},
                       first_stamp_us=self.first_us,
                       last_stamp_s=None if self.last_us is None else (self.last_us - self.first_us) * 1e-6,
                       ended=self.ended, detail=self.detail)

    def write_counts(self, line: str | None = None) -> None:
        """The node's counts and how it ended, as data beside --ticks (robot-link reads them)."""
        if self.counts_path is None:
            return
        import json

        self.ticks.flush()
        payload = {"counts": {**self.counts, "kept": self.ticks.kept}, "ended": self.ended if line is None else "error",
                   "detail": self.detail, "line": line, "first_stamp_us": self.first_us, "last_stamp_us": self.last_us}
        tmp = f"{self.counts_path}.partial"
        with open(tmp, "w") as f:
            f.write(json.dumps(payload, indent=2) + "\n")
        os.replace(tmp, self.counts_path)


def controller_node(scenario, *, url: str, prefix: str, ready=None, period: float = PERIOD_S,
                    robot_timeout_s: float = ROBOT_TIMEOUT_S, first_status_s: float = FIRST_STATUS_S,
                    stale_s: float = STALE_S, spin: bool = False, ticks=None, counts=None, parent=None) -> NodeLog:
    """The scenario's controller (built-in or a user's) until the robot goes quiet.
    ready(): called once the controller is built and subscribed. spin: poll the bus without
    sleeping (a core of its own: a lower latency, at a whole core's CPU). ticks: a CSV path the
    ticks are streamed to; counts: a JSON path for the counts and how the node ended (written on
    every way out but a kill); parent: a file descriptor whose end ends the node (robot-link's
    pipe)."""
    check_link(scenario, 0.0, stale_s, period)
    bus = Bus(url)  # first: a bus that cannot be reached is said before any work
    node = None
    try:
        node = _Node(bus, scenario, prefix=prefix, ready=ready, period=period, robot_timeout_s=robot_timeout_s,
                     first_status_s=first_status_s, stale_s=stale_s, spin=spin, ticks=ticks, parent=parent,
                     counts_path=counts)
        log = node.run()
        node.write_counts()
        return log
    except BaseException as err:
        if node is not None:
            node.write_counts(" ".join(str(err).split())[:500] or type(err).__name__)
        raise
    finally:
        bus.close()
