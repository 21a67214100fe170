"""The closed loop of any scenario: the arm station and the scenario's controller,
connected by port name, with loggers (+ Meshcat), and `run(*, scenario)` that simulates
it and returns the logs."""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator
from pydrake.systems.framework import DiagramBuilder, EventStatus, TriggerType
from pydrake.systems.primitives import LogVectorOutput

from bounded_force.errors import InputError, SimulationStopped, UserCodeError
from bounded_force.wall_budget import wall_budget
from bounded_force.signals import Interrupted, pending_signal, signals_held
from bounded_force.user_code import exit_guarded
from bounded_force.diagrams.step_logs import StepLogFolder
from bounded_force.diagrams.visualization import collect_garbage_here
from bounded_force import arm_model
from bounded_force.diagrams.arm_station import make_arm_station, station_plant
from bounded_force.diagrams.controllers import controller_raised, file_slug, make_controller
from bounded_force import reflexes
from bounded_force.diagrams.scenario import Scenario


@dataclass
class ClosedLoop:
    diagram: object
    station: object  # diagrams.arm_station.make_arm_station's Diagram
    plant: object  # the station's MultibodyPlant
    controller: object
    loggers: dict  # name -> VectorLogSink
    controller_robot: object = None  # the RobotModel the controller uses
    # derive(chunk) -> the outputs recomputed from the logged states (state-only logging)
    derive: object = None


# Logged beside the station's truth when a controller has an output of this name.
ESTIMATES_PORT = "theta_hat"
# A controller's optional input: the F/T sensor's [f; t] in its frame (systems/ft_sensor.py)
WRENCH_PORT = "wrench_measured"


def build_closed_loop(scenario: Scenario, *, meshcat=None, contact: str = "plant",
                      state_only_logging: bool | None = None) -> ClosedLoop:
    """The scenario's arm station and controller, connected by port name, with loggers;
    with `meshcat`, visualized live. contact: see make_arm_station.
    state_only_logging: log only what C++ holds at every step (the plant's state and applied
    torque, the controller's state, the measured signals where they are state) and recompute
    f_e, u and theta_hat afterwards, vectorized (run's derive): where the controller offers
    it (the continuous GSF law at a fixed target) on the ideal contact, with or without the
    noise block, the force filter and the digital link; default: where it can. (A baseline
    gains nothing: its output logged at a step's end is cached for the next step's first
    stage, and its recompute would be a Python call per sample.)"""
    scenario.validate()
    builder = DiagramBuilder()
    station = builder.AddNamedSystem("station", make_arm_station(scenario, meshcat, contact=contact))
    robot = scenario.robot_model()
    controller = builder.AddNamedSystem("controller", make_controller(scenario, robot))
    builder.Connect(station.GetOutputPort("state_measured"), controller.GetInputPort("state_measured"))
    builder.Connect(station.GetOutputPort("force_measured"), controller.GetInputPort("force_measured"))
    builder.Connect(controller.GetOutputPort("torque_commanded"), station.GetInputPort("torque_commanded"))
    if controller.HasInputPort(WRENCH_PORT):  # a controller that wants the moments too: the F/T sensor's
        if not station.HasOutputPort(WRENCH_PORT):
            raise InputError(f"controller {scenario.controller!r} reads {WRENCH_PORT}: the scenario needs its F/T "
                             f"sensor, ft_sensor.kind = flange")
        builder.Connect(station.GetOutputPort(WRENCH_PORT), controller.GetInputPort(WRENCH_PORT))

    # Loggers record at every integrator step (per-step publish), not on a periodic event:
    # 1 ms events would cut the integrator's steps and cost ~40 % more evaluations.
    # run() resamples the logs onto the log_period grid.
    def log(port, name):
        logger = LogVectorOutput(port, builder, publish_triggers={TriggerType.kPerStep})
        logger.set_name(f"log_{name}")
        return logger

    # The truth (f_e from the state) and the controller's output are recomputable after the
    # run where the plant's contact is the ideal spring on the controller's own x(q) and the
    # controller is the continuous law (whatever the link after it); the measured signals and
    # the applied torque are logged from C++ (state ports, the plant's net actuation).
    can_recompute = (contact == "plant" and scenario.plane.ideal and not scenario.plant_model.urdf
                     and not scenario.plant.discrete
                     and scenario.tool_frame_is_contact_point and getattr(controller, "batchable", False))
    if state_only_logging and not can_recompute:
        raise ValueError("state-only logging needs a continuous GSF run at a fixed target on the ideal contact")
    if state_only_logging is None:
        state_only_logging = can_recompute
    plant = station_plant(station)
    measured_logged = {"force_measured": not scenario.measures_ideal_force,
                       "state_measured": scenario.noise.kind != "none"}  # noise-free, it is the state
    if state_only_logging:
        loggers = {"state": log(station.GetOutputPort("state"), "state"),
                   "phi": log(controller.GetOutputPort("phi"), "phi")}
        # What the plant applied: Eq. (2) of u where nothing lies between (recomputed: the net
        # actuation port costs about 10 % of a noise-free run), else its own account.
        direct = scenario.control.sample_period == 0 and scenario.actuator_mode in ("clipped", "ideal")
        if not direct:
            loggers["torque_applied"] = log(station.GetOutputPort("torque_applied"), "torque_applied")
        for name in (k for k, logged in measured_logged.items() if logged):
            loggers[name] = log(station.GetOutputPort(name), name)
        derive = _recompute_outputs(controller, robot, scenario.plane.build(),
                                    scenario.T if scenario.actuator_mode == "clipped" else None)
    else:
        derive = None
        loggers = {
            "state": log(station.GetOutputPort("state"), "state"),
            "contact_force": log(station.GetOutputPort("contact_force"), "contact_force"),
            "torque_commanded": log(controller.GetOutputPort("torque_commanded"), "torque_commanded"),
            # What the plant applied, in its own account (its net actuation).
            "torque_applied": log(station.GetOutputPort("torque_applied"), "torque_applied"),
            "force_measured": log(station.GetOutputPort("force_measured"), "force_measured"),
        }
        if measured_logged["state_measured"]:
            loggers["state_measured"] = log(station.GetOutputPort("state_measured"), "state_measured")
        if controller.HasOutputPort(ESTIMATES_PORT):
            loggers["theta_hat"] = log(controller.GetOutputPort(ESTIMATES_PORT), "theta_hat")
    diagram = builder.Build()
    diagram.set_name(f"closed_loop_{file_slug(scenario.controller)}")
    return ClosedLoop(diagram, station, plant, controller, loggers, robot, derive)


def _recompute_outputs(controller, robot, plane, torque_limits):
    """What the loggers of f_e (the sensor), u, theta_hat and, where not logged, tau (Eq. 2
    with torque_limits, or u where None) would have recorded, from the plant's state, phi and
    (where logged) the measured signals at the same steps."""
    n = robot.num_joints

    def derive(chunk):
        state, phi = chunk["state"][1], chunk["phi"][1]
        q = state[:, :n]
        x = tool_positions(robot, q)
        depth = np.maximum(-(x - plane.origin) @ plane.normal, 0.0)
        f_e = -plane.stiffness * depth[:, None] * plane.normal  # docs/model.md §2
        measured = chunk["state_measured"][1] if "state_measured" in chunk else state
        f_m = chunk["force_measured"][1] if "force_measured" in chunk else f_e
        u, theta_hat = controller.compute_batch(measured[:, :n], measured[:, n:], f_m, phi)
        derived = {"contact_force": f_e, "torque_commanded": u, "theta_hat": theta_hat}
        if "torque_applied" not in chunk:
            derived["torque_applied"] = u if torque_limits is None else np.clip(u, -torque_limits, torque_limits)  # (2)
        if "force_measured" not in chunk:
            derived["force_measured"] = f_e
        return derived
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
    # the digital link's account of the torque rates (TorqueSampler.rates; None: no link)
    link_rates: dict | None = None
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


def simulate(*, scenario: Scenario, progress=None, keep_step_logs: bool = False,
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
    try:
        return _simulate(scenario, progress, keep_step_logs, state_only_logging, live_meshcat, realtime_rate)
    finally:
        if live_meshcat is not None:
            collect_garbage_here()


def _simulate(scenario, progress, keep_step_logs, state_only_logging, live_meshcat, realtime_rate) -> RunLogs:
    loop = build_closed_loop(scenario, state_only_logging=state_only_logging, meshcat=live_meshcat)
    simulator = Simulator(loop.diagram)
    ApplySimulatorConfig(scenario.simulator, simulator)
    if realtime_rate:
        simulator.set_target_realtime_rate(realtime_rate)
    context = simulator.get_mutable_context()
    plant = loop.plant
    plant_context = plant.GetMyMutableContextFromRoot(context)
    plant.SetPositions(plant_context, scenario.q0)
    plant.SetVelocities(plant_context, scenario.qdot_initial)
    integrator = simulator.get_integrator()
    simulator.set_monitor(_step_rate_monitor(integrator, scenario.budget.max_steps_per_second))

    grid = np.arange(0.0, scenario.t_final + 0.5 * scenario.log_period, scenario.log_period)
    grid[-1] = min(grid[-1], scenario.t_final)
    folder = StepLogFolder(loop.loggers, grid, keep_step_logs, derive=loop.derive)
    max_steps = scenario.budget.max_steps
    # A diverging run stops whatever its controller: the plant's joint speeds, their peaks over
    # every step of each chunk, against scenario.divergence_speeds (the built-in controllers
    # stop at max_joint_speed themselves, at once; a Simulator monitor would cost a Python call
    # per step).
    speeds, robot_n = scenario.divergence_speeds, loop.controller_robot.num_joints
    wall = 0.0
    # Signals are held while the simulator calls back into Python (a handler's exception
    # inside pybind11's argument conversion would become a TypeError); the step monitor
    # raises them between steps. The wall budget stops a run whatever it does.
    wall_limit = scenario.budget.max_wall_s
    if wall_limit and realtime_rate:
        wall_limit += scenario.t_final / realtime_rate
    with signals_held(), wall_budget(wall_limit) as deadline, exit_guarded():
        try:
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
                    _stop_if_diverged(folder, speeds, robot_n)
                    if scenario.reflexes.stop:
                        _stop_at_reflex(scenario, loop, folder, context)
                    if scenario.budget.stop_at_torque_limit:
                        _stop_at_torque_limit(folder, np.asarray(scenario.T, dtype=float), t)
                    if integrator.get_num_steps_taken() > max_steps:
                        raise SimulationStopped(
                            f"the integrator took {integrator.get_num_steps_taken()} steps, over "
                            f"budget.max_steps = {max_steps} (raise it with --set budget.max_steps=N)")
                    if progress is not None:
                        progress(t, scenario.t_final)
            except (SimulationStopped, Interrupted):  # sorted below: ours, the user's, or a bug
                raise
            except BaseException as err:
                raise _stopped_by(err, scenario, deadline, wall_limit) from None
        except SimulationStopped as err:
            at = getattr(err, "t", None)
            said = type(err)(f"simulation of {scenario.run_label} stopped "
                             + (f"at t = {at:.4f} s" if at is not None else f"near t = {context.get_time():.4f} s")
                             + f": {err}", *_original(err))
            said.__dict__.update(err.__dict__)  # what the stop measured (t, peak_u_over_T)
            raise said from None

    logs = folder.out
    t = grid
    robot = loop.controller_robot
    n = robot.num_joints
    q, qdot = logs["state"][:, :n], logs["state"][:, n:]
    x = tool_positions(robot, q)
    f_e = logs["contact_force"]
    u, tau = logs["torque_commanded"], logs["torque_applied"]
    theta_hat = logs.get("theta_hat")
    f_measured = logs["force_measured"]
    measured = logs.get("state_measured")
    q_measured, qdot_measured = (q, qdot) if measured is None else (measured[:, :n], measured[:, n:])
    return RunLogs(scenario=scenario, t=t, q=q, qdot=qdot, x=x, f_e=f_e, u=u, tau=tau,
                   theta_hat=theta_hat, link_rates=_link_rates(loop.station, context), f_measured=f_measured,
                   q_measured=q_measured,
                   qdot_measured=qdot_measured,
                   theta_true=_true_parameters(loop.controller) if theta_hat is not None else None,
                   raw=folder.step_logs(), step_peaks=folder.peaks, sim_s=float(context.get_time()),
                   wall_s=wall, num_steps=integrator.get_num_steps_taken(),
                   num_derivative_evaluations=integrator.get_num_derivative_evaluations(),
                   final_state=context.get_continuous_state_vector().CopyToVector())


def _stop_if_diverged(folder, speeds: np.ndarray, n: int) -> None:
    """SimulationStopped (with t, on the log grid) once a joint's speed, over every step so far,
    has passed its divergence speed (scenario.divergence_speeds)."""
    peak = folder.peaks.get("state", {}).get("run")
    if peak is None or np.all(peak[n:2 * n] <= speeds):
        return
    j = int(np.argmax(peak[n:2 * n] / speeds))
    logged = folder.out["state"][:folder.filled, n + j]
    over = np.flatnonzero(np.abs(logged) > speeds[j])
    t = float(folder.grid[over[0]]) if over.size else float(folder.grid[max(folder.filled - 1, 0)])
    stop = SimulationStopped(f"diverged: the joint {j + 1} speed reached {peak[n + j]:.4g} rad/s, over "
                             f"{speeds[j]:.4g} rad/s (divergence_speed_factor x its URDF velocity limit, or "
                             f"max_joint_speed)")
    stop.t = t
    raise stop


def _stop_at_reflex(scenario, loop, folder, context) -> None:
    """reflexes.stop: SimulationStopped (with t) at the first reflex fired so far, as the robot
    would have stopped there (bounded_force/reflexes.py)."""
    n, k = loop.controller_robot.num_joints, folder.filled
    start = getattr(folder, "reflexes_checked", 0)  # the samples of earlier chunks were checked then
    folder.reflexes_checked = k
    state = folder.out["state"][start:k]
    force = folder.out["contact_force"][start:k] if "contact_force" in folder.out else np.zeros((k - start, 3))
    events = reflexes.on_record(scenario.reflexes, loop.controller_robot, folder.grid[start:k], state[:, :n],
                                state[:, n:], force)
    rates = _link_rates(loop.station, context)
    if rates is not None and rates["reflex_time"] is not None:
        events["torque_discontinuity"] = reflexes.torque_rate_event(rates["reflex_time"],
                                                                    scenario.reflex_torque_rate)
    if events:
        name, (t, what) = min(events.items(), key=lambda item: item[1][0])
        stop = SimulationStopped(f"the robot's {name.replace('_', ' ')} reflex stopped it ({what}; reflexes.stop)")
        stop.t = t
        raise stop


def _stop_at_torque_limit(folder, T: np.ndarray, t: float) -> None:
    """budget.stop_at_torque_limit: SimulationStopped (with t and peak_u_over_T) once the
    commanded max |u_i| / T_i over every step so far has reached 1."""
    peak = folder.peaks.get("torque_commanded", {}).get("run")
    if peak is None:
        return
    ratio = np.asarray(peak, dtype=float) / T
    j = int(np.argmax(ratio))
    if ratio[j] >= 1.0:
        stop = SimulationStopped(f"the commanded |u_{j + 1}| reached {ratio[j]:.3f} T_{j + 1} "
                                 f"(budget.stop_at_torque_limit)")
        stop.t, stop.peak_u_over_T = float(t), float(ratio.max())
        raise stop


def _link_rates(station, root_context) -> dict | None:
    """The torque sampler's rates and reflex at the end of the run (None: no digital link)."""
    if not station.HasSubsystemNamed("torque_sampler"):
        return None
    sampler = station.GetSubsystemByName("torque_sampler")
    return sampler.rates(sampler.GetMyContextFromRoot(root_context))


def tool_positions(robot, q) -> np.ndarray:
    """The tool point at every row of q (N x 3): the paper's closed form, or the arm's chain."""
    if robot.is_paper_arm:
        return arm_model.forward_kinematics_batch(q)
    from bounded_force.chain_model import chain_model  # numba: only where needed

    return chain_model(robot).positions(q)


def _original(err) -> tuple:
    return (err.original,) if isinstance(err, UserCodeError) else ()


def _stopped_by(err: BaseException, scenario: Scenario, deadline, wall_limit: float) -> BaseException:
    """What an exception out of the simulator means: the wall budget, a non-finite command,
    an integrator that stalls, a user's controller that raised (its file and line); a
    built-in's own exception is a bug and stays itself."""
    text = " ".join(str(err).split())
    name = scenario.controller
    if deadline.expired:
        return SimulationStopped(f"the run took over budget.max_wall_s = {wall_limit:g} s of wall time (a controller "
                                 f"that blocks or loops in its calc?); raise it with --set budget.max_wall_s=S")
    if isinstance(err, RuntimeError) and "Detected NaN in the actuation" in text:
        return SimulationStopped(f"controller {name!r} commanded a non-finite torque (NaN)")
    if isinstance(err, RuntimeError) and any(k in text for k in INTEGRATOR_STALLS):
        return SimulationStopped(f"the integrator stalled: error control asked for a step below its minimum at "
                                 f"simulator.accuracy = {scenario.simulator.accuracy:g} (a loop too stiff to "
                                 f"simulate, e.g. a huge gsf.epsilon or gsf.Gamma)")
    return controller_raised(err, name) or err


def _true_parameters(controller):
    """What the estimates estimate, where the controller says (true_parameters())."""
    method = getattr(controller, "true_parameters", None)
    return None if method is None else np.asarray(method(), dtype=float)
