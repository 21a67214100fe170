"""Adds the paper's arm (from URDF) and its compliant inclined plane to a builder."""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydrake.geometry import (
    AddCompliantHydroelasticProperties,
    AddContactMaterial,
    AddRigidHydroelasticProperties,
    Box,
    HalfSpace,
    ProximityProperties,
    CollisionFilterDeclaration,
    GeometrySet,
    Role,
    RoleAssign,
    SceneGraphConfig,
)
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.tree import SpatialInertia, UnitInertia
from pydrake.multibody.plant import (
    AddMultibodyPlant,
    CoulombFriction,
    MultibodyPlant,
    MultibodyPlantConfig,
)

from bounded_force import default_urdf
from bounded_force.arm_model import GRAVITY, Plane
from bounded_force.robot_model import CONTACT_RADIUS, parse_arm
from bounded_force.systems.contact_force_sensor import ContactForceSensor
from bounded_force.systems.contact_results_sensor import force_on_surface
from bounded_force.systems.contact_spring import ContactSpring

TOOL_FRAME = "tool"  # the default tool frame: the URDF link named "tool"


class _DropDeformableHalfSpaceWarning(logging.Filter):
    """Drake warns that half-spaces do not take part in deformable contact; there is no
    deformable body here, so the warning only hides real output. Also its warning that a
    continuous plant does not enforce joint limits (when the reaction forces are evaluated, as
    the F/T sensor does): the joint-limit reflex (bounded_force/reflexes.py) stands for them."""

    def filter(self, record):
        message = record.getMessage()
        return ("half spaces are not currently supported for deformable" not in message
                and "does not handle joint limits for continuous models" not in message)


def quiet_drake_logging() -> None:
    """Drake's log at WARNING (no "Meshcat listening at ..." for servers that only record),
    without its deformable half-space warning. Called once by the application's entry
    points (the CLI, the Dask workers); a library user keeps Drake's own settings."""
    drake = logging.getLogger("drake")
    drake.setLevel(logging.WARNING)
    if not any(isinstance(f, _DropDeformableHalfSpaceWarning) for f in drake.filters):
        drake.addFilter(_DropDeformableHalfSpaceWarning())
# Radius of the tool's collision sphere (the URDF's). The half-space is shifted by
# it along -n, so the sphere's penetration equals the tool point's.
TOOL_RADIUS = CONTACT_RADIUS


@dataclass
class ArmPlant:
    """Handles later diagrams need."""

    plant: MultibodyPlant
    scene_graph: object
    model_instance: object
    plane: Plane
    tool_geometry: object  # GeometryId of the tool sphere
    plane_geometry: object  # GeometryId of the half-space or the table's box
    contact_stiffness: float  # N/m, the series combination Drake applies (point contact)
    tool_frame_name: str = TOOL_FRAME
    link_geometries: tuple = ()  # GeometryIds of the arm's other collision geometries that touch the surface

    @property
    def tool_frame(self):
        return self.plant.GetFrameByName(self.tool_frame_name, self.model_instance)


def _contact_properties(stiffness: float, dissipation: float = 0.0, friction: float = 0.0,
                        relaxation_time: float = 0.0) -> ProximityProperties:
    props = ProximityProperties()
    AddContactMaterial(dissipation=dissipation, point_stiffness=stiffness,
                       friction=CoulombFriction(friction, friction), properties=props)
    # SAP's dissipation time scale (its linear Kelvin-Voigt model; Drake's default is 0.1 s a geometry)
    props.AddProperty("material", "relaxation_time", float(relaxation_time))
    return props


@dataclass(frozen=True)
class TableContact:
    """The surface's body and contact beyond the paper's half-space (docs/conditions.md, "A
    rigid table"): geometry "half_space" or "box" (its top face the plane, centred on the
    plane's origin, box_size m along the plane's x, y and deep); contact_model "point" or
    "hydroelastic" (a rigid box under a compliant tip sphere of modulus tip_modulus Pa, meshed
    at tip_resolution_hint m; Drake's hydroelastic_with_fallback, so links stay point contact);
    links_collide: the arm's other collision geometries touch the surface too."""

    geometry: str = "half_space"
    box_size: tuple = (0.6, 0.8, 0.05)
    contact_model: str = "point"
    tip_modulus: float = 1e8
    tip_resolution_hint: float = 0.002
    links_collide: bool = False


def add_arm_and_plane(builder, *, urdf_path: str | Path | None = None,
                      plane: Plane | None = None, effort_limits="urdf",
                      tool_frame: str = TOOL_FRAME, plant_contact: bool = True, patch_center=None,
                      dissipation: float = 0.0, friction: float = 0.0, stiction_tolerance: float | None = None,
                      payload_mass: float = 0.0, link_mass_scale=None, time_step: float = 0.0,
                      discrete_contact_approximation: str = "sap", relaxation_time: float = 0.0,
                      table: TableContact | None = None) -> ArmPlant:
    """Adds a finalized MultibodyPlant with the arm and the plane to `builder`, with point
    contact: the paper's continuous model (time_step = 0), or a discrete plant stepped every
    time_step (s) by Drake's discrete_contact_approximation (sap, similar, lagged, tamsi).
    relaxation_time (s): SAP's dissipation time scale of the pair (sap only; similar and lagged
    take the Hunt-Crossley dissipation). table: the box, hydroelastic contact and the links'
    collisions (TableContact; default the paper's half-space).

    dissipation (Hunt-Crossley, s/m) and friction (Coulomb mu, static = dynamic) of the pair;
    stiction_tolerance (m/s): Drake's regularized friction's (None: Drake's default).
    payload_mass (kg): a point mass welded at the tool frame; link_mass_scale: the moving
    links' mass and inertia scaled (robot_model.scaled_urdf_text).

    patch_center: where the plane's visual patch is centred (a point of the plane; default
    its origin). Only the drawing: the contact half-space is infinite.

    effort_limits: what the plant clamps its actuation input to (Drake does, continuous
    or discrete): "urdf" (the model's effort limits), "lifted" (none: the plant applies
    whatever it is sent) or 3 numbers in N m.

    """
    plane = plane or Plane()
    urdf_path = Path(urdf_path) if urdf_path is not None else default_urdf()
    if not urdf_path.is_file():
        raise FileNotFoundError(f"urdf_path: no such file: {urdf_path}")
    table = table or TableContact()
    hydroelastic = table.contact_model == "hydroelastic"
    config = MultibodyPlantConfig(time_step=float(time_step),
                                  contact_model="hydroelastic_with_fallback" if hydroelastic else "point",
                                  discrete_contact_approximation=discrete_contact_approximation)
    # No scene-wide default contact parameters: every one is set on the two geometries
    # below, and Drake's defaults (stored as double) break AutoDiffXd conversion
    # (RobotLocomotion/drake#22312).
    scene_config = SceneGraphConfig()
    scene_config.default_proximity_properties.hunt_crossley_dissipation = None
    scene_config.default_proximity_properties.point_stiffness = None
    plant, scene_graph = AddMultibodyPlant(config, scene_config, builder)
    plant.mutable_gravity_field().set_gravity_vector([0.0, 0.0, -GRAVITY])
    model = parse_arm(plant, urdf_path, where=f"urdf_path {urdf_path}", link_mass_scale=link_mass_scale)

    # Drake combines two point stiffnesses in series, k1 k2 / (k1 + k2); giving each
    # geometry 2k makes the pair exactly k. Dissipations combine as (k2 d1 + k1 d2) / (k1 +
    # k2) and friction coefficients as 2 mu1 mu2 / (mu1 + mu2): equal values on both
    # geometries give the pair exactly d and mu. Every contact parameter is set, so no
    # Drake default (penetration allowance, dissipation, friction) fills in.
    k_each = 2.0 * plane.stiffness
    # SAP's relaxation times add (GetCombinedDissipationTimeConstant): each geometry gets half
    d, mu, tau = float(dissipation), float(friction), 0.5 * float(relaxation_time)
    plane_geometry = register_surface(plant, plane, table, _contact_properties(k_each, d, mu, tau),
                                      patch_center=patch_center)
    if not plant.HasFrameNamed(tool_frame, model):
        raise ValueError(f"urdf_path {urdf_path}: no frame or link named {tool_frame!r} for the tool point")
    tool_body = plant.GetFrameByName(tool_frame, model).body()
    tool_geoms = plant.GetCollisionGeometriesForBody(tool_body)
    if len(tool_geoms) != 1:
        raise ValueError(f"urdf_path {urdf_path}: the tool body {tool_body.name()!r} must carry exactly one "
                         f"collision geometry, its sphere (found {len(tool_geoms)})")
    (tool_geometry,) = tool_geoms
    arm_geoms = [g for b in plant.GetBodyIndices(model)
                 for g in plant.GetCollisionGeometriesForBody(plant.get_body(b)) if g != tool_geometry]
    link_geometries = _link_contact(plant, scene_graph, arm_geoms, tool_geometry, table.links_collide,
                                    _contact_properties(k_each, d, mu, tau))
    _set_effort_limits(plant, model, effort_limits)
    if payload_mass > 0:  # a point mass at the tool point
        payload = plant.AddRigidBody("payload", model, SpatialInertia(
            mass=float(payload_mass), p_PScm_E=np.zeros(3), G_SP_E=UnitInertia(0.0, 0.0, 0.0)))
        plant.WeldFrames(plant.GetFrameByName(tool_frame, model), payload.body_frame())
    if not plant_contact:
        scene_graph.collision_filter_manager().Apply(CollisionFilterDeclaration().ExcludeBetween(
            GeometrySet(tool_geometry), GeometrySet(plane_geometry)))
    tool_props = tip_properties(table, _contact_properties(k_each, d, mu, tau))
    scene_graph.AssignRole(plant.get_source_id(), tool_geometry, tool_props, RoleAssign.kReplace)
    if stiction_tolerance is not None:
        plant.set_stiction_tolerance(float(stiction_tolerance))
    plant.Finalize()
    return ArmPlant(plant=plant, scene_graph=scene_graph, model_instance=model,
                    plane=plane, tool_geometry=tool_geometry, plane_geometry=plane_geometry,
                    contact_stiffness=k_each * k_each / (k_each + k_each), tool_frame_name=tool_frame,
                    link_geometries=tuple(link_geometries))


def register_surface(plant, plane: Plane, table: TableContact, props: ProximityProperties, *,
                     patch_center=None):
    """Registers the surface on the world body: the half-space, or the box whose top face is
    the plane, each shifted by TOOL_RADIUS along -n (the sphere touches it when the tool point
    reaches the plane); rigid hydroelastic where table.contact_model says so. Its GeometryId."""
    R = RotationMatrix(plane.rotation)
    if table.contact_model == "hydroelastic":  # rigid: the tip's compliance is the contact's
        AddRigidHydroelasticProperties(properties=props)
    if table.geometry == "box":
        size = np.asarray(table.box_size, dtype=float)
        X_WB = RigidTransform(R, plane.origin - (TOOL_RADIUS + 0.5 * size[2]) * plane.normal)
        plant.RegisterVisualGeometry(plant.world_body(), X_WB, Box(*size), "table_visual",
                                     np.array([0.55, 0.5, 0.45, 1.0]))
        return plant.RegisterCollisionGeometry(plant.world_body(), X_WB, Box(*size), "table", props)
    patch = Box(0.7, 0.7, 0.004)
    center = plane.origin if patch_center is None else np.asarray(patch_center, float)
    plant.RegisterVisualGeometry(plant.world_body(), RigidTransform(R, center - 0.002 * plane.normal), patch,
                                 "inclined_plane_patch", np.array([0.3, 0.7, 0.4, 0.6]))
    return plant.RegisterCollisionGeometry(plant.world_body(), RigidTransform(R, plane.origin - TOOL_RADIUS
                                                                              * plane.normal),
                                           HalfSpace(), "inclined_plane", props)


def tip_properties(table: TableContact, props: ProximityProperties) -> ProximityProperties:
    """The tool sphere's contact properties: with hydroelastic contact, compliant, of modulus
    table.tip_modulus: p = E (1 - r / R) inside the sphere, f_n = pi E x^2 on a rigid face."""
    if table.contact_model == "hydroelastic":
        AddCompliantHydroelasticProperties(resolution_hint=float(table.tip_resolution_hint),
                                           hydroelastic_modulus=float(table.tip_modulus), properties=props)
    return props


def tip_contact_at(table: TableContact, force: float) -> dict:
    """Drake's own normal force law of the table's compliant tip, at `force` (N): the depth of
    the tool point under the top face (m), the secant stiffness force / depth (what a controller's
    linear model k delta must use to be exact at that force) and the tangent d force / d depth,
    from static contact queries of a free tip sphere (bisection to 1e-9 m). The tip's mesh puts
    its facets inside the sphere, so the depth exceeds the exact sphere's sqrt(f / (pi E))."""
    from pydrake.geometry import Sphere
    from pydrake.multibody.tree import SpatialInertia
    from pydrake.systems.framework import DiagramBuilder

    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlant(MultibodyPlantConfig(time_step=0.0, contact_model="hydroelastic_with_fallback"),
                                 builder)
    flat = Plane(origin=np.zeros(3), rotation=np.eye(3), stiffness=1.0)
    register_surface(plant, flat, table, _contact_properties(1.0))
    body = plant.AddRigidBody("tip", SpatialInertia.SolidSphereWithMass(0.1, TOOL_RADIUS))
    tip = plant.RegisterCollisionGeometry(body, RigidTransform(), Sphere(TOOL_RADIUS), "tip",
                                          tip_properties(table, _contact_properties(1.0)))
    plant.Finalize()
    diagram = builder.Build()
    context = plant.GetMyMutableContextFromRoot(diagram.CreateDefaultContext())

    def pushed(depth: float) -> float:  # the tip's push on the table (along -z) at a tool-point depth
        plant.SetFreeBodyPose(context, body, RigidTransform([0.0013, 0.0007, -depth]))
        return -force_on_surface(plant.get_contact_results_output_port().Eval(context), tip)[2]

    low, high = 0.0, TOOL_RADIUS
    while high - low > 1e-9:
        mid = 0.5 * (low + high)
        low, high = (mid, high) if pushed(mid) < force else (low, mid)
    depth, step = 0.5 * (low + high), 1e-6
    return {"depth": depth, "secant": force / depth,
            "tangent": (pushed(depth + step) - pushed(depth - step)) / (2 * step)}


def _link_contact(plant, scene_graph, geometries, tool_geometry, collide: bool, props) -> list:
    """The arm's collision geometries other than the tool's sphere: with `collide`, point contact
    with the surface (the surface's properties; none with each other or the tool); without,
    no proximity role (they touch nothing, and cost nothing)."""
    source = plant.get_source_id()
    if not collide:
        for g in geometries:
            scene_graph.RemoveRole(source, g, Role.kProximity)
        return []
    for g in geometries:
        scene_graph.AssignRole(source, g, props, RoleAssign.kReplace)
    scene_graph.collision_filter_manager().Apply(
        CollisionFilterDeclaration().ExcludeWithin(GeometrySet(list(geometries) + [tool_geometry])))
    return list(geometries)


def _set_effort_limits(plant, model, effort_limits) -> None:
    if isinstance(effort_limits, str) and effort_limits == "urdf":
        return
    # (GetJointActuatorIndices(model) is empty before Finalize; filter the plant's list.)
    actuators = [plant.get_joint_actuator(i) for i in plant.GetJointActuatorIndices()
                 if plant.get_joint_actuator(i).model_instance() == model]
    if isinstance(effort_limits, str):
        if effort_limits != "lifted":
            raise ValueError(f"effort_limits must be 'urdf', 'lifted' or {len(actuators)} numbers; "
                             f"got {effort_limits!r}")
        limits = np.full(len(actuators), np.inf)
    else:
        limits = np.asarray(effort_limits, dtype=float)
        if limits.shape != (len(actuators),) or np.any(np.isnan(limits)) or np.any(limits <= 0):
            raise ValueError(f"effort_limits must be {len(actuators)} numbers > 0 N m, "
                             f"got {limits.tolist()}")
    for actuator, limit in zip(actuators, limits):
        actuator.set_effort_limit(float(limit))


def add_contact_force_sensor(builder, handles: ArmPlant, *, from_pose: bool = False,
                             from_state: bool = False, chain=None):
    """Adds the ideal force sensor (f_e, robot on surface), wired to the scene's query, or
    (from_state: the paper's arm in closed form, any other through its `chain`) to the plant's
    state."""
    sensor = builder.AddSystem(ContactForceSensor(
        plane_geometry=handles.plane_geometry, tool_geometry=handles.tool_geometry, plane=handles.plane,
        from_pose=from_pose, from_state=from_state, chain=chain,
        stiffness=handles.contact_stiffness))
    sensor.set_name("contact_force_sensor")
    source = handles.plant.get_state_output_port() if from_state else handles.scene_graph.get_query_output_port()
    builder.Connect(source, sensor.get_input_port())
    return sensor


def add_contact_spring(builder, handles: ArmPlant, sensor) -> None:
    """The plane's push as an applied force (-f_e at the tool point), for a plant built
    with plant_contact=False: the same physics, and AutoDiffXd-convertible."""
    frame = handles.tool_frame
    spring = builder.AddNamedSystem("contact_spring", ContactSpring(
        tool_body_index=frame.body().index(), p_BoBq_B=frame.GetFixedPoseInBodyFrame().translation()))
    builder.Connect(sensor.get_output_port(), spring.get_input_port())
    builder.Connect(spring.get_output_port(), handles.plant.get_applied_spatial_force_input_port())
