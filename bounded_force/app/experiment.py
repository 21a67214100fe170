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
from bounded_force import reflexes
from bounded_force.uncertainty import covers
from bounded_force.systems.torque_sampler import reflex_limit
from bounded_force.metrics import (mean_settling_time, orientation_error_deg, orientation_indices, run_indices,
                                   bounce_indices, slide_indices, torque_rates)


@dataclass
class Result(RunLogs):
    """A run's logs and its indices (see metrics.run_indices)."""

    indices: dict = field(default_factory=dict)
    # One-line warnings that mark the result (e.g. a discretization beyond the loop's
    # stability bound, see analyze.discretization_warning).
    warnings: list = field(default_factory=list)
    # {name: (time, what)} of every reflex that fired (reflex_events), taken once
    reflex_events: dict = field(default_factory=dict)


def run(*, scenario: Scenario, meshcat=None, html: str | Path | None = None, progress=None,
        keep_step_logs: bool = False, live_meshcat=None, realtime_rate: float = 0.0) -> Result:
    """Simulates `scenario` (diagrams.closed_loop.simulate) and measures it. With `meshcat`,
    the logged run is replayed into it afterwards (the simulation has no visualizer, so
    the numbers do not depend on it); with `html` too, the recording is written there."""
    from bounded_force.app.commands.analyze import discretization_warning

    warnings = [w for w in (discretization_warning(scenario), force_warning(scenario)) if w]
    logs = closed_loop.simulate(scenario=scenario, progress=progress, keep_step_logs=keep_step_logs,
                           live_meshcat=live_meshcat, realtime_rate=realtime_rate)
    plane = scenario.plane.build()
    events = reflex_events(logs)
    indices = {**logs_indices(scenario, logs, scenario.t_final), **reflex_extras(logs, events=events)}
    warnings += [w for w in (region_warning(scenario, logs.q),) if w]
    if meshcat is not None:
        page = replay(meshcat, logs.t, logs.q, logs.qdot, urdf_path=scenario.urdf_path, plane=plane,
                      x=logs.x, f_e=logs.f_e, x_d=scenario.x_d, f_d=scenario.f_d, tool_frame=scenario.tool_frame)
        if html is not None:
            write_file_atomic(html, marked_html(page), field="--html")
    return Result(**{f.name: getattr(logs, f.name) for f in dataclasses.fields(RunLogs)}, indices=indices,
                  warnings=warnings, reflex_events=events)


def region_warning(scenario: Scenario, q) -> str | None:
    """Where the scenario states an uncertainty set, Eq. (11n)'s B_g is taken over the task
    region (check_tuning.region_box): a run whose arm leaves it is outside what check-tuning's
    certificate covers, and says so (the first joint and time)."""
    from bounded_force.app.commands.check_tuning import region_box, scenario_targets

    robot = scenario.robot_model()
    if not covers(robot, scenario.uncertainty):
        return None
    lo, hi = region_box(robot, scenario.q0, scenario_targets(scenario), scenario.uncertainty)
    out = np.flatnonzero(np.any((q < lo - 1e-9) | (q > hi + 1e-9), axis=1))
    if not out.size:
        return None
    k = int(out[0])
    j = int(np.flatnonzero((q[k] < lo - 1e-9) | (q[k] > hi + 1e-9))[0])
    return (f"the arm left the task region where the certificate's gravity bound B_g is taken (joint {j + 1} at "
            f"{np.rad2deg(q[k, j]):.2f} deg, outside [{np.rad2deg(lo[j]):.2f}, {np.rad2deg(hi[j]):.2f}], from "
            f"sample {k} of the log): check-tuning's verdict does not cover this run")


def force_warning(scenario: Scenario) -> str | None:
    """A warning where friction must carry part of f_d (its part along the plane): only while
    the tip sticks, which the plane's friction decides, not the controller (a frictionless one
    is refused when the scenario is loaded)."""
    from bounded_force.diagrams.scenario import TANGENTIAL_TOLERANCE

    tangential = scenario.f_d_tangential
    if tangential <= TANGENTIAL_TOLERANCE * float(np.linalg.norm(scenario.f_d)):
        return None
    return (f"f_d has {tangential:.4g} N along the plane: only friction (plane.friction {scenario.plane.friction:g}) "
            f"carries it, and only while the tip sticks")


def logs_indices(scenario: Scenario, logs: RunLogs, t_final: float) -> dict:
    """Table 2's indices of a run's logs (x_d(t): a moving target's on the log grid), and the
    pose task's orientation indices where it has one: what `run` reports, and robot-link."""
    path = scenario.target_path()
    normal = scenario.plane.build().normal
    indices = run_indices(logs, x_d=path.positions(logs.t) if path.moving else scenario.x_d, f_d=scenario.f_d,
                          normal=normal, t_final=t_final)
    indices["force_settling_time_mean"] = mean_settling_time(logs.t, logs.f_e, scenario.f_d, normal,
                                                             scenario.settling_window)
    indices.update(bounce_indices(logs.t, logs.f_e @ -normal))
    if path.moving:  # the force while the target slides (until t_final for a circle's or an endless line's)
        indices.update(slide_indices(logs.t, logs.f_e, scenario.f_d, normal, path.start,
                                     min(path.start + path.duration, t_final), x=logs.x))
    R_d = scenario.target.orientation
    if R_d is not None:  # the pose task
        indices.update(orientation_indices(logs.t, orientation_error_deg(tool_rotations(scenario, logs.q), R_d),
                                           t_final))
    return indices


def tool_rotations(scenario: Scenario, q) -> np.ndarray:
    """The tool frame's rotation at every row of q (the controller's arm: the plant's where the
    plant is the controller's model)."""
    from bounded_force.chain_model import chain_model

    return chain_model(scenario.robot_model()).rotations(q)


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
    error (and its signed offset along f_d), the steady normal-force std, the torque peaks
    over T and the time at a limit (limit_time_fraction) and, with estimates, theta_rel_error_k (component k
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
    extras.update(reflex_extras(result, events=result.reflex_events))
    t, f_e, f_d = result.t, result.f_e, np.asarray(s.f_d)
    if t[-1] > 1.0:
        last = t >= t[-1] - FINAL_WINDOW_S
        mean = f_e[last].mean(axis=0)
        extras["final_force_error"] = float(np.linalg.norm(mean - f_d))
        # signed: the mean's component along f_d less |f_d| (> 0 pushes harder than asked)
        norm = float(np.linalg.norm(f_d))
        extras["final_force_offset"] = float(mean @ f_d / norm - norm) if norm > 0 else 0.0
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


def reflex_extras(result, commands=None, events=None) -> dict:
    """The reflexes (docs/arms.md), in every run's indices (run's table and --json, robot-link's
    indices.json, the rows of every batch command): torque_rate_i, the largest commanded rate of
    joint i over one control sample (N m/s), peak_torque_rate their largest,
    peak_sent_torque_rate that of what the link sent (after actuator_rate_limit),
    reflex_torque_rate (the threshold: the scenario's; 0 = not checked) and reflex_stop (1: a sent
    rate exceeded it, libfranka's torque-discontinuity condition; reflex_time then says when).
    Without a digital link the command is sent as it is, and its rates are over one log_period.
    Then the scenario's other reflexes (bounded_force/reflexes.py): reflex_<name>, its time,
    reflexes_fired, first_reflex_time. commands: (t, fresh) of a real link's control samples
    (robot-link), for the missed commands; events: reflex_events's, where already taken."""
    s = result.scenario
    command, sent, reflex_time = torque_rate_account(result)
    out = {f"torque_rate_{i}": float(v) for i, v in enumerate(command, 1)}
    out.update(peak_torque_rate=float(np.max(command)), peak_sent_torque_rate=float(np.max(sent)),
               reflex_torque_rate=float(s.reflex_torque_rate), reflex_stop=float(reflex_time is not None))
    if reflex_time is not None:
        out["reflex_time"] = reflex_time
    if events is None:
        events = reflex_events(result, commands)
    out.update(reflexes.indices(events, reflexes.checked(s.reflexes, link=commands is not None)))
    return out


def torque_rate_account(result) -> tuple:
    """(commanded rate per joint, sent rate per joint, the torque-rate reflex's time or None):
    the digital link's account, or without a link the log grid's differences."""
    s, rates = result.scenario, result.link_rates
    if rates is not None:
        return rates["command_rate"], rates["sent_rate"], rates["reflex_time"]
    step = np.abs(torque_rates(result.t, result.u))
    limit = reflex_limit(s.reflex_torque_rate)
    over = np.flatnonzero(np.any(step > limit, axis=1)) if limit > 0 else []
    return step.max(axis=0), step.max(axis=0), float(result.t[over[0] + 1]) if len(over) else None


def reflex_events(result, commands=None) -> dict:
    """{name: (time, what)} of every reflex that fired in the run (reflexes.on_record, the link's
    missed commands, the torque-rate reflex): reflexes.first_line says it."""
    s = result.scenario
    events = reflexes.on_record(s.reflexes, s.robot_model(), result.t, result.q, result.qdot, result.f_e)
    if commands is not None:
        events.update(reflexes.communication_event(s.reflexes, *commands))
    reflex_time = torque_rate_account(result)[2]
    if reflex_time is not None:
        events["torque_discontinuity"] = reflexes.torque_rate_event(reflex_time, s.reflex_torque_rate)
    return events


PAPER_CONTROLLERS = ("gsf", "ref17")  # the controllers the paper ran


def scenario_differences(scenario: Scenario, controllers=PAPER_CONTROLLERS) -> list[str]:
    """The scenario paths where `scenario` differs from the paper's (docs/model.md §4): the
    controller's name, the noise kind and seed aside (the paper ran both kinds, one seed
    each), and the sections of controllers not in `controllers`."""
    import yaml

    from bounded_force.diagrams.scenario import CONTROLLER_SECTIONS, dump_scenario, load_scenario

    def flat(tree, path=""):
        if isinstance(tree, dict):
            return {k: v for key, value in tree.items() for k, v in flat(value, f"{path}{key}.").items()}
        return {path[:-1]: tree}
    paper = load_scenario()
    ours, theirs = flat(yaml.safe_load(dump_scenario(scenario))), flat(yaml.safe_load(dump_scenario(paper)))
    ignore = {"controller", "noise.kind", "noise.seed"}
    others = {s for s in CONTROLLER_SECTIONS if s not in controllers} | {"controller_config"}
    same_arm = scenario.urdf_path.resolve() == paper.urdf_path.resolve()
    return sorted(k for k in set(ours) | set(theirs)
                  if k not in ignore and k.split(".")[0] not in others and not (k == "robot_urdf" and same_arm)
                  and ours.get(k) != theirs.get(k))


def not_the_papers_experiment(scenario: Scenario) -> str:
    """"" where the scenario is the paper's experiment for a controller the paper ran (any
    noise seed), else what differs, for the reader of a table beside Table 2."""
    from bounded_force.diagrams.scenario import load_scenario

    if scenario.controller not in PAPER_CONTROLLERS:
        return f"the paper ran {' and '.join(PAPER_CONTROLLERS)}, not {scenario.controller}"
    differences = scenario_differences(scenario, (scenario.controller,))
    if not differences:
        return ""
    if "robot_urdf" in differences or "tool_frame" in differences:
        return f"another arm ({scenario.robot_urdf})"
    if "t_final" in differences:
        return f"t_final is {scenario.t_final:g} s, the paper's {load_scenario().t_final:g} s"
    shown = ", ".join(differences[:3]) + (f" and {len(differences) - 3} more" if len(differences) > 3 else "")
    return f"{shown} differ{'s' if len(differences) == 1 else ''} from the paper's"
