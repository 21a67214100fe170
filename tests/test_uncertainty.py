"""The stated uncertainty set (issue 39, item 3): the gravity parameters' bounds M_a and B_g are
the worst case over a payload range and a band on the identified link parameters, checked by
sampling the set in Pinocchio (perturbed URDFs, a payload link), not by this code's algebra."""

import re
import xml.etree.ElementTree as ET

import numpy as np
import pinocchio as pin
import pytest

from bounded_force import uncertainty
from bounded_force.app.commands.check_tuning import check_tuning, gravity_bound
from bounded_force.diagrams.scenario import load_scenario
from bounded_force.settings import UncertaintyConfig
from bounded_force.systems.gsf_controller import adaptation
from test_real_arms import _pin_order, _pin_q
from conftest import refusal

PANDA = "scenarios/panda_table.yaml"
# The Panda's file in the URDF mode (the gravity bounds from the rule or a set, not given) with its
# hand-chosen gains of before tune (issue 39): the orientation and posture bounds, the large P, F, D
URDF_MODE = ["gsf.gravity_parameters=urdf", "gsf.M_a=[58,1,3,1,0,0,12000]", "gsf.L_a=[]",
             "gsf.Gamma=[25,3.5,24.5,6,1,1,5.2e7]", "gsf.theta_hat0=[51,0.1,1.2,0.4,0,0,10000]",
             "uncertainty.kind=rule"]
HAND_GAINS = ["gsf.M_R=[1,1,1]", "gsf.M_W=[0.5,0.5,0.5]", "gsf.M_N=0.3", "gsf.M_Nd=0.2", "gsf.M_P=[15,15,25]",
              "gsf.M_F=[1,1,20]", "gsf.M_D=[5,5,30]", "gsf.M_e=[0,0,0.005]"]
STATED = UncertaintyConfig(kind="stated", payload_mass_max=1.0, payload_com_radius=0.05, link_parameter_band=0.1)


def _member(urdf_text: str, rng, config, tool_point) -> str:
    """A URDF of one member of the set: each link's mass and first moment m c moved within the
    band (independently), and a payload link of mass in [0, m_max] fixed to the tool with its
    centre of mass within the radius of the tool point."""
    root = ET.fromstring(urdf_text)
    for link in root.iter("link"):
        inertial = link.find("inertial")
        if inertial is None:
            continue
        mass = inertial.find("mass")
        origin = inertial.find("origin")
        m = float(mass.get("value"))
        c = np.array([float(v) for v in origin.get("xyz").split()])
        band = config.link_parameter_band
        m2 = m * (1 + rng.uniform(-band, band))
        h2 = m * c + np.abs(m * c) * rng.uniform(-band, band, 3)
        mass.set("value", repr(float(m2)))
        origin.set("xyz", " ".join(repr(float(v)) for v in h2 / m2))
    d = rng.normal(size=3)
    d *= config.payload_com_radius * rng.uniform() ** (1 / 3) / np.linalg.norm(d)
    _add_payload(root, max(config.payload_mass_max * rng.uniform(), 1e-12), tool_point + d)
    return ET.tostring(root, encoding="unicode")


def _add_payload(root, mass: float, at) -> None:
    """A point-like payload link of `mass` kg fixed to the tool at `at` (the tool frame's)."""
    ET.SubElement(root, "link", name="payload").append(ET.fromstring(
        f'<inertial><origin xyz="0 0 0"/><mass value="{float(mass)!r}"/>'
        f'<inertia ixx="1e-9" iyy="1e-9" izz="1e-9" ixy="0" ixz="0" iyz="0"/></inertial>'))
    joint = ET.SubElement(root, "joint", name="payload_joint", type="fixed")
    ET.SubElement(joint, "parent", link="tool")
    ET.SubElement(joint, "child", link="payload")
    ET.SubElement(joint, "origin", xyz=" ".join(repr(float(v)) for v in at))


def test_sampled_members_of_the_set_lie_inside_the_bounds_and_the_worst_case_is_reached():
    """40 members of the Panda's set (1 kg within 5 cm of the tool point, +-10 % on the links):
    the base parameters that reproduce each one's Pinocchio gravity (least squares on this
    robot's regressor G(q) over 30 q) lie inside [low, high]; the bound's members (a box corner,
    the full payload along w_l) reach it; M_a = 1.01 x the worst case; and Pinocchio's |g_i(q)| of
    every member stays under Eq. (11n)'s B_g."""
    scenario = load_scenario(PANDA, overrides=URDF_MODE)
    robot = scenario.robot_model()
    low, high = uncertainty.base_parameter_intervals(robot, STATED)
    text = robot.urdf_path.read_text()
    rng = np.random.default_rng(11)
    Q = np.random.default_rng(12).uniform(np.maximum(robot.position_limits[0], -np.pi),
                                          np.minimum(robot.position_limits[1], np.pi), (30, 7))
    G = np.vstack([robot.gravity_regressor(q) for q in Q])
    tool_point = np.zeros(3)  # the tool frame's own origin
    ad = adaptation(scenario.gsf, robot, scenario.plane.build(), STATED)
    B_g = gravity_bound(robot, ad, ad.M_a)
    r = len(low)
    assert ad.mode == "stated" and np.allclose(ad.M_a[:r], 1.01 * np.maximum(np.abs(low), np.abs(high)))
    worst_seen = np.zeros(7)
    for _ in range(40):
        member = _member(text, rng, STATED, tool_point)
        model = pin.buildModelFromXML(member)
        data, order = model.createData(), _pin_order(robot, model)
        g = np.concatenate([pin.computeGeneralizedGravity(model, data, _pin_q(robot, model, q))[order] for q in Q])
        theta, *_ = np.linalg.lstsq(G, g, rcond=None)
        assert np.all(theta >= low - 1e-7) and np.all(theta <= high + 1e-7)
        worst_seen = np.maximum(worst_seen, np.abs(g.reshape(len(Q), 7)).max(axis=0))
    assert np.all(worst_seen <= B_g + 1e-9), (worst_seen, B_g)
    # the upper end of the widest interval is reached: the member at the bound's corner (each link
    # parameter at its band's end by the sign of its coefficient, the full payload along w_l)
    P = robot.gravity_basis.projection
    l = int(np.argmax(high - low))
    corner = _corner(text, robot, P[l], STATED)
    model = pin.buildModelFromXML(corner)
    data, order = model.createData(), _pin_order(robot, model)
    g = np.concatenate([pin.computeGeneralizedGravity(model, data, _pin_q(robot, model, q))[order] for q in Q])
    theta, *_ = np.linalg.lstsq(G, g, rcond=None)
    assert theta[l] == pytest.approx(high[l], rel=1e-6)


def _corner(urdf_text, robot, row, config) -> str:
    """The member of the set at the upper end of base parameter `row` (its coefficients on pi)."""
    root = ET.fromstring(urdf_text)
    names = [body.name() for body in robot.bodies]
    for link in root.iter("link"):
        inertial = link.find("inertial")
        if inertial is None or link.get("name") not in names:
            continue
        b = names.index(link.get("name"))
        mass, origin = inertial.find("mass"), inertial.find("origin")
        m = float(mass.get("value"))
        h = m * np.array([float(v) for v in origin.get("xyz").split()])
        band = config.link_parameter_band
        m2 = m * (1 + band * np.sign(row[4 * b]))
        h2 = h + band * np.sign(row[4 * b + 1:4 * b + 4]) * np.abs(h)
        mass.set("value", repr(float(m2)))
        origin.set("xyz", " ".join(repr(float(v)) for v in h2 / m2))
    b = uncertainty.tool_body_position(robot)
    w = row[4 * b + 1:4 * b + 4]
    if row[4 * b] + config.payload_com_radius * np.linalg.norm(w) > 0:  # the tool point is the tool frame's origin
        _add_payload(root, config.payload_mass_max, config.payload_com_radius * w / np.linalg.norm(w))
    return ET.tostring(root, encoding="unicode")


def test_the_stated_set_lowers_the_panda_gravity_bound_and_no_joint_is_impossible():
    """On the Panda the fallback rule's B_g (84.9 N m at joint 2, 8.96 at joint 5) left nothing of
    T_2 = 87 and T_5 = 12 N m ("impossible"). The stated set (1 kg within 5 cm, +-10 %) leaves room
    at every joint; the report names where the bounds come from."""
    scenario = load_scenario(PANDA, overrides=URDF_MODE + HAND_GAINS)
    args = dict(q0=scenario.q0, x_d=scenario.x_d, plane=scenario.plane.build(), torque_limits=scenario.T,
                robot=scenario.robot_model(), samples=20, pose=True)
    rule = check_tuning(scenario.gsf, **args)
    stated = check_tuning(scenario.gsf, uncertainty=STATED, **args)
    impossible = [c for c in rule.checks if not c.holds and c.advice.startswith("impossible at joint")]
    assert {c.name for c in impossible} == {"Eq. (38) at joint 2", "Eq. (38) at joint 5"}
    assert not [c for c in stated.checks if not c.holds and c.advice.startswith("impossible at joint")]
    b_g = {c.name: c.lhs for c in stated.checks if c.name.startswith("Eq. (11)")}
    assert b_g["Eq. (11) B_g2^Ma < T_2"] < 70 and b_g["Eq. (11) B_g5^Ma < T_5"] < 6


def test_a_bad_uncertainty_is_one_line():
    for override, field in (("uncertainty.kind=guessed", "uncertainty.kind"),
                            ("uncertainty.link_parameter_band=2", "uncertainty.link_parameter_band"),
                            ("uncertainty.payload_mass_max=-1", "uncertainty.payload_mass_max")):
        assert field in refusal(PANDA, [override])
    assert re.search("rule", UncertaintyConfig().kind)


def test_the_payload_envelope_is_where_the_certificate_stops_holding():
    """check-tuning's payload envelope (issue 39, item 5): small bounds on the Panda (the contact
    term sized for 10,000 N/m) stay certified up to some payload m*; just under it Eqs. (10), (11),
    (38) all hold, just over it the named joint's Eq. (38) fails; with no room at 0 kg it says so."""
    import dataclasses

    from bounded_force.app.commands.check_tuning import (ENVELOPE_TOLERANCE_KG, PAPER_CONSTANTS, payload_envelope,
                                                         region_box)

    scenario = load_scenario(PANDA, overrides=URDF_MODE + [
        "gsf.M_P=[2,2,2]", "gsf.M_F=[0.5,0.5,3]", "gsf.M_D=[1,1,3]", "gsf.M_e=[0,0,0.0012]",
        "gsf.M_a=[58,1,3,1,0,0,12000]", "gsf.M_N=0.1", "gsf.M_Nd=0.1", "gsf.M_R=[0.3,0.3,0.3]",
        "gsf.M_W=[0.2,0.2,0.2]"])
    robot, plane = scenario.robot_model(), scenario.plane.build()
    box = region_box(robot, scenario.q0, scenario.x_d, STATED)  # B_g over the task region, as check-tuning's
    envelope = payload_envelope(scenario.gsf, scenario.T, robot=robot, plane=plane, pose=True, uncertainty=STATED,
                                box=box)
    joint = envelope["binding_joint"]
    assert 0.1 < envelope["mass"] < 10.0 and joint is not None

    def gravity_checks(mass):
        report = check_tuning(scenario.gsf, q0=scenario.q0, x_d=scenario.x_d, plane=plane, torque_limits=scenario.T,
                              robot=robot, pose=True, constants=PAPER_CONSTANTS,  # (Eq. 29's: not read here)
                              uncertainty=dataclasses.replace(STATED, payload_mass_max=mass))
        return {c.name: c.holds for c in report.checks if c.name.startswith(("Eq. (10)", "Eq. (11)", "Eq. (38)"))}
    assert all(gravity_checks(envelope["mass"]).values())
    beyond = gravity_checks(envelope["mass"] + 2 * ENVELOPE_TOLERANCE_KG)
    assert not beyond[f"Eq. (38) at joint {joint}"] and sum(not v for v in beyond.values()) == 1
    none = payload_envelope(load_scenario(PANDA, overrides=URDF_MODE + HAND_GAINS).gsf, scenario.T, robot=robot,
                            plane=plane, pose=True, uncertainty=STATED, box=box)
    assert none["mass"] is None  # the hand-chosen bounds: not certified even with no payload


def test_a_run_that_leaves_the_certified_task_region_says_so():
    """With a stated set, check-tuning's B_g covers the task region only (the joint box of q(0) and
    IK(x_d), +-10 deg); the shipped Panda run stays inside it (no warning), and a record with joint 1
    at 25 deg (its box is about +-10 deg around 0) is warned about in one line naming the joint."""
    from bounded_force.app.experiment import run

    stated = ["uncertainty.kind=stated", "uncertainty.payload_mass_max=0.5", "uncertainty.payload_com_radius=0.05",
              "uncertainty.link_parameter_band=0.1", "noise.kind=none", "t_final=0.3"]
    inside = run(scenario=load_scenario(PANDA, overrides=stated))
    assert not [w for w in inside.warnings if "task region" in w]
    from bounded_force.app.experiment import region_warning

    q = np.tile(np.deg2rad([25.0, -13.62, 0.0, -135.47, 0.0, 121.85, 45.0]), (3, 1))
    line = region_warning(load_scenario(PANDA, overrides=stated), q)
    assert line is not None and "joint 1 at 25.00 deg" in line and "\n" not in line
