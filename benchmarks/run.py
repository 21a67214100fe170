"""Speed benchmark of the paper's four runs (a plain script; no test asserts timings).

    .venv/bin/python benchmarks/run.py [--json benchmarks/results.json] [--repeat 3]
                                       [--skip-tight] [--skip-reproduce] [--skip-link]

Reports, per run: wall seconds inside Simulator.AdvanceTo (best of --repeat), simulated
seconds, real-time factor, derivative evaluations and steps; the diagram build time; Drake's
floor, the arm station alone driven through torque_commanded by the torque the closed loop
applied (replayed by a C++ TrajectorySource, first-order hold), and the ratios measured in
this one run (closed loop to station per evaluation, noisy to noise-free per evaluation, the
second arm to the paper's); the controllers' and the sensor's cost per evaluation (median
microseconds of one output calculation on a fixed context, cache invalidated each time); the
agreement of every Table 2 index with a tight-accuracy run (RK5, accuracy 1e-8); and the wall
time of the whole `bounded-force reproduce` (four runs, figures, HTML) in a fresh process; the
robot link's pieces in one process and one 3 s robot-link in real time (docs/link.md).
"""

import argparse
import dataclasses
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

t_import = time.perf_counter()
import numpy as np  # noqa: E402
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator, SimulatorConfig  # noqa: E402

from bounded_force.diagrams.controllers import builtin_names, builtins_where  # noqa: E402
from bounded_force.app.experiment import run  # noqa: E402
from bounded_force.diagrams.closed_loop import build_closed_loop  # noqa: E402
from bounded_force.app.commands.reproduce import RUNS, run_variant  # noqa: E402
from bounded_force.diagrams.scenario import load_scenario  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
import compiled_loop  # noqa: E402

DRAKE_IMPORT_S = time.perf_counter() - t_import
SCALAR_INDICES = ("position_error_l2_ts", "position_error_l2_ss", "force_error_l2_ts", "force_error_l2_ss")
TIGHT = SimulatorConfig(integration_scheme="runge_kutta5", accuracy=1e-8, use_error_control=True,
                        max_step_size=0.01)


def time_run(scenario, repeat, state_only_logging=None):
    best, walls = None, []
    for _ in range(repeat):
        start = time.perf_counter()
        loop = build_closed_loop(scenario, state_only_logging=state_only_logging)
        build_s = time.perf_counter() - start
        simulator = Simulator(loop.diagram)
        ApplySimulatorConfig(scenario.simulator, simulator)
        context = simulator.get_mutable_context()
        plant = loop.plant
        plant.SetPositions(plant.GetMyMutableContextFromRoot(context), scenario.q0)
        simulator.Initialize()
        start = time.perf_counter()
        simulator.AdvanceTo(scenario.t_final)
        wall = time.perf_counter() - start
        integrator = simulator.get_integrator()
        row = {"wall_s": wall, "sim_s": scenario.t_final, "real_time_factor": scenario.t_final / wall,
               "derivative_evaluations": integrator.get_num_derivative_evaluations(),
               "steps": integrator.get_num_steps_taken(), "build_s": build_s}
        # a diagram without continuous state (a discrete plant, a sampled law) takes no evaluation
        row["us_per_evaluation"] = 1e6 * wall / row["derivative_evaluations"] if row["derivative_evaluations"] \
            else None
        walls.append(wall)
        if best is None or wall < best["wall_s"]:
            best = row
    best["median_wall_s"] = float(np.median(walls))
    best["median_real_time_factor"] = scenario.t_final / best["median_wall_s"]
    return best


def station_alone(scenario, repeat, extra=None, station_scenario=None):
    """Drake's floor: the scenario's station alone, its torque_commanded driven by the torque
    the closed loop applied at every integrator step (a C++ TrajectorySource, first-order
    hold), on the same integrator: wall, evaluations and us per evaluation (best of repeat).
    station_scenario: build the station from it instead (e.g. without its Python blocks)."""
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import TrajectorySource
    from pydrake.trajectories import PiecewisePolynomial

    from bounded_force.diagrams.arm_station import make_arm_station

    logs = run(scenario=scenario, keep_step_logs=True)
    t, tau = logs.raw["torque_applied"]
    keep = np.concatenate([[True], np.diff(t) > 1e-12])
    torque = PiecewisePolynomial.FirstOrderHold(t[keep], tau[keep].T)
    best = None
    for _ in range(repeat):
        builder = DiagramBuilder()
        station = builder.AddNamedSystem("station", make_arm_station(station_scenario or scenario))
        source = builder.AddSystem(TrajectorySource(torque))
        builder.Connect(source.get_output_port(), station.GetInputPort("torque_commanded"))
        if extra is not None:
            extra(builder, station)
        diagram = builder.Build()
        simulator = Simulator(diagram)
        ApplySimulatorConfig(scenario.simulator, simulator)
        context = simulator.get_mutable_context()
        plant = station.GetSubsystemByName("plant")
        plant.SetPositions(plant.GetMyMutableContextFromRoot(context), scenario.q0)
        simulator.Initialize()
        start = time.perf_counter()
        simulator.AdvanceTo(scenario.t_final)
        wall = time.perf_counter() - start
        evaluations = simulator.get_integrator().get_num_derivative_evaluations()
        row = {"wall_s": wall, "sim_s": scenario.t_final, "real_time_factor": scenario.t_final / wall,
               "derivative_evaluations": evaluations, "steps": simulator.get_integrator().get_num_steps_taken(),
               "build_s": 0.0, "us_per_evaluation": 1e6 * wall / evaluations if evaluations else None}
        if best is None or wall < best["wall_s"]:
            best = row
    best["median_wall_s"], best["median_real_time_factor"] = best["wall_s"], best["real_time_factor"]
    return best


def python_floor(scenario, repeat):
    """The least a Python controller can cost: station_alone plus a LeafSystem that reads the
    station's measured state once per evaluation (not the force: noise-free, the GSF law
    computes the ideal sensor's itself) and writes a vector (zeros) into a C++ Integrator (so
    that every derivative evaluation calls it): one Python call per evaluation, as the
    built-ins make. Returns station_alone's row for this diagram."""
    from pydrake.systems.framework import LeafSystem
    from pydrake.systems.primitives import Integrator

    class Probe(LeafSystem):
        def __init__(self, n):
            super().__init__()
            self._x = self.DeclareVectorInputPort("state_measured", 2 * n)
            self.DeclareVectorOutputPort("y", n + 7, self._calc, {self._x.ticket()})

        def _calc(self, context, output):
            self._x.Eval(context)
            output.get_mutable_value()[:] = 0.0

    def add_probe(builder, station):
        n = scenario.robot_model().num_joints
        probe = builder.AddSystem(Probe(n))
        sink = builder.AddSystem(Integrator(n + 7))
        builder.Connect(station.GetOutputPort("state_measured"), probe.GetInputPort("state_measured"))
        builder.Connect(probe.get_output_port(), sink.get_input_port())
    return station_alone(scenario, repeat, extra=add_probe)


def cpp_sample_hold_floor(scenario, repeat):
    """Drake's own price of the noise's 2.5 ms samples: station_alone plus a C++
    ZeroOrderHold of the state at the noise block's sample period into a C++ Integrator (no
    Python at all). Returns station_alone's row for this diagram."""
    from pydrake.systems.primitives import Integrator, ZeroOrderHold

    def add_hold(builder, station):
        n = scenario.robot_model().num_joints
        hold = builder.AddSystem(ZeroOrderHold(scenario.noise.sample_period, 2 * n))
        sink = builder.AddSystem(Integrator(2 * n))
        builder.Connect(station.GetOutputPort("state"), hold.get_input_port())
        builder.Connect(hold.get_output_port(), sink.get_input_port())
    return station_alone(scenario, repeat, extra=add_hold)


def evaluation_ladder(scenario, rounds=8, n_calls=4000):
    """One closed-loop derivative evaluation at one fixed context (a contact configuration,
    the cache invalidated before each; best of `rounds` interleaved rounds), in microseconds,
    rung by rung: the station driven by a C++ source; a C++ controller of the LawDiagram's
    shape (a MatrixGain from the measured state to [y, xc_dot], Drake's Demultiplexer and
    Integrator); the LawDiagram itself with a law that writes zeros (one Python call per
    evaluation, its inputs read); the closed loop with the GSF law."""
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import Demultiplexer, Integrator, MatrixGain, TrajectorySource
    from pydrake.trajectories import PiecewisePolynomial

    from bounded_force.diagrams.arm_station import make_arm_station
    from bounded_force.diagrams.controllers import make_controller
    from bounded_force.systems.law_system import LawDiagram, LawSystem

    robot = scenario.robot_model()
    n = robot.num_joints
    s = make_controller(scenario, robot).adaptation.num_params  # the GSF's state size

    def zeros(t, state, force, xc, out):
        out[:] = 0.0

    def build(rung):
        builder = DiagramBuilder()
        station = builder.AddNamedSystem("station", make_arm_station(scenario))
        torque = station.GetInputPort("torque_commanded")
        if rung == "station":
            source = builder.AddSystem(TrajectorySource(PiecewisePolynomial.FirstOrderHold(
                [0.0, scenario.t_final], np.ones((n, 2)))))
            builder.Connect(source.get_output_port(), torque)
        elif rung == "cpp_controller":
            gain = builder.AddSystem(MatrixGain(1e-3 * np.ones((n + s, 2 * n))))
            split = builder.AddSystem(Demultiplexer([n, s]))
            integrator = builder.AddSystem(Integrator(s))
            builder.Connect(station.GetOutputPort("state_measured"), gain.get_input_port())
            builder.Connect(gain.get_output_port(), split.get_input_port())
            builder.Connect(split.get_output_port(1), integrator.get_input_port())
            builder.Connect(split.get_output_port(0), torque)
        else:
            if rung == "python_zero_law":
                controller = LawDiagram(LawSystem(calc=zeros, num_joints=n, output_size=n, xc0=np.zeros(s),
                                                  reads_force=False),
                                        name="zero_law", output_name="torque_commanded", state_name="xc")
            else:
                controller = make_controller(scenario, robot)
            controller = builder.AddSystem(controller)
            builder.Connect(station.GetOutputPort("state_measured"), controller.GetInputPort("state_measured"))
            builder.Connect(station.GetOutputPort("force_measured"), controller.GetInputPort("force_measured"))
            builder.Connect(controller.GetOutputPort("torque_commanded"), torque)
        diagram = builder.Build()
        context = diagram.CreateDefaultContext()
        plant = station.GetSubsystemByName("plant")
        plant_context = plant.GetMyMutableContextFromRoot(context)
        plant.SetPositions(plant_context, scenario.q0)
        plant.SetVelocities(plant_context, 0.1 * np.ones(n))
        return diagram, context, diagram.AllocateTimeDerivatives(), context.get_continuous_state_vector().CopyToVector()

    rungs = ("station", "cpp_controller", "python_zero_law", "gsf")
    built = {rung: build(rung) for rung in rungs}
    best = dict.fromkeys(rungs + ("invalidate",), float("inf"))
    for _ in range(rounds):
        for rung in rungs:
            diagram, context, derivatives, x0 = built[rung]
            start = time.perf_counter()
            for _ in range(n_calls):
                context.SetContinuousState(x0)
                diagram.CalcTimeDerivatives(context, derivatives)
            best[rung] = min(best[rung], (time.perf_counter() - start) / n_calls)
        _, context, _, x0 = built["station"]
        start = time.perf_counter()
        for _ in range(n_calls):
            context.SetContinuousState(x0)
        best["invalidate"] = min(best["invalidate"], (time.perf_counter() - start) / n_calls)
    us = {rung: 1e6 * (best[rung] - best["invalidate"]) for rung in rungs}
    return {"us": us, "over_station": {rung: us[rung] / us["station"] for rung in rungs}}


def print_row(key: str, row: dict) -> None:
    print(f"{key:12s} {row['wall_s']:7.3f} {row['sim_s']:6.2f} {row['real_time_factor']:6.1f} "
          f"{row['derivative_evaluations']:7d} {row['steps']:6d} "
          f"{'-' if row['us_per_evaluation'] is None else format(row['us_per_evaluation'], '.1f'):>8s} "
          f"{row['build_s']:8.3f} {row['median_wall_s']:9.3f} {row['median_real_time_factor']:8.1f}")


def qp_solver_share(scenario, repeat):
    """time_run of the qp baseline with its solve() timed: solves, us per solve and the
    solver's share of the wall time (the run with the least wall)."""
    from bounded_force.systems.qp_controller import TorqueLimitedQpController

    original, spent = TorqueLimitedQpController.solve, [0.0, 0]

    def timed(self, *a):
        start = time.perf_counter()
        try:
            return original(self, *a)
        finally:
            spent[0] += time.perf_counter() - start
            spent[1] += 1
    best = None
    TorqueLimitedQpController.solve = timed
    try:
        for _ in range(repeat):
            spent[:] = [0.0, 0]
            row = time_run(scenario, 1)
            row.update(solves=spent[1], us_per_solve=1e6 * spent[0] / max(spent[1], 1),
                       solver_share=spent[0] / row["wall_s"])
            if best is None or row["wall_s"] < best["wall_s"]:
                best = row
    finally:
        TorqueLimitedQpController.solve = original
    return best


def median_us(fn, invalidate, n=3000):
    samples = []
    for _ in range(n):
        invalidate()
        start = time.perf_counter_ns()
        fn()
        samples.append(time.perf_counter_ns() - start)
    return float(np.median(samples)) / 1e3


def per_evaluation_costs(scenario):
    """Median cost of one output calculation of each Python system, in the loop's context
    at a contact configuration; the cache is invalidated before each call."""
    costs = {}
    for controller_name in builtin_names():
        s = dataclasses.replace(scenario, controller=controller_name)
        loop = build_closed_loop(s)
        context = loop.diagram.CreateDefaultContext()
        plant = loop.plant
        plant_context = plant.GetMyMutableContextFromRoot(context)
        plant.SetPositions(plant_context, s.q0)
        plant.SetVelocities(plant_context, [0.1, -0.2, 0.3])
        controller = loop.controller
        c_context = controller.GetMyMutableContextFromRoot(context)
        xc = c_context.get_continuous_state_vector().CopyToVector()
        port = controller.GetOutputPort("torque_commanded")
        port.Eval(c_context)  # upstream (plant, sensor) computed once, then cached
        invalidate = lambda: c_context.SetContinuousState(xc)  # noqa: E731
        base = median_us(lambda: None, invalidate)
        costs[f"{controller_name}_controller_output_us"] = median_us(lambda: port.Eval(c_context), invalidate) - base
        if controller_name == "gsf":
            sensor = loop.station.GetSubsystemByName("contact_force_sensor")
            s_context = sensor.GetMyContextFromRoot(context)
            q = plant.GetPositions(plant_context)
            sensor_port = sensor.get_output_port()
            inval_plant = lambda: plant.SetPositions(plant_context, q)  # noqa: E731
            scene_graph = loop.station.GetSubsystemByName("scene_graph")
            base = median_us(lambda: scene_graph.get_query_output_port().Eval(
                scene_graph.GetMyContextFromRoot(context)), inval_plant)
            costs["sensor_output_us"] = median_us(lambda: sensor_port.Eval(s_context), inval_plant) - base
    return costs


def agreement(scenario, reference=TIGHT, against=None):
    """Relative difference of every index from a tight-accuracy run."""
    ours = run(scenario=dataclasses.replace(scenario, simulator=against) if against else scenario).indices
    tight = run(scenario=dataclasses.replace(scenario, simulator=reference)).indices
    out = {}
    for key in SCALAR_INDICES:
        if ours[key] is not None:
            out[key] = abs(ours[key] - tight[key]) / abs(tight[key])
    for key in ("commanded_torque_linf", "applied_torque_linf"):
        out[key] = max(abs(a - b) / abs(b) for a, b in zip(ours[key], tight[key]))
    return out


def time_sweep(workers: int) -> dict:
    """The 20-seed GSF white-noise sweep in a fresh folder, wall time from before the
    embedded LocalCluster starts to the written summary."""
    from bounded_force.app.batch.engine import open_client
    from bounded_force.app.commands.sweep import Axis, Study, sweep

    study = Study(set={"noise.kind": "white"}, axes=[Axis(key="noise.seed", start=0, stop=20)])
    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        with open_client(workers=workers, tasks=20) as client:
            started = time.perf_counter() - start
            frame = sweep(study, client=client, out=Path(tmp) / "sweep")
        wall = time.perf_counter() - start
    assert (frame["status"] == "ok").all()
    return {"wall_s": wall, "cluster_start_s": started, "runs": len(frame), "runs_per_s": len(frame) / wall}


def link_costs(scenario, n_ticks: int = 2000) -> dict:
    """The robot link's own costs, in this one process (no transport): the node's tick (Drake's
    status receiver, the controller's input updates and AdvanceTo, the law, Drake's command
    sender) and the robot's step (its station's AdvanceTo, Drake's status sender), median us."""
    from bounded_force.app.link.messages import NodeMessages, RobotMessages, force_message, set_fixed
    from bounded_force.app.link.nodes import PERIOD_S, node_controller, robot_station

    n = scenario.robot_model().num_joints
    rs, nc = robot_station(scenario), node_controller(scenario)
    robot_sim, robot_context, torque_in = rs.simulator, rs.context, rs.torque_in
    measured_port, force_port = rs.ports["state_measured"], rs.ports["force_measured"]
    node_sim, node_context, state_in, force_in, torque_out = (nc.simulator, nc.context, nc.state_in, nc.force_in,
                                                              nc.torque_out)
    robot_messages, node_messages = RobotMessages(n), NodeMessages(n)
    parts = {k: [] for k in ("robot_advance", "robot_status", "node_decode", "node_inputs", "node_advance",
                             "node_law", "node_encode")}
    for k in range(1, n_ticks + 1):
        clock = [time.perf_counter()]
        robot_sim.AdvanceTo(k * PERIOD_S)
        clock.append(time.perf_counter())
        measured = measured_port.Eval(robot_context)
        force_message(k * 1000, force_port.Eval(robot_context))
        data = robot_messages.status(k * 1000, measured[:n], measured[n:], measured[:n], measured[:n])
        clock.append(time.perf_counter())
        stamp, q, v = node_messages.status(data)
        clock.append(time.perf_counter())
        set_fixed(state_in, np.concatenate([q, v]))
        set_fixed(force_in, force_port.Eval(robot_context))
        clock.append(time.perf_counter())
        node_sim.AdvanceTo(stamp * 1e-6)
        clock.append(time.perf_counter())
        u = torque_out.Eval(node_context)
        clock.append(time.perf_counter())
        robot_messages.command(node_messages.command(stamp, u))
        clock.append(time.perf_counter())
        set_fixed(torque_in, rs.link(u, robot_context.get_time()))  # the robot's own step (RobotStation.step)
        for name, a, b in zip(parts, clock, clock[1:]):
            parts[name].append(b - a)
    out = {f"{name}_us": float(np.median(v) * 1e6) for name, v in parts.items()}
    out["node_tick_us"] = sum(out[f"{k}_us"] for k in ("node_decode", "node_inputs", "node_advance", "node_law",
                                                      "node_encode"))
    out["robot_step_us"] = out["robot_advance_us"] + out["robot_status_us"]
    return out


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", default="benchmarks/results.json")
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--skip-tight", action="store_true")
    parser.add_argument("--skip-reproduce", action="store_true")
    parser.add_argument("--skip-sweep", action="store_true")
    parser.add_argument("--skip-link", action="store_true")
    args = parser.parse_args(argv)

    base = load_scenario()
    report = {"drake_import_s": DRAKE_IMPORT_S, "runs": {}, "integrator": {
        "scheme": base.simulator.integration_scheme, "accuracy": base.simulator.accuracy}}
    print(f"Drake + project import: {DRAKE_IMPORT_S:.2f} s")
    print(f"{'run':12s} {'wall s':>7s} {'sim s':>6s} {'RTF':>6s} {'evals':>7s} {'steps':>6s} "
          f"{'us/eval':>8s} {'build s':>8s} {'median s':>9s} {'med RTF':>8s}")
    for key in RUNS:
        row = time_run(run_variant(base, key), args.repeat)
        report["runs"][key] = row
        print_row(key, row)
    # Drake's floor, and the ratios of this one run (issue 28's goals: closed loop <= 2x the
    # station per evaluation, noisy <= 1.2x noise-free per evaluation).
    for key in ("gsf", "gsf_noise"):
        row = station_alone(run_variant(base, key), args.repeat)
        report["runs"][f"station_alone_{key}"] = row
        print_row(f"station {key}"[:12], row)
        row = python_floor(run_variant(base, key), args.repeat)
        report["runs"][f"python_floor_{key}"] = row
        print_row(f"floor {key}"[:12], row)
    row = cpp_sample_hold_floor(run_variant(base, "gsf"), args.repeat)
    report["runs"]["station_alone_cpp_sample_hold"] = row
    print_row("station hold", row)
    ladder = evaluation_ladder(run_variant(base, "gsf"))
    report["evaluation_ladder"] = ladder
    print("one derivative evaluation at a fixed context: " + ", ".join(
        f"{rung} {ladder['us'][rung]:.1f} us ({ladder['over_station'][rung]:.2f}x)" for rung in ladder["us"]))
    # The same run as compiled code (benchmarks/compiled_loop.py): the same model and law,
    # Dormand-Prince 5(4); its final state against Drake's, its dynamics against Drake's.
    compiled = compiled_loop.compiled_run(run_variant(base, "gsf"), args.repeat)
    drake = run(scenario=run_variant(base, "gsf"))
    arm = np.concatenate([drake.q[-1], drake.qdot[-1]])  # q and qdot at t_final
    compiled["final_state_max_difference"] = float(np.max(np.abs(np.asarray(compiled.pop("final_state"))[:arm.size]
                                                                  - arm)))
    compiled["dynamics_max_relative_difference"] = compiled_loop.check_dynamics(base)
    report["compiled_loop"] = compiled
    print(f"compiled loop (same model and law, {compiled['integrator']}): {compiled['wall_s']:.4f} s, "
          f"{compiled['derivative_evaluations']} evaluations, {compiled['us_per_evaluation']:.2f} us each; "
          f"q, qdot at t_final within {compiled['final_state_max_difference']:.1e} of Drake's; M and h within "
          f"{compiled['dynamics_max_relative_difference']:.1e} (relative) of Drake's")
    unequal = load_scenario(Path(__file__).resolve().parent.parent / "scenarios" / "unequal_arm.yaml")
    report["runs"]["gsf_unequal_arm"] = row = time_run(unequal, args.repeat)
    print_row("gsf_unequal", row)
    # the real arms (issue 29): the Panda as shipped (1 kHz link, delay, rate limit, noise) and
    # noise-free continuous, against the paper's arm
    scenarios = Path(__file__).resolve().parent.parent / "scenarios"
    panda = load_scenario(scenarios / "panda_table.yaml")
    report["runs"]["gsf_panda"] = row = time_run(panda, args.repeat)
    print_row("gsf_panda", row)
    report["runs"]["gsf_panda_noise_free"] = row = time_run(load_scenario(
        scenarios / "panda_table.yaml", overrides=["noise.kind=none", "control.sample_period=0",
                                                   "control.delay_samples=0", "actuator_rate_limit=[]"]), args.repeat)
    print_row("gsf_panda_noise_free", row)
    report["runs"]["gsf_ur5e"] = row = time_run(load_scenario(scenarios / "ur5e_incline.yaml"), args.repeat)
    print_row("gsf_ur5e", row)
    # issue 40: the Panda as shipped on a discrete plant at its 1 ms period (Drake's SAP; TAMSI beside
    # it), and with the GSF law sampled at that period too (no continuous controller state)
    for name, extra in (("gsf_panda_sap", []), ("gsf_panda_tamsi", ["plant.discrete_contact_approximation=tamsi"]),
                        ("gsf_panda_sap_sampled_law", ["gsf.sample_period=0.001"])):
        report["runs"][name] = row = time_run(load_scenario(
            scenarios / "panda_table.yaml", overrides=["plant.time_step=0.001", *extra]), args.repeat)
        print_row(name, row)
    # issue 40: the rigid table (hydroelastic tip, links colliding, SAP at 1 ms), as shipped
    report["runs"]["gsf_panda_rigid_table"] = row = time_run(load_scenario(scenarios / "panda_rigid_table.yaml"),
                                                             args.repeat)
    print_row("gsf_panda_rigid_table", row)
    # issue 40: Drake's floor on those plants, the plant and its contact alone (no Python block: no
    # noise, no friction system, no link), driven by the torque the shipped closed loop applied
    no_python = ["noise.kind=none", "joint_friction.kind=none", "control.sample_period=0", "control.delay_samples=0",
                 "actuator_rate_limit=[]"]
    for name, path, extra in (("station_alone_panda_sap", "panda_table.yaml", ["plant.time_step=0.001"]),
                              ("station_alone_panda_tamsi", "panda_table.yaml",
                               ["plant.time_step=0.001", "plant.discrete_contact_approximation=tamsi"]),
                              ("station_alone_rigid_table", "panda_rigid_table.yaml", [])):
        report["runs"][name] = row = station_alone(
            load_scenario(scenarios / path, overrides=extra), args.repeat,
            station_scenario=load_scenario(scenarios / path, overrides=[*extra, *no_python]))
        print_row(name, row)
    runs = report["runs"]
    per_eval = {k: runs[k]["us_per_evaluation"] for k in runs}
    ratios = {
        "closed_loop_over_station_per_evaluation": per_eval["gsf"] / per_eval["station_alone_gsf"],
        "noisy_closed_loop_over_station_per_evaluation": per_eval["gsf_noise"] / per_eval["station_alone_gsf_noise"],
        "noisy_over_noise_free_per_evaluation": per_eval["gsf_noise"] / per_eval["gsf"],
        # the least one Python call per evaluation adds (a controller that reads its inputs, writes zeros)
        "python_floor_over_station_per_evaluation": per_eval["python_floor_gsf"] / per_eval["station_alone_gsf"],
        "closed_loop_over_python_floor_per_evaluation": per_eval["gsf"] / per_eval["python_floor_gsf"],
        # Drake's own price of a 2.5 ms sample-and-hold (C++ only), per evaluation
        "cpp_sample_hold_over_station_per_evaluation": (per_eval["station_alone_cpp_sample_hold"]
                                                        / per_eval["station_alone_gsf"]),
        # at one fixed context: a Python law that writes zeros, and a C++ controller of its shape
        "zero_python_law_over_station_fixed_context": ladder["over_station"]["python_zero_law"],
        "cpp_controller_over_station_fixed_context": ladder["over_station"]["cpp_controller"],
        "closed_loop_over_station_fixed_context": ladder["over_station"]["gsf"],
        "second_arm_over_paper_arm_wall": runs["gsf_unequal_arm"]["wall_s"] / runs["gsf"]["wall_s"],
        # issue 29's goal: a 5 s Panda run at most 3x the paper arm's
        "panda_over_paper_arm_wall": runs["gsf_panda"]["wall_s"] / runs["gsf"]["wall_s"],
        "panda_noise_free_over_paper_arm_wall": runs["gsf_panda_noise_free"]["wall_s"] / runs["gsf"]["wall_s"],
        "ur5e_over_paper_arm_wall": runs["gsf_ur5e"]["wall_s"] / runs["gsf"]["wall_s"],
        # issue 40's goal: the Panda on the discrete plant at most 0.3x the same on the continuous one
        "panda_sap_over_panda_wall": runs["gsf_panda_sap"]["wall_s"] / runs["gsf_panda"]["wall_s"],
        "panda_tamsi_over_panda_wall": runs["gsf_panda_tamsi"]["wall_s"] / runs["gsf_panda"]["wall_s"],
        "panda_sap_sampled_law_over_panda_wall": (runs["gsf_panda_sap_sampled_law"]["wall_s"]
                                                  / runs["gsf_panda"]["wall_s"]),
        # issue 40's goal: the rigid table at most the paper arm's noise-free run per simulated second
        "rigid_table_over_paper_arm_per_simulated_second": ((runs["gsf_panda_rigid_table"]["wall_s"]
                                                             / runs["gsf_panda_rigid_table"]["sim_s"])
                                                            / (runs["gsf"]["wall_s"] / runs["gsf"]["sim_s"])),
        # Drake's floor against those goals: the discrete plant alone, no Python block
        "panda_sap_station_alone_over_panda_wall": (runs["station_alone_panda_sap"]["wall_s"]
                                                    / runs["gsf_panda"]["wall_s"]),
        "panda_tamsi_station_alone_over_panda_wall": (runs["station_alone_panda_tamsi"]["wall_s"]
                                                      / runs["gsf_panda"]["wall_s"]),
        "rigid_table_station_alone_over_paper_arm_per_simulated_second": (
            (runs["station_alone_rigid_table"]["wall_s"] / runs["station_alone_rigid_table"]["sim_s"])
            / (runs["gsf"]["wall_s"] / runs["gsf"]["sim_s"])),
        "paper_gsf_run_over_compiled_loop_wall": runs["gsf"]["wall_s"] / report["compiled_loop"]["wall_s"],
    }
    report["ratios"] = ratios
    for key, value in ratios.items():
        print(f"  {key.replace('_', ' ')}: {value:.2f}x")
    # The comparison's baselines (issue 19) on the same paper scenario, every output logged;
    # noise-free (where no limit is reached) and with white noise; qp also with the tests'
    # T = [20, 60, 15] N m, where its QP is solved (2.7 % of the time), with the solver's share.
    for key in builtins_where(baseline=True):
        for suffix, scenario in (("", dataclasses.replace(base, controller=key)),
                                 ("_noise", run_variant(dataclasses.replace(base, controller=key), "gsf_noise"))):
            row = time_run(dataclasses.replace(scenario, controller=key), args.repeat)
            report["runs"][key + suffix] = row
            print_row(key + suffix, row)
    row = qp_solver_share(dataclasses.replace(base, controller="qp", torque_limits=[20.0, 60.0, 15.0]), args.repeat)
    report["runs"]["qp_tight_limits"] = row
    print_row("qp_tight", row)
    print(f"  qp with T = [20, 60, 15] N m: {row['solves']} QP solves, {row['us_per_solve']:.1f} us each, "
          f"{100 * row['solver_share']:.1f} % of the wall time in daqp")
    if not args.skip_link:
        # the robot link (issue 30): its pieces in one process, then one real-time 3 s link
        report["link"] = link = link_costs(base)
        print("robot link, in one process (median us): " + ", ".join(
            f"{k.replace('_us', '')} {v:.0f}" for k, v in link.items()))
        with tempfile.TemporaryDirectory() as tmp:
            subprocess.run([sys.executable, "-m", "bounded_force.app.cli", "robot-link", "--out", f"{tmp}/link",
                            "--t-final", "3"], check=True, capture_output=True)
            timing = json.loads(Path(tmp, "link", "timing.json").read_text())
        report["link"]["real_time"] = {k: timing[k] for k in (
            "node_ticks", "robot_steps", "held_steps", "median_age_steps", "command_age_steps", "compute",
            "latency_status_to_command", "status_to_node", "command_to_robot", "missed_deadlines")}
        print(f"  robot-link, 3 s in real time: {timing['node_ticks']} of {timing['robot_steps']} statuses answered, "
              f"median command age {timing['median_age_steps']} steps, {timing['held_steps']} held steps; round trip "
              f"p50 {timing['latency_status_to_command']['p50_us']:.0f} us, the node's compute p50 "
              f"{timing['compute']['p50_us']:.0f} us (in one process {link['node_tick_us']:.0f})")
    costs = per_evaluation_costs(base)
    report["per_evaluation"] = costs
    print("median cost of one output calculation: " +
          ", ".join(f"{k.replace('_us', '')} {v:.1f} us" for k, v in costs.items()))
    if not args.skip_tight:
        print("agreement with a tight run (RK5, accuracy 1e-8), max relative difference:")
        report["agreement_with_tight"] = {}
        for key in RUNS:
            a = agreement(run_variant(base, key))
            report["agreement_with_tight"][key] = a
            worst = max(a, key=a.get)
            print(f"  {key:12s} worst {worst} {100 * a[worst]:.3f} %  " +
                  " ".join(f"{k}={100 * v:.3f}%" for k, v in a.items()))
        # The noisy GSF run is sensitive to tiny perturbations over 5 s: two tight runs
        # differ from each other as much as ours differs from either.
        tighter = SimulatorConfig(integration_scheme="runge_kutta5", accuracy=1e-10,
                                  use_error_control=True, max_step_size=0.01)
        a = agreement(run_variant(base, "gsf_noise"), reference=tighter, against=TIGHT)
        report["tight_vs_tighter_gsf_noise"] = a
        worst = max(a, key=a.get)
        print(f"  gsf_noise, RK5 1e-8 vs RK5 1e-10: worst {worst} {100 * a[worst]:.3f} %  " +
              " ".join(f"{k}={100 * v:.3f}%" for k, v in a.items()))
    if not args.skip_reproduce:
        with tempfile.TemporaryDirectory() as tmp:
            start = time.perf_counter()
            subprocess.run([sys.executable, "-m", "bounded_force.app.cli", "reproduce", "--out",
                            str(Path(tmp) / "results")], check=True, capture_output=True)
            report["reproduce_wall_s"] = time.perf_counter() - start
        print(f"whole `bounded-force reproduce` (4 runs + 2 x 19 more noise seeds, figures, HTML, "
              f"fresh process): {report['reproduce_wall_s']:.2f} s")
    if not args.skip_sweep:
        report["sweep"] = {}
        for workers in (1, 2):
            row = time_sweep(workers)
            report["sweep"][f"{workers}_workers"] = row
            print(f"20-seed GSF white-noise sweep (5 s each), {workers} worker(s), cluster start "
                  f"included: {row['wall_s']:.1f} s wall, {row['runs_per_s']:.2f} runs/s "
                  f"(cluster start {row['cluster_start_s']:.1f} s)")
        one, two = report["sweep"]["1_workers"]["wall_s"], report["sweep"]["2_workers"]["wall_s"]
        report["sweep"]["speedup_2_over_1"] = one / two
        print(f"  scaling 1 -> 2 workers: {one / two:.2f}x")
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps(report, indent=2) + "\n")
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
