"""The closed loop of any scenario: plant + plane + force sensor + controller + actuators
+ loggers (+ Meshcat), and `run(*, scenario)` that simulates it and returns the logs."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator
from pydrake.systems.framework import DiagramBuilder, TriggerType
from pydrake.systems.primitives import LogVectorOutput

from bounded_force.errors import SimulationStopped
from bounded_force.metrics import TS, table2_indices
from bounded_force.diagrams.scenario import Scenario
from bounded_force.diagrams.arm_plant import add_arm_and_plane, add_contact_force_sensor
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


def build_closed_loop(scenario: Scenario, *, meshcat=None) -> ClosedLoop:
    """Builds the scenario's diagram (validated first); with `meshcat`, visualized live."""
    scenario.validate()
    builder = DiagramBuilder()
    plane = scenario.plane.build()
    # Eq. (2) has one owner: the plant clamps only when actuator_clipping is "plant".
    clip_in_plant = scenario.actuator_mode == "clipped" and scenario.actuator_clipping == "plant"
    handles = add_arm_and_plane(builder, urdf_path=scenario.urdf_path, plane=plane,
                                effort_limits=scenario.T if clip_in_plant else "lifted")
    plant = handles.plant

    sensor = add_contact_force_sensor(builder, handles)

    robot = scenario.robot_model()
    if scenario.controller == "gsf":
        controller = GsfAdaptiveController(scenario.gsf, x_d=scenario.x_d, f_d=scenario.f_d, robot=robot,
                                           plane=plane, max_joint_speed=scenario.max_joint_speed)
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
    def log(port):
        return LogVectorOutput(port, builder, publish_triggers={TriggerType.kPerStep})

    loggers = {
        "state": log(plant.get_state_output_port()),
        "contact_force": log(sensor.get_output_port()),
        "torque_commanded": log(controller.GetOutputPort("torque_commanded")),
        # What the plant applied, in its own account (after any clamping of its own).
        "torque_applied": log(plant.get_net_actuation_output_port()),
        "force_measured": log(force_measured),
    }
    if scenario.controller == "gsf":
        loggers["theta_hat"] = log(controller.GetOutputPort("theta_hat"))
    visualizer = None
    if meshcat is not None:
        from bounded_force.diagrams.visualization import add_meshcat

        visualizer, _ = add_meshcat(builder, handles, meshcat)
    diagram = builder.Build()
    diagram.set_name(f"closed_loop_{scenario.controller}")
    return ClosedLoop(diagram, handles, controller, loggers, visualizer, robot)


@dataclass
class Result:
    """A run's logs (rows are samples on the log_period grid) and its Table 2 indices."""

    scenario: Scenario
    t: np.ndarray
    q: np.ndarray
    qdot: np.ndarray
    x: np.ndarray
    f_e: np.ndarray
    u: np.ndarray
    tau: np.ndarray
    theta_hat: np.ndarray | None
    theta_true: np.ndarray | None = None  # the arm's and plane's true parameters (GSF runs)
    f_measured: np.ndarray | None = None
    # name -> (times, samples) at every integrator step; only with keep_step_logs=True.
    raw: dict = field(default_factory=dict)
    # name -> max |sample| per component over every integrator step: {"run": ..., "ts": ...}
    # ("ts": the transient window [0, 1] s).
    step_peaks: dict = field(default_factory=dict)
    indices: dict = field(default_factory=dict)
    sim_s: float = 0.0
    wall_s: float = 0.0
    num_steps: int = 0
    num_derivative_evaluations: int = 0


# Simulated seconds per AdvanceTo call: the per-step logs are folded onto the log grid
# and cleared after each, so memory does not grow with the steps.
CHUNK_S = 0.1


def resample(t, t_raw, samples):
    """Linear interpolation of step samples (rows) onto the times t."""
    return np.column_stack([np.interp(t, t_raw, column) for column in samples.T])


class _StepLogFolder:
    """Folds per-step logs, chunk by chunk, onto the log grid and into running peaks."""

    def __init__(self, loggers: dict, grid: np.ndarray, keep: bool):
        self.loggers, self.grid, self.keep = loggers, grid, keep
        self.filled = 0  # grid points done
        self.carry = {}  # name -> (t, sample) of the previous chunk's last step
        self.out = {name: None for name in loggers}
        self.peaks = {name: {"run": None, "ts": None} for name in loggers}
        self.kept = {name: [] for name in loggers}

    def fold(self, context, final: bool = False):
        upto = None
        for name, logger in self.loggers.items():
            log = logger.FindMutableLog(context)
            times, data = log.sample_times().copy(), log.data().T.copy()
            log.Clear()
            if times.size == 0:
                continue
            if self.keep:
                self.kept[name].append((times, data))
            self._peak(name, times, data)
            if name in self.carry:
                t_prev, d_prev = self.carry[name]
                times, data = np.concatenate([[t_prev], times]), np.vstack([d_prev, data])
            self.carry[name] = (times[-1], data[-1])
            if self.out[name] is None:
                self.out[name] = np.empty((len(self.grid), data.shape[1]))
            stop = len(self.grid) if final else int(np.searchsorted(self.grid, times[-1], side="right"))
            self.out[name][self.filled:stop] = resample(self.grid[self.filled:stop], times, data)
            upto = stop
        if upto is not None:
            self.filled = upto

    def _peak(self, name, times, data):
        def merge(old, new):
            return new if old is None else np.maximum(old, new)
        peaks = self.peaks[name]
        peaks["run"] = merge(peaks["run"], np.abs(data).max(axis=0))
        transient = times <= TS[1]
        if transient.any():
            peaks["ts"] = merge(peaks["ts"], np.abs(data[transient]).max(axis=0))

    def step_logs(self) -> dict:
        return {name: (np.concatenate([t for t, _ in pieces]), np.vstack([d for _, d in pieces]))
                for name, pieces in self.kept.items() if pieces}


def run(*, scenario: Scenario, meshcat=None, html: str | Path | None = None,
        progress=None, keep_step_logs: bool = False) -> Result:
    """Simulates `scenario` over [0, t_final] and returns its logs and indices.

    With `meshcat`, the logged run is replayed into it as an animation (the simulation
    itself has no visualizer, so the numbers do not depend on it); with `html` too, the
    recording is written there as a self-contained page. `progress(t, t_final)` is called
    after every chunk of CHUNK_S simulated seconds. keep_step_logs keeps every integrator
    step's samples in Result.raw (memory grows with the steps).
    Raises SimulationStopped on the project's own stop conditions, naming the time.
    """
    loop = build_closed_loop(scenario)
    simulator = Simulator(loop.diagram)
    ApplySimulatorConfig(scenario.simulator, simulator)
    context = simulator.get_mutable_context()
    plant = loop.handles.plant
    plant_context = plant.GetMyMutableContextFromRoot(context)
    plant.SetPositions(plant_context, scenario.q0)
    plant.SetVelocities(plant_context, np.asarray(scenario.qdot0, dtype=float))
    integrator = simulator.get_integrator()

    grid = np.arange(0.0, scenario.t_final + 0.5 * scenario.log_period, scenario.log_period)
    grid[-1] = min(grid[-1], scenario.t_final)
    folder = _StepLogFolder(loop.loggers, grid, keep_step_logs)
    max_steps = scenario.budget.max_steps
    # The controllers stop a diverging run (|qdot| > max_joint_speed) themselves: a
    # Simulator monitor would cost a Python call per step.
    wall = 0.0
    try:
        simulator.Initialize()
        t, chunk = 0.0, 0
        while t < scenario.t_final:
            chunk += 1
            t = min(chunk * CHUNK_S, scenario.t_final)
            start = time.perf_counter()
            simulator.AdvanceTo(t)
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
    indices = table2_indices(t, x, scenario.x_d, f_e, scenario.f_d, u, tau,
                             loop.handles.plane.normal, scenario.t_final)
    # Peaks from every integrator step, not only the resampled grid.
    peaks = folder.peaks
    indices["commanded_torque_linf"] = peaks["torque_commanded"]["run"].tolist()
    indices["applied_torque_linf"] = peaks["torque_applied"]["run"].tolist()
    if theta_hat is not None:
        indices["final_theta_hat"] = theta_hat[-1].tolist()
    indices["sim_s"] = float(context.get_time())
    indices["wall_s"] = wall
    if meshcat is not None:
        from bounded_force.diagrams.visualization import replay

        replay(meshcat, t, q, qdot, urdf_path=scenario.urdf_path,
               plane=loop.handles.plane, html=html)
    return Result(scenario=scenario, t=t, q=q, qdot=qdot, x=x, f_e=f_e, u=u, tau=tau,
                  theta_hat=theta_hat, f_measured=f_measured, indices=indices,
                  theta_true=loop.controller.true_parameters() if theta_hat is not None else None,
                  raw=folder.step_logs(), step_peaks=peaks, sim_s=float(context.get_time()),
                  wall_s=wall, num_steps=integrator.get_num_steps_taken(),
                  num_derivative_evaluations=integrator.get_num_derivative_evaluations())
