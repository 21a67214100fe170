"""One experiment: a closed-loop run, its Table 2 indices and, on request, its Meshcat
replay written as a self-contained page. What `run`, `reproduce`, `sweep`, the notebook
and the benchmark call."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

from bounded_force.app.output_paths import marked_html, write_file_atomic
from bounded_force.diagrams import closed_loop
from bounded_force.diagrams.closed_loop import RunLogs
from bounded_force.diagrams.scenario import Scenario
from bounded_force.diagrams.visualization import replay
from bounded_force.metrics import run_indices


@dataclass
class Result(RunLogs):
    """A run's logs and its indices (see metrics.run_indices)."""

    indices: dict = field(default_factory=dict)
    # One-line warnings that mark the result (e.g. a discretization beyond the loop's
    # stability bound, see analyze.discretization_warning).
    warnings: list = field(default_factory=list)


def run(*, scenario: Scenario, meshcat=None, html: str | Path | None = None, progress=None,
        keep_step_logs: bool = False, live_meshcat=None, realtime_rate: float = 0.0) -> Result:
    """Simulates `scenario` (diagrams.closed_loop.simulate) and measures it. With `meshcat`,
    the logged run is replayed into it afterwards (the simulation has no visualizer, so
    the numbers do not depend on it); with `html` too, the recording is written there."""
    from bounded_force.app.analyze import discretization_warning

    warning = discretization_warning(scenario)
    logs = closed_loop.simulate(scenario=scenario, progress=progress, keep_step_logs=keep_step_logs,
                           live_meshcat=live_meshcat, realtime_rate=realtime_rate)
    plane = scenario.plane.build()
    indices = run_indices(logs, x_d=scenario.x_d, f_d=scenario.f_d, normal=plane.normal,
                          t_final=scenario.t_final)
    if meshcat is not None:
        page = replay(meshcat, logs.t, logs.q, logs.qdot, urdf_path=scenario.urdf_path, plane=plane,
                      x=logs.x, f_e=logs.f_e, x_d=scenario.x_d, f_d=scenario.f_d, tool_frame=scenario.tool_frame)
        if html is not None:
            write_file_atomic(html, marked_html(page), field="--html")
    return Result(**{f.name: getattr(logs, f.name) for f in dataclasses.fields(RunLogs)}, indices=indices,
                  warnings=[warning] if warning else [])
