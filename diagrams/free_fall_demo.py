"""The arm falls under gravity with zero torque from q(0) onto the plane."""

from __future__ import annotations

import numpy as np
from pydrake.geometry import Meshcat, MeshcatVisualizer, MeshcatVisualizerParams, Role
from pydrake.multibody.meshcat import ContactVisualizer, ContactVisualizerParams
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from bounded_force.arm_model import Q0
from bounded_force.diagrams.arm_plant import add_arm_and_plane
from bounded_force.diagrams.visualization import (FPS, METERS_PER_NEWTON, collect_garbage_here, make_meshcat,
                                                 recording_html)


def run_free_fall(*, duration: float = 2.0, meshcat: Meshcat | None = None) -> str:
    """Simulates the fall; returns its Meshcat recording as a self-contained page."""
    if not duration > 0:
        raise ValueError(f"duration must be > 0 s, got {duration!r}")
    try:
        return _free_fall(duration, meshcat)
    finally:
        collect_garbage_here()  # the diagram's cycles hold the Meshcat: free them on this thread


def _free_fall(duration: float, meshcat: Meshcat | None) -> str:
    builder = DiagramBuilder()
    handles = add_arm_and_plane(builder)
    zero = builder.AddSystem(ConstantVectorSource(np.zeros(3)))
    builder.Connect(zero.get_output_port(), handles.plant.get_actuation_input_port())
    meshcat = meshcat or make_meshcat()
    meshcat.SetProperty("/Grid", "visible", False)
    MeshcatVisualizer.AddToBuilder(builder, handles.scene_graph, meshcat,
                                   MeshcatVisualizerParams(role=Role.kIllustration, publish_period=1 / FPS))
    contact = ContactVisualizerParams()
    contact.publish_period, contact.force_threshold = 1 / FPS, 0.05
    contact.newtons_per_meter = 1.0 / METERS_PER_NEWTON
    ContactVisualizer.AddToBuilder(builder, handles.plant, meshcat, contact)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    handles.plant.SetPositions(handles.plant.GetMyMutableContextFromRoot(context), Q0)
    meshcat.StartRecording(set_visualizations_while_recording=False)
    simulator.AdvanceTo(duration)
    return recording_html(meshcat)
