"""The drive's joint friction (issue 39, item 1): Gaz et al.'s identified Panda friction in
the plant, checked against the published formula and numbers, not against this code."""

import numpy as np
import pinocchio as pin
import pytest
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from bounded_force.diagrams.arm_station import make_arm_station, station_plant
from bounded_force.diagrams.scenario import load_scenario
from bounded_force.errors import InputError
from bounded_force.settings import JointFrictionConfig
from bounded_force.systems.joint_friction import make_joint_friction
from test_real_arms import _pin_order, _pin_q, pinocchio_model
from conftest import refusal

# Gaz et al., RA-L 2019: the authors' franka_model.h (FrankaEmikaPandaDynModel), per joint
FI_1 = np.array([0.54615, 0.87224, 0.64068, 1.2794, 0.83904, 0.30301, 0.56489])
FI_2 = np.array([5.1181, 9.0657, 10.136, 5.5903, 8.3469, 17.133, 10.336])
FI_3 = np.array([0.039533, 0.025882, -0.04607, 0.036194, 0.026226, -0.021047, 0.0035526])


def gaz_friction(dq):
    """FrictionTorque.cpp: tau_f = FI_1 / (1 + exp(-FI_2 (dq + FI_3))) - FI_1 / (1 + exp(-FI_2 FI_3))."""
    return FI_1 / (1 + np.exp(-FI_2 * (dq + FI_3))) - FI_1 / (1 + np.exp(-FI_2 * FI_3))


PANDA = "scenarios/panda_table.yaml"
IDEAL = ["noise.kind=none", "control.sample_period=0", "control.delay_samples=0", "actuator_rate_limit=[]"]


def _accelerations(scenario, q, qdot):
    station = make_arm_station(scenario)
    context = station.CreateDefaultContext()
    station.GetInputPort("torque_commanded").FixValue(context, np.zeros(7))
    plant = station_plant(station)
    plant_context = plant.GetMyContextFromRoot(context)
    plant.SetPositions(plant_context, q)
    plant.SetVelocities(plant_context, qdot)
    return plant.get_generalized_acceleration_output_port().Eval(plant_context)


def test_the_panda_plant_feels_gaz_et_als_friction_at_sampled_speeds():
    """M (qddot_with - qddot_without) = -tau_f(qdot): M from Pinocchio, tau_f from the paper's
    formula and numbers, at speeds up to the Panda's limits (2.175 and 2.61 rad/s)."""
    with_friction = load_scenario(PANDA, overrides=IDEAL)
    without = load_scenario(PANDA, overrides=[*IDEAL, "joint_friction.kind=none"])
    robot = with_friction.robot_model()
    model = pinocchio_model(robot.urdf_path, robot)
    data, order = model.createData(), _pin_order(robot, model)
    rng = np.random.default_rng(3)
    q = with_friction.q0 + np.deg2rad(20) * np.array([0, 1, 0, 1, 0, -1, 0]) * 0.5
    worst = 0.0
    for qdot in [np.zeros(7), *rng.uniform(-2.0, 2.0, (4, 7)), np.full(7, 0.01), np.full(7, -0.05)]:
        delta = _accelerations(with_friction, q, qdot) - _accelerations(without, q, qdot)
        M = pin.crba(model, data, _pin_q(robot, model, q))
        M = (np.triu(M) + np.triu(M, 1).T)[np.ix_(order, order)]
        tau = -M @ delta
        expected = gaz_friction(qdot)
        assert np.allclose(tau, expected, rtol=1e-6, atol=1e-9), (qdot, tau, expected)
        worst = max(worst, np.max(np.abs(expected)))
    assert worst > 0.4  # the sampled speeds reach the sigmoid's saturated part


def test_the_scale_and_the_switch_act_on_every_term():
    base = load_scenario(PANDA, overrides=IDEAL)
    half = load_scenario(PANDA, overrides=[*IDEAL, "joint_friction.scale=0.5"])
    qdot = np.linspace(-2, 2, 7)
    assert np.allclose(np.array(base.joint_friction.law(7).torque(qdot)), gaz_friction(qdot))
    assert np.allclose(np.array(half.joint_friction.law(7).torque(qdot)), 0.5 * gaz_friction(qdot))
    assert load_scenario(PANDA, overrides=[*IDEAL, "joint_friction.kind=none"]).joint_friction.law(7) is None
    assert load_scenario(PANDA, overrides=[*IDEAL, "joint_friction.scale=0"]).joint_friction.law(7) is None
    assert load_scenario().joint_friction.law(3) is None  # the paper's arm: its URDF's viscous F only


DISK = """<robot name="disk">
  <link name="world_base"/>
  <link name="disk"><inertial><mass value="2.0"/><origin xyz="0 0 0"/>
    <inertia ixx="0.03" iyy="0.03" izz="{izz}" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="spin" type="revolute"><parent link="world_base"/><child link="disk"/><axis xyz="0 0 1"/>
    <limit effort="10" velocity="10" lower="-1e3" upper="1e3"/></joint>
</robot>"""


@pytest.mark.parametrize("joint", [3, 5])
def test_a_released_joint_slows_down_as_the_model_predicts(joint):
    """A disk spinning about the vertical (no gravity torque) under joint `joint`'s friction
    alone: I dw/dt = -tau_f(w), so it reaches speed w at t(w) = integral from w to w0 of
    I / tau_f(v) dv (the quadrature of the published formula)."""
    izz, w0 = 0.05, 1.5
    config = JointFrictionConfig(kind="identified", sigmoid_amplitude=[FI_1[joint]],
                                 sigmoid_steepness=[FI_2[joint]], sigmoid_offset=[FI_3[joint]]).validate(1)
    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlantSceneGraph(builder, 0.0)
    Parser(plant).AddModelsFromString(DISK.format(izz=izz), "urdf")
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("world_base"))
    plant.Finalize()
    friction = builder.AddSystem(make_joint_friction(config.law(1), 1))
    builder.Connect(plant.get_state_output_port(), friction.get_input_port())
    builder.Connect(friction.get_output_port(), plant.get_applied_generalized_force_input_port())
    diagram = builder.Build()
    simulator = Simulator(diagram)
    simulator.get_mutable_integrator().set_target_accuracy(1e-10)
    plant_context = plant.GetMyMutableContextFromRoot(simulator.get_mutable_context())
    plant.SetVelocities(plant_context, [w0])

    def tau_f(v):
        return (FI_1[joint] / (1 + np.exp(-FI_2[joint] * (v + FI_3[joint])))
                - FI_1[joint] / (1 + np.exp(-FI_2[joint] * FI_3[joint])))
    for w in (1.0, 0.5, 0.2, 0.05):
        v = np.linspace(w, w0, 200_001)
        t = np.trapezoid(izz / tau_f(v), v)
        simulator.AdvanceTo(t)
        assert plant.GetVelocities(plant_context)[0] == pytest.approx(w, rel=1e-4), (w, t)


@pytest.mark.parametrize("override, field", [
    ("joint_friction.kind=lubricated", "joint_friction.kind"),
    ("joint_friction.sigmoid_amplitude=[1, 2]", "joint_friction.sigmoid_amplitude"),
    ("joint_friction.viscous=[-1, 0, 0, 0, 0, 0, 0]", "joint_friction.viscous"),
    ("joint_friction.scale=-1", "joint_friction.scale"),
    ("joint_friction.sigmoid_offset=[]", "sigmoid_amplitude, sigmoid_steepness and sigmoid_offset"),
])
def test_a_bad_friction_is_one_line_naming_the_field(override, field):
    assert field in refusal(PANDA, [override])


def test_identified_friction_with_no_term_is_refused():
    with pytest.raises(InputError, match="no term is given"):
        load_scenario(overrides=["joint_friction.kind=identified"])


def test_property_8_comes_from_the_friction_envelope():
    """f_m and f_M (Property 8, Eq. 29) on the Panda's pose task, recomputed by hand: each joint's
    least and largest tau_f(qdot) / qdot of Gaz et al.'s formula over |qdot| <= its published speed
    limit (franka: 2.175 and 2.61 rad/s), plus the URDF's 0.003 N m s/rad (franka_arm.xacro),
    mapped to the task by Pinocchio's M and J: F_x = Lambda J M^-1 F M^-1 J^T Lambda."""
    from bounded_force.app.commands.check_tuning import plant_constants

    scenario = load_scenario(PANDA)
    robot = scenario.robot_model()
    rng = np.random.default_rng(5)
    points = [scenario.q0 + rng.uniform(-0.2, 0.2, 7) for _ in range(6)]
    ours = plant_constants(points, robot, pose=True, friction=scenario.joint_friction.law(7))
    limits = np.array([2.175] * 4 + [2.61] * 3)
    grid = np.linspace(1e-4, 1.0, 20_001)
    low, high = [], []
    for i in range(7):
        v = np.concatenate([-limits[i] * grid, limits[i] * grid])
        dq = np.zeros((v.size, 7))
        dq[:, i] = v
        ratio = gaz_friction(dq)[:, i] / v
        low.append(ratio.min())
        high.append(ratio.max())
    F_low, F_high = np.diag(0.003 + np.array(low)), np.diag(0.003 + np.array(high))
    model = pinocchio_model(robot.urdf_path, robot)
    data, order, frame = model.createData(), _pin_order(robot, model), model.getFrameId("tool")
    f_m, f_M = np.inf, 0.0
    for q in points:
        q_pin = _pin_q(robot, model, q)
        M = pin.crba(model, data, q_pin)
        M = (np.triu(M) + np.triu(M, 1).T)[np.ix_(order, order)]
        J = pin.computeFrameJacobian(model, data, q_pin, frame, pin.LOCAL_WORLD_ALIGNED)[:, order]
        M_inv = np.linalg.inv(M)
        Lam = np.linalg.inv(J @ M_inv @ J.T)
        JMH = M_inv @ J.T @ Lam
        f_m = min(f_m, np.linalg.eigvalsh(JMH.T @ F_low @ JMH)[0])
        f_M = max(f_M, np.linalg.eigvalsh(JMH.T @ F_high @ JMH)[-1])
    assert ours["f_m"] == pytest.approx(f_m, rel=1e-3) and ours["f_M"] == pytest.approx(f_M, rel=1e-3)
    without = plant_constants(points, robot, pose=True)  # the URDF's damping alone: 38x smaller f_m
    assert ours["f_m"] > 20 * without["f_m"]


def test_a_discrete_plants_friction_is_the_same_law_without_any_state():
    """On a discrete plant (plant.time_step > 0) the station's friction is a stateless system:
    its output at sampled speeds is -tau_f of FrictionTorque.cpp, and it adds no state."""
    scenario = load_scenario(PANDA, overrides=["plant.time_step=0.001"])
    system = make_joint_friction(scenario.joint_friction.law(7), 7, scenario.plant.time_step)
    context = system.CreateDefaultContext()
    assert context.num_continuous_states() == 0 and context.num_discrete_state_groups() == 0
    rng = np.random.default_rng(5)
    for qdot in rng.uniform(-2.0, 2.0, (3, 7)):
        system.get_input_port().FixValue(context, np.r_[scenario.q0, qdot])
        np.testing.assert_allclose(system.get_output_port().Eval(context), -gaz_friction(qdot), rtol=1e-12)
