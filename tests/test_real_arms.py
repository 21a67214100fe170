"""The Franka Emika Panda and the UR5e (urdf/panda.urdf, urdf/ur5e.urdf; docs/arms.md),
checked against Pinocchio, an independent rigid-body library reading the same URDF, and
against their published limits and masses (issue 29, item 5)."""

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from bounded_force.chain_model import chain_model
from bounded_force.robot_model import load_robot_model

URDF = Path(__file__).resolve().parent.parent / "urdf"
ARMS = {"panda": URDF / "panda.urdf", "ur5e": URDF / "ur5e.urdf",
        "paper": URDF / "anthropomorphic_3dof.urdf", "unequal": URDF / "unequal_3dof.urdf"}
# Published: the Panda's libfranka / franka_description joint_limits.yaml; UR's "Max. joint torques".
PUBLISHED_TORQUE = {"panda": [87, 87, 87, 87, 12, 12, 12], "ur5e": [150, 150, 150, 28, 28, 28]}
PUBLISHED_SPEED = {"panda": [2.175] * 4 + [2.61] * 3, "ur5e": [np.pi] * 6}  # rad/s (UR: 180 deg/s)
# The moving links' masses (kg): Gaz et al. 2019 (links 1-7); UR's DH-parameter article (shoulder to wrist 3).
PUBLISHED_MASS = {"panda": 4.970684 + 0.646926 + 3.228604 + 3.587895 + 1.225946 + 1.666555 + 0.735522,
                  "ur5e": 3.761 + 8.058 + 2.846 + 1.37 + 1.3 + 0.365}
RELATIVE = 1e-9
# Reflected rotor inertia (kg m^2): Franka's FR-3 values as Drake's franka_description README
# lists them; MuJoCo Menagerie's UR5e armature. Pinocchio's URDF parser reads no drive: its
# armature, which crba adds to M's diagonal as Drake's plant does.
PUBLISHED_REFLECTED_INERTIA = {"panda.urdf": [0.605721456, 0.605721456, 0.462474144, 0.462474144, 0.205544064,
                                              0.205544064, 0.205544064], "ur5e.urdf": [0.1] * 6}


def pinocchio_model(path, robot=None):
    """Pinocchio's model of the URDF at `path`, with the drives' published reflected inertia."""
    model = pin.buildModelFromUrdf(str(path))
    armature = PUBLISHED_REFLECTED_INERTIA.get(Path(path).name)
    if armature is not None:
        robot = robot or load_robot_model(path)
        model.armature[_pin_order(robot, model)] = armature
    return model


@pytest.fixture(scope="module", params=sorted(ARMS))
def arm(request):
    path = ARMS[request.param]
    model = pinocchio_model(path)
    return request.param, load_robot_model(path), model, model.createData()


def _samples(robot, count=20, seed=7):
    """q uniform inside the joint-limit box (within +-pi where a joint turns freely)."""
    lower = np.maximum(robot.position_limits[0], -np.pi)
    upper = np.minimum(robot.position_limits[1], np.pi)
    return np.random.default_rng(seed).uniform(lower, upper, (count, robot.num_joints))


def _pin_q(robot, model, q):
    """q in Pinocchio's coordinates: by joint name; a continuous joint is (cos q, sin q) there."""
    by_name = dict(zip((j.name() for j in robot.joints), q))
    parts = []
    for i in range(1, model.njoints):
        angle = by_name[model.names[i]]
        parts.append([np.cos(angle), np.sin(angle)] if model.joints[i].nq == 2 else [angle])
    return np.concatenate(parts)


def _pin_order(robot, model):
    """Pinocchio's velocity index of each of the robot's joints."""
    index = {model.names[i]: model.joints[i].idx_v for i in range(1, model.njoints)}
    return np.array([index[j.name()] for j in robot.joints])


def _relative(a, b):
    return np.linalg.norm(np.asarray(a) - np.asarray(b)) / max(np.linalg.norm(b), 1e-12)


def test_gravity_and_mass_matrix_match_pinocchio(arm):
    name, robot, model, data = arm
    assert model.nv == robot.num_joints
    chain, order = chain_model(robot), _pin_order(robot, model)
    worst = {"g": 0.0, "G theta": 0.0, "M": 0.0, "chain M": 0.0}
    for q in _samples(robot):
        q_pin = _pin_q(robot, model, q)
        g = pin.computeGeneralizedGravity(model, data, q_pin)[order]
        M = pin.crba(model, data, q_pin)
        M = (np.triu(M) + np.triu(M, 1).T)[np.ix_(order, order)]  # crba fills the upper triangle
        worst["g"] = max(worst["g"], _relative(robot.gravity(q), g))
        worst["G theta"] = max(worst["G theta"], _relative(robot.gravity_regressor(q) @ robot.gravity_basis.theta, g))
        worst["M"] = max(worst["M"], _relative(robot.mass_matrix(q), M))
        worst["chain M"] = max(worst["chain M"], _relative(chain.mass_matrix(q), M))
    assert max(worst.values()) < RELATIVE, (name, worst)


def test_tool_point_and_jacobian_match_pinocchio(arm):
    name, robot, model, data = arm
    frame = model.getFrameId("tool")
    chain, order = chain_model(robot), _pin_order(robot, model)
    for q in _samples(robot, count=10):
        q_pin = _pin_q(robot, model, q)
        pin.framesForwardKinematics(model, data, q_pin)
        x = data.oMf[frame].translation
        J = pin.computeFrameJacobian(model, data, q_pin, frame, pin.LOCAL_WORLD_ALIGNED)[:3, order]
        assert _relative(robot.position(q), x) < RELATIVE, name
        assert _relative(chain.positions(q[None])[0], x) < RELATIVE, name
        assert _relative(robot.jacobian(q), J) < RELATIVE, name
        _, J_c, _ = chain.terms(q)
        assert _relative(J_c, J) < RELATIVE, name


@pytest.mark.parametrize("name", sorted(PUBLISHED_TORQUE))
def test_published_limits_and_masses(name):
    robot = load_robot_model(ARMS[name])
    model = pinocchio_model(ARMS[name])
    np.testing.assert_array_equal(robot.torque_limits, PUBLISHED_TORQUE[name])
    np.testing.assert_allclose(robot.velocity_limits, PUBLISHED_SPEED[name], rtol=1e-9)
    np.testing.assert_allclose(robot.position_limits[0], model.lowerPositionLimit, rtol=0, atol=1e-12)
    np.testing.assert_allclose(robot.position_limits[1], model.upperPositionLimit, rtol=0, atol=1e-12)
    moving = sum(body.default_mass() for body in robot.bodies)
    assert moving == pytest.approx(PUBLISHED_MASS[name], rel=1e-12)
    assert sum(model.inertias[i].mass for i in range(1, model.njoints)) == pytest.approx(PUBLISHED_MASS[name])


@pytest.mark.parametrize("name, last", [("panda", "panda_joint7"), ("ur5e", "wrist_3_joint")])
def test_a_stylus_on_the_last_axis_leaves_that_joint_to_the_orientation(name, last):
    """On a redundant arm the flange joint under a stylus turns the tool, not its point; the
    paper's square arm refuses such a joint (test_robot_model's tool_on_axis)."""
    robot = load_robot_model(ARMS[name])
    assert robot.orientation_joints == [last]
    q = _samples(robot, count=1)[0]
    assert np.allclose(robot.jacobian(q)[:, -1], 0.0, atol=1e-12)
    assert np.linalg.svd(robot.jacobian(q), compute_uv=False)[-1] > 1e-3


def test_tool_pose_jacobian_and_coriolis_match_pinocchio(arm):
    """The 6-D task's terms: the tool frame's rotation and the 6 x n Jacobian (Pinocchio's
    rows: linear, then angular velocity, world frame), from Drake's plant (its spatial velocity
    Jacobian, angular rows first: Drake's order) and from the compiled chain (the law's order,
    linear first); and the Coriolis torques C(q, qdot) qdot of the robot model's coriolis against
    Pinocchio's RNEA less its gravity."""
    name, robot, model, data = arm
    frame = model.getFrameId("tool")
    chain, order = chain_model(robot), _pin_order(robot, model)
    for q in _samples(robot, count=10, seed=8):
        q_pin = _pin_q(robot, model, q)
        pin.framesForwardKinematics(model, data, q_pin)
        R = data.oMf[frame].rotation
        J = pin.computeFrameJacobian(model, data, q_pin, frame, pin.LOCAL_WORLD_ALIGNED)[:, order]
        x_c, R_c, J_c, _ = chain.pose_terms(q)
        for ours in (robot.rotation(q), R_c):
            assert _relative(ours, R) < RELATIVE, name
        for ours in (robot.spatial_velocity_jacobian(q)[[3, 4, 5, 0, 1, 2]], J_c):
            assert _relative(ours, J) < RELATIVE, name
        assert _relative(robot.spatial_velocity_jacobian(q)[3:], robot.jacobian(q)) < RELATIVE
        assert _relative(x_c, data.oMf[frame].translation) < RELATIVE, name
        v = np.random.default_rng(9).uniform(-1.0, 1.0, robot.num_joints)
        v_pin = np.zeros(model.nv)
        v_pin[order] = v
        coriolis = (pin.rnea(model, data, q_pin, v_pin, np.zeros(model.nv))
                    - pin.computeGeneralizedGravity(model, data, q_pin))[order]
        assert _relative(robot.coriolis(q, v), coriolis) < RELATIVE, name
        assert np.array_equal(robot.coriolis(q, np.zeros(robot.num_joints)), np.zeros(robot.num_joints))


# The Panda's file with the URDF rule's gravity bounds instead of its stated set (docs/arms.md)
RULE = ["--set", "uncertainty.kind=rule", "--set", "gsf.gravity_parameters=urdf",
        "--set", "gsf.M_a=[58,1,3,1,0,0,12000]", "--set", "gsf.L_a=[]", "--set", "gsf.Gamma=[25,3.5,24.5,6,1,1,5.2e7]",
        "--set", "gsf.theta_hat0=[51,0.1,1.2,0.4,0,0,10000]"]


@pytest.mark.parametrize("command, expected", [
    (["run", "--scenario", "ur5e_incline.yaml", "--t-final", "0.3", "--quiet"], (0, "commanded torque 6 Linf")),
    (["check-tuning", "--scenario", "panda_table.yaml", "--strict"], (0, "all conditions hold")),
    (["check-tuning", "--scenario", "panda_table.yaml", *RULE], (0, "[FAILS ] Eq. (38) at joint 2")),
    (["tune", "--scenario", "ur5e_incline.yaml", "--set", "joint_friction.kind=none", "--trials", "1", "--quiet"],
     (2, "impossible on ur5e.urdf: f_m = 0")),
])
def test_the_commands_take_the_arms_scenarios(command, expected, tmp_path, capsys, monkeypatch):
    """A run on the UR5e prints its six joints; the Panda's shipped gains are certified for its
    stated set, and the bound rule in its place fails Eq. (38) at joint 2; tune refuses the
    UR5e's Eq. (29) without its joint friction in one line (exit 2)."""
    from bounded_force.app.cli import main

    monkeypatch.chdir(tmp_path)
    root = Path(__file__).resolve().parents[1] / "scenarios"
    argv = [str(root / a) if a.endswith(".yaml") else a for a in command]
    if command[0] == "tune":
        argv += ["--out", str(tmp_path / "tuned")]
    code, text = expected
    assert main(argv) == code
    out = capsys.readouterr()
    assert text in (out.out if code == 0 else out.err), (out.out[-500:], out.err[-500:])
    if code:
        assert len(out.err.strip().splitlines()) == 1 and not (tmp_path / "tuned").exists()
