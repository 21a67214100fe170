"""`bounded-force scenario`: every scenario field with its default and unit, as commented
YAML that `--scenario` reads back."""

from __future__ import annotations


import dataclasses

import yaml

from bounded_force.diagrams.scenario import Scenario, field_types

# Drake's SimulatorConfig cannot carry field metadata: its fields' units live here. Every
# other field's unit sits beside it, in its dataclass's field metadata ("unit").
SIMULATOR_UNITS = {
    "simulator.integration_scheme": "Drake integrator", "simulator.max_step_size": "s",
    "simulator.accuracy": "relative", "simulator.start_time": "s (must be 0)",
    "simulator.target_realtime_rate": "0 = as fast as possible",
    "simulator.use_error_control": "true | false (false: fixed steps of max_step_size)",
    "simulator.publish_every_time_step": "true | false",
}


def field_units(schema=Scenario, path: str = "") -> dict:
    """path -> unit and meaning, with the allowed range where the field declares one (the
    fields' metadata, nested sections included)."""
    out = {}
    for f in dataclasses.fields(schema):
        if "unit" in f.metadata:
            allowed = f.metadata.get("range")
            out[f"{path}{f.name}"] = f.metadata["unit"] + (f"; allowed {allowed.interval()}" if allowed else "")
        if dataclasses.is_dataclass(f.type):
            out.update(field_units(f.type, f"{path}{f.name}."))
    return out


UNITS = {**field_units(), **SIMULATOR_UNITS}
SIGNIFICANT_DIGITS = 12  # the docs' table: no 0.9999999999999999 for a rounded 1 (the YAML is exact)


def _rounded(value):
    """12 significant digits, and round-off below 1e-12 printed as 0."""
    if isinstance(value, float):
        return float(f"{round(value, SIGNIFICANT_DIGITS):.{SIGNIFICANT_DIGITS}g}") + 0.0
    if isinstance(value, list):
        return [_rounded(v) for v in value]
    return value


ADAPTATION_FIELDS = ("gsf.theta_hat0", "gsf.M_a", "gsf.L_a", "gsf.Gamma")


def adaptation_notes(scenario: Scenario) -> dict:
    """What gsf.theta_hat0, M_a, L_a and Gamma mean for this scenario's arm, where it is not all
    of each: with its gravity parameters from the URDF, only their last 3 (the stiffness) are read."""
    from bounded_force.systems.gsf_controller import adaptation

    ad = adaptation(scenario.gsf, scenario.robot_model(), scenario.plane.build(), scenario.uncertainty)
    if ad.mode not in ("urdf", "stated"):
        return {}
    r = ad.num_gravity
    note = (f"for {scenario.urdf_path.name} (gravity_parameters {scenario.gsf.gravity_parameters} -> {ad.mode}) "
            f"only the last 3, the stiffness k_e, are read; its {r} gravity parameters and their bounds come from the "
            f"URDF{' and the stated uncertainty' if ad.mode == 'stated' else ''} (run --gravity-parameters lists them)")
    return dict.fromkeys(ADAPTATION_FIELDS, note)


def _lines(obj, schema, path: str, indent: int, notes: dict) -> list[str]:
    out = []
    for name, kind in field_types(schema).items():
        key = f"{path}{name}"
        value = getattr(obj, name)
        pad = "  " * indent
        comment = f"  # {UNITS[key]}" if key in UNITS else ""
        if key in notes:
            comment += f"; {notes[key]}"
        if field_types(kind):
            out.append(f"{pad}{name}:{comment}")
            out += _lines(value, kind, key + ".", indent + 1, notes)
        else:
            # floats exactly (Python's shortest repr): what is printed reads back to the same run
            text = yaml.safe_dump(value, default_flow_style=True, width=10_000).strip().removesuffix("...").strip()
            out.append(f"{pad}{name}: {text}{comment}")
    return out


def scenario_template(scenario: Scenario | None = None) -> str:
    scenario = scenario or Scenario()
    head = ["# A bounded-force scenario: every field, its default and its unit (floats exact: it reads back "
            "to the same scenario).",
            "# Edit and pass back with --scenario FILE; a key left out keeps its default."]
    return "\n".join(head + _lines(scenario, Scenario, "", 0, adaptation_notes(scenario))) + "\n"


def _rows(obj, schema, path: str) -> list[tuple]:
    out = []
    for name, kind in field_types(schema).items():
        key, value = f"{path}{name}", getattr(obj, name)
        if field_types(kind):
            out += _rows(value, kind, key + ".")
        else:
            text = yaml.safe_dump(_rounded(value), default_flow_style=True, width=10_000).strip()
            out.append((key, text.removesuffix("...").strip(), UNITS.get(key, "")))
    return out


def scenario_fields_markdown(scenario: Scenario | None = None) -> str:
    """Every field, its default and its unit as a markdown table: the README's (from the
    same UNITS as the YAML template, so that each unit is declared once)."""
    lines = ["| field | default | unit, meaning |", "|---|---|---|"]
    for key, value, unit in _rows(scenario or Scenario(), Scenario, ""):
        lines.append(f"| `{key}` | `{value}` | {unit.replace('|', '/')} |")
    return "\n".join(lines) + "\n"
