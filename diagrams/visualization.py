"""Meshcat for the arm: live visualizers, and recordings replayed from a run's logs.

A run is recorded by replaying its logged states after the simulation, so that
visualization never adds publish events to the simulated loop: a run's numbers are
the same with and without Meshcat.
"""

from __future__ import annotations


import numpy as np
from pydrake.geometry import (Box, Cylinder, Meshcat, MeshcatCone, MeshcatVisualizer, MeshcatVisualizerParams, Rgba,
                              Role, Sphere)
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.meshcat import ContactVisualizer, ContactVisualizerParams
from pydrake.systems.framework import DiagramBuilder

from bounded_force.diagrams.arm_plant import add_arm_and_plane

FPS = 60.0


def add_meshcat(builder, handles, meshcat: Meshcat, *, publish_period: float = 1 / FPS):
    """Adds illustration geometry and contact-force arrows to `meshcat`."""
    # Meshcat's floor grid sits at z = 0, which here is the shoulder, not the floor.
    meshcat.SetProperty("/Grid", "visible", False)
    meshcat.SetCameraPose(camera_in_world=[1.7, -1.3, 0.5], target_in_world=[0.3, 0.35, -0.35])
    params = MeshcatVisualizerParams(role=Role.kIllustration, publish_period=publish_period)
    visualizer = MeshcatVisualizer.AddToBuilder(builder, handles.scene_graph, meshcat, params)
    contact_params = ContactVisualizerParams()
    contact_params.publish_period = publish_period
    contact_params.force_threshold = 0.05  # N
    contact_params.newtons_per_meter = 40.0  # a 10 N push draws a 25 cm arrow
    contact = ContactVisualizer.AddToBuilder(builder, handles.plant, meshcat, contact_params)
    return visualizer, contact


def recording_html(meshcat: Meshcat) -> str:
    """Publishes the recording (arm and contact arrows); returns it as a self-contained page."""
    meshcat.StopRecording()
    meshcat.PublishRecording()
    return meshcat.StaticHtml()


# The replay's drawing: arrows scaled so that 10 N reads as 25 cm.
METERS_PER_NEWTON = 0.025
FORCE_RGBA = Rgba(0.9, 0.1, 0.6, 1.0)  # magenta: contrasts with the green plane
DESIRED_RGBA = Rgba(1.0, 0.75, 0.0, 0.8)  # amber
ARROW_RADIUS, HEAD_LENGTH, HEAD_RADIUS = 0.008, 0.035, 0.02
ARROW_OFFSET = 0.05  # m beside the tool point, along the plane


def _arrow(meshcat: Meshcat, path: str, rgba: Rgba) -> None:
    """A unit arrow along +z, tail at the origin: a shaft (scaled in z) and a head."""
    meshcat.SetObject(f"{path}/shaft", Cylinder(ARROW_RADIUS, 1.0), rgba)
    meshcat.SetObject(f"{path}/head", MeshcatCone(HEAD_LENGTH, HEAD_RADIUS, HEAD_RADIUS), rgba)


def _arrow_poses(tip, vector):
    """Poses of the shaft and the head of an arrow whose head ends at `tip`, along `vector`
    (length METERS_PER_NEWTON |vector|); None when the vector is ~0."""
    length = METERS_PER_NEWTON * float(np.linalg.norm(vector))
    if length < 1e-4:
        return None
    z = np.asarray(vector, float) / np.linalg.norm(vector)
    R = RotationMatrix.MakeFromOneVector(z, 2)
    shaft = max(length - HEAD_LENGTH, 1e-4)
    tail = np.asarray(tip, float) - length * z
    X_shaft = RigidTransform(R, tail + 0.5 * shaft * z)
    # MeshcatCone's apex is at its origin and it opens along +z: flip it to point along z.
    X_head = RigidTransform(R.multiply(RotationMatrix.MakeXRotation(np.pi)), np.asarray(tip, float))
    return X_shaft, shaft, X_head


def replay(meshcat: Meshcat, t, q, qdot, *, urdf_path=None, plane=None, fps: float = FPS,
           x=None, f_e=None, x_d=None, f_d=None) -> str:
    """Plays logged states (rows of q, qdot at times t) into `meshcat` as an animation and
    returns it as a self-contained page that opens at t = 0. The simulated time is a bar
    along the plane's far edge, with a tick at every second. With x and f_e (the tool point
    and the force of the robot on the surface, rows like q) the force is one magenta arrow
    ending at the tool point; with f_d, the desired force is an amber arrow beside it, and
    x_d an amber marker."""
    builder = DiagramBuilder()
    handles = add_arm_and_plane(builder, urdf_path=urdf_path, plane=plane)
    meshcat.SetProperty("/Grid", "visible", False)
    meshcat.SetProperty("/Axes", "visible", False)
    # Frame the arm and the plane: from the side and above, looking at the contact region.
    target = np.asarray(x_d, float) if x_d is not None else np.array([0.3, 0.45, -0.3])
    meshcat.SetCameraPose(camera_in_world=target + [1.0, -0.8, 0.45], target_in_world=target)
    visualizer = MeshcatVisualizer.AddToBuilder(
        builder, handles.scene_graph, meshcat, MeshcatVisualizerParams(role=Role.kIllustration))
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    plant = handles.plant
    plant_context = plant.GetMyMutableContextFromRoot(context)
    plant.get_actuation_input_port().FixValue(plant_context, np.zeros(plant.num_actuators()))
    viz_context = visualizer.GetMyContextFromRoot(context)
    draw_force = x is not None and f_e is not None
    tangent = handles.plane.rotation[:, 0]  # the user frame's x axis, in the plane
    offset = ARROW_OFFSET * tangent
    arrows = (["/forces/f_e"] if draw_force else []) + (["/forces/f_d"] if draw_force and f_d is not None else [])
    for path, rgba in zip(arrows, (FORCE_RGBA, DESIRED_RGBA)):
        _arrow(meshcat, path, rgba)
        meshcat.SetProperty(path, "visible", False)  # shown by the animation where the force is
    if x_d is not None:
        meshcat.SetObject("/forces/x_d", Sphere(0.012), DESIRED_RGBA)
        meshcat.SetTransform("/forces/x_d", RigidTransform(np.asarray(x_d, float)))
    t = np.asarray(t)
    clock = _add_clock(meshcat, handles.plane, float(t[0]), float(t[-1]))
    meshcat.StartRecording(frames_per_second=fps, set_visualizations_while_recording=False)
    animation = meshcat.get_mutable_recording()
    frame_times = np.arange(t[0], t[-1] + 0.5 / fps, 1.0 / fps)
    for frame, frame_time in enumerate(frame_times):
        i = min(int(np.searchsorted(t, frame_time)), len(t) - 1)
        context.SetTime(float(t[i]))
        plant.SetPositions(plant_context, q[i])
        plant.SetVelocities(plant_context, qdot[i])
        visualizer.ForcedPublish(viz_context)
        if draw_force:
            _set_arrows(animation, frame, x[i], f_e[i], f_d, offset=offset)
        clock(animation, frame, frame_time)
    animation.set_autoplay(False)
    meshcat.StopRecording()
    meshcat.PublishRecording()
    # The page's scene is the first frame's (the animation then plays from t = 0).
    context.SetTime(float(t[0]))
    plant.SetPositions(plant_context, q[0])
    visualizer.ForcedPublish(viz_context)
    if draw_force:
        _set_arrows(None, None, x[0], f_e[0], f_d, offset=offset, meshcat=meshcat)
    clock(meshcat, None, float(t[0]))
    return meshcat.StaticHtml()


CLOCK_LENGTH = 0.5  # m: the simulated time as a bar along the plane's far edge
CLOCK_RGBA = Rgba(0.15, 0.15, 0.2, 1.0)


def _add_clock(meshcat: Meshcat, plane, t0: float, t1: float):
    """The simulated time, visible in the scene: a bar along the plane's edge that grows
    from t0 to t1, with a tick at every whole second. Returns set(target, frame, t)."""
    R = RotationMatrix(plane.rotation)
    along, across, up = plane.rotation[:, 0], plane.rotation[:, 1], plane.normal
    start = plane.origin - 0.25 * along + 0.38 * across + 0.01 * up
    duration = max(t1 - t0, 1e-9)
    meshcat.SetObject("/clock/bar", Box(1.0, 0.012, 0.012), CLOCK_RGBA)
    for k in range(int(np.floor(t0)), int(np.floor(t1)) + 1):
        if t0 <= k <= t1:
            meshcat.SetObject(f"/clock/tick_{k}", Box(0.004, 0.03, 0.03), CLOCK_RGBA)
            meshcat.SetTransform(f"/clock/tick_{k}", RigidTransform(R, start + CLOCK_LENGTH * (k - t0) / duration * along))

    def set_time(target, frame, time):
        length = max(CLOCK_LENGTH * (time - t0) / duration, 1e-4)
        args = () if frame is None else (frame,)
        target.SetTransform(*args, "/clock/bar", RigidTransform(R, start + 0.5 * length * along))
        target.SetProperty(*args, "/clock/bar", "scale", [length, 1.0, 1.0])
    return set_time


def _set_arrows(animation, frame, tip, f_e, f_d, *, offset, meshcat=None):
    """Poses the force arrows for one animation frame (or, with meshcat, in the scene):
    beside the tool (offset along the plane, so that the forearm does not hide them), f_e
    on one side and f_d on the other, their heads at the surface."""
    arrows = [("/forces/f_e", f_e, offset)] + ([("/forces/f_d", f_d, -offset)] if f_d is not None else [])
    for path, vector, shift in arrows:
        poses = _arrow_poses(np.asarray(tip) + shift, vector) if np.linalg.norm(f_e) > 1e-9 else None
        target = meshcat if meshcat is not None else animation
        args = () if meshcat is not None else (frame,)
        target.SetProperty(*args, path, "visible", poses is not None)
        if poses is not None:
            X_shaft, shaft, X_head = poses
            target.SetTransform(*args, f"{path}/shaft", X_shaft)
            target.SetProperty(*args, f"{path}/shaft", "scale", [1.0, 1.0, shaft])
            target.SetTransform(*args, f"{path}/head", X_head)
