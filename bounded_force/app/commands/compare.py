"""`bounded-force compare`: the GSF law beside Ref. [17] and today's baselines (clipped OSC,
torque-limited QP, direction-keeping QP) on the same arm, signals, nominal model and limits,
on the sweep engine: noise-free and over white-noise seeds, and over plane stiffness.

Writes compare.md, compare.json (per controller and index: the noise-free value, and mean,
std, min, max over seeds), runs.parquet (one row per run) and the figures (pareto.png: peak
|u|/T against force settling time, one marker per controller and seed; stiffness.png)."""

from __future__ import annotations

import dataclasses
import json
import math
import re
import time

import numpy as np

from bounded_force.app.batch import engine
from bounded_force.app.output_paths import marked_parquet
from bounded_force.app.batch.rows import fmt, number, stats
from bounded_force.app.batch.driver import batch
from bounded_force.diagrams.controllers import REGISTRY, builtin_names, resolve, title
from bounded_force.diagrams.scenario import Scenario, dump_scenario
from bounded_force.errors import InputError, SimulationStopped
from bounded_force.metrics import REFLEX_LABELS, SLIDE_KEYS
from bounded_force.reflexes import checked as reflex_checks
from bounded_force.settings import ReflexConfig

CONTROLLERS = builtin_names()
STIFFNESS = (500.0, 1000.0, 2000.0, 5000.0, 10000.0, 20000.0)  # N/m, the stiffness study
DEFAULT_SEEDS = 20
DEFAULT_GAINS = "the scenario's gains"
# What compare reports per run: Table 2, then the comparison's own indices (run_extras), per
# joint i = 1..n; the reflexes; on the pose task the orientation's.
def indices(n: int, pose: bool = False, slide: bool = False, reflexes: tuple = ()) -> tuple:
    """reflexes: the names the scenario checks beyond the torque rate (reflexes.checked)."""
    joints = range(1, n + 1)
    table2 = ("position_error_l2_ts", "position_error_l2_ss", "force_error_l2_ts", "force_error_l2_ss",
              *(f"commanded_torque_linf_{i}" for i in joints), *(f"applied_torque_linf_{i}" for i in joints))
    own = ("peak_u_over_T", *(f"u_over_T_{i}" for i in joints), "peak_tau_over_T",
           *(f"tau_over_T_{i}" for i in joints), "limit_time_fraction", "force_settling_time",
           "force_settling_time_mean", "time_to_first_contact", "contact_losses", "contact_lost_s",
           "peak_contact_force", "final_normal_force",
           "final_force_error",
           "peak_torque_rate", *(f"torque_rate_{i}" for i in joints), "peak_sent_torque_rate", "reflex_stop",
           "reflex_time")
    orientation = ("orientation_error_final_deg", "orientation_error_ss_max_deg", "orientation_settling_time")
    sliding = SLIDE_KEYS
    robot = tuple(key for name in reflexes for key in (f"reflex_{name}", f"reflex_{name}_time"))
    return (table2 + own + robot + (("reflexes_fired", "first_reflex_time") if robot else ())
            + (orientation if pose else ()) + (sliding if slide else ()))


# the paper's arm, position task, with the default reflexes (its URDF's joint limits)
INDICES = indices(3, reflexes=tuple(reflex_checks(ReflexConfig(), link=False)))
LABELS = {
    "position_error_l2_ts": "position error L2, TS (m)", "position_error_l2_ss": "position error L2, SS (m)",
    "force_error_l2_ts": "force error L2, TS (N)", "force_error_l2_ss": "force error L2, SS (N)",
    "peak_u_over_T": "max_i max |u_i| / T_i, commanded",
    "peak_tau_over_T": "max_i max |tau_i| / T_i, applied",
    "limit_time_fraction": "fraction of time a joint is at its limit",
    "force_settling_time": "force settling time, 2 % (s)", "time_to_first_contact": "time to first contact (s)",
    "force_settling_time_mean": "force settling time, 2 % of the trailing mean (settling_window) (s)",
    "peak_contact_force": "peak contact force (N)", "final_normal_force": "final normal force (N)",
    "contact_losses": "bounce: contact lost after first touch (times)",
    "contact_lost_s": "bounce: time out of contact after first touch (s)",
    "final_force_error": "|mean f_e - f_d| over the last 0.5 s (N)",
    "peak_torque_rate": "max_i torque rate commanded, per control sample (N m/s)",
    "peak_sent_torque_rate": "max_i torque rate sent by the link (N m/s)",
    "reflex_stop": "torque-rate reflex fired (1) or not (0)", "reflex_time": "when the reflex fired (s)",
    "orientation_error_final_deg": "orientation error at t_f (deg)",
    "orientation_error_ss_max_deg": "orientation error, max over SS (deg)",
    "orientation_settling_time": "orientation settling time, 1 deg (s)",
    "slide_force_error_mean": "mean |f_n - f_d| while the target slides (N)",
    "slide_force_error_max": "max |f_n - f_d| while the target slides (N)",
    "slide_friction_force_mean": "mean tangential force while the target slides (N)",
    "slide_friction_ratio": "mean tangential / mean normal force while the target slides",
    "slide_stick_fraction": "fraction of the slide the tip sticks (under 1 mm/s)",
    "slide_stick_slip": "stick-slip: times the tip sticks again after it first slid",
    "reflexes_fired": "reflexes fired (how many kinds)", "first_reflex_time": "when the first reflex fired (s)",
    **{f"reflex_{name}": f"{label} reflex fired (1) or not (0)" for name, label in REFLEX_LABELS.items()},
    **{f"reflex_{name}_time": f"when the {label} reflex fired (s)" for name, label in REFLEX_LABELS.items()},
}
_PER_JOINT = {"commanded_torque_linf": "max |u_{i}| commanded (N m)",
              "applied_torque_linf": "max |tau_{i}| applied (N m)",
              "u_over_T": "max |u_{i}| / T_{i}, commanded", "tau_over_T": "max |tau_{i}| / T_{i}, applied",
              "torque_rate": "max torque rate {i} commanded (N m/s)"}


def label(key: str) -> str:
    """An index's row label in compare.md."""
    if key in LABELS:
        return LABELS[key]
    stem, _, i = key.rpartition("_")
    return _PER_JOINT[stem].format(i=i)


def check_arguments(seeds: int, stiffness, controllers) -> None:
    if isinstance(seeds, bool) or not isinstance(seeds, int) or not 0 <= seeds <= 1000:
        raise InputError(f"--seeds must be a whole number in [0, 1000], got {seeds!r}")
    for k in stiffness:
        if not (math.isfinite(k) and 1.0 <= k <= 1e6):
            raise InputError(f"--stiffness values must be in [1, 1e6] N/m, got {k!r}")
    if not controllers or len(set(controllers)) != len(controllers):
        raise InputError(f"--controllers must name at least one controller, each once; got {','.join(controllers)!r}")
    for name in controllers:
        resolve(name)  # one line naming the allowed forms


def plan(scenario: Scenario, *, seeds: int, stiffness, controllers, configs: dict | None = None) -> list[dict]:
    """Every run: {study, controller, seed, stiffness, yaml}. Noise seeds from the
    scenario's noise.seed on; the stiffness study is noise-free. Every controller meets the
    same actuators (Eq. 2's sat_T unless the scenario says ideal); a user controller with its
    own tuned controller_config (configs) runs with it."""
    jobs = []
    # the same limits for all: "paper" actuators would leave Ref. [17] unlimited, as the paper ran it
    actuators = "clipped" if scenario.actuators == "paper" else scenario.actuators
    for name in controllers:
        base = dataclasses.replace(scenario, controller=name, actuators=actuators,
                                   controller_config=(configs or {}).get(name, scenario.controller_config))
        clean = dataclasses.replace(base, noise=dataclasses.replace(base.noise, kind="none"))
        jobs.append({"study": "noise_free", "controller": name, "seed": None, "stiffness": scenario.plane.stiffness,
                     "yaml": dump_scenario(clean)})
        for i in range(seeds):
            noisy = dataclasses.replace(base, noise=dataclasses.replace(base.noise, kind="white",
                                                                        seed=scenario.noise.seed + i))
            jobs.append({"study": "white_noise", "controller": name, "seed": scenario.noise.seed + i,
                         "stiffness": scenario.plane.stiffness, "yaml": dump_scenario(noisy)})
        for k in stiffness:
            if k == scenario.plane.stiffness:
                continue  # the noise-free run above
            stiff = dataclasses.replace(clean, plane=clean.plane.with_stiffness(k, push=clean.f_d_normal))
            jobs.append({"study": "stiffness", "controller": name, "seed": None, "stiffness": float(k),
                         "yaml": dump_scenario(stiff)})
    return jobs


def gains_used(scenario: Scenario, name: str):
    """The scenario's gains of a built-in controller (what the comparison ran)."""
    part = getattr(scenario, name, None) if name in REGISTRY else None
    if dataclasses.is_dataclass(part):
        return dataclasses.asdict(part)
    return ({"controller_config": scenario.controller_config} if scenario.controller_config
            else "its own (no controller_config given)")


def same_controller(a: str, b: str) -> bool:
    """Whether two controller names name one controller (a user's file by its resolved path)."""
    from bounded_force.diagrams.controllers import user_file

    if a == b:
        return True
    fa, fb = user_file(a), user_file(b)
    return fa is not None and fa == fb and a.rpartition(":")[2] == b.rpartition(":")[2]


def with_gains(scenario: Scenario, files, controllers) -> tuple[Scenario, dict, dict]:
    """The scenario with each file's controller section (a tuned.yaml names its controller),
    where each controller's gains come from, and a user controller's own controller_config
    (its tuned.yaml's), by its name in `controllers`."""
    from bounded_force.diagrams.scenario import load_scenario, read_scenario_text

    sources = {name: DEFAULT_GAINS for name in controllers}
    configs = {}
    for path in files:
        other = load_scenario(path)
        text = read_scenario_text(path)
        named = re.search(r"^controller:", text, re.M) is not None
        user = next((c for c in controllers if c not in REGISTRY and same_controller(c, other.controller)), None)
        if named and user is not None:  # a user controller's tuned.yaml: its controller_config
            if sources[user] != DEFAULT_GAINS:
                raise InputError(f"--gains {path}: the gains of {user} are given twice")
            configs[user], sources[user] = dict(other.controller_config), f"from {path}"
            continue
        name = other.controller
        if not named or name not in controllers or not dataclasses.is_dataclass(getattr(other, name, None)):
            baselines = "tune-baselines" in text[:200]
            raise InputError(
                f"--gains {path}: --gains takes a scenario file whose controller: names one built-in controller of "
                f"the comparison ({', '.join(c for c in controllers if c in REGISTRY)}), and uses that controller's "
                f"section (a tuned.yaml of bounded-force tune); "
                + (f"this file's controller is {name!r}" if named else "this file names no controller")
                + ("; a tune-baselines gains.yaml holds the osc, qp and qp_dir sections at once: give it as "
                   "--scenario" if baselines else ""))
        if sources[name] != DEFAULT_GAINS:
            raise InputError(f"--gains {path}: the gains of {name} are given twice")
        scenario = dataclasses.replace(scenario, **{name: getattr(other, name)})
        sources[name] = f"from {path}"
    return scenario, sources, configs


def summarize(rows: list[dict], scenario: Scenario, controllers, seeds: int, stiffness) -> dict:
    """compare.json: per controller the noise-free indices, their spread over seeds, the
    stiffness study and the failed runs."""
    out = {"controllers": list(controllers), "seeds": seeds,
           "seed_range": [scenario.noise.seed, scenario.noise.seed + seeds - 1] if seeds else [],
           "stiffness": [float(k) for k in sorted({*stiffness, scenario.plane.stiffness})],
           "torque_limits": [float(t) for t in scenario.T], "f_d": float(np.linalg.norm(scenario.f_d)),
           "t_final": scenario.t_final, "reflex_torque_rate": scenario.reflex_torque_rate,
           "actuators": "clipped" if scenario.actuators == "paper" else scenario.actuators,
           "gains": {name: gains_used(scenario, name) for name in controllers},
           "indices": {}, "stiffness_study": {}, "failed": []}
    keys = indices(len(scenario.T), scenario.target.orientation is not None, scenario.target_path().moving,
                   tuple(reflex_checks(scenario.reflexes, link=False)))
    for row in rows:
        if row["status"] != "ok":
            out["failed"].append({k: row[k] for k in ("study", "controller", "seed", "stiffness", "error")})
    for name in controllers:
        mine = [r for r in rows if r["controller"] == name and r["status"] == "ok"]
        clean = next((r for r in mine if r["study"] == "noise_free"), None)
        noisy = [r for r in mine if r["study"] == "white_noise"]
        out["indices"][name] = {key: {"noise_free": number(clean, key) if clean else None,
                                      "over_seeds": stats([number(r, key) for r in noisy])} for key in keys}
        study = {}
        for r in mine:
            if r["study"] in ("noise_free", "stiffness"):
                study[f"{r['stiffness']:g}"] = {key: number(r, key) for key in keys}
        out["stiffness_study"][name] = dict(sorted(study.items(), key=lambda kv: float(kv[0])))
    return out


def _cell(text: str) -> str:
    return text.replace("|", "\\|")  # a bar inside a markdown table cell


def markdown(summary: dict) -> str:
    names, seeds = summary["controllers"], summary["seeds"]
    lines = ["# GSF law against Ref. [17] and today's baselines", "",
             f"Same arm, measured signals, nominal model and torque limits T = {summary['torque_limits']} N m; "
             f"f_d = {summary['f_d']:g} N, {summary['t_final']:g} s runs; every controller meets the same actuators "
             f"({summary['actuators']}). Three tables: the noise-free run; the mean ± std over {seeds} white-noise "
             f"seeds ({'-'.join(str(s) for s in summary['seed_range'])}); their smallest and largest. '-' is a value "
             "a run does not have (a run that never settles in the 2 % band has no settling time, one whose "
             "torque-rate reflex never fired no reflex time, a failed run none at all); below the tables, every "
             "statistic over seeds that misses some seeds says how many it has.", ""]
    heads = [f"{title(n)} (`{n}`)" if title(n) != n else f"`{n}`" for n in names]
    keys = list(summary["indices"][names[0]])

    def table(heading, cell):
        out = [f"## {heading}", "", "| index | " + " | ".join(_cell(h) for h in heads) + " |",
               "|---|" + "---|" * len(names)]
        out += [f"| {_cell(label(key))} | " + " | ".join(cell(summary["indices"][n][key]) for n in names) + " |"
                for key in keys]
        return out + [""]

    def spread(s, a, b, sep):
        return f"{fmt(s.get(a))}{sep}{fmt(s.get(b))}" if s["n"] else "-"
    lines += table("Noise-free", lambda e: fmt(e["noise_free"]))
    if seeds:
        lines += table(f"White noise, {seeds} seeds: mean ± std",
                       lambda e: spread(e["over_seeds"], "mean", "std", " ± "))
        lines += table(f"White noise, {seeds} seeds: min to max",
                       lambda e: spread(e["over_seeds"], "min", "max", " to "))
        short = [f"- {label(key)}, `{n}`: n = {s['n']} of {seeds} ({s['missing']} missing)" for key in keys
                 for n in names if (s := summary["indices"][n][key]["over_seeds"])["missing"]]
        lines += ["Statistics over fewer than every seed:", ""] + (short or ["- none: every statistic is over "
                                                                            f"all {seeds} seeds"]) + [""]
    lines += ["", "## Stiffness study (noise-free)", ""]
    ks = summary["stiffness"]
    for key in ("final_normal_force", "peak_contact_force", "peak_u_over_T", "force_settling_time", "peak_torque_rate"):
        lines += [f"{_cell(label(key))}:", "", "| k (N/m) | " + " | ".join(_cell(h) for h in heads) + " |",
                  "|---|" + "---|" * len(names)]
        for k in ks:
            lines.append(f"| {k:g} | " + " | ".join(
                fmt(summary["stiffness_study"][n].get(f"{k:g}", {}).get(key)) for n in names) + " |")
        lines.append("")
    if summary["failed"]:
        lines += ["## Failed runs", ""] + [f"- {f['controller']} {f['study']} seed {f['seed']} k {f['stiffness']:g}: "
                                           f"{f['error']}" for f in summary["failed"]] + [""]
    source = summary.get("gains_source") or {}
    lines += ["## Gains used", ""] + [f"- `{n}` ({source.get(n, DEFAULT_GAINS)}): {json.dumps(summary['gains'][n])}"
                                      for n in names] + [""]
    return "\n".join(lines)


def compare(*, scenario: Scenario, out, seeds: int = DEFAULT_SEEDS, stiffness=STIFFNESS,
            controllers=CONTROLLERS, workers: int | None = None, scheduler: str | None = None,
            client=None, progress=None, gains_source: dict | None = None, configs: dict | None = None) -> dict:
    """Runs the comparison on the Dask engine and writes `out` (checked before any run,
    written beside and moved into place at the end: see output_paths.OutputFolder).
    progress(done, total) after each run. Returns the summary and a text line."""
    scenario.validate()
    controllers = tuple(controllers)
    check_arguments(seeds, stiffness, controllers)
    engine.check_scheduler(scheduler)
    jobs = plan(scenario, seeds=seeds, stiffness=stiffness, controllers=controllers, configs=configs)
    start = time.perf_counter()
    columns = ("study", "controller", "seed", "stiffness")
    with batch(jobs, command="compare", out=out, task=lambda job: job["yaml"],
               merge=lambda job, row: {**{key: job[key] for key in columns}, **row}, client=client,
               workers=workers, scheduler=scheduler, progress=progress) as (folder, rows):
        if all(r["status"] != "ok" for r in rows):
            raise SimulationStopped(f"every run of the comparison failed; the first: {rows[0]['error']}")
        summary = summarize(rows, scenario, controllers, seeds, stiffness)
        for name, config in (configs or {}).items():  # a user controller's own tuned gains
            summary["gains"][name] = {"controller_config": config}
        summary["gains_source"] = {n: (gains_source or {}).get(n, DEFAULT_GAINS) for n in controllers}
        import pandas as pd

        folder.write("runs.parquet", marked_parquet(pd.DataFrame(rows), {"study": "compare"}))
        folder.write("compare.json", json.dumps(summary, indent=2) + "\n")
        folder.write("compare.md", markdown(summary))
        folder.write("scenario.yaml", dump_scenario(scenario))
        from bounded_force.app.reports.compare_figures import write_compare_figures  # matplotlib: only when writing

        figures = write_compare_figures(rows, summary, folder.path)
    wall = time.perf_counter() - start
    failed = len(summary["failed"])
    line = (f"wrote {folder.out}/ (compare.md, compare.json, runs.parquet, {len(figures)} figures; {len(jobs)} runs, "
            f"{failed} failed) in {wall:.1f} s")
    return {"summary": summary, "out": folder.out, "wall_s": wall, "line": line}
