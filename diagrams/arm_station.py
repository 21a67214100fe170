"""The arm station: everything of a run but the controller, as one Diagram with named ports
(in the manner of Drake's hardware_sim and the manipulation course's MakeHardwareStation).

    inputs:  torque_commanded (n)
    outputs: state_measured (2n: q then qdot, as measured), force_measured (3: the force of
             the robot on the surface, world frame, as measured), and the truth: state (2n),
             contact_force (3, robot on surface) and torque_applied (n, the plant's net
             actuation: what it applied); with ft_sensor.kind flange, wrench_measured (6: the
             F/T sensor's [f; t] in its frame)

It holds the plant with the arm and the compliant plane, the digital link (sampling, delay,
rate limit: control.*, actuator_rate_limit), Eq. (2)'s actuators, the ideal force sensor and
the measurement noise. A controller is added outside and connected by
port name (diagrams.closed_loop).
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.controllers import InverseDynamics
from pydrake.systems.primitives import Adder, ConstantVectorSource, FirstOrderLowPassFilter, ZeroOrderHold

from bounded_force.diagrams.arm_plant import (TableContact, add_arm_and_plane, add_contact_force_sensor,
                                              add_contact_spring)
from bounded_force.diagrams.visualization import add_live_view
from bounded_force.systems.actuator_limit import make_actuator_limit
from bounded_force.arm_model import GRAVITY
from bounded_force.errors import InputError
from bounded_force.settings import short
from bounded_force.systems.contact_results_sensor import ContactResultsSensor
from bounded_force.systems.ft_sensor import FlangeWrenchSensor
from bounded_force.systems.joint_friction import make_joint_friction
from bounded_force.systems.joint_torque_estimate import JointTorqueForceEstimate
from bounded_force.systems.measurement_noise import MeasurementNoise
from bounded_force.systems.torque_sampler import TorqueSampler

CONTACTS = ("plant", "spring")
INPUTS = ("torque_commanded",)
OUTPUTS = ("state_measured", "force_measured", "state", "contact_force", "torque_applied")


def make_arm_station(scenario, meshcat=None, *, contact: str = "plant") -> Diagram:
    """The station of `scenario` (validated by its loader). With `meshcat`, the run is drawn
    live. contact: "plant" (the plant's point contact) or "spring" (the same force applied
    by ContactSpring, which converts to AutoDiffXd: for linearization, noise-free only).

    Subsystems by name: plant, scene_graph, contact_force_sensor, and where present
    torque_sampler, actuator_limit, measurement_noise, force_filter, contact_spring, joint_friction,
    robot_gravity and robot_gravity_sum."""
    if contact not in CONTACTS:
        raise ValueError(f"contact must be one of {', '.join(CONTACTS)}, got {contact!r}")
    builder = DiagramBuilder()
    plane = scenario.plane.build()
    # Eq. (2) has one owner, the actuator_limit block; the plant's own effort limits are lifted.
    config = scenario.plane
    discrete = scenario.plant.discrete
    if contact == "spring" and discrete:
        raise ValueError("the spring contact (linearization) is on the continuous plant only: plant.time_step = 0")
    if contact == "spring" and not config.ideal:
        raise ValueError("the spring contact (linearization) is frictionless and undamped only: "
                         "plane.friction and plane.dissipation must be 0")
    model = scenario.plant_model  # the plant's, never the controller's
    handles = add_arm_and_plane(builder, urdf_path=scenario.plant_urdf_path, plane=plane,
                                tool_frame=scenario.tool_frame,
                                payload_mass=model.payload_mass,
                                link_mass_scale=model.link_mass_scale or None,
                                plant_contact=contact == "plant", effort_limits="lifted",
                                patch_center=plane.surface_point(scenario.x_d) if meshcat is not None else None,
                                dissipation=config.dissipation, friction=config.friction,
                                stiction_tolerance=None if config.ideal else config.stiction_tolerance,
                                time_step=scenario.plant.time_step,
                                discrete_contact_approximation=scenario.plant.discrete_contact_approximation,
                                relaxation_time=config.relaxation_time,
                                table=TableContact(geometry=config.geometry, box_size=tuple(config.box_size),
                                                   contact_model=config.contact_model, tip_modulus=config.tip_modulus,
                                                   tip_resolution_hint=config.tip_resolution_hint,
                                                   links_collide=config.links_collide))
    plant = handles.plant
    robot = scenario.robot_model()
    friction = scenario.joint_friction.law(robot.num_joints)
    if friction is not None:  # the drive's friction, against the motion (the URDF's damping is the plant's own)
        joints = builder.AddNamedSystem("joint_friction", make_joint_friction(friction, robot.num_joints,
                                                                               scenario.plant.time_step))
        builder.Connect(plant.get_state_output_port(), joints.get_input_port())
        builder.Connect(joints.get_output_port(), plant.get_applied_generalized_force_input_port())
    if config.ideal and not discrete:
        # On the paper's arm (and the plant's own contact) x(q) has a closed form: the sensor
        # reads it from the state (no geometry query per call).
        from_state = contact == "plant" and state_sensor(scenario)
        chain = None
        if from_state and not robot.is_paper_arm:
            from bounded_force.chain_model import chain_model  # numba: only where needed

            chain = chain_model(robot)
        sensor = add_contact_force_sensor(builder, handles, from_pose=contact == "spring", from_state=from_state,
                                          chain=chain)
    else:  # friction, dissipation, a table, a discrete plant: what the plant's contact applied
        sensor = builder.AddNamedSystem("contact_force_sensor", ContactResultsSensor(
            tool_geometry=handles.tool_geometry))
        builder.Connect(plant.get_contact_results_output_port(), sensor.get_input_port())
    if contact == "spring":
        add_contact_spring(builder, handles, sensor)

    ft = add_ft_sensor(builder, handles, scenario) if scenario.ft_sensor.kind == "flange" else None

    if scenario.noise.kind == "none":  # the ideal, continuous measurement path
        state_measured, force_measured = plant.get_state_output_port(), sensor.get_output_port()
        if not (config.ideal or discrete):
            # The plant's contact results depend (for Drake) on its inputs: fed back, they close
            # an algebraic loop. A real F/T sensor samples: held every noise.force_sample_period.
            hold = builder.AddNamedSystem("force_sample_hold", ZeroOrderHold(scenario.noise.force_sample_period, 3))
            builder.Connect(force_measured, hold.get_input_port())
            force_measured = hold.get_output_port()
    else:
        if contact == "spring":
            raise ValueError("the spring contact (linearization) is noise-free only")
        noise = builder.AddNamedSystem("measurement_noise", MeasurementNoise(scenario.noise, robot.num_joints))
        builder.Connect(plant.get_state_output_port(), noise.GetInputPort("state"))
        builder.Connect(sensor.get_output_port(), noise.GetInputPort("contact_force"))
        state_measured, force_measured = noise.GetOutputPort("state_measured"), noise.GetOutputPort("force_measured")

    if scenario.force_source == "ft_sensor":  # the F/T sensor's reading, its own noise and rate
        force_measured = ft.GetOutputPort("force_measured")
    elif scenario.force_source == "joint_torque":  # the estimate from the joint torques
        force_measured = add_joint_torque_estimate(builder, plant, scenario, robot).GetOutputPort("force_measured")

    if scenario.noise.force_filter_cutoff > 0:  # tau = 1 / (2 pi f_c)
        lowpass = builder.AddNamedSystem("force_filter", force_filter(scenario.noise.force_filter_cutoff))
        builder.Connect(force_measured, lowpass.get_input_port())
        force_measured = lowpass.get_output_port()

    # torque_commanded -> [the digital link: sampled, delayed, rate-limited, held] -> [+ g_robot(q), where
    # control.robot_gravity] -> [Eq. (2)] -> plant
    actuation = plant.get_actuation_input_port()
    if scenario.actuator_mode == "clipped":
        actuators = builder.AddSystem(make_actuator_limit(scenario.T))  # Eq. (2)
        builder.Connect(actuators.get_output_port(), actuation)
        actuation = actuators.get_input_port()
    control = scenario.control
    if control.sample_period > 0:
        sampler = builder.AddNamedSystem("torque_sampler", TorqueSampler(
            period=control.sample_period, delay_samples=link_delay_line(scenario), size=robot.num_joints,
            rate_limit=link_rate_limit(scenario), reflex_rate=scenario.reflex_torque_rate))
        builder.Connect(sampler.get_output_port(), actuation)
        actuation = sampler.get_input_port()
    if control.robot_gravity:  # the robot's own gravity model added after the link (FCI; the driver's default)
        actuation = add_robot_gravity(builder, plant, robot, actuation)
    builder.ExportInput(actuation, "torque_commanded")

    builder.ExportOutput(state_measured, "state_measured")
    builder.ExportOutput(force_measured, "force_measured")
    builder.ExportOutput(plant.get_state_output_port(), "state")
    builder.ExportOutput(sensor.get_output_port(), "contact_force")
    builder.ExportOutput(plant.get_net_actuation_output_port(), "torque_applied")
    if ft is not None:
        builder.ExportOutput(ft.GetOutputPort("wrench_measured"), "wrench_measured")
    if meshcat is not None:
        add_live_view(builder, handles, meshcat, robot=robot, x_d=scenario.x_d, f_d=scenario.f_d,
                      t_final=scenario.t_final, contact_force_port=sensor.get_output_port())
    station = builder.Build()
    station.set_name("arm_station")
    return station


def add_ft_sensor(builder, handles, scenario):
    """The F/T sensor between the tool's weld and its parent body (the flange), in ft_sensor.frame
    (a frame on that body; '' = its body frame), seeded by noise.seed."""
    plant, config = handles.plant, scenario.ft_sensor
    tool = handles.tool_frame.body()
    welds = [plant.get_joint(j) for j in plant.GetJointIndices(handles.model_instance)
             if plant.get_joint(j).num_velocities() == 0 and plant.get_joint(j).child_body().index() == tool.index()]
    if len(welds) != 1:
        raise InputError(f"ft_sensor: the tool body {tool.name()!r} must hang from one fixed joint (the flange's), "
                         f"found {len(welds)}")
    flange = welds[0].parent_body()
    frame = flange.body_frame()
    if config.frame:
        if not plant.HasFrameNamed(config.frame, handles.model_instance) or \
                plant.GetFrameByName(config.frame, handles.model_instance).body().index() != flange.index():
            raise InputError(f"ft_sensor.frame must be a frame on the flange body {flange.name()!r} (or ''), "
                             f"got {short(config.frame)}")
        frame = plant.GetFrameByName(config.frame, handles.model_instance)
    sigma = np.r_[np.full(3, config.force_std), np.full(3, config.torque_std)]
    # the tool side's weight as the user's model knows it: the tool body's mass in robot_urdf
    mass = scenario.robot_model().tool_frame.body().default_mass()
    sensor = builder.AddNamedSystem("ft_sensor", FlangeWrenchSensor(
        plant, welds[0], frame, period=config.sample_period, bias=config.bias or np.zeros(6), sigma=sigma,
        seed=scenario.noise.seed, tool_weight=np.array([0.0, 0.0, -GRAVITY * mass])))
    builder.Connect(plant.get_reaction_forces_output_port(), sensor.GetInputPort("reaction_forces"))
    builder.Connect(plant.get_body_poses_output_port(), sensor.GetInputPort("body_poses"))
    return sensor


def add_joint_torque_estimate(builder, plant, scenario, robot):
    """The external force from the joint torques (systems/joint_torque_estimate.py), on the
    controller's model; tau_J from the plant's applied torque, its drives' friction (where the
    station has it), damping and rotor inertia; seeded by noise.seed."""
    n = robot.num_joints
    joints = [plant.get_joint(j) for j in plant.GetJointIndices() if plant.get_joint(j).num_velocities() == 1]
    damping = np.array([float(np.ravel(j.default_damping())[0]) for j in joints])
    actuators = [plant.get_joint_actuator(a) for a in plant.GetJointActuatorIndices()]
    reflected = np.array([a.default_reflected_inertia() for a in actuators])
    config = scenario.joint_torque_sensor
    estimate = builder.AddNamedSystem("joint_torque_estimate", JointTorqueForceEstimate(
        robot, period=config.sample_period, sigma_tau=config.noise_std, seed=scenario.noise.seed,
        reflected_inertia=reflected, damping=damping))
    builder.Connect(plant.get_state_output_port(), estimate.GetInputPort("state"))
    builder.Connect(plant.get_net_actuation_output_port(), estimate.GetInputPort("torque_applied"))
    builder.Connect(plant.get_generalized_acceleration_output_port(), estimate.GetInputPort("acceleration"))
    friction = builder.GetMutableSubsystemByName("joint_friction") if builder.HasSubsystemNamed("joint_friction") \
        else builder.AddNamedSystem("no_joint_friction", ConstantVectorSource(np.zeros(n)))
    builder.Connect(friction.get_output_port(), estimate.GetInputPort("friction_torque"))
    return estimate


def link_rate_limit(scenario):
    """The link's rate limit per joint (N m/s; inf where a joint has none), or None."""
    if not scenario.actuator_rate_limit:
        return None
    rates = np.asarray(scenario.actuator_rate_limit, dtype=float)
    return np.where(rates > 0, rates, np.inf)


def link_delay_line(scenario) -> int:
    """The link's delay line, in samples. A discrete plant stepped at the sample period takes its
    input at each step before the link's update of the same instant, so it applies the held
    torque one sample later than a continuous plant: that sample is the last of
    control.delay_samples, and the line is one shorter. With m > 1 steps a sample the line is
    whole, and the plant's first step of each sample (h = T / m) still applies the torque held
    before it (docs/conditions.md, "A discrete plant")."""
    k = scenario.control.delay_samples
    plant = scenario.plant
    return k - 1 if plant.discrete and plant.steps_per_sample(scenario.control) == 1 else k


def add_robot_gravity(builder, plant, robot, actuation):
    """u_sent + g_robot(q) into `actuation`; returns the new input of the sum. g_robot is Drake's
    InverseDynamics in gravity-compensation mode on the robot's own model (robot_urdf's arm,
    which knows no plant_model payload), as FCI adds its model to every torque command."""
    n = robot.num_joints
    gravity = builder.AddNamedSystem("robot_gravity", InverseDynamics(
        robot.plant, InverseDynamics.InverseDynamicsMode.kGravityCompensation))
    total = builder.AddNamedSystem("robot_gravity_sum", Adder(2, n))
    builder.Connect(plant.get_state_output_port(), gravity.get_input_port_estimated_state())
    builder.Connect(gravity.get_output_port_generalized_force(), total.get_input_port(1))
    builder.Connect(total.get_output_port(), actuation)
    return total.get_input_port(0)


def force_filter(cutoff_hz: float) -> FirstOrderLowPassFilter:
    """The measured force's first-order low-pass: y' = (f - y) / tau, tau = 1 / (2 pi f_c)."""
    return FirstOrderLowPassFilter(1.0 / (2.0 * np.pi * cutoff_hz), 3)


def state_sensor(scenario) -> bool:
    """Whether the sensor may compute f_e from x(q) of the plant's state (no geometry query):
    the plant's kinematics are the controller's model (no other plant URDF) and the tool sphere
    is centred on the tool point (on the paper's arm in closed form, on any other its chain)."""
    return not scenario.plant_model.urdf and scenario.tool_frame_is_contact_point


def station_plant(station: Diagram):
    return station.GetSubsystemByName("plant")
