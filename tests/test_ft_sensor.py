"""The wrench a user measures (issue 40, item 3): the 6-axis F/T sensor at the flange and the
estimate from the joint torques, physical facts on the Panda (held still by its own gravity
torque, or moving under a known drive), the numbers from the URDF's text, m g and a known force."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
from pydrake.multibody.math import SpatialForce
from pydrake.multibody.plant import ExternallyAppliedSpatialForce
from pydrake.multibody.tree import JacobianWrtVariable
from pydrake.systems.analysis import Simulator

from bounded_force.arm_model import GRAVITY
from bounded_force.diagrams.scenario import load_scenario
from bounded_force.errors import InputError
from diagrams.arm_station import make_arm_station, station_plant

PAYLOAD = 0.5  # kg, welded at the tool point
STILL = ["control.sample_period=0", "control.delay_samples=0", "actuator_rate_limit=[]", "control.robot_gravity=false",
         "joint_friction.kind=none", "actuators=ideal", f"plant_model.payload_mass={PAYLOAD}"]


def _tool_offset() -> np.ndarray:
    """The tool point in the flange frame: the URDF's tool_joint origin (its text, not Drake's)."""
    root = ET.parse(Path(__file__).resolve().parents[1] / "urdf" / "panda.urdf").getroot()
    joint = next(j for j in root.iter("joint") if j.get("name") == "tool_joint")
    assert joint.find("parent").get("link") == "panda_link8"  # the flange
    return np.array([float(v) for v in joint.find("origin").get("xyz").split()])


def _held_station(extra=(), external=None, at=(0.0, 0.0, 0.0)):
    """The Panda's station at q0, its actuation the torque that holds it still (the plant's own
    gravity, and J^T of an external force at the point `at` of the tool, in its frame; the tool
    point by default): every acceleration 0."""
    scenario = load_scenario("scenarios/panda_table.yaml", overrides=["ft_sensor.kind=flange", *STILL, *extra])
    station = make_arm_station(scenario)
    context = station.CreateDefaultContext()
    plant = station_plant(station)
    pc = plant.GetMyMutableContextFromRoot(context)
    plant.SetPositions(pc, scenario.q0)
    tau = -plant.CalcGravityGeneralizedForces(pc)
    if external is not None:
        tool = plant.GetBodyByName("tool")
        applied = ExternallyAppliedSpatialForce()
        applied.body_index, applied.p_BoBq_B = tool.index(), np.asarray(at, dtype=float)
        applied.F_Bq_W = SpatialForce(np.zeros(3), external)
        plant.get_applied_spatial_force_input_port().FixValue(pc, [applied])
        J = plant.CalcJacobianTranslationalVelocity(pc, JacobianWrtVariable.kV, tool.body_frame(), applied.p_BoBq_B,
                                                    plant.world_frame(), plant.world_frame())
        tau = tau - J.T @ external
    station.GetInputPort("torque_commanded").FixValue(context, tau)
    sensor = station.GetSubsystemByName("ft_sensor")
    vdot = plant.get_generalized_acceleration_output_port().Eval(pc)
    assert np.max(np.abs(vdot)) < 1e-9  # held still: the reading is the static load
    R_WS = plant.GetFrameByName("panda_link8").CalcPoseInWorld(pc).rotation().matrix()
    return scenario, station, context, sensor, R_WS


def test_in_free_space_the_sensor_reads_the_payloads_weight_in_its_frame():
    """The tool side pulls the flange down by m g (the tool link has no mass in the URDF): f_S =
    R_SW (0, 0, -m g), and about the flange's origin t_S = p x f_S with p the URDF's tool offset."""
    _, _, context, sensor, R_WS = _held_station()
    w = sensor.GetOutputPort("wrench").Eval(sensor.GetMyContextFromRoot(context))
    f_S = R_WS.T @ np.array([0.0, 0.0, -PAYLOAD * GRAVITY])
    np.testing.assert_allclose(w[:3], f_S, atol=1e-9)
    np.testing.assert_allclose(w[3:], np.cross(_tool_offset(), f_S), atol=1e-9)


def test_a_known_force_at_the_tool_point_is_read_beside_the_weight():
    """An external force F on the tool point (the surface's push, say) reaches the flange through
    the tool: held still, the flange holds the tool with m g z - F, so the tool side pushes the
    flange with -m g z + F."""
    F = np.array([3.0, -2.0, 10.0])
    _, _, context, sensor, R_WS = _held_station(external=F)
    w = sensor.GetOutputPort("wrench").Eval(sensor.GetMyContextFromRoot(context))
    f_S = R_WS.T @ (np.array([0.0, 0.0, -PAYLOAD * GRAVITY]) + F)
    np.testing.assert_allclose(w[:3], f_S, atol=1e-9)
    np.testing.assert_allclose(w[3:], np.cross(_tool_offset(), f_S), atol=1e-9)


def test_the_sample_holds_the_wrench_with_its_bias_and_seeded_noise():
    """A sample adds the bias and sigma n_k; the same seed draws the same noise, another seed
    another."""
    bias = [0.5, -0.2, 1.0, 0.01, 0.02, -0.03]
    readings = {}
    for seed in (0, 0, 1):
        _, station, context, sensor, _ = _held_station(["ft_sensor.force_std=0.1", "ft_sensor.torque_std=0.01",
                                                        f"ft_sensor.bias={bias}", f"noise.seed={seed}"])
        simulator = Simulator(station, context)
        simulator.AdvanceTo(1e-6)  # the sample of t = 0 (held still: the wrench is static)
        sc = sensor.GetMyContextFromRoot(context)
        readings.setdefault(seed, []).append(station.GetOutputPort("wrench_measured").Eval(context)
                                             - sensor.GetOutputPort("wrench").Eval(sc))
    a, b = readings[0]
    np.testing.assert_array_equal(a, b)
    noise = a - bias
    assert np.all(np.abs(noise[:3]) < 0.5) and np.all(np.abs(noise[3:]) < 0.05) and np.any(noise != 0)
    assert not np.array_equal(readings[1][0], a)


@pytest.mark.parametrize("payload", [0.0, PAYLOAD])
def test_the_controllers_force_from_the_sensor_is_the_robots_push_less_what_the_model_misses(payload):
    """force_source ft_sensor: force_measured is the robot's force on the surface, -F, where the
    model knows the tool side's mass; a payload it does not know stays in it as m g up (the
    tool link's URDF mass is 0: the model knows none)."""
    F = np.array([3.0, -2.0, 10.0])  # the surface's push on the tool
    _, station, context, _, _ = _held_station(["force_source=ft_sensor", f"plant_model.payload_mass={payload}"],
                                              external=F)
    Simulator(station, context).AdvanceTo(1e-6)  # the sample of t = 0
    np.testing.assert_allclose(station.GetOutputPort("force_measured").Eval(context),
                               -F + np.array([0.0, 0.0, payload * GRAVITY]), atol=1e-9)


@pytest.mark.parametrize("overrides, message", [
    (["force_source=ft_sensor", "ft_sensor.kind=none"], "force_source = ft_sensor needs an F/T sensor"),
    (["ft_sensor.kind=wrist"], "ft_sensor.kind must be one of none, flange"),
    (["ft_sensor.bias=[1, 2]"], "ft_sensor.bias must be [] or 6 finite numbers"),
    (["ft_sensor.sample_period=0"], "ft_sensor.sample_period"),
])
def test_a_bad_ft_sensor_is_one_line(overrides, message):
    with pytest.raises(InputError) as err:
        load_scenario("scenarios/panda_table.yaml", overrides=overrides)
    assert message in str(err.value) and "\n" not in str(err.value)


def test_a_sensor_frame_off_the_flange_is_one_line():
    scenario = load_scenario("scenarios/panda_table.yaml", overrides=["ft_sensor.kind=flange",
                                                                      "ft_sensor.frame=panda_link3"])
    with pytest.raises(InputError, match="ft_sensor.frame must be a frame on the flange body 'panda_link8'"):
        make_arm_station(scenario)


@pytest.mark.parametrize("payload", [0.0, PAYLOAD])
def test_the_joint_torque_estimate_returns_a_known_force(payload):
    """force_source joint_torque, held still with the surface's push F at the tool point: with
    the exact model (no payload) the estimate is the robot's force on the surface, -F, to 1e-6;
    a payload the model does not know stays in it as m g up: the torque holding it up is in
    tau_J and not in the model's g(q)."""
    F = np.array([3.0, -2.0, 10.0])
    _, station, context, _, _ = _held_station(["force_source=joint_torque", f"plant_model.payload_mass={payload}"],
                                              external=F)
    Simulator(station, context).AdvanceTo(1e-6)  # the sample of t = 0
    np.testing.assert_allclose(station.GetOutputPort("force_measured").Eval(context),
                               -F + np.array([0.0, 0.0, payload * GRAVITY]), atol=1e-6)


def test_the_joint_torque_estimate_returns_a_force_that_acts_off_the_tool_point():
    """A contact acts where the tip touches, 1 cm from the tool point (the sphere's centre): about
    the tool point the force F there is the wrench (r x F, F). FCI estimates the 6-D wrench at
    its K frame, O_F_ext_hat_K = (J^T)^+ tau_ext with the full 6 x 7 Jacobian, whose force part is
    F wherever F acts; the force alone, (J_v^T)^+ tau_ext, would take the moment in as force (the
    baselines read 0.03 to 0.07 N too much on the rigid table's slide, from friction's moment)."""
    F = np.array([3.0, -2.0, 10.0])  # a push with friction's share along the table
    _, station, context, _, _ = _held_station(["force_source=joint_torque", "plant_model.payload_mass=0"],
                                              external=F, at=[0.0, 0.0, 0.01])
    Simulator(station, context).AdvanceTo(1e-6)  # the sample of t = 0
    np.testing.assert_allclose(station.GetOutputPort("force_measured").Eval(context), -F, atol=1e-6)


def test_the_joint_torque_estimate_is_exact_on_a_moving_arm_with_its_drive():
    """Moving (0.3 rad/s at every joint), driven by an arbitrary torque, with the Gaz friction,
    the URDF's damping and the rotor inertia in the plant: with the exact model the estimate of
    the surface's push F is still -F (the link-side torque and M_l qddot cancel the drive), to 1e-6."""
    F = np.array([-4.0, 1.0, 8.0])
    scenario = load_scenario("scenarios/panda_table.yaml", overrides=[
        "force_source=joint_torque", *STILL, "plant_model.payload_mass=0", "joint_friction.kind=identified"])
    station = make_arm_station(scenario)
    context = station.CreateDefaultContext()
    plant = station_plant(station)
    pc = plant.GetMyMutableContextFromRoot(context)
    plant.SetPositions(pc, scenario.q0)
    plant.SetVelocities(pc, np.full(7, 0.3))
    applied = ExternallyAppliedSpatialForce()
    applied.body_index, applied.p_BoBq_B = plant.GetBodyByName("tool").index(), np.zeros(3)
    applied.F_Bq_W = SpatialForce(np.zeros(3), F)
    plant.get_applied_spatial_force_input_port().FixValue(pc, [applied])
    station.GetInputPort("torque_commanded").FixValue(context, -plant.CalcGravityGeneralizedForces(pc) + 1.5)
    assert np.max(np.abs(plant.get_generalized_acceleration_output_port().Eval(pc))) > 1.0  # it accelerates
    estimate = station.GetSubsystemByName("joint_torque_estimate")
    Simulator(station, context).AdvanceTo(1e-9)  # the sample of t = 0
    ec = estimate.GetMyContextFromRoot(context)
    np.testing.assert_allclose(estimate.GetOutputPort("force_measured").Eval(ec), -F, atol=1e-6)


WRENCH_CONTROLLER = '''
import numpy as np
from pydrake.systems.framework import LeafSystem


class HoldReadingWrench(LeafSystem):
    """Holds the arm (its gravity) and keeps the last wrench it read: a controller that wants moments."""

    def __init__(self, robot):
        super().__init__()
        n = robot.num_joints
        self.robot, self.seen = robot, []
        self.state = self.DeclareVectorInputPort("state_measured", 2 * n)
        self.DeclareVectorInputPort("force_measured", 3)
        self.wrench = self.DeclareVectorInputPort("wrench_measured", 6)
        self.DeclareVectorOutputPort("torque_commanded", n, self.calc)

    def calc(self, context, output):
        self.seen.append(self.wrench.Eval(context).copy())
        output.SetFromVector(self.robot.gravity(self.state.Eval(context)[:self.robot.num_joints]))


def make(scenario, robot):
    return HoldReadingWrench(robot)
'''


def test_a_controller_with_a_wrench_input_reads_the_sensor_and_without_one_is_refused(tmp_path):
    """A controller's optional input wrench_measured is the F/T sensor's reading (closed_loop
    connects it by name), in the robot link's node too; without a sensor, one line says why."""
    from bounded_force.diagrams.closed_loop import build_closed_loop

    (tmp_path / "wrench_ctrl.py").write_text(WRENCH_CONTROLLER)
    name = f"{tmp_path / 'wrench_ctrl.py'}:make"
    scenario = load_scenario("scenarios/panda_table.yaml", overrides=[f"controller={name}", "ft_sensor.kind=flange",
                                                                      *STILL, "t_final=0.01"])
    loop = build_closed_loop(scenario)
    simulator = Simulator(loop.diagram)
    loop.plant.SetPositions(loop.plant.GetMyMutableContextFromRoot(simulator.get_mutable_context()), scenario.q0)
    simulator.AdvanceTo(0.005)
    station_context = loop.station.GetMyContextFromRoot(simulator.get_context())
    assert loop.controller.seen  # it read the port
    np.testing.assert_array_equal(loop.controller.seen[-1], loop.station.GetOutputPort("wrench_measured")
                                  .Eval(station_context))
    with pytest.raises(InputError, match="reads wrench_measured: the scenario needs its F/T sensor"):
        build_closed_loop(load_scenario("scenarios/panda_table.yaml", overrides=[f"controller={name}"]))
    from bounded_force.app.link.nodes import node_controller

    assert node_controller(scenario).wrench_in is not None  # the link feeds it the robot's WRENCH
    with pytest.raises(InputError, match="reads wrench_measured: the scenario needs its F/T sensor"):
        node_controller(load_scenario("scenarios/panda_table.yaml", overrides=[f"controller={name}"]))
