"""The rigid table (issue 40, items 2 and 7): a box under a compliant hydroelastic tip, the links'
collisions, and the slide's friction, tested as physical facts: a box's weight (m g), Drake's
elastic-foundation law for a sphere on a rigid face (f_n = kappa V, kappa = E / R), and Coulomb
sliding (deceleration mu g)."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.geometry import AddCompliantHydroelasticProperties, Box, HydroelasticContactRepresentation, Sphere
from pydrake.math import RigidTransform
from pydrake.multibody.math import SpatialVelocity
from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlantConfig
from pydrake.multibody.tree import SpatialInertia
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from bounded_force.arm_model import GRAVITY, Plane
from bounded_force.diagrams.arm_plant import (TOOL_RADIUS, TableContact, _contact_properties, add_arm_and_plane,
                                              register_surface, tip_properties)
from bounded_force.diagrams.scenario import load_scenario
from bounded_force.errors import InputError
from bounded_force.metrics import STICK_SPEED, slide_indices

FLAT = Plane(origin=np.zeros(3), rotation=np.eye(3), stiffness=1e5)  # the table's top face z = 0 (+ TOOL_RADIUS)
TABLE = TableContact(geometry="box", box_size=(1.0, 1.0, 0.05), contact_model="hydroelastic")
TOP = -TOOL_RADIUS  # the box's top face: the plane shifted by the tool sphere's radius


def _rig(*, body_shape, body_props, mass, time_step, mu=0.0):
    """A free body over the table, registered as the station registers it (register_surface)."""
    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlant(MultibodyPlantConfig(time_step=time_step, contact_model="hydroelastic_with_fallback",
                                                      discrete_contact_approximation="sap"), builder)
    plant.mutable_gravity_field().set_gravity_vector([0.0, 0.0, -GRAVITY])
    register_surface(plant, FLAT, TABLE, _contact_properties(2e5, friction=mu))
    body = plant.AddRigidBody("body", SpatialInertia.SolidBoxWithMass(mass, 0.05, 0.05, 0.05))
    plant.RegisterCollisionGeometry(body, RigidTransform(), body_shape, "body", body_props)
    plant.Finalize()
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    return plant, body, diagram, context, plant.GetMyMutableContextFromRoot(context)


def _force_on_body(plant, plant_context) -> np.ndarray:
    results = plant.get_contact_results_output_port().Eval(plant_context)
    f = np.zeros(3)
    for i in range(results.num_hydroelastic_contacts()):
        info = results.hydroelastic_contact_info(i)
        sign = -1.0 if info.contact_surface().id_M() == plant.GetCollisionGeometriesForBody(
            plant.world_body())[0] else 1.0  # F_Ac_W acts on the body of id_M
        f += sign * info.F_Ac_W().translational()
    return f


def _box_props(mu=0.0):
    props = _contact_properties(2e5, friction=mu)
    AddCompliantHydroelasticProperties(resolution_hint=0.05, hydroelastic_modulus=1e7, properties=props)
    return props


def test_a_box_resting_on_the_table_carries_its_weight():
    mass = 1.3
    plant, body, diagram, context, pc = _rig(body_shape=Box(0.05, 0.05, 0.05), body_props=_box_props(),
                                             mass=mass, time_step=0.001)
    plant.SetFreeBodyPose(pc, body, RigidTransform([0.0, 0.0, TOP + 0.025 + 1e-4]))
    Simulator(diagram, context).AdvanceTo(1.0)
    f = _force_on_body(plant, pc)
    assert abs(f[2] - mass * GRAVITY) < 1e-3 * mass * GRAVITY, f
    assert np.linalg.norm(f[:2]) < 1e-6


def test_a_sliding_box_decelerates_at_mu_g_and_its_friction_is_mu_times_its_weight():
    mu, v0 = 0.3, 0.4
    plant, body, diagram, context, pc = _rig(body_shape=Box(0.05, 0.05, 0.05), body_props=_box_props(mu),
                                             mass=1.0, time_step=0.001, mu=mu)
    plant.SetFreeBodyPose(pc, body, RigidTransform([0.0, 0.0, TOP + 0.025 - 1e-4]))
    simulator = Simulator(diagram, context)
    simulator.AdvanceTo(0.02)  # settled on its face
    plant.SetFreeBodySpatialVelocity(pc, body, SpatialVelocity(np.zeros(3), [v0, 0.0, 0.0]))
    t0 = context.get_time()
    simulator.AdvanceTo(t0 + 0.05)  # still sliding: v0 / (mu g) = 0.136 s to stop
    v = plant.EvalBodySpatialVelocityInWorld(pc, body).translational()[0]
    f = _force_on_body(plant, pc)
    assert (v0 - v) / 0.05 == pytest.approx(mu * GRAVITY, rel=0.02)
    assert -f[0] / f[2] == pytest.approx(mu, rel=0.01)  # the friction opposes the motion


def _tip_force(delta, *, modulus, hint, R=TOOL_RADIUS):
    """Drake's normal force on the compliant tip sphere, its centre delta inside the top face."""
    props = tip_properties(TableContact(contact_model="hydroelastic", tip_modulus=modulus, tip_resolution_hint=hint,
                                        geometry="box"), _contact_properties(2e5))
    plant, body, diagram, context, pc = _rig(body_shape=Sphere(R), body_props=props, mass=0.1, time_step=0.0)
    plant.SetFreeBodyPose(pc, body, RigidTransform([0.0013, 0.0007, TOP + R - delta]))
    query = plant.get_geometry_query_input_port().Eval(pc)
    assert len(query.ComputeContactSurfaces(HydroelasticContactRepresentation.kPolygon)) == 1
    return _force_on_body(plant, pc)[2]


def _sphere_law(delta, modulus, R=TOOL_RADIUS):
    """p = E (1 - r / R) integrated over the disc the face cuts at depth delta: with h = R - delta,
    f = pi E [(R^2 - h^2) - 2 (R^3 - h^3) / (3 R)] = pi E delta^2 (1 - 2 delta / (3 R)); Drake's
    "Estimation of Hydroelastic Parameters" gives its leading term, pi E x^2."""
    h = R - delta
    return np.pi * modulus * ((R * R - h * h) - 2.0 * (R ** 3 - h ** 3) / (3.0 * R))


@pytest.mark.parametrize("delta", [1.5e-4, 3e-4])
def test_the_tip_pressed_indents_as_the_hydroelastic_sphere_law_says(delta):
    # a fine mesh (0.3 mm on the 10 mm sphere): its facets sit under 2e-6 m inside the sphere
    assert _tip_force(delta, modulus=1e8, hint=3e-4) == pytest.approx(_sphere_law(delta, 1e8), rel=0.025)


def test_the_rigid_table_scenarios_tip_is_stiffer_than_1e5_n_per_m_at_10_n():
    scenario = load_scenario("scenarios/panda_rigid_table.yaml")
    E, hint = scenario.plane.tip_modulus, scenario.plane.tip_resolution_hint
    lo, hi = 1e-4, 6e-4  # the depth at which the scenario's mesh carries 10 N (bisection)
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if _tip_force(mid, modulus=E, hint=hint) < 10.0 else (lo, mid)
    step = 1e-6
    k = (_tip_force(hi + step, modulus=E, hint=hint) - _tip_force(hi - step, modulus=E, hint=hint)) / (2 * step)
    # d/dx of pi E x^2 at pi E x^2 = f: 2 sqrt(pi E f); the coarse mesh shifts x, not this slope
    assert k == pytest.approx(2.0 * np.sqrt(np.pi * E * 10.0), rel=0.05)
    assert k >= 1e5
    # the controllers' nominal k is the secant f / delta there, where their k delta is exact
    assert scenario.plane.stiffness == pytest.approx(10.0 / hi, rel=2e-3)
    assert scenario.x_d[2] == pytest.approx(scenario.plane.origin[2] - hi, abs=1e-5)


def _panda_over_a_table(links_collide: bool):
    """The Panda at q = 0 (straight up) with a table's top at z = 0.5 m, through its links."""
    builder = DiagramBuilder()
    handles = add_arm_and_plane(builder, urdf_path="urdf/panda.urdf", time_step=0.001,
                                plane=Plane(origin=np.array([0.0, 0.0, 0.5]), rotation=np.eye(3), stiffness=1e5),
                                table=TableContact(geometry="box", box_size=(1.0, 1.0, 0.05),
                                                   links_collide=links_collide))
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    query = handles.plant.get_geometry_query_input_port().Eval(handles.plant.GetMyContextFromRoot(context))
    pairs = {frozenset((p.id_A, p.id_B)) for p in query.ComputePointPairPenetration()}
    return handles, pairs


def test_the_links_touch_the_table_only_where_the_scenario_says():
    handles, pairs = _panda_over_a_table(True)
    assert any(frozenset((handles.plane_geometry, g)) in pairs for g in handles.link_geometries)
    assert all(len(p) == 2 and handles.plane_geometry in p for p in pairs)  # never a link with a link
    handles, pairs = _panda_over_a_table(False)
    assert handles.link_geometries == () and not pairs


def test_slide_indices_count_stick_slip_from_the_tips_speed():
    t = np.arange(0.0, 0.4, 0.001)
    speed = np.where((t % 0.2) < 0.1, 0.0, 0.05)  # stuck 0.1 s, slides 0.1 s, stuck, slides
    x = np.c_[np.cumsum(speed) * 0.001, np.zeros_like(t), np.zeros_like(t)]
    f_e = np.c_[np.full_like(t, 3.0), np.zeros_like(t), np.full_like(t, -10.0)]
    out = slide_indices(t, f_e, [0.0, 0.0, -10.0], [0.0, 0.0, 1.0], 0.0, t[-1], x=x)
    assert out["slide_stick_slip"] == 1  # stuck again once after it first slid
    assert out["slide_stick_fraction"] == pytest.approx(0.5, abs=0.01)
    assert out["slide_friction_ratio"] == pytest.approx(0.3)
    assert out["slide_friction_force_mean"] == pytest.approx(3.0)
    assert STICK_SPEED < 0.05


@pytest.mark.parametrize("overrides, says", [
    (["plant.time_step=0"], "plane.contact_model hydroelastic needs a discrete plant"),
    (["plane.geometry=half_space"], "needs plane.geometry box"),
    (["plane.box_size=[0.6, 0.8]"], "plane.box_size must be 3 numbers"),
    (["plane.contact_model=soft"], "plane.contact_model must be one of point, hydroelastic"),
])
def test_bad_table_settings_are_refused_in_one_line(overrides, says):
    with pytest.raises(InputError, match=says) as err:
        load_scenario("scenarios/panda_rigid_table.yaml", overrides=overrides)
    assert "\n" not in str(err.value)


def test_bounce_counts_each_loss_of_contact_after_the_first_touch():
    from bounded_force.metrics import bounce_indices

    t = np.arange(0.0, 1.0, 0.01)
    f_n = np.where((t >= 0.2) & ~((t >= 0.3) & (t < 0.35)) & ~((t >= 0.5) & (t < 0.6)), 10.0, 0.0)
    out = bounce_indices(t, f_n)
    assert out["contact_losses"] == 2
    assert out["contact_lost_s"] == pytest.approx(0.15, abs=1e-9)
    assert bounce_indices(t, np.zeros_like(t)) == {"contact_losses": None, "contact_lost_s": None}


def test_a_stiffness_on_the_hydroelastic_table_sets_the_tips_modulus_and_the_nominal_secant():
    scenario = load_scenario("scenarios/panda_rigid_table.yaml")
    for k in (1e4, 1e6):
        plane = scenario.plane.with_stiffness(k, push=scenario.f_d_normal)
        assert 2.0 * np.sqrt(np.pi * plane.tip_modulus * 10.0) == pytest.approx(k, rel=1e-12)
        # the nominal: the secant of the tip's mesh at 10 N, below the exact sphere's k / 2
        depth = 10.0 / plane.stiffness
        assert _tip_force(depth, modulus=plane.tip_modulus, hint=plane.tip_resolution_hint) == pytest.approx(10.0,
                                                                                                            rel=1e-3)
        assert plane.stiffness < k / 2


def test_analyze_linearizes_a_frictional_contact_without_its_friction_and_says_so():
    from conftest import cli_in_process

    r = cli_in_process("analyze", "--set", "plane.friction=0.3", "--set", "t_final=1.5")
    assert r.returncode == 0, r.stderr
    assert "note: the contact is linearized without its friction 0.3" in r.stdout


def test_the_rigid_tables_gains_pass_check_tuning_strict():
    """The shipped GSF gains, their stiffness terms at the table's nominal (the tip's secant), meet
    the paper's certificate for the file's uncertainty set (docs/arms.md says what tune adds)."""
    from conftest import cli_in_process

    r = cli_in_process("check-tuning", "--scenario", "scenarios/panda_rigid_table.yaml", "--strict", "--quiet")
    assert r.returncode == 0, r.stdout[-400:]
    assert "all conditions hold" in r.stdout
