"""Scenarios as data: a typed `Scenario`, loaded from YAML with yaml_load_typed.

The paper's experiment (SPEC.md 4) is the default and `diagrams/scenarios/paper.yaml`.
"""


import dataclasses
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import List

import numpy as np
import yaml
from pydrake.common.yaml import yaml_dump_typed, yaml_load_typed
from pydrake.systems.analysis import SimulatorConfig

from bounded_force import arm_model
from bounded_force.systems.gsf_controller import GsfParams
from bounded_force.systems.measurement_noise import NoiseConfig
from bounded_force.systems.ref17_controller import Ref17Gains

CONTROLLERS = ("gsf", "ref17")
ACTUATORS = ("paper", "clipped", "ideal")
CLIPPING_OWNERS = ("block", "plant")


@dataclass
class PlaneConfig:
    """The user frame of Eq. (41) and the normal stiffness (SPEC.md 2)."""

    origin: List[float] = field(default_factory=lambda: [0.5, 0.35, -0.49])
    # R_e, row-major (9 numbers); the default is Eq. (41) with cos 30 deg exact.
    rotation: List[float] = field(default_factory=lambda: arm_model.Plane().rotation.ravel().tolist())
    stiffness: float = 2000.0  # N/m

    def build(self) -> arm_model.Plane:
        if len(self.rotation) != 9:
            raise ValueError(f"plane.rotation must be 9 numbers (R_e row-major), got {len(self.rotation)}")
        return arm_model.Plane(origin=np.array(self.origin),
                               rotation=np.array(self.rotation, dtype=float).reshape(3, 3),
                               stiffness=self.stiffness)


def _default_simulator_config() -> SimulatorConfig:
    return SimulatorConfig(integration_scheme="runge_kutta3", accuracy=1e-3, use_error_control=True,
                           max_step_size=0.01, target_realtime_rate=0.0,
                           publish_every_time_step=False)


@dataclass
class Scenario:
    """Everything one run needs. Angles in degrees, lengths in m, forces in N, time in s."""

    robot_urdf: str = ""  # "" is the packaged urdf/anthropomorphic_3dof.urdf
    plane: PlaneConfig = field(default_factory=PlaneConfig)
    q0_deg: List[float] = field(default_factory=lambda: [-10.0, 110.0, -75.0])
    qdot0: List[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])  # rad/s
    x_d: List[float] = field(default_factory=lambda: [0.307, 0.658, -0.335])
    # f_d is the force of the robot on the surface (SPEC.md 2), 10 N along -n.
    f_d: List[float] = field(default_factory=lambda: [0.0, 5.0, -8.66])
    t_final: float = 5.0
    controller: str = "gsf"
    gsf: GsfParams = field(default_factory=GsfParams)
    ref17: Ref17Gains = field(default_factory=Ref17Gains)
    noise: NoiseConfig = field(default_factory=NoiseConfig)
    # "paper": the paper's choice per controller (gsf: clipped by Eq. 2; ref17: ideal,
    # since Table 2's 518 N m at joint 2 shows it applied them unclipped).
    actuators: str = "paper"
    # Who applies Eq. (2) when clipped: "block" (a Saturation block before the plant, whose
    # own effort limits are lifted) or "plant" (the MultibodyPlant's effort limits, set to
    # torque_limits). Never both. Ideal actuators lift the plant's limits.
    actuator_clipping: str = "block"
    torque_limits: List[float] = field(default_factory=lambda: arm_model.TORQUE_LIMITS.tolist())
    log_period: float = 0.001
    # Stop with an error when |qdot| exceeds this (rad/s): a diverging run.
    max_joint_speed: float = 50.0
    simulator: SimulatorConfig = field(default_factory=_default_simulator_config)

    def validate(self) -> "Scenario":
        """Raises ValueError naming the first field out of range."""
        if self.controller not in CONTROLLERS:
            raise ValueError(f"controller must be one of {', '.join(CONTROLLERS)}; got {self.controller!r}")
        if self.actuators not in ACTUATORS:
            raise ValueError(f"actuators must be one of {', '.join(ACTUATORS)}; got {self.actuators!r}")
        if self.actuator_clipping not in CLIPPING_OWNERS:
            raise ValueError(f"actuator_clipping must be one of {', '.join(CLIPPING_OWNERS)}; "
                             f"got {self.actuator_clipping!r}")
        for name in ("q0_deg", "qdot0", "x_d", "f_d", "torque_limits"):
            v = np.asarray(getattr(self, name), dtype=float)
            if v.shape != (3,) or not np.all(np.isfinite(v)):
                raise ValueError(f"{name} must be 3 finite numbers, got {getattr(self, name)!r}")
        if np.any(np.asarray(self.torque_limits) <= 0):
            raise ValueError(f"torque_limits must be > 0 N m, got {self.torque_limits}")
        for name in ("t_final", "log_period", "max_joint_speed"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be > 0, got {v!r}")
        if self.log_period > self.t_final:
            raise ValueError(f"log_period ({self.log_period} s) must not exceed t_final ({self.t_final} s)")
        if self.robot_urdf and not Path(self.robot_urdf).is_file():
            raise ValueError(f"robot_urdf: no such file: {self.robot_urdf}")
        self.plane.build()
        try:
            arm_model.check_regular(np.deg2rad(self.q0_deg))
        except arm_model.SingularConfigurationError as err:
            raise ValueError(f"q0_deg: {err}") from None
        self.gsf.validate()
        self.ref17.validate()
        self.noise.validate()
        if not self.simulator.accuracy > 0:
            raise ValueError(f"simulator.accuracy must be > 0, got {self.simulator.accuracy}")
        return self

    @property
    def q0(self) -> np.ndarray:
        return np.deg2rad(self.q0_deg)

    @property
    def run_key(self) -> str:
        """gsf, gsf_noise, ref17 or ref17_noise (the keys of Table 2's runs)."""
        return self.controller + ("_noise" if self.noise.kind != "none" else "")

    @property
    def actuator_mode(self) -> str:
        if self.actuators != "paper":
            return self.actuators
        return {"gsf": "clipped", "ref17": "ideal"}[self.controller]


def paper_scenario_file() -> Path:
    from importlib.resources import files

    return Path(str(files("bounded_force.diagrams.scenarios") / "paper.yaml"))


def _field_types(schema) -> dict:
    if dataclasses.is_dataclass(schema):
        return {f.name: f.type for f in dataclasses.fields(schema)}
    return {f.name: f.type for f in getattr(schema, "__fields__", ())}


def check_keys(tree, schema=None, path: str = "") -> None:
    """Raises ValueError naming the full path of the first key the schema lacks."""
    schema = schema or Scenario
    if not isinstance(tree, dict):
        return
    fields = _field_types(schema)
    for key, value in tree.items():
        where = f"{path}.{key}" if path else str(key)
        if key not in fields:
            raise ValueError(f"{where}: unknown key; valid keys here: {', '.join(fields)}")
        if typing.get_origin(fields[key]) is list and not isinstance(value, list):
            raise ValueError(f"{where}: must be a list, got {value!r}")
        if _field_types(fields[key]):
            if not isinstance(value, dict):
                raise ValueError(f"{where}: must be a mapping of {', '.join(_field_types(fields[key]))}")
            check_keys(value, fields[key], where)


def parse_override(text: str):
    """'gsf.K_P=[600, 700, 40]' -> {'gsf': {'K_P': [600, 700, 40]}} (the value is YAML)."""
    path, sep, value = text.partition("=")
    if not sep or not path.strip():
        raise ValueError(f"override {text!r} must look like key.subkey=value")
    try:
        tree = yaml.safe_load(value)
    except yaml.YAMLError:
        raise ValueError(f"override {text!r}: the value is not valid YAML") from None
    for key in reversed(path.strip().split(".")):
        tree = {key: tree}
    return tree


def _merge(base: dict, extra: dict) -> dict:
    out = dict(base)
    for key, value in extra.items():
        out[key] = _merge(out[key], value) if isinstance(value, dict) and isinstance(out.get(key), dict) else value
    return out


def load_scenario(filename: str | Path | None = None, *, data: str | None = None,
                  overrides=()) -> Scenario:
    """Loads and validates a scenario (default: the paper's); keys left out keep defaults.

    overrides: strings 'key.subkey=YAML value', applied on top of the file.
    Raises FileNotFoundError or ValueError (one line, naming the field).
    """
    if filename is None and data is None:
        filename = paper_scenario_file()
    if filename is not None and not Path(filename).is_file():
        raise FileNotFoundError(f"scenario file not found: {filename}")
    where = filename or "scenario"
    try:
        raw = yaml.safe_load(Path(filename).read_text() if filename else data)
    except yaml.YAMLError as err:
        raise ValueError(f"{where}: not valid YAML: {' '.join(str(err).split())}") from None
    if raw is not None and not isinstance(raw, dict):
        raise ValueError(f"{where}: a scenario is a mapping of keys, got {type(raw).__name__}")
    raw = raw or {}
    for text in overrides:
        raw = _merge(raw, parse_override(text))
    if overrides:
        where = f"{where} with --set {' '.join(overrides)}"
    try:
        check_keys(raw)
    except ValueError as err:
        raise ValueError(f"{where}: {err}") from None
    try:
        scenario = yaml_load_typed(schema=Scenario, data=yaml.safe_dump(raw) if raw else "{}",
                                   defaults=Scenario())
    except (RuntimeError, TypeError, KeyError, ValueError) as err:
        message = " ".join(str(err).split())
        raise ValueError(f"{where}: {message}") from None
    return scenario.validate()


def with_overrides(scenario: Scenario, **changes) -> Scenario:
    """A validated copy with top-level fields replaced (None values are ignored)."""
    changes = {k: v for k, v in changes.items() if v is not None}
    return dataclasses.replace(scenario, **changes).validate()


def dump_scenario(scenario: Scenario) -> str:
    """The scenario as YAML that load_scenario reads back to an equal scenario."""
    return yaml_dump_typed(scenario)
