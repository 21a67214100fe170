"""Meshcat for the arm: live visualizers, and recordings replayed from a run's logs.

A run is recorded by replaying its logged states after the simulation, so that
visualization never adds publish events to the simulated loop: a run's numbers are
the same with and without Meshcat.
"""

from __future__ import annotations


import numpy as np
from pydrake.geometry import Meshcat, MeshcatVisualizer, MeshcatVisualizerParams, Role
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


def replay(meshcat: Meshcat, t, q, qdot, *, urdf_path=None, plane=None, fps: float = FPS) -> str:
    """Plays logged states (rows of q, qdot at times t) into `meshcat` as an animation,
    with the contact force drawn; returns the recording as a self-contained page."""
    builder = DiagramBuilder()
    handles = add_arm_and_plane(builder, urdf_path=urdf_path, plane=plane)
    visualizer, contact = add_meshcat(builder, handles, meshcat)
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    plant = handles.plant
    plant_context = plant.GetMyMutableContextFromRoot(context)
    plant.get_actuation_input_port().FixValue(plant_context, np.zeros(plant.num_actuators()))
    viz_context = visualizer.GetMyContextFromRoot(context)
    contact_context = contact.GetMyContextFromRoot(context)
    meshcat.Delete("/drake/contact_forces")
    meshcat.StartRecording(frames_per_second=fps, set_visualizations_while_recording=False)
    t = np.asarray(t)
    for frame_time in np.arange(t[0], t[-1] + 0.5 / fps, 1.0 / fps):
        i = min(int(np.searchsorted(t, frame_time)), len(t) - 1)
        context.SetTime(float(t[i]))
        plant.SetPositions(plant_context, q[i])
        plant.SetVelocities(plant_context, qdot[i])
        visualizer.ForcedPublish(viz_context)
        contact.ForcedPublish(contact_context)
    return recording_html(meshcat)
