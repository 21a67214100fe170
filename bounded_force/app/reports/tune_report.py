"""What `bounded-force tune` writes: tuned.yaml (or, when no trial meets every constraint,
uncertified.yaml, labelled so), report.md, tune.json, trials.parquet and pareto.png."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import yaml

from bounded_force.app.output_paths import marked_json, marked_parquet
from bounded_force.app.batch.rows import fmt, number, run_id
from bounded_force.diagrams.scenario import dump_scenario

FINAL_FORCE_TOL_N = 0.1
ORIENTATION_TOL_DEG = 1.0  # the pose task: the orientation error over the steady state stays below it
ORIENTATION_INDEX = "orientation_error_ss_max_deg"
# What tune judges a seed run by (issue 39, item 8): the 2 % band on the force's trailing mean
# (scenario.settling_window), and the force band on the mean over the last 0.5 s, never one sample
SETTLING_INDEX = "force_settling_time_mean"
FORCE_BAND_INDEX = "final_force_error"
OBJECTIVES = ("force_settling_time", "force_error_l2_ss", "position_error_l2_ts", "peak_contact_force")
OBJECTIVE_LABELS = {"force_settling_time": "force settling time (2 % of the trailing mean), worst seed (s)",
                    "force_error_l2_ss": "force error L2, SS, mean (N)",
                    "position_error_l2_ts": "position error L2, TS, mean (m)",
                    "peak_contact_force": "peak contact force, worst seed (N)"}
CONSTRAINT_LABELS = {"certificate": "fail the certificate (with its margin)",
                     "stability": "are not stable through the link with the period margin",
                     "torque": "command |u_i| >= T_i in a seed", "settling": "do not settle in a seed run",
                     "final_force": "hold a mean over the last 0.5 s more than 0.1 N off f_d in a seed run",
                     "reflex": "fire a reflex the scenario models in a seed run (the torque-rate one with --reflex)",
                     "orientation": "leave 1 degree of orientation error over the steady state in a seed run",
                     "seeds": "did not run every seed (not stable, or raced out)"}
SEED_INDICES = (SETTLING_INDEX, "force_settling_time", FORCE_BAND_INDEX, "final_normal_force", "force_error_l2_ss",
                "position_error_l2_ts", "peak_contact_force", "peak_u_over_T")
SEED_LABELS = {"force_settling_time": "force settling time, 2 % (s)", "final_normal_force": "final normal force (N)",
               SETTLING_INDEX: "force settling time, 2 % of the trailing mean (s)",
               FORCE_BAND_INDEX: "|mean f_e - f_d| over the last 0.5 s (N)",
               "force_error_l2_ss": "force error L2, SS (N)", "position_error_l2_ts": "position error L2, TS (m)",
               "peak_contact_force": "peak contact force (N)", "peak_u_over_T": "max_i max |u_i| / T_i, commanded"}


def admissible(row: dict, f_d: float) -> bool:
    """One run that meets the acceptance: ends, |u_i| < T_i, its force's trailing mean settles,
    and the mean force over the last 0.5 s is within 0.1 N of f_d."""
    return (row.get("status") == "ok" and number(row, "peak_u_over_T") is not None and row["peak_u_over_T"] < 1.0
            and number(row, SETTLING_INDEX) is not None
            and number(row, FORCE_BAND_INDEX) is not None and row[FORCE_BAND_INDEX] <= FINAL_FORCE_TOL_N)


def _spread(rows, key) -> str:
    values = [number(r, key) for r in rows if r.get("status") == "ok"]
    have = [v for v in values if v is not None]
    if not have:
        return f"none of {len(rows)}"
    text = f"{np.mean(have):.4g} [{min(have):.4g}, {max(have):.4g}]"
    return text + (f" ({len(have)} of {len(rows)})" if len(have) < len(rows) else "")


def section(scenario) -> dict:
    """The tuned controller's gains: a built-in's section, a user controller's controller_config."""
    part = getattr(scenario, scenario.controller, None)
    return dataclasses.asdict(part) if dataclasses.is_dataclass(part) else dict(scenario.controller_config)


def section_name(scenario) -> str:
    part = getattr(scenario, scenario.controller, None)
    return scenario.controller if dataclasses.is_dataclass(part) else "controller_config"


def _flat(prefix: str, values: dict) -> dict:
    out = {}
    for k, v in values.items():
        if isinstance(v, list):
            out.update({f"{prefix}{k}_{i}": float(x) for i, x in enumerate(v, 1)})
        elif isinstance(v, (int, float)) and not isinstance(v, bool):
            out[f"{prefix}{k}"] = float(v)
    return out


def scenario_id(scenario) -> str:
    return run_id(dump_scenario(scenario))


def trial_rows(records, chosen, front) -> list[dict]:
    on_front = {id(r) for r in front}
    rows = []
    for r in records:
        s = r["stability"] or {}
        failed, how = first_failure(r)
        # measured values only: None (a null) where the trial's stage did not measure it
        row = {"trial": r["number"], "feasible": r["feasible"], "regulates": r["regulates"],
               "on_front": id(r) in on_front, "chosen": r is chosen, "stage": r["stage"],
               "first_failed": failed or None, "by_how_much": how or None,
               "why_not_built": r["info"].get("why", ""), "seeds_run": len(r["rows"]),
               "seeds_admissible": sum(1 for x in r["rows"] if _admissible(x, r)),
               "lhs_over_u_M": r["certificate"].get("lhs_over_u_M"),
               "stable": s.get("stable"), "rho": s.get("rho"), "period_ratio": s.get("ratio"),
               **{f"param_{k}": v for k, v in r["params"].items()},
               **{k: v for k, v in r["measured"].items()},
               **{f"constraint_{k}": v for k, v in r["tested"].items()}}
        if r["scenario"] is not None:
            row["scenario_file"] = f"scenarios/{scenario_id(r['scenario'])}.yaml"
            row.update(_flat(f"{section_name(r['scenario'])}.", section(r["scenario"])))
        rows.append(row)
    return rows


def _admissible(row, record) -> bool:
    return admissible(row, float(np.linalg.norm(record["scenario"].f_d)))


def _certificate_lines(chosen_cert: dict, reference_cert: dict, label: str, margin: float, note: str = "") -> list[str]:
    if not chosen_cert.get("checks"):
        return [note or "The controller has no certificate of its own (not the GSF law): the torque bound is checked "
                "over the seeds only.", ""]
    ref = {c["name"]: c for c in reference_cert.get("checks", [])}
    lines = [f"| condition | {label}: left | right | margin | holds | scenario's gains: margin | holds |",
             "|---|---|---|---|---|---|---|"]
    for c in chosen_cert["checks"]:
        r = ref.get(c["name"], {})
        lines.append(f"| {c['name']} | {c['lhs']:.6g} | {c['rhs']:.6g} | {c['margin']:+.4g} | "
                     f"{'yes' if c['holds'] else 'NO'} | {fmt(r.get('margin'), 4, fixed=False)} | "
                     f"{'yes' if r.get('holds') else 'NO' if r else '-'} |")
    return lines + ["", f"LHS / u_M of Eq. (38): {label} {chosen_cert['lhs_over_u_M']:.4f}, the scenario's gains "
                        f"{fmt(reference_cert.get('lhs_over_u_M'), 4, fixed=False)} (the tuner certifies at most "
                        f"{1 - margin:g})", ""]


def _stability_text(s: dict | None, S: float, k: int) -> str:
    if not s:
        return "not computed"
    if not s.get("supported", True):
        return f"no linearization: {s.get('error', '')}"
    if s.get("error"):
        return s["error"]
    ratio = s.get("ratio")
    return (f"|lambda|max {s['rho']:.6f} at {S * 1e3:g} ms and {k} sample(s) of delay (neutral modes left out: "
            f"{s['neutral_modes']}); largest stable period "
            + ("none (unstable at rest)" if ratio is None
               else f"{s['bound'] * 1e3:.4g} ms = {ratio:.3g} x the sample period"))


# The stages a trial goes through, in order, and the stage that tests each constraint (in
# the order they are tested).
STAGES = ("not built", "certificate", "linearization", "raced seeds", "all seeds")
STAGE_ORDER = {stage: i for i, stage in enumerate(STAGES)}
TESTED_AT = {"certificate": "certificate", "stability": "linearization", "torque": "raced seeds",
             "reflex": "raced seeds", "settling": "raced seeds", "final_force": "raced seeds",
             "orientation": "raced seeds"}
# How a violation reads.
FAILURE_TEXT = {
    "certificate": lambda v: f"Eq. (38) LHS / u_M {v:+.3g} over the allowed",
    "torque": lambda v: f"max |u_i| / T_i {1 + v:.3g}",
    "reflex": lambda v: f"{v:.0%} of the seeds run fire a reflex",
    "orientation": lambda v: f"orientation error over the steady state up to {v + ORIENTATION_TOL_DEG:.3g} deg",
    "settling": lambda v: f"{v:.0%} of the seeds run never settle",
    "final_force": lambda v: f"|mean f_e - f_d| over the last 0.5 s {v + FINAL_FORCE_TOL_N:.3g} N",
}


def first_failure(record: dict) -> tuple[str, str]:
    """The first constraint a trial failed, in the order of its stages, and by how much."""
    if record["stage"] == "not built":
        return "certificate", record["info"].get("why", "no room in Eq. (38)") or "no room in Eq. (38)"
    tested = record["tested"]
    for key in TESTED_AT:
        v = tested.get(key)
        if v is not None and v > 0:
            if key == "stability":
                s = record["stability"] or {}
                ratio = s.get("ratio") if s.get("stable") else None
                return key, ("unstable at the sample period through the link" if ratio is None else
                             f"stable up to {ratio:.3g} x S, the margin asks {ratio + v:.3g} x S")
            return key, FAILURE_TEXT[key](v)
    if record["stage"] == "raced seeds":
        return "seeds", f"raced out after {record['seeds_run']} seed(s)"
    return "", ""


def funnel_lines(records: list[dict], settings, wall_s: float, certified: bool = True) -> list[str]:
    """How far the trials got, each constraint counted over the trials that reached the stage
    testing it, and what the budget was worth (certified: the controller has a certificate)."""
    default_trials = next(f.default for f in dataclasses.fields(settings) if f.name == "trials")
    n = len(records)
    reached = {stage: sum(STAGE_ORDER[r["stage"]] >= STAGE_ORDER[stage] for r in records) for stage in STAGE_ORDER}
    built = (f"{reached['certificate']} built (the other {n - reached['certificate']} left no room in Eq. (38)); "
             if certified else "")
    lines = [f"Stages reached by the {n} trials: {built}{reached['linearization']} linearized through "
             f"the link; {reached['raced seeds']} ran the raced seeds; {reached['all seeds']} ran every seed.", "",
             "Each constraint counted over the trials that reached the stage testing it:", ""]
    for key, stage in TESTED_AT.items():  # every one a constraint (the reflex: the scenario's, --reflex's too)
        if key == "certificate" and not certified:
            continue
        pool = [r for r in records if STAGE_ORDER[r["stage"]] >= STAGE_ORDER[stage]]
        tested = [r for r in pool if r["tested"].get(key) is not None]
        failed = sum(r["tested"][key] > 0 for r in tested)
        untested = len(pool) - len(tested)
        lines.append(f"- {failed} of {len(tested)} {CONSTRAINT_LABELS[key]}"
                     + (f" ({untested} of the {len(pool)} could not be tested)" if untested else ""))
    regulating = [r for r in records if r["regulates"] and r["certificate"].get("lhs_over_u_M") is not None]
    if regulating:
        best = min(r["certificate"]["lhs_over_u_M"] for r in regulating)
        lines.append(f"The smallest LHS / u_M of Eq. (38) among the {len(regulating)} trials that regulate f_d in "
                     f"every seed: {best:.4f} (certified needs <= {1 - settings.margins.certificate:g}).")
    reached_lhs = [r["certificate"]["lhs_over_u_M"] for r in records if r["certificate"].get("lhs_over_u_M")]
    if reached_lhs:
        lines.append(f"The smallest LHS / u_M over all trials: {min(reached_lhs):.4f}.")
    per_trial = wall_s / n if n else 0.0
    small = n < default_trials
    lines += ["", (f"This verdict comes from {n} trial(s): a small budget (tune's default is {default_trials}), "
                   "so it says that this search found no tuning, not that none exists. " if small else
                   f"This verdict comes from {n} trials: it says that this search found no tuning, not that none "
                   "exists. ")
              + f"At this search's pace ({per_trial:.0f} s per trial on this machine), --trials "
                f"{max(2 * n, default_trials)} "
              f"would take about {max(2 * n, default_trials) * per_trial / 60:.0f} min.", ""]
    return lines


def trials_table(records: list[dict]) -> list[str]:
    """Every trial: the stage it reached, the first constraint it failed and by how much, and
    what was measured ('-': not measured at the stage it reached)."""
    lines = ["## Every trial", "",
             "| trial | stage reached | first constraint failed | by how much | seeds run | " +
             " | ".join(_short(k) for k in OBJECTIVES) + " | LHS / u_M |",
             "|---|---|---|---|---|" + "---|" * (len(OBJECTIVES) + 1)]
    for r in sorted(records, key=lambda r: r["number"]):
        key, how = first_failure(r)
        lines.append(f"| {r['number']}{' (feasible)' if r['feasible'] else ''} | {r['stage']} | "
                     f"{_cell(CONSTRAINT_NAMES.get(key, key) or 'none')} | {_cell(how or '-')} | {r['seeds_run']} | "
                     + " | ".join(fmt(r["measured"][k], 4, fixed=False) for k in OBJECTIVES)
                     + f" | {fmt(r['certificate'].get('lhs_over_u_M'), 4, fixed=False)} |")
    return lines + [""]


CONSTRAINT_NAMES = {"certificate": "certificate", "stability": "stability through the link", "torque": "|u_i| < T_i",
                    "settling": "settles (2 %)", "final_force": "final force within 0.1 N",
                    "reflex": "no reflex", "orientation": "orientation within 1 deg",
                    "seeds": "every seed admissible"}


def _cell(text: str) -> str:
    return str(text).replace("|", "\\|")


def report_markdown(space, settings, records, chosen, front, why, uncertified, why_uncertified, reference,
                    wall_s, runs, refinement=(), out: str = "OUT") -> str:
    sc = space.scenario
    name = sc.controller
    S, k = settings.sample_period, settings.delay_samples
    m = settings.margins
    feasible = [r for r in records if r["feasible"]]
    lines = [f"# `bounded-force tune`: {name}", "",
             f"Conditions: control.sample_period {S * 1e3:g} ms, {k} sample(s) of delay, noise {settings.noise}"
             + (f" over {settings.seeds} seeds ({sc.noise.seed}-{sc.noise.seed + settings.seeds - 1})"
                if settings.noise != "none" else "")
             + f", t_final {sc.t_final:g} s, T = {np.asarray(sc.T).tolist()} N m, f_d = {np.linalg.norm(sc.f_d):.4g} N"
             + (" (" + "; ".join(f"{k.replace('_', ' ')} from {v}" for k, v in settings.origin.items()) + ")"
                if settings.origin else "") + ".",
             f"Search: {len(records)} trials (budget {settings.trials} trials or {settings.time_limit_s:g} s), "
             f"optimizer "
             f"seed {settings.seed}, optuna TPE with constraints; {runs['executed']} runs and linearizations "
             f"executed, {runs['reused']} reused from the folder; {wall_s:.0f} s.",
             "Margins: " + ("" if getattr(space, "certificate_note", "")
                           else f"Eq. (38) LHS <= {1 - m.certificate:g} u_M; ")
             + f"the loop stable up to {m.period:g} x the sample "
             f"period; |u_i| < T_i, settling (2 % band on the force's trailing mean) and |mean f_e - f_d| over "
             f"the last 0.5 s <= 0.1 N in every seed"
             + "; no reflex the scenario models fires in any seed"
             + (", the torque-rate one among them (--reflex)" if settings.reflex else "")
             + (f"; the seeds run in turn at the plane's stiffness and at the ends of its certified band, "
                f"k / {1 + 0.99 * m.stiffness:.4g} and k x {1 + 0.99 * m.stiffness:.4g} (--stiffness-band)."
                if getattr(settings, "stiffness_band", False) else "."), ""]
    if getattr(space, "rules", None):
        lines += ["Steps 1-2 of the paper, by rule:", ""] + [f"- {r}" for r in space.rules] + [""]
    if refinement:
        lines += refinement_lines(refinement)
    lines += [f"{len(feasible)} of {len(records)} trials meet every constraint; the front has {len(front)}.", ""]
    if chosen is None:
        lines += ["## No trial met every constraint", ""] + funnel_lines(
            records, settings, wall_s, certified=not getattr(space, "certificate_note", ""))
        if uncertified is not None:
            lines += ["## Best UNCERTIFIED tuning (uncertified.yaml): not certified, do not rely on its torque bound",
                      "", f"Trial {uncertified['number']}: {why_uncertified}.", "",
                      "```yaml", yaml.safe_dump({section_name(sc): section(uncertified["scenario"])},
                                                sort_keys=False).rstrip(),
                      "```", ""]
        shown = uncertified
    else:
        first = sc.noise.seed + settings.seeds  # the first seed tune did not run
        lines += ["## Chosen", "", f"Trial {chosen['number']}: {why}.", "",
                  "```yaml", yaml.safe_dump({section_name(sc): section(chosen["scenario"])}, sort_keys=False).rstrip(),
                  "```", "", "Validate it on 20 seeds tune never saw (tuned.yaml is a whole scenario):", "",
                  f"    bounded-force sweep --scenario {out}/tuned.yaml --vary noise.seed={first}:{first + 20} --out V",
                  ""]
        shown = chosen
    if shown is not None:
        label = "chosen" if shown is chosen else "uncertified"
        lines += ["## Certificate (check_tuning)", ""]
        lines += _certificate_lines(shown["certificate"], reference["reference_certificate"], label, m.certificate,
                                    getattr(space, "certificate_note", ""))
        peaks = [number(r, "peak_u_over_T") for r in shown["rows"] if number(r, "peak_u_over_T") is not None]
        if shown["certificate"].get("checks") and shown["constraints"]["certificate"] <= 0 and peaks:
            worst = max(peaks)
            lines += [f"The certificate bounds every commanded |u_i| below T_i whatever the measurements; over the "
                      f"{len(peaks)} seeds max_i max |u_i| / T_i = {worst:.4f}: "
                      + ("consistent with it." if worst < 1 else "CONTRADICTS it (a defect to report)."), ""]
        lines += ["## Stability of the loop through the link", "",
                  f"- {label}: {_stability_text(shown['stability'], S, k)}",
                  f"- the scenario's gains: {_stability_text(reference['reference_stability'], S, k)}", ""]
        lines += [f"## {label.capitalize()} against the scenario's gains on the same runs", "",
                  "Each cell: mean [min, max] over the seeds.", "",
                  f"| index | {label} | scenario's gains |", "|---|---|---|"]
        for key in SEED_INDICES:
            lines.append(f"| {SEED_LABELS[key]} | {_spread(shown['rows'], key)} | "
                         f"{_spread(reference['reference'], key)} |")
        f_d = float(np.linalg.norm(sc.f_d))
        lines.append(f"| seeds admissible (|u| < T, settles, within 0.1 N) | "
                     f"{sum(admissible(r, f_d) for r in shown['rows'])} of {len(shown['rows'])} | "
                     f"{sum(admissible(r, f_d) for r in reference['reference'])} of {len(reference['reference'])} |")
        lines.append("")
    mine = reference.get("chosen_continuous", [{}])[0]
    ref = reference["reference_continuous"][0]
    label = "chosen" if chosen is not None else "uncertified" if uncertified is not None else None
    lines += ["## Noise-free, continuous time (the paper's setting)", "",
              (f"Force settling time: {label} {fmt(number(mine, 'force_settling_time'), 4, fixed=False)} s (final "
               f"normal force "
               f"{fmt(number(mine, 'final_normal_force'), 4, fixed=False)} N), " if label else "Force settling time: ")
              + f"the scenario's gains {fmt(number(ref, 'force_settling_time'), 4, fixed=False)} s (final normal force "
              f"{fmt(number(ref, 'final_normal_force'), 4, fixed=False)} N"
              + ("; the paper's Table 1 gains: 1.28 s" if sc.robot_model().is_paper_arm and name == "gsf" else "")
              + "). '-': "
              "never settles "
              "in t_final.", ""]
    lines += ["## Pareto front (feasible trials)", "",
              "| trial | " + " | ".join(_short(k) for k in OBJECTIVES) + " | LHS / u_M | period ratio |",
              "|---|" + "---|" * (len(OBJECTIVES) + 2)]
    for r in sorted(front, key=lambda r: r["objectives"]["force_settling_time"]):
        s = r["stability"] or {}
        mark = " (chosen)" if r is chosen else ""
        objectives = " | ".join(fmt(r["objectives"][k], 4, fixed=False) for k in OBJECTIVES)
        lines.append(f"| {r['number']}{mark} | " + objectives
                     + f" | {fmt(r['certificate'].get('lhs_over_u_M'), 4, fixed=False)} | "
                       f"{fmt(s.get('ratio'), 4, fixed=False)} |")
    if not front:
        lines.append("| - | none |" + " |" * (len(OBJECTIVES) + 1))
    lines += ["", "Objectives: " + "; ".join(f"{_short(k)} = {v}" for k, v in OBJECTIVE_LABELS.items()) + ".", ""]
    lines += trials_table(records)
    return "\n".join(lines)


def refinement_lines(refinement) -> list[str]:
    """Step 9 on the start trials: each grid's noise-free final force offsets and the factor taken."""
    lines = ["Step 9 on the start trials: the stiffness adaptation's factor of the scenario's Gamma where the "
             "final force of its first seed run (the last 0.5 s' mean) meets f_d; offsets in N "
             "('-': the run failed):", ""]
    for a in refinement:
        grid = ", ".join(f"{x:.3g}: {fmt(e, 3, fixed=False)}" for x, e in zip(a["grid"], a["offsets_N"]))
        lines.append(f"- start trial {a['start']}: {a['factor']:.3g} -> {a['refined']:.3g} ({grid})")
    return lines + [""]


def _short(key: str) -> str:
    return {"force_settling_time": "settling (s)", "force_error_l2_ss": "SS force (N)",
            "position_error_l2_ts": "TS position (m)", "peak_contact_force": "peak force (N)"}[key]


def pareto_figure(records, front, chosen, reference, controller: str = "") -> bytes:
    """pareto.png: every trial on two pairs of objectives (log axes), the front, the choice,
    the scenario's gains; a trial that cannot be drawn is counted on the figure, with why."""
    import io

    from bounded_force.signals import use_agg

    use_agg()
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(12, 5.4))
    pairs = (("force_settling_time", "force_error_l2_ss"), ("position_error_l2_ts", "peak_contact_force"))
    ref = reference["reference_verdict"].get("measured", {})
    on_front = {id(r) for r in front}
    groups = (("feasible, on the Pareto front", lambda r: r["feasible"] and id(r) in on_front,
               dict(s=46, c="tab:orange", edgecolors="k", linewidths=0.5)),
              ("feasible", lambda r: r["feasible"] and id(r) not in on_front, dict(s=22, c="tab:blue")),
              ("fails a constraint", lambda r: not r["feasible"], dict(s=14, c="0.6")))
    for ax, (x, y) in zip(axes, pairs):
        def drawable(values, x=x, y=y):  # a trial's or the reference's measured objectives, on log axes
            vx, vy = values.get(x), values.get(y)
            return vx is not None and vy is not None and vx > 0 and vy > 0
        for label, member, style in groups:
            pool = [r for r in records if member(r) and drawable(r["measured"])]
            if pool:
                ax.scatter([r["measured"][x] for r in pool], [r["measured"][y] for r in pool], label=label, **style)
        if chosen is not None and drawable(chosen["measured"]):
            ax.scatter([chosen["measured"][x]], [chosen["measured"][y]], marker="*", s=240, c="tab:red", label="chosen")
        if drawable(ref):
            ax.scatter([ref[x]], [ref[y]], marker="X", s=90, c="k", label="the scenario's gains")
        missing = [r for r in records if not drawable(r["measured"])]
        why = {}
        for r in missing:
            if r["seeds_run"] == 0:
                reason = f"ran no seed ({r['stage']})"
            elif any(r["measured"][k] == 0 for k in (x, y) if r["measured"][k] is not None):
                reason = "at 0 (never touched the plane: no place on a log axis)"
            else:
                reason = "never settled in a seed run" if r["measured"][x] is None and x == "force_settling_time" \
                    else "not measured"
            why[reason] = why.get(reason, 0) + 1
        text = "; ".join(f"{n} trial(s) {reason}" for reason, n in why.items())
        if not drawable(ref):
            text += ("; " if text else "") + "the scenario's gains (a seed never settled, or no value)"
        drawn = len(records) - len(missing)
        ax.set_title(f"{drawn} of {len(records)} trials drawn" + (f"; not drawn: {text}" if text else ""),
                     fontsize=8, wrap=True)
        ax.set_xlabel(OBJECTIVE_LABELS[x])
        ax.set_ylabel(OBJECTIVE_LABELS[y])
        if ax.collections:
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.legend(fontsize=8, loc="best", framealpha=0.6)
        else:
            ax.text(0.5, 0.5, "no trial to draw", transform=ax.transAxes, ha="center")
        ax.grid(True, which="both", alpha=0.3)
    feasible = sum(r["feasible"] for r in records)
    fig.suptitle(f"bounded-force tune{' ' + controller if controller else ''}: {len(records)} trials, "
                 f"{feasible} feasible, {len(front)} on the front")
    fig.tight_layout()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=110)
    plt.close(fig)
    return buffer.getvalue()


def write_outputs(folder, *, space, settings, records, chosen, front, why, uncertified, why_uncertified, reference,
                  wall_s, runs, refinement=()) -> dict:
    import pandas as pd

    name = space.scenario.controller
    header = (f"# bounded-force tune: {name} at control.sample_period {settings.sample_period:g} s, "
              f"{settings.delay_samples} sample(s) of delay, noise {settings.noise}, {settings.seeds} seeds.\n")
    if chosen is not None:
        folder.write("tuned.yaml", header + "# Meets every constraint of report.md (run --scenario, check-tuning "
                     "--strict).\n" + dump_scenario(chosen["scenario"]))
    elif uncertified is not None:
        folder.write("uncertified.yaml", header + "# UNCERTIFIED: regulates f_d in every seed but fails the "
                     "certificate (report.md). Not a tuned result.\n" + dump_scenario(uncertified["scenario"]))
    md = report_markdown(space, settings, records, chosen, front, why, uncertified, why_uncertified, reference,
                         wall_s, runs, refinement, out=str(getattr(folder, "out", "OUT")))
    folder.write("report.md", md)
    rows = trial_rows(records, chosen, front)
    for r in records:  # each trial's scenario, named in trials.parquet's scenario_file
        if r["scenario"] is not None:
            folder.write(f"scenarios/{scenario_id(r['scenario'])}.yaml", dump_scenario(r["scenario"]))
    settings_dict = dataclasses.asdict(settings)
    folder.write("trials.parquet", marked_parquet(pd.DataFrame(rows), {"study": "tune", "controller": name,
                                                                       "settings": json.dumps(settings_dict)}))
    folder.write("pareto.png", pareto_figure(records, front, chosen, reference, controller=name))
    summary = {"controller": name, "settings": settings_dict, "trials": len(records),
               "feasible": sum(r["feasible"] for r in records), "front": [r["number"] for r in front],
               "chosen": None if chosen is None else {"trial": chosen["number"], "why": why,
                                                      "gains": section(chosen["scenario"]),
                                                      "objectives": chosen["measured"],
                                                      "constraints": chosen["tested"]},
               "uncertified": None if uncertified is None or chosen is not None else {
                   "trial": uncertified["number"], "gains": section(uncertified["scenario"]),
                   "objectives": uncertified["measured"], "constraints": uncertified["tested"]},
               "reference": {"objectives": reference["reference_verdict"]["measured"],
                             "constraints": reference["reference_verdict"]["tested"],
                             "stage": reference["reference_verdict"]["stage"]},
               "stages": {stage: sum(r["stage"] == stage for r in records) for stage in STAGE_ORDER},
               "start_refinement": list(refinement), "wall_s": wall_s, "runs": runs}
    folder.write("tune.json", marked_json(summary))
    return summary
