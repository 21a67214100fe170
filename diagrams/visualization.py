"""Meshcat for any diagram holding the arm: the arm, the plane and the contact force."""

from __future__ import annotations

from pathlib import Path

from pydrake.geometry import Meshcat, MeshcatVisualizer, MeshcatVisualizerParams, Role
from pydrake.multibody.meshcat import ContactVisualizer, ContactVisualizerParams


def add_meshcat(builder, handles, meshcat: Meshcat, *, publish_period: float = 1 / 60):
    """Adds illustration geometry and contact-force arrows to `meshcat`."""
    params = MeshcatVisualizerParams(role=Role.kIllustration, publish_period=publish_period)
    visualizer = MeshcatVisualizer.AddToBuilder(builder, handles.scene_graph, meshcat, params)
    contact_params = ContactVisualizerParams()
    contact_params.publish_period = publish_period
    contact_params.force_threshold = 0.05  # N
    contact_params.newtons_per_meter = 40.0  # a 10 N push draws a 25 cm arrow
    contact = ContactVisualizer.AddToBuilder(builder, handles.plant, meshcat, contact_params)
    return visualizer, contact


def write_recording(meshcat: Meshcat, path: str | Path) -> Path:
    """Publishes the recording (arm and contact arrows) and writes a self-contained HTML."""
    meshcat.StopRecording()
    meshcat.PublishRecording()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(meshcat.StaticHtml())
    return path
