"""The robot link's two processes (docs/link.md): the simulated robot and the controller node.

    robot:  every 1 ms of wall time, the arm station advanced 1 ms with the torque it holds;
            then lcmt_panda_status (q, qdot, the applied torque; utime = the station's time in
            us) and lcmt_force_torque (the measured force) published. A command is used from
            the step after it arrives; one older than STALE_S is stale, and the robot then holds
            the arm itself (model gravity plus joint damping) and says so in its log.
    node:   the newest status received (those it overtook are skipped and counted) fixes the
            controller's inputs (the latest force with it),
            advances the controller's own Simulator to the status's time, evaluates
            torque_commanded once and publishes lcmt_panda_command stamped with the status's
            utime. A node that hears no status for NODE_TIMEOUT_S exits with one line.

Channels: <prefix>STATUS, <prefix>COMMAND, <prefix>FORCE (a prefix unique to each run).
"""

from __future__ import annotations

import dataclasses
import os
import time

import numpy as np

STALE_S = 0.010  # a command older than this is stale: the robot holds the arm
NODE_TIMEOUT_S = 1.0  # a node that hears no status for this long exits
POLL_S = 50e-6  # s between two polls of the node's subscriptions
HOLD_DAMPING = 5.0  # N m s/rad: the robot's own hold (gravity plus damping)


def _lcm(url: str):
    """A DrakeLcm on `url`, LCM's 'connecting...' line kept off our stderr."""
    from pydrake.lcm import DrakeLcm

    saved = os.dup(2)
    null = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(null, 2)
        return DrakeLcm(url)
    finally:
        os.dup2(saved, 2)
        os.close(null)
        os.close(saved)


def robot(scenario, *, url: str, prefix: str, t_final: float, period: float = 0.001) -> dict:
    """Runs the simulated robot for t_final of wall time; returns its log (arrays) and counts."""
    from drake import lcmt_force_torque, lcmt_panda_command, lcmt_panda_status
    from pydrake.systems.analysis import Simulator

    from bounded_force.diagrams.arm_station import make_arm_station, station_plant

    # the link replaces the in-process digital link; the robot applies Eq. (2) itself (the station's)
    plain = dataclasses.replace(scenario, control=dataclasses.replace(scenario.control, sample_period=0.0,
                                                                      delay_samples=0), actuator_rate_limit=[])
    station = make_arm_station(plain)
    simulator = Simulator(station)
    context = simulator.get_mutable_context()
    plant = station_plant(station)
    plant_context = plant.GetMyMutableContextFromRoot(context)
    plant.SetPositions(plant_context, scenario.q0)
    plant.SetVelocities(plant_context, scenario.qdot_initial)
    robot_model = scenario.robot_model()
    n = robot_model.num_joints
    torque_in = station.GetInputPort("torque_commanded")
    lcm = _lcm(url)
    latest = {"u": None, "utime": -1, "wall": 0.0}
    counts = {"commands": 0, "malformed": 0, "stale_steps": 0}

    def on_command(data):
        try:
            msg = lcmt_panda_command.decode(data)
            u = np.asarray(msg.joint_torque, dtype=float)
            if u.shape != (n,) or not np.all(np.isfinite(u)):
                raise ValueError
        except (ValueError, TypeError):
            counts["malformed"] += 1
            return
        counts["commands"] += 1
        latest.update(u=u, utime=msg.utime, wall=time.perf_counter())
    lcm.Subscribe(prefix + "COMMAND", on_command)
    steps = int(round(t_final / period))
    log = {k: [] for k in ("t", "state", "f_e", "tau", "stale", "latency")}
    sent_wall = {}
    start = time.perf_counter()
    for k in range(steps):
        now = time.perf_counter()
        stale = latest["u"] is None or now - latest["wall"] > STALE_S
        state = station.GetOutputPort("state").Eval(context)
        if stale:  # the robot's own hold: gravity plus damping
            u = robot_model.gravity(state[:n]) - HOLD_DAMPING * state[n:]
            counts["stale_steps"] += 1
        else:
            u = latest["u"]
        torque_in.FixValue(context, u)
        simulator.AdvanceTo((k + 1) * period)
        t_us = int(round((k + 1) * period * 1e6))
        state = station.GetOutputPort("state").Eval(context)
        tau = station.GetOutputPort("torque_applied").Eval(context)
        status = lcmt_panda_status()
        status.utime = status.robot_utime = t_us
        status.num_joints = n
        status.joint_position, status.joint_velocity = state[:n].tolist(), state[n:].tolist()
        status.joint_torque = status.joint_torque_desired = tau.tolist()
        for name in ("joint_position_desired", "joint_velocity_desired", "joint_acceleration_desired",
                     "joint_torque_external"):
            setattr(status, name, [0.0] * n)
        force = lcmt_force_torque()
        force.timestamp = t_us
        force.fx, force.fy, force.fz = station.GetOutputPort("force_measured").Eval(context).tolist()
        lcm.Publish(prefix + "FORCE", force.encode(), None)
        lcm.Publish(prefix + "STATUS", status.encode(), None)
        sent_wall[t_us] = time.perf_counter()
        log["t"].append((k + 1) * period)
        log["state"].append(state.copy())
        log["f_e"].append(station.GetOutputPort("contact_force").Eval(context).copy())
        log["tau"].append(tau.copy())
        log["stale"].append(stale)
        log["latency"].append(np.nan if stale or latest["utime"] not in sent_wall
                              else latest["wall"] - sent_wall[latest["utime"]])
        deadline = start + (k + 1) * period
        while True:  # the rest of the period: commands arrive (no busy wait: the node needs the core)
            left = deadline - time.perf_counter()
            if left <= 0:
                break
            if left >= 0.001:
                lcm.HandleSubscriptions(int(left * 1000))
            else:
                time.sleep(left)
        lcm.HandleSubscriptions(0)
    out = {k: np.asarray(v) for k, v in log.items()}
    out.update(counts=counts, wall_s=time.perf_counter() - start, period=period)
    return out


FIRST_STATUS_S = 30.0  # s: how long a node waits for the robot's first status


def controller_node(scenario, *, url: str, prefix: str, ready=None, period: float = 0.001) -> dict:
    """Runs the scenario's controller until the robot goes quiet; returns per-tick timing.
    ready(): called once the controller is built and subscribed."""
    from drake import lcmt_force_torque, lcmt_panda_command, lcmt_panda_status
    from pydrake.systems.analysis import Simulator

    from bounded_force.diagrams.controllers import make_controller

    from bounded_force.diagrams.scenario import SAMPLED_CONTROLLERS

    robot_model = scenario.robot_model()
    n = robot_model.num_joints
    name = scenario.controller
    if name in SAMPLED_CONTROLLERS and getattr(scenario, name).sample_period == 0:
        # as on a real arm, the node's law runs at the link's rate (its own forward-Euler sample),
        # not as a continuous system integrated between statuses
        scenario = dataclasses.replace(scenario, **{name: dataclasses.replace(getattr(scenario, name),
                                                                              sample_period=period)})
    controller = make_controller(scenario, robot_model)
    simulator = Simulator(controller)
    context = simulator.get_mutable_context()
    state_in, force_in = controller.GetInputPort("state_measured"), controller.GetInputPort("force_measured")
    torque_out = controller.GetOutputPort("torque_commanded")
    force_in.FixValue(context, np.zeros(3))
    state_in.FixValue(context, np.concatenate([scenario.q0, scenario.qdot_initial]))
    lcm = _lcm(url)
    pending = []
    force = np.zeros(3)

    def on_force(data):
        nonlocal force
        msg = lcmt_force_torque.decode(data)
        force = np.array([msg.fx, msg.fy, msg.fz])

    def on_status(data):
        pending.append((time.perf_counter(), data))
    lcm.Subscribe(prefix + "FORCE", on_force)
    lcm.Subscribe(prefix + "STATUS", on_status)
    ticks = {"compute_s": [], "arrival": [], "utime": []}
    malformed = skipped = 0
    torque_out.Eval(context)  # the compiled law loaded before the first status
    if ready is not None:
        ready()
    heard = time.perf_counter() + FIRST_STATUS_S - NODE_TIMEOUT_S
    while time.perf_counter() - heard < NODE_TIMEOUT_S:
        lcm.HandleSubscriptions(0)  # polled: a waiting call returns only at its timeout on tcpq
        if not pending:
            time.sleep(POLL_S)
        if pending:  # the newest status only: those it overtook are counted as skipped
            skipped += len(pending) - 1
            arrival, data = pending[-1]
            pending.clear()
            heard = arrival
            begin = time.perf_counter()
            try:
                status = lcmt_panda_status.decode(data)
                q, v = np.asarray(status.joint_position, float), np.asarray(status.joint_velocity, float)
                if q.shape != (n,) or v.shape != (n,):
                    raise ValueError
            except (ValueError, TypeError):
                malformed += 1
                continue
            state_in.FixValue(context, np.concatenate([q, v]))
            force_in.FixValue(context, force)
            t = status.utime * 1e-6
            if t > context.get_time():
                simulator.AdvanceTo(t)
            command = lcmt_panda_command()
            command.utime = status.utime
            command.num_joint_position = command.num_joint_velocity = 0
            command.joint_torque = torque_out.Eval(context).tolist()
            command.num_joint_torque = n
            command.control_mode_expected = lcmt_panda_status.CONTROL_MODE_TORQUE
            lcm.Publish(prefix + "COMMAND", command.encode(), None)
            ticks["compute_s"].append(time.perf_counter() - begin)
            ticks["arrival"].append(arrival)
            ticks["utime"].append(status.utime)
    return {**{k: np.asarray(v) for k, v in ticks.items()}, "malformed": malformed, "skipped": skipped}
