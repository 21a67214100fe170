"""The generic path (any arm: the GSF law compiled on the arm's product-of-exponentials
closed form) against the plant's own kinematics and against the paper arm's kernel."""

import re
from pathlib import Path

import numpy as np
import pytest

from bounded_force import arm_model as am
from bounded_force.chain_model import chain_model
from bounded_force.robot_model import RobotModel
from bounded_force.systems.gsf_controller import GsfAdaptiveController
from bounded_force.settings import GsfParams

from conftest import random_regular_configurations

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
    controller = GsfAdaptiveController(GsfParams(), x_d=robot.position(am.Q0), f_d=[0.0, 5.0, -8.66],
                                       robot=robot)
    assert not controller.fast_path
    _assert_equal_laws(controller, controller.compute, controller.compute_generic, seed=6)


def _assert_equal_laws(controller, ours, reference, seed):
    """u and phidot of two computations of the law agree to 1e-10 over random states."""
    for q, qdot, f_e, phi in _states(controller, np.random.default_rng(seed)):
        a, b = ours(q, qdot, f_e, phi), reference(q, qdot, f_e, phi)
        np.testing.assert_allclose(a.u, b.u, rtol=1e-10, atol=1e-9)
        np.testing.assert_allclose(a.phidot, b.phidot, rtol=1e-10, atol=1e-6)


def test_on_the_paper_arm_the_generic_path_equals_the_kernel():
    x_d, f_d = [0.307, 0.658, -0.335], [0.0, 5.0, -8.66]
    fast = GsfAdaptiveController(x_d=x_d, f_d=f_d)
    generic = GsfAdaptiveController(x_d=x_d, f_d=f_d, generic=True)
    assert fast.fast_path and not generic.fast_path
    _assert_equal_laws(fast, generic.compute, fast.compute, seed=7)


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
        np.testing.assert_allclose(a.u, b.u, rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(a.phidot, b.phidot, rtol=1e-12, atol=1e-6)
    assert inside > 20
