"""The closed loop of any scenario: plant + plane + force sensor + controller + actuators
+ loggers (+ Meshcat), and `run(*, scenario)` that simulates it and returns the logs."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator
from pydrake.systems.framework import DiagramBuilder, EventStatus, TriggerType
from pydrake.systems.primitives import LogVectorOutput

from bounded_force.errors import SimulationStopped
from bounded_force.signals import Interrupted, pending_signal, signals_held
from bounded_force.diagrams.visualization import add_live_view
from bounded_force.diagrams.step_logs import StepLogFolder
from bounded_force import arm_model
from bounded_force.diagrams.scenario import Scenario
from bounded_force.diagrams.arm_plant import add_arm_and_plane, add_contact_force_sensor, add_contact_spring
from bounded_force.systems.actuator_limit import make_actuator_limit
from bounded_force.systems.gsf_controller import GsfAdaptiveController
from bounded_force.systems.measurement_noise import MeasurementNoise
from bounded_force.systems.ref17_controller import make_ref17_controller


@dataclass
class ClosedLoop:
    diagram: object
    handles: object  # diagrams.arm_plant.ArmPlant
    controller: object
    loggers: dict  # name -> VectorLogSink
    visualizer: object = None
    controller_robot: object = None  # the RobotModel the controller uses
    # derive(chunk) -> the outputs recomputed from the logged states (state-only logging)
    derive: object = None


def build_closed_loop(scenario: Scenario, *, meshcat=None, contact: str = "plant",
                      state_only_logging: bool | None = None) -> ClosedLoop:
    """Builds the scenario's diagram (validated first); with `meshcat`, visualized live.
    contact: "plant" (the plant's point contact) or "spring" (the same force applied by
    ContactSpring, which converts to AutoDiffXd: for linearization).
    state_only_logging: log only what C++ computes at every step (the plant's state and
    phi) and recompute f_e, u, tau and theta_hat afterwards, vectorized (run's derive);
    default: where it can (noise-free, continuous GSF on the paper's arm)."""
    if contact not in ("plant", "spring"):
        raise ValueError(f"contact must be plant or spring, got {contact!r}")
    scenario.validate()
    builder = DiagramBuilder()
    plane = scenario.plane.build()
    # Eq. (2) has one owner: the plant clamps only when actuator_clipping is "plant".
    clip_in_plant = scenario.actuator_mode == "clipped" and scenario.actuator_clipping == "plant"
    handles = add_arm_and_plane(builder, urdf_path=scenario.urdf_path, plane=plane, tool_frame=scenario.tool_frame,
                                plant_contact=contact == "plant",
                                effort_limits=scenario.T if clip_in_plant else "lifted",
                                patch_center=plane.surface_point(scenario.x_d) if meshcat is not None else None)
    plant = handles.plant

    robot = scenario.robot_model()
    # On the paper's arm (and the plant's own contact) x(q) has a closed form: the sensor
    # reads it from the state (no geometry query per call).
    closed_form = contact == "plant" and robot.is_paper_arm and scenario.tool_frame == "tool"
    sensor = add_contact_force_sensor(builder, handles, from_pose=contact == "spring", from_state=closed_form)
    if contact == "spring":
        add_contact_spring(builder, handles, sensor)

    if scenario.controller == "gsf":
        # Noise-free on the paper's arm, the controller computes the ideal sensor's force
        # itself (tested equal); the sensor stays in the diagram for the loggers.
        fused = closed_form and scenario.noise.kind == "none" and scenario.gsf.gravity_parameters in ("auto", "paper")
        controller = GsfAdaptiveController(scenario.gsf, x_d=scenario.x_d, f_d=scenario.f_d, robot=robot,
                                           plane=plane, max_joint_speed=scenario.max_joint_speed,
                                           ideal_force_stiffness=handles.contact_stiffness if fused else None)
    else:
        controller = make_ref17_controller(scenario.ref17, x_d=scenario.x_d, f_d=scenario.f_d, robot=robot,
                                           q_branch=scenario.q0, max_joint_speed=scenario.max_joint_speed)
    builder.AddSystem(controller)
    controller.set_name(f"{scenario.controller}_controller")
    if scenario.noise.kind == "none":  # the ideal, continuous measurement path
        state_measured, force_measured = plant.get_state_output_port(), sensor.get_output_port()
    else:
        noise = builder.AddSystem(MeasurementNoise(scenario.noise))
        noise.set_name("measurement_noise")
        builder.Connect(plant.get_state_output_port(), noise.GetInputPort("state"))
        builder.Connect(sensor.get_output_port(), noise.GetInputPort("contact_force"))
        state_measured = noise.GetOutputPort("state_measured")
        force_measured = noise.GetOutputPort("force_measured")
    builder.Connect(state_measured, controller.GetInputPort("state_measured"))
    builder.Connect(force_measured, controller.GetInputPort("force_measured"))

    torque_commanded = controller.GetOutputPort("torque_commanded")
    if scenario.actuator_mode == "clipped" and not clip_in_plant:
        actuators = builder.AddSystem(make_actuator_limit(scenario.T))
        builder.Connect(torque_commanded, actuators.get_input_port())
        builder.Connect(actuators.get_output_port(), plant.get_actuation_input_port())
    else:
        builder.Connect(torque_commanded, plant.get_actuation_input_port())

    # Loggers record at every integrator step (per-step publish), not on a periodic event:
    # 1 ms events would cut the integrator's steps and cost ~40 % more evaluations.
    # run() resamples the logs onto the log_period grid.
    def log(port, name):
        logger = LogVectorOutput(port, builder, publish_triggers={TriggerType.kPerStep})
        logger.set_name(f"log_{name}")
        return logger

    can_recompute = (scenario.noise.kind == "none" and scenario.controller == "gsf"
                     and controller.fast_path and scenario.gsf.sample_period == 0 and contact == "plant"
                     and scenario.actuator_mode in ("clipped", "ideal"))
    if state_only_logging and not can_recompute:
        raise ValueError("state-only logging needs a noise-free, continuous GSF run on the paper's arm")
    if state_only_logging is None:
        state_only_logging = can_recompute
    if state_only_logging:
        loggers = {"state": log(plant.get_state_output_port(), "state"),
                   "phi": log(controller.GetOutputPort("phi"), "phi")}
        derive = _recompute_outputs(controller, plane, handles.contact_stiffness,
                                    scenario.T if scenario.actuator_mode == "clipped" else None)
        visualizer = _live_view(builder, handles, meshcat, scenario, robot, sensor)
        diagram = builder.Build()
        diagram.set_name(f"closed_loop_{scenario.controller}")
        return ClosedLoop(diagram, handles, controller, loggers, visualizer, robot, derive)
    loggers = {
        "state": log(plant.get_state_output_port(), "state"),
        "contact_force": log(sensor.get_output_port(), "contact_force"),
        "torque_commanded": log(controller.GetOutputPort("torque_commanded"), "torque_commanded"),
        # What the plant applied, in its own account (after any clamping of its own).
        "torque_applied": log(plant.get_net_actuation_output_port(), "torque_applied"),
        "force_measured": log(force_measured, "force_measured"),
    }
    if scenario.noise.kind != "none":  # noise-free, the measured state is the state
        loggers["state_measured"] = log(state_measured, "state_measured")
    if scenario.controller == "gsf":
        loggers["theta_hat"] = log(controller.GetOutputPort("theta_hat"), "theta_hat")
    visualizer = _live_view(builder, handles, meshcat, scenario, robot, sensor)
    diagram = builder.Build()
    diagram.set_name(f"closed_loop_{scenario.controller}")
    return ClosedLoop(diagram, handles, controller, loggers, visualizer, robot)


def _live_view(builder, handles, meshcat, scenario, robot, sensor):
    if meshcat is None:
        return None
    return add_live_view(builder, handles, meshcat, robot=robot, x_d=scenario.x_d, f_d=scenario.f_d,
                         t_final=scenario.t_final, contact_force_port=sensor.get_output_port())


def _recompute_outputs(controller, plane, stiffness: float, torque_limits):
    """What the loggers of f_e (the sensor), u, tau (Eq. 2, or u when ideal) and theta_hat
    would have recorded, from the plant's state and phi at the same steps."""
    def derive(chunk):
        state, phi = chunk["state"][1], chunk["phi"][1]
        q, qdot = state[:, :3], state[:, 3:]
        depth = -(arm_model.forward_kinematics_batch(q) - plane.origin) @ plane.normal  # docs/model.md §2
        f_e = np.where(depth[:, None] > 0, -stiffness * depth[:, None] * plane.normal, 0.0)
        u, theta_hat = controller.compute_batch(q, qdot, f_e, phi)
        tau = u if torque_limits is None else np.clip(u, -torque_limits, torque_limits)  # (2)
        return {"contact_force": f_e, "torque_commanded": u, "torque_applied": tau,
                "force_measured": f_e, "theta_hat": theta_hat}
    return derive


@dataclass
class RunLogs:
    """A run's logs (rows are samples on the log_period grid) and its integrator counts."""

    scenario: Scenario
    t: np.ndarray
    q: np.ndarray
    qdot: np.ndarray
    x: np.ndarray  # the tool point, from the controller's robot model
    f_e: np.ndarray
    u: np.ndarray
    tau: np.ndarray
    theta_hat: np.ndarray | None
    theta_true: np.ndarray | None = None  # the arm's and plane's true parameters (GSF runs)
    f_measured: np.ndarray | None = None
    q_measured: np.ndarray | None = None  # as the controller measured them
    qdot_measured: np.ndarray | None = None
    # name -> (times, samples) at every integrator step; only with keep_step_logs=True.
    raw: dict = field(default_factory=dict)
    # name -> max |sample| per component over every integrator step: {"run": ..., "ts": ...}
    # ("ts": the transient window [0, 1] s).
    step_peaks: dict = field(default_factory=dict)
    sim_s: float = 0.0
    wall_s: float = 0.0
    num_steps: int = 0
    num_derivative_evaluations: int = 0
    final_state: np.ndarray | None = None  # the diagram's continuous state at t_final


# Simulated seconds per AdvanceTo call: the per-step logs are folded onto the log grid
# and cleared after each, so memory does not grow with the steps.
CHUNK_S = 0.1
STEP_WINDOW = 2000  # steps between two checks of the step rate


def _step_rate_monitor(integrator, max_rate: float):
    """A Simulator monitor that stops a run crawling at more than max_rate steps per
    simulated second, measured over every STEP_WINDOW steps (one cheap Python call per
    step, beside the controllers' several per step)."""
    last = {"steps": 0, "t": 0.0}

    def monitor(root_context):
        signum = pending_signal()  # a Ctrl-C held while C++ calls back into Python
        if signum is not None:
            raise Interrupted(signum)
        steps = integrator.get_num_steps_taken()
        if steps - last["steps"] >= STEP_WINDOW:
            t = root_context.get_time()
            rate = (steps - last["steps"]) / max(t - last["t"], 1e-300)
            if rate > max_rate:
                raise SimulationStopped(
                    f"the integrator crawls at {rate:.3g} steps per simulated second, over "
                    f"budget.max_steps_per_second = {max_rate:g} (a loop too stiff to simulate, e.g. a huge "
                    f"gsf.epsilon or gsf.Gamma; raise it with --set budget.max_steps_per_second=N)")
            last["steps"], last["t"] = steps, t
        return EventStatus.Succeeded()
    return monitor


# Drake's messages when error control cannot take a step it accepts.
INTEGRATOR_STALLS = ("smaller than minimum", "minimum step size", "step size below")


def run(*, scenario: Scenario, progress=None, keep_step_logs: bool = False,
        state_only_logging: bool | None = None, live_meshcat=None, realtime_rate: float = 0.0) -> RunLogs:
    """Simulates `scenario` over [0, t_final] and returns its logs (one job: indices are
    bounded_force.metrics', replays diagrams.visualization's).

    `progress(t, t_final)` is called after every chunk of CHUNK_S simulated seconds.
    keep_step_logs keeps every integrator step's samples in RunLogs.raw (memory grows
    with the steps). Raises SimulationStopped on the project's own stop conditions,
    naming the time. live_meshcat: visualize while simulating (its publish events cut the
    integrator's steps, so the numbers differ slightly from a run without it), at
    realtime_rate (0: as fast as possible).
    """
    loop = build_closed_loop(scenario, state_only_logging=state_only_logging, meshcat=live_meshcat)
    simulator = Simulator(loop.diagram)
    ApplySimulatorConfig(scenario.simulator, simulator)
    if realtime_rate:
        simulator.set_target_realtime_rate(realtime_rate)
    context = simulator.get_mutable_context()
    plant = loop.handles.plant
    plant_context = plant.GetMyMutableContextFromRoot(context)
    plant.SetPositions(plant_context, scenario.q0)
    plant.SetVelocities(plant_context, np.asarray(scenario.qdot0, dtype=float))
    integrator = simulator.get_integrator()
    simulator.set_monitor(_step_rate_monitor(integrator, scenario.budget.max_steps_per_second))

    grid = np.arange(0.0, scenario.t_final + 0.5 * scenario.log_period, scenario.log_period)
    grid[-1] = min(grid[-1], scenario.t_final)
    folder = StepLogFolder(loop.loggers, grid, keep_step_logs, derive=loop.derive)
    max_steps = scenario.budget.max_steps
    # The controllers stop a diverging run (|qdot| > max_joint_speed) themselves: a
    # Simulator monitor would cost a Python call per step.
    wall = 0.0
    # Signals are held while the simulator calls back into Python (a handler's exception
    # inside pybind11's argument conversion would become a TypeError); the step monitor
    # raises them between steps.
    with signals_held():
        try:
            simulator.Initialize()
            t, chunk = 0.0, 0
            while t < scenario.t_final:
                chunk += 1
                t = min(chunk * CHUNK_S, scenario.t_final)
                start = time.perf_counter()
                try:
                    simulator.AdvanceTo(t)
                except RuntimeError as err:  # the integrator's own refusals: a run it cannot carry on
                    text = " ".join(str(err).split())
                    if not any(k in text for k in INTEGRATOR_STALLS):
                        raise
                    raise SimulationStopped(f"the integrator stalled: error control asked for a step below its "
                                            f"minimum at simulator.accuracy = {scenario.simulator.accuracy:g} (a loop "
                                            f"too stiff to simulate, e.g. a huge gsf.epsilon or gsf.Gamma)") from None
                wall += time.perf_counter() - start
                folder.fold(context, final=t >= scenario.t_final)
                if integrator.get_num_steps_taken() > max_steps:
                    raise SimulationStopped(
                        f"the integrator took {integrator.get_num_steps_taken()} steps, over "
                        f"budget.max_steps = {max_steps} (raise it with --set budget.max_steps=N)")
                if progress is not None:
                    progress(t, scenario.t_final)
        except SimulationStopped as err:
            raise SimulationStopped(f"simulation of {scenario.run_key} stopped near t = "
                                    f"{context.get_time():.4f} s: {err}") from None

    logs = folder.out
    t = grid
    q, qdot = logs["state"][:, :3], logs["state"][:, 3:]
    robot = loop.controller_robot
    x = np.array([robot.position(qi) for qi in q])
    f_e = logs["contact_force"]
    u, tau = logs["torque_commanded"], logs["torque_applied"]
    theta_hat = logs.get("theta_hat")
    f_measured = logs["force_measured"]
    n = q.shape[1]
    measured = logs.get("state_measured")
    q_measured, qdot_measured = (q, qdot) if measured is None else (measured[:, :n], measured[:, n:])
    return RunLogs(scenario=scenario, t=t, q=q, qdot=qdot, x=x, f_e=f_e, u=u, tau=tau,
                   theta_hat=theta_hat, f_measured=f_measured, q_measured=q_measured,
                   qdot_measured=qdot_measured,
                   theta_true=loop.controller.true_parameters() if theta_hat is not None else None,
                   raw=folder.step_logs(), step_peaks=folder.peaks, sim_s=float(context.get_time()),
                   wall_s=wall, num_steps=integrator.get_num_steps_taken(),
                   num_derivative_evaluations=integrator.get_num_derivative_evaluations(),
                   final_state=context.get_continuous_state_vector().CopyToVector())
