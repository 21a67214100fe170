"""Meshcat for the arm: recordings replayed from a run's logs, and the live view.

A run is recorded by replaying its logged states after the simulation, so that
visualization never adds publish events to the simulated loop: a run's numbers are the
same with and without a recording. The live view (run --meshcat) draws the same scene
while simulating. Every Meshcat here listens on loopback only.

The scene: the plane's patch centred under the target, the force of the robot on the
surface as a magenta arrow beside the tool (its head at the surface), f_d as an amber
arrow beside it (at the target while the tool is off the surface), the target as an
amber marker on the surface above x_d (x_d itself lies inside the surface), and the
simulated time as a bar along the plane's far edge with a tick per second.
"""

from __future__ import annotations

import gc

import numpy as np
from pydrake.geometry import (Box, Cylinder, Meshcat, MeshcatCone, MeshcatParams, MeshcatVisualizer,
                              MeshcatVisualizerParams, Rgba, Role, Sphere)
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.meshcat import ContactVisualizer, ContactVisualizerParams
from pydrake.multibody.plant import ContactModel
from pydrake.systems.framework import DiagramBuilder

from bounded_force.diagrams.arm_plant import TOOL_FRAME, add_arm_and_plane
from bounded_force.signals import Interrupted, pending_signal, signals_held
from bounded_force.systems.scene_overlay import SceneOverlay

FPS = 60.0
# Arrows: 10 N reads as 25 cm, unless the largest force of the run would then leave the
# frame: the whole recording is then drawn at the scale that makes it MAX_ARROW_M long.
METERS_PER_NEWTON = 0.025
MAX_ARROW_M = 0.60
FORCE_RGBA = Rgba(0.9, 0.1, 0.6, 1.0)  # magenta: contrasts with the green plane
DESIRED_RGBA = Rgba(1.0, 0.75, 0.0, 0.8)  # amber
ARROW_RADIUS, HEAD_LENGTH, HEAD_RADIUS = 0.008, 0.035, 0.02
ARROW_OFFSET = 0.05  # m beside the tool point, along the plane
MARKER_RADIUS = 0.012
CLOCK_LENGTH = 0.5  # m: the simulated time as a bar along the plane's far edge
CLOCK_RGBA = Rgba(0.15, 0.15, 0.2, 1.0)
CONTACT_THRESHOLD_N = 1e-9

# Meshcat's page applies a clip only once it has been played; this makes the time slider
# seek on a freshly opened page (the actions are scheduled, paused, before the first play).
SEEK_BEFORE_PLAY_JS = """<script>
(function () {
  var a = viewer.animator, seek = a.seek.bind(a), play = a.play.bind(a);
  a.seek = function (t) {
    a.actions.forEach(function (x) { if (!x.isScheduled()) { x.play(); x.paused = true; } });
    seek(t);
  };
  a.play = function () { a.actions.forEach(function (x) { x.paused = false; }); play(); };
})();
</script>
"""


MESHCATS_MADE = [0]  # how many make_meshcat made in this process (the CLI frees their cycles)


def make_meshcat() -> Meshcat:
    """A Meshcat server on loopback (Drake's default listens on every interface)."""
    params = MeshcatParams()
    params.host = "localhost"
    MESHCATS_MADE[0] += 1
    return Meshcat(params)


def static_html(meshcat: Meshcat) -> str:
    """The self-contained page, with the time slider working before the first play."""
    page = meshcat.StaticHtml()
    head, sep, tail = page.rpartition("</body>")
    return head + SEEK_BEFORE_PLAY_JS + sep + tail if sep else page + SEEK_BEFORE_PLAY_JS


def recording_html(meshcat: Meshcat) -> str:
    """Publishes the recording; returns it as a self-contained page."""
    meshcat.StopRecording()
    meshcat.PublishRecording()
    return static_html(meshcat)


def arrow_scale(f_e) -> float:
    """Metres per newton for a run whose largest contact force is max |f_e|."""
    peak = float(np.max(np.linalg.norm(np.atleast_2d(f_e), axis=1))) if f_e is not None and len(f_e) else 0.0
    return METERS_PER_NEWTON if peak * METERS_PER_NEWTON <= MAX_ARROW_M else MAX_ARROW_M / peak


def _arrow(meshcat: Meshcat, path: str, rgba: Rgba) -> None:
    """A unit arrow along +z, tail at the origin: a shaft (scaled in z) and a head."""
    meshcat.SetObject(f"{path}/shaft", Cylinder(ARROW_RADIUS, 1.0), rgba)
    meshcat.SetObject(f"{path}/head", MeshcatCone(HEAD_LENGTH, HEAD_RADIUS, HEAD_RADIUS), rgba)


def _arrow_poses(tip, vector, meters_per_newton: float = METERS_PER_NEWTON):
    """Poses of the shaft and the head of an arrow whose head ends at `tip`, along `vector`
    (length meters_per_newton |vector|); None when the vector is ~0."""
    length = meters_per_newton * float(np.linalg.norm(vector))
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


class SceneDrawing:
    """The drawing shared by recordings and the live view (see the module)."""

    def __init__(self, meshcat: Meshcat, plane, *, x_d=None, f_d=None, t0: float = 0.0, t1: float = 1.0,
                 meters_per_newton: float = METERS_PER_NEWTON):
        self.meshcat, self.plane = meshcat, plane
        self.f_d = None if f_d is None else np.asarray(f_d, float)
        self.scale = meters_per_newton
        self.offset = ARROW_OFFSET * plane.rotation[:, 0]  # along the user frame's x axis
        self.target = plane.surface_point(x_d) if x_d is not None else None
        meshcat.SetProperty("/Grid", "visible", False)
        meshcat.SetProperty("/Axes", "visible", False)
        look_at = self.target if self.target is not None else np.array([0.3, 0.45, -0.3])
        meshcat.SetCameraPose(camera_in_world=look_at + CAMERA_OFFSET, target_in_world=look_at)
        _arrow(meshcat, "/forces/f_e", FORCE_RGBA)
        meshcat.SetProperty("/forces/f_e", "visible", False)
        if self.f_d is not None:
            _arrow(meshcat, "/forces/f_d", DESIRED_RGBA)
        if self.target is not None:  # on the surface, so the translucent plane never hides it
            meshcat.SetObject("/forces/x_d", Sphere(MARKER_RADIUS), DESIRED_RGBA)
            meshcat.SetTransform("/forces/x_d", RigidTransform(self.target + MARKER_RADIUS * plane.normal))
        self._clock = _add_clock(meshcat, plane, t0, t1, center=self.target)
        add_legend(meshcat, look_at, meters_per_newton, with_target=self.f_d is not None)

    def draw(self, t: float, x, f_e, *, animation=None, frame=None) -> None:
        """One frame: into `animation` at `frame`, or into the scene itself."""
        target, args = (self.meshcat, ()) if animation is None else (animation, (frame,))
        in_contact = float(np.linalg.norm(f_e)) > CONTACT_THRESHOLD_N
        tip = np.asarray(x, float)
        arrows = [("/forces/f_e", f_e, tip + self.offset if in_contact else None)]
        if self.f_d is not None:
            if in_contact:
                arrows.append(("/forces/f_d", self.f_d, tip - self.offset))
            elif self.target is not None:
                arrows.append(("/forces/f_d", self.f_d, self.target))
            else:
                arrows.append(("/forces/f_d", self.f_d, None))
        for path, vector, at in arrows:
            poses = _arrow_poses(at, vector, self.scale) if at is not None else None
            target.SetProperty(*args, path, "visible", poses is not None)
            if poses is not None:
                X_shaft, shaft, X_head = poses
                target.SetTransform(*args, f"{path}/shaft", X_shaft)
                target.SetProperty(*args, f"{path}/shaft", "scale", [1.0, 1.0, shaft])
                target.SetTransform(*args, f"{path}/head", X_head)
        self._clock(target, frame, t)


LEGEND_PATH = "/legend"
LEGEND_SIZE_M = (0.72, 0.28)  # the card's width and height in the scene
CAMERA_OFFSET = np.array([1.0, -0.8, 0.45])  # the camera, from what it looks at


def legend_lines(meters_per_newton: float, with_target: bool = True) -> list[tuple[str, tuple]]:
    """What the scene's marks mean, with their colours: the card's text (and the docs')."""
    newton_cm = 10 * meters_per_newton * 100
    lines = [(f"magenta arrow: the robot's force on the surface (10 N = {newton_cm:.3g} cm)", _rgb(FORCE_RGBA))]
    if with_target:
        lines += [("amber arrow: the desired force f_d", _rgb(DESIRED_RGBA)),
                  ("amber ball: the target on the surface, above x_d", _rgb(DESIRED_RGBA))]
    lines.append(("dark bar: simulated time, a tick every second", _rgb(CLOCK_RGBA)))
    return lines


def _rgb(rgba: Rgba) -> tuple:
    return (rgba.r(), rgba.g(), rgba.b())


def legend_png(meters_per_newton: float, with_target: bool = True) -> bytes:
    """The legend card as a PNG, drawn on a canvas of its own (matplotlib's Agg, without pyplot:
    the caller's backend, a notebook's inline one, stays as it is)."""
    import io

    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.patches import Rectangle

    from bounded_force.signals import matplotlib_config_dir

    matplotlib_config_dir()
    lines = legend_lines(meters_per_newton, with_target)
    width, height = LEGEND_SIZE_M
    fig = Figure(figsize=(8.0, 8.0 * height / width), dpi=160)
    FigureCanvasAgg(fig)
    fig.patch.set_facecolor("white")
    step = 0.8 / len(lines)
    texts = []
    for k, (text, colour) in enumerate(lines):
        y = 0.9 - (k + 0.5) * step
        fig.patches.append(Rectangle((0.025, y - 0.05), 0.04, 0.10, color=colour, transform=fig.transFigure))
        texts.append(fig.text(0.085, y, text, fontsize=16, va="center", color="black", weight="bold"))
    renderer = fig.canvas.get_renderer()  # the longest line fits the card, with a margin
    widest = max(t.get_window_extent(renderer).x1 for t in texts) / fig.bbox.width
    if widest > 0.96:
        for t in texts:
            t.set_fontsize(16 * (0.96 - 0.085) / (widest - 0.085))
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", facecolor="white")
    return buffer.getvalue()


def add_legend(meshcat: Meshcat, look_at, meters_per_newton: float, *, with_target: bool = True) -> None:
    """A card in the scene that says what the arrows, the ball and the bar mean: a textured
    quad (an OBJ with its material and PNG, which Meshcat carries inside its message, so that
    the live view and the recording's page both show it), above the scene, facing the camera."""
    import tempfile
    from pathlib import Path

    from pydrake.geometry import Mesh

    width, height = LEGEND_SIZE_M
    with tempfile.TemporaryDirectory(prefix="bounded-force-legend-") as folder:
        folder = Path(folder)
        (folder / "legend.png").write_bytes(legend_png(meters_per_newton, with_target))
        (folder / "legend.mtl").write_text("newmtl legend\nKa 1 1 1\nKd 1 1 1\nmap_Kd legend.png\n")
        (folder / "legend.obj").write_text(
            "mtllib legend.mtl\n"
            f"v {-width / 2} {-height / 2} 0\nv {width / 2} {-height / 2} 0\nv {width / 2} {height / 2} 0\n"
            f"v {-width / 2} {height / 2} 0\nvt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\nvn 0 0 1\nusemtl legend\n"
            "f 1/1/1 2/2/1 3/3/1\nf 1/1/1 3/3/1 4/4/1\n")
        meshcat.SetObject(LEGEND_PATH, Mesh(str(folder / "legend.obj")), Rgba(1, 1, 1, 1))
    toward_camera = CAMERA_OFFSET / np.linalg.norm(CAMERA_OFFSET)
    right = np.cross(-toward_camera, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, -toward_camera)
    R = RotationMatrix(np.column_stack([right, up, toward_camera]))
    meshcat.SetTransform(LEGEND_PATH, RigidTransform(R, np.asarray(look_at, float) + 0.36 * up + 0.42 * right))


def collect_garbage_here() -> None:
    """Frees now, in this thread, the reference cycles a diagram with a Meshcat leaves: a
    Meshcat destroyed by the garbage collector on another thread (tqdm's monitor, a
    notebook's heartbeat) aborts the process (drake: meshcat.cc ~Impl() IsThread)."""
    gc.collect()


def replay(meshcat: Meshcat, t, q, qdot, **options) -> str:
    """Plays logged states (rows of q, qdot at times t) into `meshcat` as an animation and
    returns it as a self-contained page that opens at t = 0 (see the module for the
    scene). Options: urdf_path, plane, fps, tool_frame; with x and f_e (the tool point and
    the force of the robot on the surface, rows like q) the force is drawn; with f_d and
    x_d, the target."""
    try:
        return _replay(meshcat, t, q, qdot, **options)
    finally:
        collect_garbage_here()


def _replay(meshcat: Meshcat, t, q, qdot, *, urdf_path=None, plane=None, fps: float = FPS,
            x=None, f_e=None, x_d=None, f_d=None, tool_frame: str = TOOL_FRAME) -> str:
    builder = DiagramBuilder()
    handles = add_arm_and_plane(builder, urdf_path=urdf_path, plane=plane, tool_frame=tool_frame,
                                patch_center=plane.surface_point(x_d) if (plane and x_d is not None) else None)
    visualizer = MeshcatVisualizer.AddToBuilder(
        builder, handles.scene_graph, meshcat, MeshcatVisualizerParams(role=Role.kIllustration))
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    plant = handles.plant
    plant_context = plant.GetMyMutableContextFromRoot(context)
    plant.get_actuation_input_port().FixValue(plant_context, np.zeros(plant.num_actuators()))
    viz_context = visualizer.GetMyContextFromRoot(context)
    t = np.asarray(t)
    draw_force = x is not None and f_e is not None
    scene = SceneDrawing(meshcat, handles.plane, x_d=x_d, f_d=f_d if draw_force else None,
                         t0=float(t[0]), t1=float(t[-1]), meters_per_newton=arrow_scale(f_e if draw_force else None))
    meshcat.StartRecording(frames_per_second=fps, set_visualizations_while_recording=False)
    animation = meshcat.get_mutable_recording()
    frame_times = np.arange(t[0], t[-1] + 0.5 / fps, 1.0 / fps)
    zero = np.zeros(3)
    with signals_held():  # raised between two frames, never inside a binding's conversion
        for frame, frame_time in enumerate(frame_times):
            signum = pending_signal()
            if signum is not None:
                raise Interrupted(signum)
            i = min(int(np.searchsorted(t, frame_time)), len(t) - 1)
            context.SetTime(float(t[i]))
            plant.SetPositions(plant_context, q[i])
            plant.SetVelocities(plant_context, qdot[i])
            visualizer.ForcedPublish(viz_context)
            scene.draw(frame_time, x[i] if draw_force else zero, f_e[i] if draw_force else zero,
                       animation=animation, frame=frame)
    animation.set_autoplay(False)
    meshcat.StopRecording()
    meshcat.PublishRecording()
    # The page's scene is the first frame's (the animation then plays from t = 0).
    context.SetTime(float(t[0]))
    plant.SetPositions(plant_context, q[0])
    visualizer.ForcedPublish(viz_context)
    scene.draw(float(t[0]), x[0] if draw_force else zero, f_e[0] if draw_force else zero)
    return static_html(meshcat)


def add_live_view(builder, handles, meshcat: Meshcat, *, robot, x_d, f_d, t_final: float,
                  contact_force_port, period: float = 1 / FPS):
    """The recordings' scene, drawn while simulating: the arm (MeshcatVisualizer) and the
    arrows, target and clock (a SceneOverlay fed by the plant's state and the sensor)."""
    params = MeshcatVisualizerParams(role=Role.kIllustration, publish_period=period)
    visualizer = MeshcatVisualizer.AddToBuilder(builder, handles.scene_graph, meshcat, params)
    scene = SceneDrawing(meshcat, handles.plane, x_d=x_d, f_d=f_d, t0=0.0, t1=t_final)

    def draw(t, q, f_e):
        scene.draw(t, robot.position(q), f_e)
    overlay = builder.AddNamedSystem("scene_overlay", SceneOverlay(
        draw, num_positions=handles.plant.num_positions(), period=period))
    builder.Connect(handles.plant.get_state_output_port(), overlay.get_input_port(0))
    builder.Connect(contact_force_port, overlay.get_input_port(1))
    if handles.link_geometries or handles.plant.get_contact_model() != ContactModel.kPoint:
        # a table the links or a hydroelastic tip touch: every contact's force, as Drake draws it
        ContactVisualizer.AddToBuilder(builder, handles.plant, meshcat,
                                       ContactVisualizerParams(publish_period=period, force_threshold=0.5))
    return visualizer


def _add_clock(meshcat: Meshcat, plane, t0: float, t1: float, center=None):
    """The simulated time, visible in the scene: a bar along the far edge of the plane's
    patch (centred at `center`, default the plane's origin) that grows from t0 to t1, with
    a tick at every whole second. Returns set(target, frame, t)."""
    R = RotationMatrix(plane.rotation)
    along, across, up = plane.rotation[:, 0], plane.rotation[:, 1], plane.normal
    middle = plane.origin if center is None else np.asarray(center, float)
    start = middle - 0.25 * along + 0.38 * across + 0.01 * up
    duration = max(t1 - t0, 1e-9)
    meshcat.SetObject("/clock/bar", Box(1.0, 0.012, 0.012), CLOCK_RGBA)
    for k in range(int(np.floor(t0)), int(np.floor(t1)) + 1):
        if t0 <= k <= t1:
            meshcat.SetObject(f"/clock/tick_{k}", Box(0.004, 0.03, 0.03), CLOCK_RGBA)
            meshcat.SetTransform(f"/clock/tick_{k}", RigidTransform(R,
                                                                    start + CLOCK_LENGTH * (k - t0) / duration * along))

    def set_time(target, frame, time):
        length = max(CLOCK_LENGTH * (min(time, t1) - t0) / duration, 1e-4)
        args = () if frame is None else (frame,)
        target.SetTransform(*args, "/clock/bar", RigidTransform(R, start + 0.5 * length * along))
        target.SetProperty(*args, "/clock/bar", "scale", [length, 1.0, 1.0])
    return set_time
