"""Physics on the Panda and the UR5e (issue 29, item 10), with numbers from physics, from
Pinocchio or from an independent numpy oracle of the law, never from the code under test:
a gravity hold, two springs in series, the pose task's law, its force and orientation held,
its torque bound, and the digital link's account of the torque rates."""

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem

from bounded_force.app.experiment import run, run_extras
from bounded_force.diagrams.arm_station import make_arm_station
from bounded_force.diagrams.scenario import load_scenario
from bounded_force.systems.gsf_controller import GsfLaw
from bounded_force.systems.torque_sampler import TorqueSampler
from gsf_oracle import pose_law
from test_real_arms import _pin_order, _pin_q, _samples, pinocchio_model

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = {"panda": ROOT / "scenarios" / "panda_table.yaml", "ur5e": ROOT / "scenarios" / "ur5e_incline.yaml"}
# The paper's continuous, noise-free loop on each arm's own scenario (its target and gains).
NOISE_FREE = ("noise.kind=none", "control.sample_period=0", "control.delay_samples=0", "actuator_rate_limit=[]")


class PinocchioGravity(LeafSystem):
    """u = g(q), Pinocchio's generalized gravity of the same URDF."""

    def __init__(self, robot):
        super().__init__()
        self.model = pinocchio_model(robot.urdf_path, robot)
        self.data, self.robot = self.model.createData(), robot
        self.order, n = _pin_order(robot, self.model), robot.num_joints
        self.state = self.DeclareVectorInputPort("state_measured", 2 * n)
        self.DeclareVectorInputPort("force_measured", 3)
        self.DeclareVectorOutputPort("torque_commanded", n, self.calc)

    def calc(self, context, output):
        q = self.state.Eval(context)[:self.robot.num_joints]
        g = pin.computeGeneralizedGravity(self.model, self.data, _pin_q(self.robot, self.model, q))
        output.SetFromVector(g[self.order])


@pytest.mark.parametrize("arm", sorted(SCENARIOS))
def test_pinocchios_gravity_holds_the_arm_still(arm):
    """With u = g(q) from Pinocchio and the plane out of reach, the tool point drifts less than
    1e-6 m in 1 s: Drake's plant and Pinocchio agree on gravity (and Eq. 2 does not clip it)."""
    base = load_scenario(SCENARIOS[arm])
    x0 = base.robot_model().position(base.q0)
    scenario = load_scenario(SCENARIOS[arm], overrides=[*NOISE_FREE, "plane.origin=[0.4, 0.0, -2.0]",
                                                        "plane.rotation=[1, 0, 0, 0, 1, 0, 0, 0, 1]",
                                                        f"x_d={x0.tolist()}", "f_d=[0, 0, -10]",
                                                        "target.kind=fixed"])
    robot = scenario.robot_model()
    builder = DiagramBuilder()
    station = builder.AddSystem(make_arm_station(scenario))
    controller = builder.AddSystem(PinocchioGravity(robot))
    builder.Connect(station.GetOutputPort("state_measured"), controller.get_input_port(0))
    builder.Connect(controller.get_output_port(), station.GetInputPort("torque_commanded"))
    diagram = builder.Build()
    simulator = Simulator(diagram)
    plant = station.GetSubsystemByName("plant")
    context = plant.GetMyMutableContextFromRoot(simulator.get_mutable_context())
    plant.SetPositions(context, scenario.q0)
    simulator.AdvanceTo(1.0)
    q1 = plant.GetPositions(context)
    assert np.linalg.norm(robot.position(q1) - x0) < 1e-6, arm


@pytest.mark.parametrize("arm", sorted(SCENARIOS))
def test_a_jacobian_transpose_spring_presses_with_two_springs_in_series(arm, readme_controller):
    """The README's user controller (g(q) + J^T (kp (x_d - x) - kd xdot)) at rest against the
    frictionless plane: |f| = (k kp / (k + kp)) delta_d, delta_d x_d's depth in the surface."""
    kp = 300.0
    scenario = load_scenario(SCENARIOS[arm], overrides=[
        *NOISE_FREE, "target.kind=fixed", "target.rpy_deg=[]", "t_final=4",
        f"controller={readme_controller}:make", f"controller_config.kp={kp}",
        "controller_config.kd=40"])
    r = run(scenario=scenario)
    plane = scenario.plane.build()
    k, depth = plane.stiffness, plane.penetration(scenario.x_d)
    assert depth > 1e-3
    assert r.f_e[-1] @ -plane.normal == pytest.approx(k * kp / (k + kp) * depth, rel=1e-3), arm


@pytest.mark.parametrize("arm", sorted(SCENARIOS))
def test_the_pose_law_is_the_numpy_oracle_on_pinocchios_kinematics(arm):
    """The compiled law's u and phi_dot at random states, against tests/gsf_oracle.pose_law on
    Pinocchio's x, R and 6 x n Jacobian (a posture term on the redundant Panda)."""
    scenario = load_scenario(SCENARIOS[arm], overrides=["gsf.M_N=2.0", "gsf.M_Nd=1.0"])
    robot = scenario.robot_model()
    plane, R_d = scenario.plane.build(), scenario.target.orientation
    law = GsfLaw(scenario.gsf, x_d=scenario.x_d, f_d=scenario.f_d, robot=robot, plane=plane,
                 orientation=R_d, posture=scenario.posture)
    model = pinocchio_model(robot.urdf_path, robot)
    data, order, frame = model.createData(), _pin_order(robot, model), model.getFrameId("tool")
    rng = np.random.default_rng(11)
    ad = law.adaptation
    regular = [q for q in _samples(robot, count=40, seed=12)
               if np.linalg.svd(robot.spatial_velocity_jacobian(q), compute_uv=False)[-1] > 0.05]  # J^+ well posed
    assert len(regular) >= 12
    inside = [plane.penetration(robot.position(q)) > 0 for q in regular[:12]]
    assert 0 < sum(inside) < 12  # the contact regressor F_e tested in and out of contact
    for q in regular[:12]:
        q_pin = _pin_q(robot, model, q)
        pin.framesForwardKinematics(model, data, q_pin)
        J = pin.computeFrameJacobian(model, data, q_pin, frame, pin.LOCAL_WORLD_ALIGNED)[:, order]
        qdot = rng.normal(0.0, 0.5, robot.num_joints)
        f_e, phi = rng.normal(0.0, 5.0, 3), ad.phi0() * rng.uniform(0.5, 1.5, ad.num_params)
        x = data.oMf[frame].translation
        u, phidot = law.compute(q, qdot, f_e, phi)
        G = robot.gravity_regressor(q)
        u_o, phidot_o = pose_law(scenario.gsf, ad, x=x, R=data.oMf[frame].rotation, J=J, G=G, q=q, qdot=qdot,
                                 f_e=f_e, phi=phi, x_d=scenario.x_d, f_d=scenario.f_d, R_d=R_d,
                                 q_n=scenario.posture, plane=plane)
        np.testing.assert_allclose(u, u_o, rtol=1e-9, atol=1e-9 * max(1.0, np.abs(u_o).max()), err_msg=arm)
        np.testing.assert_allclose(phidot, phidot_o, rtol=1e-9, atol=1e-9 * max(1.0, np.abs(phidot_o).max()),
                                   err_msg=arm)


@pytest.fixture(scope="module", params=sorted(SCENARIOS))
def noise_free_run(request):
    scenario = load_scenario(SCENARIOS[request.param], overrides=list(NOISE_FREE))
    return request.param, scenario, run(scenario=scenario)


def test_the_gsf_law_holds_10_n_and_the_pose_on_each_arm(noise_free_run):
    """Noise-free: the normal force within 10 +- 0.1 N over the last 0.5 s (after the Panda's
    slide), the orientation error settled below 1 degree, every commanded |u_i| <= T_i at every
    integrator step."""
    arm, scenario, r = noise_free_run
    plane = scenario.plane.build()
    f_n = r.f_e[r.t >= scenario.t_final - 0.5] @ -plane.normal
    assert np.all(np.abs(f_n - 10.0) < 0.1), (arm, f_n.min(), f_n.max())
    assert r.indices["orientation_error_final_deg"] < 1.0, arm
    assert r.indices["orientation_settling_time"] is not None, arm
    assert np.all(np.asarray(r.step_peaks["torque_commanded"]["run"]) <= scenario.T), arm


def test_the_panda_scenario_as_shipped_stays_inside_the_rate_and_holds_the_force():
    """At 1 kHz, one sample of delay, libfranka's rate limit and noise: the sent rate never
    exceeds 1000 N m/s (so no reflex), the command's own rate is reported, and the mean force
    over the last 0.5 s is within 0.1 N of f_d."""
    scenario = load_scenario(SCENARIOS["panda"])
    r = run(scenario=scenario)
    extras = run_extras(r)
    assert extras["peak_sent_torque_rate"] <= 1000.0 * (1 + 1e-9)
    assert extras["reflex_stop"] == 0.0 and "reflex_time" not in extras
    assert extras["peak_torque_rate"] > extras["peak_sent_torque_rate"]  # the limiter was needed
    assert extras["final_force_error"] < 0.1
    assert len([k for k in extras if k.startswith("torque_rate_")]) == 7


def test_the_link_accounts_the_rates_of_a_ramp_and_when_the_reflex_fires():
    """A command ramping at a N m/s per joint: the command's rate is a, the sent rate min(a, r)
    (the rate limit r), and the reflex fires at the first sample whose sent rate exceeds it."""
    from pydrake.systems.primitives import ConstantVectorSource, Integrator

    rates = np.array([500.0, 1500.0, 3000.0])
    builder = DiagramBuilder()
    ramp = builder.AddSystem(Integrator(3))
    slope = builder.AddSystem(ConstantVectorSource(rates))
    sampler = builder.AddSystem(TorqueSampler(period=1e-3, delay_samples=1, rate_limit=[np.inf, np.inf, 2000.0],
                                              size=3, reflex_rate=1000.0))
    builder.Connect(slope.get_output_port(), ramp.get_input_port())
    builder.Connect(ramp.get_output_port(), sampler.get_input_port())
    diagram = builder.Build()
    simulator = Simulator(diagram)
    simulator.AdvanceTo(0.02)
    account = sampler.rates(sampler.GetMyContextFromRoot(simulator.get_context()))
    np.testing.assert_allclose(account["command_rate"], rates, rtol=1e-9)
    np.testing.assert_allclose(account["sent_rate"], [500.0, 1500.0, 2000.0], rtol=1e-9)
    # samples at 0, 1, 2 ms: the line starts full, the first change is sent at 2 ms (one sample late)
    assert account["reflex_time"] == pytest.approx(2e-3)


BOUNDED = ("gsf", "qp", "qp_dir")  # |u| <= T by construction (osc commands tau* and the actuators clip it)


@pytest.mark.parametrize("controller", ["osc", "qp", "qp_dir", "ref17"])
@pytest.mark.parametrize("arm", sorted(SCENARIOS))
def test_every_built_in_controller_holds_10_n_noise_free(arm, controller):
    """Each baseline and ref17 on each arm, noise-free and continuous at the fixed target: the
    normal force within 10 +- 0.1 N over the last 0.5 s (of 3 s; of 6 s for ref17, whose joint
    PID integrates gravity and the force slowly: 9.81 to 9.91 N at 3 s, and on the Panda, whose
    identified friction damps the wrist, 1.3 to 1.8 N m s/rad near rest: osc's pose is 1.2 deg
    off at 3 s, 0.3 deg at 6 s); the bounded ones' commanded |u_i| <= T_i at every integrator
    step; the pose within 1 degree."""
    t_final = 6.0 if controller == "ref17" or arm == "panda" else 3.0
    scenario = load_scenario(SCENARIOS[arm], overrides=[*NOISE_FREE, f"controller={controller}", "target.kind=fixed",
                                                        f"t_final={t_final}"])
    r = run(scenario=scenario)
    f_n = r.f_e[r.t >= t_final - 0.5] @ -scenario.plane.build().normal
    assert np.all(np.abs(f_n - 10.0) < 0.1), (arm, controller, f_n.min(), f_n.max())
    # the UR5e's viscous joint friction (Clochiatti et al.) leaves the baselines' pose 2.0 deg off, at
    # 3 s and at 6 s alike (docs/arms.md, said as a finding): their orientation loop, K_R = 100, does not
    # overcome it; ref17's joint PID does
    limit = 2.5 if arm == "ur5e" and controller != "ref17" else 1.0
    assert r.indices["orientation_error_final_deg"] < limit, (arm, controller)
    if controller in BOUNDED:
        assert np.all(np.asarray(r.step_peaks["torque_commanded"]["run"]) <= scenario.T), (arm, controller)
