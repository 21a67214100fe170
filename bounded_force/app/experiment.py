"""One experiment: a closed-loop run, its Table 2 indices and, on request, its Meshcat
replay written as a self-contained page. What `run`, `reproduce`, `sweep`, the notebook
and the benchmark call."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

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
    path = scenario.target_path()  # x_d(t): a moving target's on the log grid
    indices = run_indices(logs, x_d=path.positions(logs.t) if path.moving else scenario.x_d, f_d=scenario.f_d,
                          normal=plane.normal, t_final=scenario.t_final)
    if meshcat is not None:
        page = replay(meshcat, logs.t, logs.q, logs.qdot, urdf_path=scenario.urdf_path, plane=plane,
                      x=logs.x, f_e=logs.f_e, x_d=scenario.x_d, f_d=scenario.f_d, tool_frame=scenario.tool_frame)
        if html is not None:
            write_file_atomic(html, marked_html(page), field="--html")
    return Result(**{f.name: getattr(logs, f.name) for f in dataclasses.fields(RunLogs)}, indices=indices,
                  warnings=[warning] if warning else [])


THETA_CONVERGED = 0.05  # the surface-following study's "theta_hat converges"
LIMIT_RTOL = 1e-6  # |tau_i| >= T_i (1 - 1e-6): the joint is at its limit
FINAL_WINDOW_S = 0.5  # "the force error goes to zero": |mean f_e - f_d| over the last 0.5 s


def result_logs(result) -> dict:
    """The arrays of a Result that figures and recordings use (picklable); u_peak /
    u_peak_ts: max |u| over every integrator step of the run / of [0, 1] s."""
    peaks = result.step_peaks["torque_commanded"]
    path = result.scenario.target_path()
    return {"t": result.t, "q": result.q, "qdot": result.qdot, "x": result.x, "f_e": result.f_e,
            "x_d": path.positions(result.t) if path.moving else np.asarray(result.scenario.x_d, dtype=float),
            "u": result.u, "tau": result.tau,
            "theta_hat": result.theta_hat, "theta_true": result.theta_true,
            "u_peak": peaks["run"], "u_peak_ts": peaks["ts"]}


def run_extras(result) -> dict:
    """What the paper's conclusions need from one run beyond Table 2, as flat numbers:
    u_peak_i / u_peak_ts_i (max |u_i| over every step / over [0, 1] s), the final force
    error, the steady normal-force std, the torque peaks over T and the time at a limit
    (limit_time_fraction) and, with estimates, theta_rel_error_k (component k
    of theta_hat at t_f against the true value, where that is not 0)."""
    s = result.scenario
    peaks = result.step_peaks["torque_commanded"]
    extras = {**{f"u_peak_{i}": float(v) for i, v in enumerate(peaks["run"], 1)},
              **{f"u_peak_ts_{i}": float(v) for i, v in enumerate(peaks["ts"], 1)}}
    # against the limits: max |u_i| / T_i commanded (every step), max |tau_i| / T_i applied,
    # and the fraction of the logged samples at which some joint's applied torque is at T_i
    T = np.asarray(s.T, dtype=float)
    for name, key in (("u", "torque_commanded"), ("tau", "torque_applied")):
        ratio = np.asarray(result.step_peaks[key]["run"], dtype=float) / T
        extras.update({f"{name}_over_T_{i}": float(v) for i, v in enumerate(ratio, 1)})
        extras[f"peak_{name}_over_T"] = float(ratio.max())
    if result.tau is not None:
        extras["limit_time_fraction"] = float(np.mean(np.any(np.abs(result.tau) >= T * (1 - LIMIT_RTOL), axis=1)))
    t, f_e, f_d = result.t, result.f_e, np.asarray(s.f_d)
    if t[-1] > 1.0:
        last = t >= t[-1] - FINAL_WINDOW_S
        extras["final_force_error"] = float(np.linalg.norm(f_e[last].mean(axis=0) - f_d))
        # steady oscillation: std of the normal force over the second half of [1, t_f]
        f_n = f_e @ -np.asarray(s.plane.build().normal)
        late = t >= (1.0 + t[-1]) / 2
        extras["steady_force_std"] = float(f_n[late].std())
    if result.theta_hat is not None and result.theta_true is not None:
        theta = result.theta_true
        for k in np.flatnonzero(np.abs(theta) > 0):
            extras[f"theta_rel_error_{k + 1}"] = float(abs(result.theta_hat[-1][k] - theta[k]) / abs(theta[k]))
        # surface following: every non-zero component within THETA_CONVERGED of the truth at t_f
        errors = [v for k, v in extras.items() if k.startswith("theta_rel_error_")]
        extras["theta_converged"] = float(bool(errors) and max(errors) <= THETA_CONVERGED)
    return extras


def not_the_papers_experiment(scenario: Scenario) -> str:
    """"" where the scenario is the paper's experiment (its arm, plane, start, target, force,
    horizon, the controller's gains, limits and noise model; any noise seed) for a controller
    the paper ran, else what differs first, for the reader of a table beside Table 2."""
    from bounded_force.diagrams.scenario import load_scenario

    if scenario.controller not in ("gsf", "ref17"):
        return f"the paper ran gsf and ref17, not {scenario.controller}"
    paper = load_scenario()
    if scenario.urdf_path.resolve() != paper.urdf_path.resolve() or scenario.tool_frame != paper.tool_frame:
        return f"another arm ({scenario.robot_urdf})"
    checks = [("plane", scenario.plane, paper.plane), ("q0_deg", scenario.q0_deg, paper.q0_deg),
              ("qdot0", scenario.qdot0, paper.qdot0), ("x_d", scenario.x_d, paper.x_d),
              ("f_d", scenario.f_d, paper.f_d), ("t_final", scenario.t_final, paper.t_final),
              (scenario.controller, getattr(scenario, scenario.controller), getattr(paper, scenario.controller)),
              ("actuators", scenario.actuators, paper.actuators), ("torque_limits", list(scenario.T), list(paper.T)),
              ("target", scenario.target, paper.target), ("control", scenario.control, paper.control),
              ("plant_model", scenario.plant_model, paper.plant_model),
              ("actuator_rate_limit", scenario.actuator_rate_limit, paper.actuator_rate_limit),
              ("noise", dataclasses.replace(scenario.noise, seed=0, kind="none"),
               dataclasses.replace(paper.noise, seed=0, kind="none"))]
    for name, ours, theirs in checks:
        if ours != theirs:
            if name == "t_final":
                return f"t_final is {ours:g} s, the paper's {theirs:g} s"
            return f"its {name} differs from the paper's"
    return ""
