"""The compiled law on any arm (the GSF law on the arm's product-of-exponentials closed form,
n joints) against the plant's own kinematics and the paper's equations written out."""

import re
from pathlib import Path

import numpy as np
import pytest

from bounded_force import arm_model as am
from bounded_force.chain_model import chain_model
from bounded_force.robot_model import RobotModel
from bounded_force.systems.gsf_controller import GsfAdaptiveController
from bounded_force.settings import GsfParams

from conftest import chain_urdf, random_regular_configurations
from gsf_oracle import plant_law

URDF_DIR = Path(__file__).resolve().parents[1] / "urdf"
# The generic path's compiled law: on one pytest worker, so that numba compiles it once there
# (a fresh clone's first compile takes ~9 s; the others then load it from its cache).
pytestmark = pytest.mark.xdist_group("generic")
SECOND = URDF_DIR / "unequal_3dof.urdf"


@pytest.fixture(scope="module")
def skewed(tmp_path_factory):
    """The second arm with a tilted joint-2 axis, a rotated joint-3 origin, and its joints
    listed in the file in reverse order."""
    text = SECOND.read_text()
    text = text.replace('<origin xyz="0.2 0 0" rpy="0 0 0"/>\n    <axis xyz="1 0 0"/>',
                        '<origin xyz="0.2 0.03 0.01" rpy="0.1 0 0.2"/>\n    <axis xyz="0.6 0.8 0"/>', 1)
    text = text.replace('<origin xyz="0 0 -0.5" rpy="0 0 0"/>\n    <axis xyz="1 0 0"/>',
                        '<origin xyz="0.01 0 -0.5" rpy="0 0.3 0"/>\n    <axis xyz="1 0 0"/>', 1)
    joints = re.findall(r'<joint name="joint\d" type=.*?</joint>', text, re.S)
    assert len(joints) == 3
    for j in joints:
        text = text.replace(j, "")
    text = text.replace("</robot>", "\n".join(reversed(joints)) + "\n</robot>")
    path = tmp_path_factory.mktemp("skewed") / "skewed.urdf"
    path.write_text(text)
    return RobotModel(path)


@pytest.mark.parametrize("which", ["paper", "second", "skewed"])
def test_the_closed_form_is_the_plants_kinematics_and_gravity(which, skewed):
    robot = {"paper": RobotModel(URDF_DIR / "anthropomorphic_3dof.urdf"), "second": RobotModel(SECOND),
             "skewed": skewed}[which]
    model = chain_model(robot)  # checked at 12 points on building; here at 200 more
    for q in np.random.default_rng(5).uniform(-np.pi, np.pi, (200, 3)):
        x, J, G = model.terms(q)
        np.testing.assert_allclose(x, robot.position(q), rtol=0, atol=1e-12)
        np.testing.assert_allclose(J, robot.jacobian(q), rtol=0, atol=1e-12)
        np.testing.assert_allclose(G, robot.gravity_regressor(q), rtol=0, atol=1e-11)
        np.testing.assert_allclose(G @ robot.gravity_basis.theta, robot.gravity(q), rtol=0, atol=1e-10)
        M = robot.mass_matrix(q)  # Drake's CalcMassMatrix
        np.testing.assert_allclose(model.mass_matrix(q), M, rtol=0, atol=1e-12 * np.abs(M).max())


def _states(controller, rng, n=100):
    """Random states at configurations away from the arm's singularities."""
    for q in random_regular_configurations(n, seed=int(rng.integers(1000))):
        if np.linalg.svd(controller.robot.jacobian(q), compute_uv=False)[-1] < 0.02:
            continue
        qdot, f_e = rng.uniform(-5, 5, 3), rng.uniform(-30, 30, 3)
        phi = controller.adaptation.phi0() + rng.normal(0, 0.2, controller.adaptation.num_params)
        yield q, qdot, f_e, phi


@pytest.mark.parametrize("which", ["second", "skewed"])
def test_the_compiled_law_equals_the_law_on_the_plants_model(which, skewed):
    robot = RobotModel(SECOND) if which == "second" else skewed
    _assert_the_papers_law(robot, seed=6)


def _assert_the_papers_law(robot, seed):
    """u and phidot of the compiled law equal the paper's equations on the plant's model
    (tests/gsf_oracle.py) to 1e-10 over random states."""
    x_d, f_d = robot.position(am.Q0), np.array([0.0, 5.0, -8.66])
    controller = GsfAdaptiveController(GsfParams(), x_d=x_d, f_d=f_d, robot=robot)
    for q, qdot, f_e, phi in _states(controller, np.random.default_rng(seed)):
        u, phidot = controller.compute(q, qdot, f_e, phi)
        ref_u, ref_phidot = plant_law(controller, q, qdot, f_e, phi, x_d, f_d, am.Plane())
        np.testing.assert_allclose(u, ref_u, rtol=1e-10, atol=1e-9)
        np.testing.assert_allclose(phidot, ref_phidot, rtol=1e-10, atol=1e-6)


def test_on_the_paper_arm_the_compiled_law_is_the_papers_on_the_plant():
    _assert_the_papers_law(RobotModel(URDF_DIR / "anthropomorphic_3dof.urdf"), seed=7)


@pytest.mark.parametrize("n", [4, 7])
def test_an_arm_of_n_joints_its_closed_form_and_law(n, tmp_path):
    """chain_model and the GSF law for n joints: x, J (3 x n), G (n x r) and M (n x n) equal the plant's;
    with theta_hat the URDF's, at x = x_d, f = f_d, at rest and off the plane, u = g(q) (Drake's
    gravity); and the adaptation's gravity rows are -Gamma G^T J^+ w (J^+ the least-norm inverse)."""
    path = tmp_path / f"chain{n}.urdf"
    path.write_text(chain_urdf(n, seed=n))
    robot = RobotModel(path)
    assert robot.num_joints == n and not robot.is_paper_arm
    model = chain_model(robot)
    rng = np.random.default_rng(n)
    plane = am.Plane(origin=[0.0, 0.0, -10.0])  # far below: no contact
    for q in rng.uniform(-np.pi, np.pi, (30, n)):
        x, J, G = model.terms(q)
        np.testing.assert_allclose(x, robot.position(q), rtol=0, atol=1e-12)
        np.testing.assert_allclose(J, robot.jacobian(q), rtol=0, atol=1e-12)
        np.testing.assert_allclose(G @ robot.gravity_basis.theta, robot.gravity(q), rtol=0, atol=1e-10)
        M = robot.mass_matrix(q)  # Drake's CalcMassMatrix, n x n
        np.testing.assert_allclose(model.mass_matrix(q), M, rtol=0, atol=1e-12 * np.abs(M).max())
        controller = GsfAdaptiveController(GsfParams(), x_d=x, f_d=np.zeros(3), robot=robot, plane=plane)
        phi0 = controller.adaptation.phi0()
        u, _ = controller.compute(q, np.zeros(n), np.zeros(3), phi0)
        np.testing.assert_allclose(u, robot.gravity(q), rtol=1e-9, atol=1e-9)
        qdot = rng.uniform(-1, 1, n)
        u, phidot = controller.compute(q, qdot, np.zeros(3), phi0)
        s_D = np.clip(np.asarray(GsfParams().K_D) * (J @ qdot), -np.asarray(GsfParams().M_D), GsfParams().M_D)
        np.testing.assert_allclose(u, robot.gravity(q) - J.T @ s_D, rtol=1e-9, atol=1e-9)
        r = len(robot.gravity_basis.theta)
        z = np.linalg.pinv(J) @ (J @ qdot)  # eps (s_P + s_F) = 0 here
        np.testing.assert_allclose(phidot[:r], -controller.adaptation.Gamma[:r] * (G.T @ z), rtol=1e-8, atol=1e-9)


def test_the_generic_fused_force_is_the_ideal_sensors():
    """Noise-free, the generic path too computes f_e = k delta (-n) (model §2) from its own
    x(q) instead of reading the sensor."""
    robot = RobotModel(SECOND)
    plane = am.Plane()
    args = dict(x_d=robot.position(am.Q0), f_d=[0.0, 5.0, -8.66], robot=robot, plane=plane)
    fused, fed = GsfAdaptiveController(ideal_force_stiffness=2000.0, **args), GsfAdaptiveController(**args)
    rng = np.random.default_rng(9)
    inside = 0
    for q, qdot, _, phi in _states(fed, rng):
        if rng.random() < 0.7:  # near the surface, inside or outside it
            target = plane.surface_point(robot.position(q)) - rng.uniform(-0.01, 0.01) * plane.normal
            try:
                moved = robot.inverse_kinematics(target, q)
                if np.linalg.svd(robot.jacobian(moved), compute_uv=False)[-1] > 0.02:
                    q = moved
            except ValueError:
                pass
        f_e = plane.force_on_surface(robot.position(q))
        inside += np.linalg.norm(f_e) > 0
        a, b = fused.compute(q, qdot, None, phi), fed.compute(q, qdot, f_e, phi)
        np.testing.assert_allclose(a[0], b[0], rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(a[1], b[1], rtol=1e-12, atol=1e-6)
    assert inside > 20
