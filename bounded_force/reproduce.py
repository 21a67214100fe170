"""`bounded-force reproduce`: the paper's four runs, Table 2, Figures 2-9, Meshcat HTML."""

from __future__ import annotations

import dataclasses
import json
import os
import time
from pathlib import Path

import numpy as np

from bounded_force.metrics import INDEX_LABELS, PAPER_TABLE2
from bounded_force.output_paths import OutputFolder
from bounded_force.processes import map_in_processes
from bounded_force.scenario import Scenario, dump_scenario

RUNS = ("gsf", "gsf_noise", "ref17", "ref17_noise")
TITLES = {"gsf": "GSF adaptive", "gsf_noise": "GSF adaptive (WN)", "ref17": "Ref. [17]",
          "ref17_noise": "Ref. [17] (WN)"}


def run_variant(base: Scenario, key: str) -> Scenario:
    controller, noisy = key.split("_")[0], key.endswith("_noise")
    noise = dataclasses.replace(base.noise, kind="white" if noisy else "none")
    return dataclasses.replace(base, controller=controller, noise=noise).validate()


def _one_run(scenario_yaml: str, html: str | None):
    """Worker: one run, with its Meshcat recording. Returns picklable results."""
    from bounded_force.diagrams.closed_loop import run
    from bounded_force.figures import result_logs
    from bounded_force.scenario import load_scenario

    scenario = load_scenario(data=scenario_yaml)
    meshcat = None
    if html:
        from pydrake.geometry import Meshcat

        meshcat = Meshcat()
    result = run(scenario=scenario, meshcat=meshcat, html=html)
    return {"indices": result.indices, "logs": result_logs(result),
            "derivative_evaluations": result.num_derivative_evaluations}


def conclusions(indices: dict, logs: dict, torque_limits) -> list[dict]:
    """SPEC.md 7's conclusions, each decided from the runs' logs and indices."""
    T = np.asarray(torque_limits)
    out = []

    def add(statement, holds, evidence):
        out.append({"statement": statement, "holds": bool(holds), "evidence": evidence})

    for key in ("gsf", "gsf_noise"):
        if key in logs:
            peak = np.asarray(logs[key]["u_peak"])
            add(f"{TITLES[key]}: commanded torques stay inside T at all times",
                np.all(peak < T), f"max |u| = {np.round(peak, 2).tolist()} N m vs T = {T.tolist()}")
    for key in ("ref17", "ref17_noise"):
        if key in logs:
            peak = np.asarray(logs[key]["u_peak_ts"])
            add(f"{TITLES[key]}: exceeds T2 and T3 in the transient",
                peak[1] > T[1] and peak[2] > T[2],
                f"max |u| over [0, 1] s = {np.round(peak, 2).tolist()} N m")
    for key in RUNS:
        if key in logs and logs[key]["t"][-1] > 1.0:
            t, fe = logs[key]["t"], logs[key]["f_e"]
            window = t >= t[-1] - 0.5
            err = np.linalg.norm(fe[window].mean(axis=0) - logs[key]["f_d"])
            add(f"{TITLES[key]}: the force error goes to zero", err < 0.1,
                f"|mean f_e - f_d| over the last 0.5 s = {err:.4f} N (< 0.1 N)")
    for suffix in ("", "_noise"):
        g, r = indices.get("gsf" + suffix), indices.get("ref17" + suffix)
        if not (g and r):
            continue
        label = " (white noise)" if suffix else " (noise-free)"
        if g["force_error_l2_ss"] is not None:
            add("GSF has the smaller steady-state force error" + label,
                g["force_error_l2_ss"] < r["force_error_l2_ss"],
                f"{g['force_error_l2_ss']:.4f} N vs {r['force_error_l2_ss']:.4f} N")
        add("Ref. [17] has the smaller transient position error" + label,
            r["position_error_l2_ts"] < g["position_error_l2_ts"],
            f"{r['position_error_l2_ts']:.4f} m vs {g['position_error_l2_ts']:.4f} m")
    return out


def _fmt(v, digits):
    return "-" if v is None else f"{v:.{digits}f}"


def table2_markdown(indices: dict, verdicts: list[dict]) -> str:
    keys = [k for k in RUNS if k in indices]
    head = "| index | " + " | ".join(f"{TITLES[k]} paper | {TITLES[k]} ours" for k in keys) + " |"
    lines = ["# Table 2: published vs this project", "",
             "Noise-free and white-noise (WN) runs of the paper's scenario (SPEC.md 4). "
             "Torques are the commanded u; the applied torque tau is listed below.", "",
             head, "|" + "---|" * (1 + 2 * len(keys))]
    digits = {"position": 3, "force": 3}
    for key, label in INDEX_LABELS.items():
        d = digits[key.split("_")[0]]
        cells = [f"{PAPER_TABLE2[k][key]:.{d}f} | {_fmt(indices[k][key], d + 1)}" for k in keys]
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    for i in range(3):
        cells = [f"{PAPER_TABLE2[k]['commanded_torque_linf'][i]:.2f} | "
                 f"{indices[k]['commanded_torque_linf'][i]:.2f}" for k in keys]
        lines.append(f"| commanded torque {i + 1} Linf (N m) | " + " | ".join(cells) + " |")
    extra = [("applied torque {} Linf (N m)", "applied_torque_linf", 2),
             ("peak contact force (N)", "peak_contact_force", 3),
             ("final normal force (N)", "final_normal_force", 4),
             ("time to first contact (s)", "time_to_first_contact", 3),
             ("force settling time, 2 % band (s)", "force_settling_time", 3)]
    for label, key, d in extra:
        if key == "applied_torque_linf":
            for i in range(3):
                cells = [f"- | {indices[k][key][i]:.2f}" for k in keys]
                lines.append(f"| {label.format(i + 1)} | " + " | ".join(cells) + " |")
        else:
            cells = [f"- | {_fmt(indices[k][key], d)}" for k in keys]
            lines.append(f"| {label} | " + " | ".join(cells) + " |")
    lines += ["", "## The paper's conclusions in our runs", ""]
    for v in verdicts:
        lines.append(f"- [{'holds' if v['holds'] else 'does NOT hold'}] {v['statement']}: {v['evidence']}")
    lines.append("")
    return "\n".join(lines)


def check_workers(workers: int | None, runs: int) -> int:
    """The worker count: at most one per CPU and per run; 0 or less is refused."""
    cpus = os.cpu_count() or 1
    if workers is None:
        return max(1, min(cpus, runs))
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"--workers must be a whole number >= 1, got {workers!r}")
    return min(workers, cpus, runs)


def reproduce(*, scenario: Scenario, out: str | Path = "results", html: bool = True,
              workers: int | None = None, progress=print) -> dict:
    """Runs the four runs (in parallel processes) and writes everything into `out`.
    progress(line) is called once per finished run; the returned "summary" is the
    conclusions and what was written, as text.

    `out` is checked before any run (see output_paths.OutputFolder): a new folder, or
    one this tool wrote. Everything is written to a partial folder beside it and moved
    into place at the end, so a failed or interrupted run leaves `out` as it was.
    """
    scenario.validate()
    scenarios = {key: run_variant(scenario, key) for key in RUNS}
    workers = check_workers(workers, len(RUNS))
    start = time.perf_counter()
    with OutputFolder(out, command="reproduce") as folder:
        tmp = folder.path
        jobs = [(dump_scenario(scenarios[k]), str(tmp / f"{k}.html") if html else None) for k in RUNS]
        results = {}
        for n, (key, r) in enumerate(map_in_processes(_one_run_job, list(zip(RUNS, jobs)), workers), 1):
            results[key] = r
            i = r["indices"]
            progress(f"[{n}/{len(RUNS)}] {key:12s} {i['sim_s']:.2f} s simulated, "
                     f"{i['wall_s']:.2f} s in AdvanceTo (real-time factor {i['sim_s'] / i['wall_s']:.2f}), "
                     f"{r['derivative_evaluations']} derivative evaluations; "
                     f"final normal force {i['final_normal_force']:.3f} N")
        indices = {k: results[k]["indices"] for k in RUNS}
        logs = {k: {**results[k]["logs"], "f_d": np.asarray(scenarios[k].f_d)} for k in RUNS}
        verdicts = conclusions(indices, logs, scenario.torque_limits)
        for key in RUNS:
            (tmp / f"scenario_{key}.yaml").write_text(dump_scenario(scenarios[key]))
        (tmp / "table2.json").write_text(json.dumps(indices, indent=2) + "\n")
        (tmp / "conclusions.json").write_text(json.dumps(verdicts, indent=2) + "\n")
        (tmp / "table2.md").write_text(table2_markdown(indices, verdicts))
        from bounded_force.figures import write_figures

        figures = write_figures(logs, tmp, x_d=scenario.x_d, f_d=scenario.f_d,
                                torque_limits=scenario.torque_limits, plane=scenario.plane.build())
    out = folder.out
    wall = time.perf_counter() - start
    n_hold = sum(v["holds"] for v in verdicts)
    summary = ["", f"The paper's conclusions in our runs ({n_hold} of {len(verdicts)} hold):"]
    summary += [f"  [{'holds' if v['holds'] else 'does NOT hold'}] {v['statement']}: {v['evidence']}"
                for v in verdicts]
    summary.append(f"wrote {out}/ (table2.md, table2.json, conclusions.json, scenarios, {len(figures)} "
                   f"figures{', 4 Meshcat recordings' if html else ''}) in {wall:.1f} s")
    return {"indices": indices, "conclusions": verdicts, "out": out, "wall_s": wall,
            "summary": "\n".join(summary)}


def _one_run_job(item):
    key, (scenario_yaml, html) = item
    return key, _one_run(scenario_yaml, html)
