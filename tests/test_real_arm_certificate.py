"""The certificate on n joints (issue 29, item 3), recomputed by hand from Pinocchio's
Jacobians and gravity: Eq. (38n)'s B_J over the joint-limit box, B_g against the arm's
gravity torques, each joint's verdict, and "impossible" named where it is."""

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from bounded_force.app.commands.check_tuning import check_tuning, gravity_bound, jacobian_bound
from bounded_force.diagrams.scenario import load_scenario
from bounded_force.systems.gsf_controller import adaptation
from test_real_arms import _pin_order, _pin_q, _samples, pinocchio_model

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = {"panda": ROOT / "scenarios" / "panda_table.yaml", "ur5e": ROOT / "scenarios" / "ur5e_incline.yaml"}


@pytest.fixture(scope="module", params=sorted(SCENARIOS))
def arm(request):
    scenario = load_scenario(SCENARIOS[request.param])
    robot = scenario.robot_model()
    model = pinocchio_model(robot.urdf_path, robot)
    data, order, frame = model.createData(), _pin_order(robot, model), model.getFrameId("tool")
    Q = _samples(robot, count=2000, seed=21)
    J = []
    g = []
    for q in Q:
        q_pin = _pin_q(robot, model, q)
        J.append(pin.computeFrameJacobian(model, data, q_pin, frame, pin.LOCAL_WORLD_ALIGNED)[:, order])
        g.append(pin.computeGeneralizedGravity(model, data, q_pin)[order])
    return request.param, scenario, robot, np.array(J), np.array(g)


def test_the_jacobian_bound_is_the_largest_lever_over_the_box(arm):
    """B_Ji >= ||J_i|| (the tool point's rows) at every Pinocchio sample, and above the
    largest of them within 5 % (refined by a local search, the bound may only be above: 2000 random
    samples of a 6- or 7-joint box come a few % short of its largest lever); the angular
    column is a unit axis (B_Wi = 1)."""
    name, _, robot, J, _ = arm
    sampled = np.linalg.norm(J[:, :3, :], axis=1).max(axis=0)
    B_J = np.asarray(jacobian_bound(robot))
    assert np.all(B_J >= sampled - 1e-12), name
    assert np.all(B_J <= sampled * 1.05 + 1e-9), (name, B_J, sampled)
    np.testing.assert_allclose(np.linalg.norm(J[:, 3:, :], axis=1), 1.0, rtol=1e-12)


def test_the_gravity_bound_covers_the_arms_own_gravity(arm):
    """The nominal parameters lie inside the bounds M_a, so |g_i(q)| (Pinocchio) <= B_gi^Ma at
    every sample: the bound of the GSF's gravity term covers the arm's gravity."""
    name, scenario, robot, _, g = arm
    ad = adaptation(scenario.gsf, robot, scenario.plane.build())
    assert np.all(np.abs(ad.theta_hat0[:ad.num_params - 3]) < ad.M_a[:ad.num_params - 3] + 1e-12)
    assert np.all(np.abs(g).max(axis=0) <= gravity_bound(robot, ad, ad.M_a) + 1e-9), name


def test_each_joints_verdict_recomputed_by_hand(arm):
    """Eq. (38n) at every joint, from the Pinocchio samples' largest lever: the same verdict as
    check-tuning, and "impossible" (with the binding term named) exactly where the right side
    leaves nothing."""
    name, scenario, robot, J, _ = arm
    p = scenario.gsf
    report = check_tuning(p, q0=scenario.q0, x_d=scenario.x_d, plane=scenario.plane.build(),
                          torque_limits=scenario.T, robot=robot, samples=20, pose=True)
    ad = adaptation(p, robot, scenario.plane.build())
    r = ad.num_params - 3
    per_axis = np.asarray(p.M_P) + np.asarray(p.M_F) + np.asarray(p.M_D) + ad.M_a[r:] * np.asarray(p.M_e)
    lhs = np.sqrt(np.sum(per_axis ** 2))
    U_o = np.sqrt(np.sum((np.asarray(p.M_R) + np.asarray(p.M_W)) ** 2))
    B_N = np.sqrt(robot.num_joints) * (p.M_N + p.M_Nd) if robot.num_joints > 6 else 0.0
    lever = np.linalg.norm(J[:, :3, :], axis=1).max(axis=0)
    room = np.asarray(scenario.T) - gravity_bound(robot, ad, ad.M_a) - U_o - B_N
    for i in range(robot.num_joints):
        check = next(c for c in report.checks if c.name == f"Eq. (38) at joint {i + 1}")
        holds = room[i] > 0 if lever[i] < 1e-9 else lhs < room[i] / lever[i]
        assert check.holds == holds, (name, i, check)
        if room[i] <= 0:
            assert check.advice.startswith(f"impossible at joint {i + 1}"), check.advice


def test_an_arm_without_viscous_friction_cannot_meet_eq_29():
    """The UR5e's URDF gives no joint damping: without its scenario's joint friction f_m = 0, so
    Eq. (28) leaves no epsilon > 0, and check-tuning and tune say so in words."""
    from bounded_force.app.commands.tune_space import GsfSpace

    scenario = load_scenario(SCENARIOS["ur5e"], overrides=["joint_friction.kind=none"])
    report = check_tuning(scenario.gsf, q0=scenario.q0, x_d=scenario.x_d, plane=scenario.plane.build(),
                          torque_limits=scenario.T, robot=scenario.robot_model(), samples=20, pose=True)
    ours = next(c for c in report.checks if c.name == "Eq. (29) epsilon < min(eps1, eps2) [ours]")
    assert not ours.holds and ours.advice.startswith("impossible: f_m = 0")
    with pytest.raises(ValueError, match=r"impossible on ur5e.urdf: f_m = 0"):
        GsfSpace(scenario)


def test_the_shipped_gains_are_certified_recomputed_from_outside(arm):
    """Issue 39, item 11: each file's certified gains (check-tuning --strict passes) checked from
    outside the certificate's code. Members of the file's stated set (perturbed URDFs with a
    payload, parsed by Pinocchio) at samples of the task region: each one's base parameters, fitted
    to its own gravity, lie inside the file's bounds M_a (Eq. 10) and its |g_i(q)| under B_g
    (Eq. 11n); then Eq. (38n) by hand at every joint, from the file's numbers and Pinocchio's
    largest lever over the joint-limit box (widened by the 5 % the bound may lie above it)."""
    from test_uncertainty import _member

    from bounded_force.app.commands.check_tuning import region_box, scenario_targets

    name, scenario, robot, J, _ = arm
    p, n = scenario.gsf, robot.num_joints
    assert scenario.uncertainty.kind == "stated", name
    ad = adaptation(p, robot, scenario.plane.build(), scenario.uncertainty)
    r = ad.num_params - 3
    box = region_box(robot, scenario.q0, scenario_targets(scenario), scenario.uncertainty)
    B_g = gravity_bound(robot, ad, ad.M_a, box)
    rng = np.random.default_rng(39)
    Q = rng.uniform(box[0], box[1], (40, n))
    G = np.vstack([robot.gravity_regressor(q) for q in Q])
    text, worst = robot.urdf_path.read_text(), np.zeros(n)
    for _ in range(25):
        model = pin.buildModelFromXML(_member(text, rng, scenario.uncertainty, np.zeros(3)))
        data, order = model.createData(), _pin_order(robot, model)
        g = np.concatenate([pin.computeGeneralizedGravity(model, data, _pin_q(robot, model, q))[order] for q in Q])
        theta, *_ = np.linalg.lstsq(G, g, rcond=None)
        assert np.all(np.abs(theta) < ad.M_a[:r] + 1e-9), (name, np.abs(theta) - ad.M_a[:r])  # Eq. (10)
        worst = np.maximum(worst, np.abs(g.reshape(len(Q), n)).max(axis=0))
    assert np.all(worst <= B_g + 1e-9), (name, worst, B_g)  # Eq. (11n) covers the members' gravity
    per_axis = np.asarray(p.M_P) + np.asarray(p.M_F) + np.asarray(p.M_D) + ad.M_a[r:] * np.asarray(p.M_e)
    lhs = np.sqrt(np.sum(per_axis ** 2))
    U_o = np.sqrt(np.sum((np.asarray(p.M_R) + np.asarray(p.M_W)) ** 2))
    B_N = np.sqrt(n) * (p.M_N + p.M_Nd) if n > 6 else 0.0
    lever = 1.05 * np.linalg.norm(J[:, :3, :], axis=1).max(axis=0)
    room = np.asarray(scenario.T) - B_g - U_o - B_N
    assert np.all(room > 0) and np.all(lhs * lever < room), (name, lhs * lever, room)  # Eq. (38n)
    assert p.u_M <= np.min(room[lever > 1e-9] / lever[lever > 1e-9]) * 1.05, name  # Eq. (39)


def test_eq_29_is_checked_with_the_papers_constants_on_its_arm_only(arm):
    """The paper's constants (mu_M = 3589, f_m = 0.722, ...) are its 3-DOF arm's: check-tuning
    checks Eq. (29) with them there, and with the arm's own constants only on another arm."""
    from bounded_force.app.commands.check_tuning import epsilon_constants
    from bounded_force.robot_model import load_robot_model

    name, scenario, robot, _, _ = arm
    assert [label for label, _ in epsilon_constants({}, robot)] == ["ours"], name
    assert [label for label, _ in epsilon_constants({}, load_robot_model())] == ["ours", "paper's constants"]
