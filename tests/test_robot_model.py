"""The robot model taken from a URDF: kinematics against the simulated plant, the gravity
regressor against the plant's potential energy (independent of the regressor code) and
against the paper's G(q) theta_g, IK, and the URDFs it refuses."""

from pathlib import Path

import numpy as np
import pytest
from pydrake.systems.framework import DiagramBuilder

from bounded_force import arm_model as am
from bounded_force import default_urdf
from bounded_force.diagrams.arm_plant import add_arm_and_plane
from bounded_force.robot_model import RobotModel, RobotModelError

URDF_DIR = Path(default_urdf()).parent
SECOND = URDF_DIR / "unequal_3dof.urdf"
# The generic path's compiled law: on one pytest worker, so that numba compiles it once there
# (a fresh clone's first compile takes ~9 s; the others then load it from its cache).
pytestmark = pytest.mark.xdist_group("generic")
CONFIGS = np.random.default_rng(11).uniform(-np.pi, np.pi, (20, 3))


@pytest.fixture(scope="module", params=["paper", "second"])
def arm(request):
    path = default_urdf() if request.param == "paper" else SECOND
    return request.param, RobotModel(path)


def test_kinematics_equal_the_simulated_plant(arm):
    _, model = arm
    builder = DiagramBuilder()
    handles = add_arm_and_plane(builder, urdf_path=model.urdf_path)
    context = builder.Build().CreateDefaultContext()
    pc = handles.plant.GetMyMutableContextFromRoot(context)
    for q in CONFIGS:
        handles.plant.SetPositions(pc, q)
        x = handles.plant.CalcPointsPositions(pc, handles.tool_frame, np.zeros(3),
                                              handles.plant.world_frame()).ravel()
        np.testing.assert_allclose(model.position(q), x, atol=1e-12)
        h = 1e-6
        J_fd = np.column_stack([(model.position(q + h * e) - model.position(q - h * e)) / (2 * h)
                                for e in np.eye(3)])
        np.testing.assert_allclose(model.jacobian(q), J_fd, atol=1e-8)


def test_gravity_regressor_is_the_gradient_of_the_potential_energy(arm):
    """g(q) = dU/dq, U from the plant's own potential energy, by central differences."""
    _, model = arm
    plant, context = model.plant, model.plant.CreateDefaultContext()

    def U(q):
        plant.SetPositions(context, q)
        return plant.CalcPotentialEnergy(context)
    h = 1e-6
    for q in CONFIGS:
        dU = np.array([(U(q + h * e) - U(q - h * e)) / (2 * h) for e in np.eye(3)])
        np.testing.assert_allclose(model.gravity(q), dU, atol=1e-6)
        np.testing.assert_allclose(model.gravity_regressor(q) @ model.gravity_basis.theta, dU, atol=1e-6)


def test_paper_arm_regressor_is_G_theta_g_up_to_an_invertible_map():
    model = RobotModel(default_urdf())
    assert model.is_paper_arm
    G_model = np.vstack([model.gravity_regressor(q) for q in CONFIGS])
    G_paper = np.vstack([am.gravity_regressor(q) for q in CONFIGS])
    assert G_model.shape[1] == 4  # docs/model.md §1: four identifiable gravity parameters
    A, *_ = np.linalg.lstsq(G_model, G_paper, rcond=None)
    np.testing.assert_allclose(G_model @ A, G_paper, atol=1e-12)
    assert abs(np.linalg.det(A)) > 1e-8
    np.testing.assert_allclose(A @ am.THETA_G, model.gravity_basis.theta, rtol=1e-9)


def test_second_arm_is_not_the_papers_and_reads_its_urdf():
    model = RobotModel(SECOND)
    assert not model.is_paper_arm
    np.testing.assert_array_equal(model.torque_limits, [40.0, 120.0, 20.0])
    np.testing.assert_array_equal(model.damping, [1.0, 1.8, 0.3])
    # tool point at q = 0: d along x, hanging 0.50 + 0.38 m below the shoulder
    np.testing.assert_allclose(model.position(np.zeros(3)), [0.2, 0.0, -0.88], atol=1e-12)
    # link 2's centre-of-mass offset along its own joint axis (x) cannot be identified
    assert "link2.h_x" not in " ".join(model.gravity_basis.names)


def test_ik_round_trip_on_the_branch_and_out_of_reach():
    model = RobotModel(SECOND)
    q_branch = np.deg2rad([-10.0, 110.0, -75.0])
    for dq in np.random.default_rng(3).uniform(-0.3, 0.3, (10, 3)):
        q = q_branch + dq
        q_ik = model.inverse_kinematics(model.position(q), q_branch)
        np.testing.assert_allclose(model.position(q_ik), model.position(q), atol=1e-9)
        np.testing.assert_allclose(q_ik, q, atol=1e-6)  # the same branch
    with pytest.raises(ValueError, match=r"IK target x = \[2.0, 0.0, 0.0\] m is out of reach"):
        model.inverse_kinematics([2.0, 0.0, 0.0], q_branch)
    paper = RobotModel(default_urdf())
    np.testing.assert_allclose(paper.inverse_kinematics(am.forward_kinematics(am.Q0), am.Q0), am.Q0, atol=1e-12)


def _variant(tmp_path, name, *replacements):
    text = Path(default_urdf()).read_text()
    for old, new in replacements:
        assert old in text, old
        text = text.replace(old, new, 1)
    path = tmp_path / f"{name}.urdf"
    path.write_text(text)
    return path


@pytest.mark.parametrize("name, replacements, message", [
    ("prismatic", [('<joint name="joint3" type="continuous">', '<joint name="joint3" type="prismatic">'),
                   ('<limit effort="15" velocity="100"/>', '<limit effort="15" velocity="100" lower="-1" upper="1"/>')],
     "needs 3 or more joints, all revolute"),
    ("two_joints", [('<joint name="joint3" type="continuous">', '<joint name="joint3" type="fixed">')],
     "needs 3 or more joints, all revolute"),
    ("no_tool", [('<link name="tool">', '<link name="flange">'), ('<child link="tool"/>', '<child link="flange"/>')],
     "no frame or link named 'tool'"),
    ("no_limit", [('<limit effort="15" velocity="100"/>', '')], "finite effort limit > 0"),
    ("tool_on_axis", [('''<child link="tool"/>
    <origin xyz="0 0 -0.45" rpy="0 0 0"/>''', '''<child link="tool"/>
    <origin xyz="0.1 0 0" rpy="0 0 0"/>''')], "the tool point lies on the axis of joint3"),
])
def test_urdfs_it_cannot_control_are_refused_naming_why(tmp_path, name, replacements, message):
    with pytest.raises(RobotModelError, match=message):
        RobotModel(_variant(tmp_path, name, *replacements))


def test_missing_or_broken_urdf(tmp_path):
    with pytest.raises(RobotModelError, match="no such file"):
        RobotModel(tmp_path / "none.urdf")
    broken = tmp_path / "broken.urdf"
    broken.write_text("<robot name='x'><link name='a'></robot>")
    with pytest.raises(RobotModelError, match="cannot parse it"):
        RobotModel(broken)


def test_gsf_presses_10_N_with_the_second_arm_inside_its_own_limits():
    from bounded_force.app.experiment import run
    from bounded_force.diagrams.closed_loop import build_closed_loop
    from bounded_force.diagrams.scenario import load_scenario, with_overrides

    scenario = with_overrides(load_scenario(URDF_DIR.parent / "scenarios" / "unequal_arm.yaml"), t_final=2.0)
    loop = build_closed_loop(scenario)
    assert loop.controller.adaptation.mode == "urdf"
    np.testing.assert_array_equal(scenario.T, [40.0, 120.0, 20.0])  # from its URDF
    r = run(scenario=scenario)
    n = scenario.plane.build().normal
    assert r.f_e[-1] @ -n == pytest.approx(10.0, rel=0.02)  # docs/model.md §4's 10 N, normal
    np.testing.assert_allclose(r.f_e[-1] - (r.f_e[-1] @ n) * n, 0.0, atol=1e-9)  # frictionless
    assert np.all(np.asarray(r.step_peaks["torque_commanded"]["run"]) < [40.0, 120.0, 20.0])
    # the controller's x is the model's, which is the plant's tool point
    np.testing.assert_allclose(r.x[-1], RobotModel(SECOND).position(r.q[-1]), atol=1e-12)


def test_a_tool_frame_of_another_name(tmp_path):
    from bounded_force.diagrams.closed_loop import build_closed_loop
    from bounded_force.diagrams.scenario import load_scenario

    path = _variant(tmp_path, "flange", ('<link name="tool">', '<link name="flange">'),
                    ('<child link="tool"/>', '<child link="flange"/>'))
    model = RobotModel(path, tool_frame="flange")
    np.testing.assert_allclose(model.position(am.Q0), am.forward_kinematics(am.Q0), atol=1e-12)
    scenario = load_scenario(overrides=[f"robot_urdf={path}", "tool_frame=flange"])
    loop = build_closed_loop(scenario)
    assert loop.plant.HasFrameNamed("flange") and not loop.plant.HasFrameNamed("tool")
    assert loop.controller_robot.is_paper_arm and loop.controller_robot.tool_frame.name() == "flange"


def test_an_arm_whose_tool_and_joints_have_other_names_runs_replays_and_is_checked(tmp_path, monkeypatch, capsys):
    """The replay and the tuning report used to assume a link "tool" and joints "joint1..3"."""
    from bounded_force.app.cli import main

    text = default_urdf().read_text()
    for old, new in (('<link name="tool">', '<link name="flange">'), ('<child link="tool"/>', '<child link="flange"/>'),
                     ('"joint1"', '"shoulder_yaw"'), ('"joint2"', '"shoulder_pitch"'), ('"joint3"', '"elbow"')):
        assert old in text
        text = text.replace(old, new)
    urdf = tmp_path / "renamed.urdf"
    urdf.write_text(text)
    monkeypatch.chdir(tmp_path)
    args = ["--set", f"robot_urdf={urdf}", "--set", "tool_frame=flange"]
    assert main(["run", "--t-final", "0.3", "--quiet", "--html", "r.html", *args]) == 0
    assert (tmp_path / "r.html").stat().st_size > 0
    assert main(["check-tuning", "--samples", "20", *args]) == 0
    out, err = capsys.readouterr()
    assert "Eq. (38)" in out and err == ""
