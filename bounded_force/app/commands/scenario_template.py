"""`bounded-force scenario`: every scenario field with its default and unit, as commented
YAML that `--scenario` reads back."""

from __future__ import annotations


import yaml

from bounded_force.diagrams.controllers import builtins_where
from bounded_force.diagrams.scenario import Scenario, field_types

# path -> unit and meaning (fields left out are plain numbers or names)
UNITS = {
    "robot_urdf": 'the arm\'s URDF ("" = urdf/anthropomorphic_3dof.urdf)',
    "tool_frame": "the URDF frame whose origin is the tool point",
    "plane.origin": "m, the user frame's origin o_e (Eq. 41)",
    "plane.rotation": "R_e row-major (Eq. 41)",
    "plane.stiffness": "N/m, normal stiffness",
    "plane.friction": "Coulomb mu; 0 = frictionless (the paper)",
    "plane.dissipation": "s/m, Hunt-Crossley; 0 = undamped (the paper)",
    "plane.stiction_tolerance": "m/s, Drake's regularized friction",
    "q0_deg": "deg, q(0)", "qdot0": "rad/s", "x_d": "m, desired tool point",
    "f_d": "N, desired force of the robot on the surface", "t_final": "s",
    "controller": "gsf | ref17 | osc | qp | qp_dir | an installed controller | package.module:factory | file.py:factory",
    "controller_config": "a user controller's own settings (free-form mapping)",
    "actuators": "paper | clipped | ideal",
    "torque_limits": "N m; [] = the URDF's effort limits", "log_period": "s",
    "max_joint_speed": "rad/s; above it a run stops as diverged",
    "gsf.K_P": "N/m", "gsf.K_F": "1", "gsf.K_D": "N s/m", "gsf.M_P": "N", "gsf.M_F": "N", "gsf.M_D": "N",
    "gsf.L_P": "N; [] = 0.9 M_P", "gsf.L_F": "N; [] = 0.9 M_F", "gsf.L_a": "[] = 0.9 M_a",
    "gsf.M_e": "m", "gsf.L_e": "m; [] = 0.7 M_e", "gsf.M_a": "bounds of theta_hat (N m; N/m for stiffness)",
    "gsf.Gamma": "adaptation gains", "gsf.theta_hat0": "theta_hat(0)", "gsf.epsilon": "Eq. (8)",
    "gsf.sample_period": "s; 0 = continuous controller",
    "gsf.gravity_parameters": "auto | paper | urdf | given",
    "ref17.K_Pf": "m/N", "ref17.K_If": "m/(N s)", "ref17.K_p": "N m/rad", "ref17.K_i": "N m/(rad s)",
    "ref17.K_d": "N m s/rad",
    "noise.kind": "none | white", "noise.seed": "whole number", "noise.sample_period": "s, encoders",
    "noise.force_sample_period": "s, force channel", "noise.encoder_pulse": "rad",
    "noise.angle_error_pulses": "pulses", "noise.derivative_time_constant": "s, dirty derivative",
    "noise.force_relative_std": "fraction of the reading", "noise.force_std_floor": "N",
    "noise.force_distribution": "gaussian | uniform",
    "simulator.integration_scheme": "Drake integrator", "simulator.max_step_size": "s",
    "simulator.accuracy": "relative", "simulator.start_time": "s (must be 0)",
    "simulator.target_realtime_rate": "0 = as fast as possible",
    "budget.max_log_samples": "t_final / log_period + 1", "budget.max_discrete_samples": "per sample period",
    "budget.max_steps": "integrator steps",
    "budget.max_steps_per_second": "integrator steps per simulated second (over every 2000 steps)",
    "budget.max_wall_s": "s of wall time per run (+ t_final / a real-time rate); 0 = no limit",
    "simulator.use_error_control": "true | false (false: fixed steps of max_step_size)",
    "simulator.publish_every_time_step": "true | false",
    "gsf.u_M": "N m, the torque bound u_M of Eqs. (38)-(39)",
    "qp.rho": "(m/s^2 per N m)^2, weight of |u - tau*| in the QP",
    "target.kind": "fixed | line | circle", "target.speed": "m/s, along the plane",
    "target.direction": "projected on the plane", "target.radius": "m, circle",
    "control.sample_period": "s; the torque sampled and held (any controller); 0 = continuous",
    "control.delay_samples": "whole samples, measurement to torque",
    "actuator_rate_limit": "N m/s per joint, per control sample; [] = none, 0 = unlimited",
    "noise.force_filter_cutoff": "Hz, first-order low-pass on the measured force; 0 = none",
    "plant_model.payload_mass": "kg, point mass at the tool point (the plant only)",
    "plant_model.link_mass_scale": "per moving link, mass and inertia (the plant only); [] = 1",
    "plant_model.urdf": "the plant's URDF (\"\" = robot_urdf; the controller keeps robot_urdf)",
}
EXPLICIT_FORCE_UNITS = {  # the baselines' shared law (systems/explicit_force.py)
    "K_p": "1/s^2, tangential impedance (times the task inertia)",
    "K_d": "1/s, damping in every direction (times the task inertia)",
    "K_Pf": "1, force P along n", "K_If": "1/s, force I along n",
    "sample_period": "s; 0 = continuous controller",
}
UNITS.update({f"{name}.{key}": unit for name in builtins_where(baseline=True) for key, unit in EXPLICIT_FORCE_UNITS.items()})
SIGNIFICANT_DIGITS = 12  # the docs' table: no 0.9999999999999999 for a rounded 1 (the YAML is exact)


def _rounded(value):
    """12 significant digits, and round-off below 1e-12 printed as 0."""
    if isinstance(value, float):
        return float(f"{round(value, SIGNIFICANT_DIGITS):.{SIGNIFICANT_DIGITS}g}") + 0.0
    if isinstance(value, list):
        return [_rounded(v) for v in value]
    return value


def _lines(obj, schema, path: str, indent: int) -> list[str]:
    out = []
    for name, kind in field_types(schema).items():
        key = f"{path}{name}"
        value = getattr(obj, name)
        pad = "  " * indent
        comment = f"  # {UNITS[key]}" if key in UNITS else ""
        if field_types(kind):
            out.append(f"{pad}{name}:{comment}")
            out += _lines(value, kind, key + ".", indent + 1)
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
    return "\n".join(head + _lines(scenario, Scenario, "", 0)) + "\n"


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
