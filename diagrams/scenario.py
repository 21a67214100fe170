"""Scenarios as data: a typed `Scenario`, loaded from YAML with yaml_load_typed.

The paper's experiment (docs/model.md §4) is the default and `scenarios/paper.yaml`.
"""


import dataclasses
import functools
import re
import typing
from dataclasses import dataclass, field
from pathlib import Path
from importlib.resources import files

import numpy as np
import yaml
from pydrake.common.yaml import yaml_dump_typed, yaml_load_typed
from pydrake.systems.analysis import GetIntegrationSchemes, SimulatorConfig

from bounded_force import arm_model, default_urdf
from bounded_force.errors import InputError
from bounded_force.metrics import SS_START
from bounded_force.robot_model import RobotModel, RobotModelError

from bounded_force.choices import ACTUATORS
from bounded_force.diagrams.controllers import BUILTINS, builtin_names, builtins_where, resolve as resolve_controller
from bounded_force.settings import (SIGMA_MIN_J, ExplicitForceGains, GsfParams, JointFrictionConfig, NoiseConfig,
                                    QpGains, Range, ReflexConfig, UncertaintyConfig,
                                    Ref17Gains, check_ranges, number, short)
MAX_SCENARIO_BYTES = 1 << 20  # a scenario file is read only up to 1 MiB
MAX_LIST_LENGTH = 64  # no scenario list is longer (the longest has 9 numbers)
MIN_ACCURACY = 1e-10  # the integrator's relative accuracy: tighter is below round-off here
MIN_STIFFNESS, MAX_STIFFNESS = 1.0, 1e7  # N/m: a plane softer than a sponge to one stiffer than steel


WHOLE_BUDGET = Range(1, 1e12, whole=True)


@dataclass
class Budget:
    """Bounds on one run's cost, checked before it starts. Raise them to run more."""

    # t_final / log_period + 1 (about 200 bytes each)
    max_log_samples: int = number(200_000, "t_final / log_period + 1", WHOLE_BUDGET)
    # t_final / each sample period (noise, discrete GSF)
    max_discrete_samples: int = number(1_000_000, "per sample period", WHOLE_BUDGET)
    # Integrator steps: t_final / simulator.max_step_size is the least a run can take; the
    # count is also enforced while running (an error-controlled run can take many more).
    max_steps: int = number(2_000_000, "integrator steps", WHOLE_BUDGET)
    # Integrator steps per simulated second, over every 2000 steps: a run that crawls
    # faster stops with a message (a loop too stiff to simulate, e.g. a huge gsf.epsilon
    # or Gamma). The paper's runs take 120-1000 on average, RK5 at 1e-8 15,000 at its densest.
    max_steps_per_second: int = number(200_000, "integrator steps per simulated second (over every 2000 steps)",
                                       WHOLE_BUDGET)
    # s of wall time one run may take (plus t_final / a target real-time rate); a run still
    # going then is stopped, whatever it does (a controller blocked in its calc). 0 = none.
    max_wall_s: float = number(600.0, "s of wall time per run (+ t_final / a real-time rate); 0 = no limit",
                               Range(0, 1e7, unit="s"))
    # Stop the run (a failed row) once a commanded |u_i| has reached T_i, checked every 0.1 s
    # of simulated time: tune's trials, for which such a run is inadmissible whatever follows.
    stop_at_torque_limit: bool = field(default=False, metadata={"unit": "true / false"})

    def validate(self) -> "Budget":
        if not isinstance(self.stop_at_torque_limit, bool):
            raise InputError(f"budget.stop_at_torque_limit must be true or false, got "
                             f"{short(self.stop_at_torque_limit)}")
        check_ranges(self, "budget")
        return self


PLANE_GEOMETRIES = ("half_space", "box")
PLANE_CONTACT_MODELS = ("point", "hydroelastic")


@dataclass
class PlaneConfig:
    """The user frame of Eq. (41) and the normal stiffness (docs/model.md §2)."""

    origin: list[float] = field(default_factory=lambda: [0.5, 0.35, -0.49],
        metadata={"unit": "m, the user frame's origin o_e (Eq. 41)"})
    # R_e, row-major (9 numbers); the default is Eq. (41) with cos 30 deg exact.
    rotation: list[float] = field(default_factory=lambda: arm_model.Plane().rotation.ravel().tolist(),
        metadata={"unit": "R_e row-major (Eq. 41)"})
    stiffness: float = number(2000.0, "N/m, normal stiffness", Range(MIN_STIFFNESS, MAX_STIFFNESS, unit="N/m"))
    # Coulomb mu (static = dynamic), Drake's regularized point-contact friction
    friction: float = number(0.0, "Coulomb mu; 0 = frictionless (the paper)", Range(0, 10))
    # s/m, Hunt-Crossley: f_n = k delta (1 + d delta_dot)
    dissipation: float = number(0.0, "s/m, Hunt-Crossley; 0 = undamped (the paper)", Range(0, 1e4, unit="s/m"))
    # m/s, Drake's stiction tolerance v_s: below ~v_s the regularized friction is a stiff
    # viscous band, from 2 v_s on it is mu f_n. 1 mm/s: full Coulomb friction for the
    # studies' 1-10 cm/s sliding, without Drake's 0.1 mm/s default making the ODE stiffer.
    stiction_tolerance: float = number(1e-3, "m/s, Drake's regularized friction", Range(1e-6, 1, unit="m/s"))
    # s: SAP's dissipation time scale, its linear Kelvin-Voigt contact (a discrete plant with
    # plant.discrete_contact_approximation sap; Drake's own default would be 0.2 s for the pair)
    relaxation_time: float = number(0.0, "s, SAP's dissipation time scale of the contact (a discrete plant, sap); "
                                    "0 = undamped (the paper)", Range(0, 10, unit="s"))
    # The surface's body: an infinite half-space (the paper's) or a box whose top face is the
    # plane, centred on plane.origin (docs/conditions.md, "A rigid table").
    geometry: str = field(default="half_space", metadata={"unit": " | ".join(PLANE_GEOMETRIES)})
    box_size: list[float] = field(default_factory=lambda: [0.6, 0.8, 0.05],
                                  metadata={"unit": "m: the box along the plane's x, y and its depth"})
    # point (k delta, the paper's) or hydroelastic: a rigid table under a compliant tip sphere
    # (Drake's hydroelastic_with_fallback; a discrete plant). plane.stiffness stays the
    # controllers' nominal k (and the links' point contact with the table); the tip's own
    # stiffness is 2 sqrt(pi E f) at the force f (docs/conditions.md, "A rigid table").
    contact_model: str = field(default="point", metadata={"unit": " | ".join(PLANE_CONTACT_MODELS)})
    # Pa: the tip's hydroelastic modulus E; f_n = pi E x^2 for a sphere on a rigid face (Drake's
    # "Estimation of Hydroelastic Parameters"). 1e8 Pa: the top of the 1e7-1e8 Pa that guide
    # gives for stiff objects; 0.18 mm and 1.1e5 N/m under the tip at 10 N.
    tip_modulus: float = number(1e8, "Pa, the tip sphere's hydroelastic modulus (contact_model hydroelastic)",
                                Range(1e4, 1e11, unit="Pa"))
    # m: the tip's tetrahedral mesh (Drake's resolution hint); its facets lie up to ~h^2/(8 R)
    # inside the sphere, which shifts the contact, not its stiffness at a force.
    tip_resolution_hint: float = number(0.002, "m, the tip mesh's resolution hint (contact_model hydroelastic)",
                                        Range(1e-4, 0.02, unit="m"))
    # The arm's other collision geometries (the URDF's) against the surface: off, the tool's
    # sphere is the only one that touches it (the paper's).
    links_collide: bool = field(default=False, metadata={"unit": "true / false"})

    @property
    def ideal(self) -> bool:
        """Frictionless and undamped point contact on the half-space: the paper's plane
        (f_e = k delta (-n) exactly)."""
        return (self.friction == 0 and self.dissipation == 0 and self.geometry == "half_space"
                and self.contact_model == "point" and not self.links_collide)

    def with_stiffness(self, k: float, push: float) -> "PlaneConfig":
        """The plane at stiffness k (N/m). On a hydroelastic table k is the tip's stiffness at the
        push |f_d|: its modulus E = k^2 / (4 pi f) (2 sqrt(pi E f) = k), and the controllers'
        nominal plane.stiffness the secant f / delta of the tip's law on its mesh at f
        (arm_plant.tip_contact_at), where their linear model k delta is exact."""
        if self.contact_model != "hydroelastic":
            return dataclasses.replace(self, stiffness=float(k))
        from bounded_force.diagrams.arm_plant import TableContact, tip_contact_at

        moved = dataclasses.replace(self, tip_modulus=float(k) ** 2 / (4.0 * np.pi * push))
        secant = tip_contact_at(TableContact(geometry="box", contact_model="hydroelastic",
                                             tip_modulus=moved.tip_modulus,
                                             tip_resolution_hint=moved.tip_resolution_hint), push)["secant"]
        return dataclasses.replace(moved, stiffness=float(secant))

    def validate(self) -> "PlaneConfig":
        check_ranges(self, "plane")
        for name in ("origin", "rotation"):
            v = np.asarray(getattr(self, name), dtype=float)
            if not np.all(np.isfinite(v)) or np.any(np.abs(v) > 1e3):
                raise InputError(f"plane.{name} must hold finite numbers of magnitude <= 1000, got "
                                 f"{short(getattr(self, name))}")
        if len(self.origin) != 3:
            raise InputError(f"plane.origin must be 3 numbers, got {short(self.origin)}")
        for name, allowed in (("geometry", PLANE_GEOMETRIES), ("contact_model", PLANE_CONTACT_MODELS)):
            if getattr(self, name) not in allowed:
                raise InputError(f"plane.{name} must be one of {', '.join(allowed)}; got {short(getattr(self, name))}")
        size = np.asarray(self.box_size, dtype=float)
        if size.shape != (3,) or not np.all((size >= 0.01) & (size <= 100)):
            raise InputError(f"plane.box_size must be 3 numbers in [0.01, 100] m; got {short(self.box_size)}")
        if not isinstance(self.links_collide, bool):
            raise InputError(f"plane.links_collide must be true or false, got {short(self.links_collide)}")
        if self.contact_model == "hydroelastic" and self.geometry != "box":
            raise InputError("plane.contact_model hydroelastic needs plane.geometry box (the rigid table's mesh)")
        return self

    def build(self) -> arm_model.Plane:
        if len(self.rotation) != 9:
            raise InputError(f"plane.rotation must be 9 numbers (R_e row-major), got {len(self.rotation)}")
        return arm_model.Plane(origin=np.array(self.origin),
                               rotation=np.array(self.rotation, dtype=float).reshape(3, 3),
                               stiffness=self.stiffness)


def check_urdf_file(field: str, text: str) -> None:
    """One line (InputError) for a URDF path that is not a readable regular file."""
    path = _resolve_urdf(text)
    if path.exists() and not path.is_file():
        kind = "a folder" if path.is_dir() else "not a regular file (a FIFO, a device or a socket)"
        raise InputError(f"{field}: {text} is {kind}")
    if not path.is_file():
        raise InputError(f"{field}: no such file: {text} (nor in {default_urdf().parent})")


def _resolve_urdf(text: str) -> Path:
    """"" is the packaged URDF; a relative path that does not exist from the working folder
    is looked up in the packaged urdf/ folder."""
    if not text:
        return default_urdf()
    path = Path(text)
    if not path.is_absolute() and not path.exists() and (default_urdf().parent / path).is_file():
        return default_urdf().parent / path
    return path


TANGENTIAL_TOLERANCE = 1e-3  # f_d's part along the plane, relative to |f_d|: the paper's (0, 5, -8.66) N is
# 2.5e-4 N off its plane's normal (8.66 for 8.660254), which is rounding, not a push along the plane
GRAVITY_ADDING = ("gsf", "osc", "qp", "qp_dir")  # the built-ins whose command holds their own gravity estimate
MAX_ANGLE_DEG = 3600.0  # |q0_deg|: ten turns (beyond, the trigonometry of the kinematics loses its digits)


@dataclass
class PlantModelConfig:
    """What the simulated arm has that the controller's model (robot_urdf) does not; the
    controllers never see it. The defaults: none (the paper)."""

    # kg, a point mass welded at the tool point
    payload_mass: float = number(0.0, "kg, point mass at the tool point (the plant only)", Range(0, 1000, unit="kg"))
    # per moving link, mass and inertia; [] = 1
    link_mass_scale: list[float] = field(default_factory=list,
        metadata={"unit": "per moving link, mass and inertia (the plant only); [] = 1"})
    # a different URDF for the plant ("" = robot_urdf)
    urdf: str = field(default="",
        metadata={"unit": 'the plant\'s URDF ("" = robot_urdf; the controller keeps robot_urdf)'})

    def validate(self) -> "PlantModelConfig":
        check_ranges(self, "plant_model")
        s = np.asarray(self.link_mass_scale, dtype=float)
        if s.size and (s.ndim != 1 or not np.all(np.isfinite(s)) or np.any(s <= 0) or np.any(s > 100)):
            raise InputError(f"plant_model.link_mass_scale must be [] or one number in (0, 100] per joint, "
                             f"got {short(self.link_mass_scale)}")
        if self.urdf:
            check_urdf_file("plant_model.urdf", self.urdf)
        return self

    @property
    def exact(self) -> bool:
        """The plant is the controller's model."""
        return self.payload_mass == 0 and not self.link_mass_scale and not self.urdf


@dataclass
class TargetConfig:
    """The desired tool point's motion (bounded_force/target.py): fixed (the paper), or from
    x_d along a line or around a circle, parallel to the plane, at `speed`."""

    kind: str = field(default="fixed", metadata={"unit": "fixed | line | circle"})  # fixed | line | circle
    speed: float = number(0.0, "m/s, along the plane", Range(0, 10, unit="m/s"))
    # projected on the plane
    direction: list[float] = field(default_factory=lambda: [1.0, 0.0, 0.0], metadata={"unit": "projected on the plane"})
    radius: float = number(0.05, "m, circle", Range(1e-4, 10, unit="m"))
    # s: x_d holds until then (a press, then a slide)
    start: float = number(0.0, "s, the motion starts then (x_d held before)", Range(0, 1e6, unit="s"))
    # m: a line stops after this distance; 0 = it goes on
    length: float = number(0.0, "m, a line stops after it; 0 = no end", Range(0, 1e3, unit="m"))
    # The tool frame's desired orientation in the world (Drake's RollPitchYaw: R = Rz(y) Ry(p)
    # Rx(r)): the 6-D pose task; [] = the position task (the paper's)
    rpy_deg: list[float] = field(default_factory=list,
        metadata={"unit": "deg, the tool frame's roll, pitch, yaw in the world: the pose task; [] = position only"})

    def validate(self) -> "TargetConfig":
        from bounded_force.target import KINDS

        if self.kind not in KINDS:
            raise InputError(f"target.kind must be one of {', '.join(KINDS)}; got {short(self.kind)}")
        check_ranges(self, "target")
        d = np.asarray(self.direction, dtype=float)
        if d.shape != (3,) or not np.all(np.isfinite(d)) or np.any(np.abs(d) > 1e6) or not np.any(np.abs(d) > 1e-6):
            raise InputError(f"target.direction must be 3 finite numbers of magnitude at most 1e6, not all below "
                             f"1e-6 (a direction), got {short(self.direction)}")
        r = np.asarray(self.rpy_deg, dtype=float)
        if r.size and (r.shape != (3,) or not np.all(np.isfinite(r)) or np.any(np.abs(r) > 360)):
            raise InputError(f"target.rpy_deg must be [] or 3 numbers in [-360, 360] deg, got {short(self.rpy_deg)}")
        return self

    @property
    def orientation(self):
        """R_d (3 x 3) of rpy_deg, or None: the position task."""
        if not len(self.rpy_deg):
            return None
        from pydrake.math import RollPitchYaw

        return RollPitchYaw(np.deg2rad(self.rpy_deg)).ToRotationMatrix().matrix()


MAX_DELAY_SAMPLES = 1000


@dataclass
class ControlConfig:
    """The digital link from any controller to the actuators (systems/torque_sampler.py):
    the commanded torque sampled every sample_period, delayed by delay_samples whole
    samples and held. 0 = continuous (the paper)."""

    # s; 0 = continuous
    sample_period: float = number(0.0, "s; the torque sampled and held (any controller); 0 = continuous",
                                  Range(0, 1, unit="s"))
    # whole samples, measurement to torque (1 on most real arms)
    delay_samples: int = number(0, "whole samples, measurement to torque", Range(0, MAX_DELAY_SAMPLES, whole=True))
    # The robot adds its own gravity model to every command, after the link: FCI on a Panda, and
    # drake-franka-driver without --remove_gravity_compensation (the model: robot_urdf's arm)
    robot_gravity: bool = field(default=False, metadata={"unit": "true / false: the robot adds its own model's "
                                                                 "gravity g(q) to every command (FCI)"})

    def validate(self) -> "ControlConfig":
        if not isinstance(self.robot_gravity, bool):
            raise InputError(f"control.robot_gravity must be true or false, got {short(self.robot_gravity)}")
        check_ranges(self, "control")
        k = self.delay_samples
        if k and self.sample_period == 0:
            raise InputError(f"control.delay_samples = {k} needs control.sample_period > 0 (whole samples of it)")
        return self



FT_SENSOR_KINDS = ("none", "flange")
FORCE_SOURCES = ("contact", "ft_sensor", "joint_torque")


@dataclass
class FtSensorConfig:
    """A 6-axis F/T sensor between the flange and the tool (systems/ft_sensor.py): the station's
    wrench_measured port, [f; t] in the sensor frame. The controllers' force_measured stays the
    3-D contact force."""

    kind: str = field(default="none", metadata={"unit": "none | flange (between the tool's weld and its parent)"})
    # "" = the body frame of the weld's parent (the Panda's panda_link8, its flange)
    frame: str = field(default="", metadata={"unit": "a frame on the flange body ('' = its body frame)"})
    sample_period: float = number(0.001, "s, the sensor's sample period", Range(1e-5, 0.1, unit="s"))
    bias: list[float] = field(default_factory=list, metadata={"unit": "N then N m, 6 numbers; [] = none"})
    force_std: float = number(0.0, "N, white noise per force axis", Range(0, 1e3, unit="N"))
    torque_std: float = number(0.0, "N m, white noise per torque axis", Range(0, 1e3, unit="N m"))

    def validate(self) -> "FtSensorConfig":
        if self.kind not in FT_SENSOR_KINDS:
            raise InputError(f"ft_sensor.kind must be one of {', '.join(FT_SENSOR_KINDS)}; got {short(self.kind)}")
        check_ranges(self, "ft_sensor")
        b = np.asarray(self.bias, dtype=float)
        if b.size and (b.shape != (6,) or not np.all(np.isfinite(b)) or np.any(np.abs(b) > 1e3)):
            raise InputError(f"ft_sensor.bias must be [] or 6 finite numbers of magnitude <= 1000 (N, then N m), "
                             f"got {short(self.bias)}")
        return self


@dataclass
class JointTorqueSensorConfig:
    """The joint-torque sensors a force_source joint_torque estimates the force from
    (systems/joint_torque_estimate.py)."""

    sample_period: float = number(0.001, "s, the estimate's sample period (the Panda's 1 kHz)", Range(1e-5, 0.1,
                                                                                                     unit="s"))
    noise_std: float = number(0.0, "N m, white noise per joint-torque sensor", Range(0, 1e3, unit="N m"))

    def validate(self) -> "JointTorqueSensorConfig":
        check_ranges(self, "joint_torque_sensor")
        return self


DISCRETE_CONTACT_APPROXIMATIONS = ("sap", "similar", "lagged", "tamsi")  # Drake's DiscreteContactApproximation


@dataclass
class PlantConfig:
    """The MultibodyPlant's time stepping (docs/conditions.md, "A discrete plant"). 0: the paper's
    continuous plant, integrated by `simulator`; > 0: a discrete plant that Drake steps every
    time_step with its contact solver, as Drake's hardware_sim and the manipulation station
    simulate a real arm. Linearization (analyze, tune's stability) uses the continuous physics."""

    time_step: float = number(0.0, "s; 0 = continuous (the paper's); > 0 = a discrete plant, stepped at the "
                              "control period or a whole divisor of it", Range(0, 0.1, unit="s"))
    discrete_contact_approximation: str = field(default="sap", metadata={
        "unit": " | ".join(DISCRETE_CONTACT_APPROXIMATIONS)
        + " (Drake's; a discrete plant's contact solver; TAMSI deprecated by Drake)"})

    @property
    def discrete(self) -> bool:
        return self.time_step > 0

    def steps_per_sample(self, control: "ControlConfig") -> int:
        """m = control.sample_period / time_step (1 without a link: the plant samples the controller)."""
        return int(round(control.sample_period / self.time_step)) if control.sample_period > 0 else 1

    def validate(self, control: "ControlConfig") -> "PlantConfig":
        check_ranges(self, "plant")
        if self.discrete_contact_approximation not in DISCRETE_CONTACT_APPROXIMATIONS:
            raise InputError(f"plant.discrete_contact_approximation must be one of "
                             f"{', '.join(DISCRETE_CONTACT_APPROXIMATIONS)}; got "
                             f"{short(self.discrete_contact_approximation)}")
        h, S = self.time_step, control.sample_period
        if h > 0 and S > 0:
            if not whole_divisor(h, S):
                raise InputError(f"plant.time_step must be control.sample_period ({S:g} s) or a whole divisor of "
                                 f"it ({S / 2:g}, {S / 3:g}, ... s), got {h:g} s")
            if self.steps_per_sample(control) == 1 and control.delay_samples < 1:
                raise InputError(f"plant.time_step = control.sample_period ({S:g} s): the discrete plant applies "
                                 f"a command from its next step, one sample after it is sent, so "
                                 f"control.delay_samples must be in [1, {MAX_DELAY_SAMPLES}] (the link's last "
                                 f"sample of delay is the plant's), or plant.time_step a divisor of the period")
        return self


def whole_divisor(h: float, period: float) -> bool:
    """Whether a step h is `period` or a whole divisor of it (period / h whole, to 1e-6)."""
    m = period / h
    return round(m) >= 1 and abs(m - round(m)) <= 1e-6 * m


def default_simulator_config() -> SimulatorConfig:
    return SimulatorConfig(integration_scheme="runge_kutta3", accuracy=1e-3, use_error_control=True,
                           max_step_size=0.01, target_realtime_rate=0.0,
                           publish_every_time_step=False)


SAMPLED_CONTROLLERS = builtins_where(sampled=True)  # the built-ins with a sample_period of their own
CONTROLLER_SECTIONS = tuple(spec.section for spec in BUILTINS if spec.section)
# No gain, bound or rate of a controller is larger: beyond it the law's arithmetic overflows.
MAX_MAGNITUDE = 1e9


def _check_magnitudes(name: str, section) -> None:
    for f in dataclasses.fields(section):
        value = getattr(section, f.name)
        if isinstance(value, bool) or isinstance(value, str):
            continue
        v = np.asarray(value, dtype=float) if isinstance(value, (int, float, list)) else None
        if v is not None and v.size and np.any(np.abs(v[np.isfinite(v)]) > MAX_MAGNITUDE):
            raise InputError(f"{name}.{f.name} must be of magnitude at most {MAX_MAGNITUDE:g} in every component, "
                             f"got {short(value)}")


POSITIVE = Range(0, low_open=True)


@dataclass
class Scenario:
    """Everything one run needs. Angles in degrees, lengths in m, forces in N, time in s."""

    # "" is the packaged urdf/anthropomorphic_3dof.urdf; a relative path that does not
    # exist from the working folder is looked up in the packaged urdf/ folder.
    robot_urdf: str = field(default="", metadata={"unit": 'the arm\'s URDF ("" = urdf/anthropomorphic_3dof.urdf)'})
    plane: PlaneConfig = field(default_factory=PlaneConfig)
    q0_deg: list[float] = field(default_factory=lambda: [-10.0, 110.0, -75.0],
        metadata={"unit": "deg, q(0), one per joint"})
    qdot0: list[float] = field(default_factory=list, metadata={"unit": "rad/s, one per joint; [] = at rest"})
    x_d: list[float] = field(default_factory=lambda: [0.307, 0.658, -0.335], metadata={"unit": "m, desired tool point"})
    # f_d is the force of the robot on the surface (docs/model.md §2), 10 N along -n.
    f_d: list[float] = field(default_factory=lambda: [0.0, 5.0, -8.66],
        metadata={"unit": "N, desired force of the robot on the surface"})
    t_final: float = number(5.0, "s", POSITIVE)
    # A built-in (diagrams/controllers.py's BUILTINS), an installed entry point, package.module:factory or
    # path/to/file.py:factory (diagrams/controllers.py).
    controller: str = field(default="gsf",
        metadata={"unit": " | ".join([*builtin_names(), "an installed controller", "package.module:factory",
                                      "file.py:factory"])})
    # A user controller's own settings, free-form (e.g. --set controller_config.kp=300).
    # (Loaded and dumped beside yaml_load_typed, which has no schema for free-form values.)
    controller_config: dict = field(default_factory=dict,
        metadata={"unit": "a user controller's own settings (free-form mapping)"})
    gsf: GsfParams = field(default_factory=GsfParams)
    ref17: Ref17Gains = field(default_factory=Ref17Gains)
    osc: ExplicitForceGains = field(default_factory=ExplicitForceGains)  # the clipped OSC baseline
    qp: QpGains = field(default_factory=QpGains)  # the torque-limited QP baseline
    qp_dir: ExplicitForceGains = field(default_factory=ExplicitForceGains)  # the direction-keeping QP
    noise: NoiseConfig = field(default_factory=NoiseConfig)
    # "paper": the paper's choice per controller (gsf: clipped by Eq. 2; ref17: ideal,
    # since Table 2's 518 N m at joint 2 shows it applied them unclipped; a user's
    # controller: clipped). Eq. (2) is the station's Saturation block; the plant's own
    # effort limits are lifted.
    actuators: str = field(default="paper", metadata={"unit": "paper | clipped | ideal"})
    # N m; [] = the URDF's effort limits
    torque_limits: list[float] = field(default_factory=list, metadata={"unit": "N m; [] = the URDF's effort limits"})
    target: TargetConfig = field(default_factory=TargetConfig)
    control: ControlConfig = field(default_factory=ControlConfig)
    plant_model: PlantModelConfig = field(default_factory=PlantModelConfig)
    # The plant's time stepping: continuous (the paper's) or discrete (Drake's SAP, as for real arms)
    plant: PlantConfig = field(default_factory=PlantConfig)
    # A 6-axis F/T sensor at the flange: the station's wrench_measured (systems/ft_sensor.py)
    ft_sensor: FtSensorConfig = field(default_factory=FtSensorConfig)
    # What the controllers' force_measured is: the contact force plus noise (the paper's), the F/T
    # sensor's reading turned into the robot's force on the surface (systems/ft_sensor.py), or the
    # estimate from the joint torques (systems/joint_torque_estimate.py)
    force_source: str = field(default="contact", metadata={"unit": " | ".join(FORCE_SOURCES)})
    joint_torque_sensor: JointTorqueSensorConfig = field(default_factory=JointTorqueSensorConfig)
    # The drive's joint friction, beside the URDF's damping (bounded_force/joint_friction.py)
    joint_friction: JointFrictionConfig = field(default_factory=JointFrictionConfig)
    # N m/s per joint (libfranka's limitRate, per control sample); [] = none, 0 = that joint unlimited
    actuator_rate_limit: list[float] = field(default_factory=list,
        metadata={"unit": "N m/s per joint, per control sample; [] = none, 0 = unlimited"})
    # N m/s: the torque-rate reflex checked on what the digital link sends, over one sample
    # (libfranka's kMaxTorqueRate; a Panda stops with controller_torque_discontinuity)
    reflex_torque_rate: float = number(1000.0, "N m/s per joint, the reflex on the sent torque's rate "
                                       "(libfranka's kMaxTorqueRate); 0 = not checked", Range(0, 1e9, unit="N m/s"))
    # What the user states of their arm's gravity: payload and link-parameter ranges (bounded_force/uncertainty.py)
    uncertainty: UncertaintyConfig = field(default_factory=UncertaintyConfig)
    # The robot's other reflexes: joint limits, collision thresholds, missed commands (bounded_force/reflexes.py)
    reflexes: ReflexConfig = field(default_factory=ReflexConfig)
    # The tool point: the origin of this URDF frame (or link).
    tool_frame: str = field(default="tool", metadata={"unit": "the URDF frame whose origin is the tool point"})
    log_period: float = number(0.001, "s", POSITIVE)
    # s: force_settling_time_mean judges the 2 % band on the normal force's trailing mean over this
    # window (metrics.mean_settling_time; tune's settling constraint); force_settling_time stays beside it
    settling_window: float = number(0.1, "s, the trailing mean of the force settling index judged under noise",
                                    Range(0, 10, low_open=True, unit="s"))
    # Stop with an error when |qdot| exceeds this (rad/s): a diverging run.
    max_joint_speed: float = number(50.0, "rad/s; above it a run stops as diverged", POSITIVE)
    # ... or exceeds this multiple of the joint's own URDF velocity limit (the arm's: a Panda's
    # 2.175 rad/s makes 10.9 rad/s; 0 = max_joint_speed only)
    divergence_speed_factor: float = number(5.0, "times each joint's URDF velocity limit; a measured |qdot_i| "
                                            "above it (or above max_joint_speed) stops a run as diverged; 0 = "
                                            "max_joint_speed only", Range(0, 1e6))
    simulator: SimulatorConfig = field(default_factory=default_simulator_config)
    budget: Budget = field(default_factory=Budget)

    def validate(self) -> "Scenario":
        """Raises InputError naming the first field out of range (the user's input: exit 2)."""
        try:
            return self._validate()
        except InputError:
            raise
        except ValueError as err:
            raise InputError(str(err)) from None

    def _validate(self) -> "Scenario":
        resolve_controller(self.controller)
        if self.actuators not in ACTUATORS:
            raise InputError(f"actuators must be one of {', '.join(ACTUATORS)}; got {short(self.actuators)}")
        if not isinstance(self.controller_config, dict):
            raise InputError(f"controller_config must be a mapping, got {short(self.controller_config)}")
        if self.robot_urdf:
            check_urdf_file("robot_urdf", self.robot_urdf)
        robot = self.robot_model()
        n, arm = robot.num_joints, robot.urdf_path.name
        for name, size in (("q0_deg", n), ("qdot0", n), ("x_d", 3), ("f_d", 3), ("torque_limits", n),
                           ("actuator_rate_limit", n), ("plant_model.link_mass_scale", n),
                           *((f"ref17.{k}", n) for k in ("K_p", "K_i", "K_d") if self.controller == "ref17")):
            value = _field(self, name)
            v = np.asarray(value, dtype=float)
            if v.size == 0 and name not in ("q0_deg", "x_d", "f_d") and not name.startswith("ref17"):
                continue  # [] = the default (at rest, the URDF's limits, none, 1)
            per = f" (one per joint of {arm})" if size == n else ""
            if v.shape != (size,) or not np.all(np.isfinite(v)):
                raise InputError(f"{name} must be {size} finite numbers{per}, got {short(value)}")
        posture = np.asarray(self.gsf.posture_deg, dtype=float)
        if posture.size and (posture.shape != (n,) or not np.all(np.isfinite(posture))):
            raise InputError(f"gsf.posture_deg must be [] or {n} finite numbers (one per joint of {arm}), "
                             f"got {short(self.gsf.posture_deg)}")
        if np.any(np.asarray(self.torque_limits) <= 0):
            raise InputError(f"torque_limits must be > 0 N m, got {self.torque_limits}")
        check_ranges(self, "")
        if self.log_period > self.t_final:
            raise InputError(f"log_period ({self.log_period} s) must not exceed t_final ({self.t_final} s)")
        if SS_START < self.t_final < SS_START + self.log_period:
            raise InputError(f"t_final = {self.t_final} s leaves the steady window [{SS_START}, t_final] "
                             f"shorter than one log_period ({self.log_period} s): use t_final <= {SS_START} "
                             f"or >= {SS_START + self.log_period}")
        plane = self.plane.validate().build()
        if np.any(np.abs(np.asarray(self.q0_deg, dtype=float)) > MAX_ANGLE_DEG):
            raise InputError(f"q0_deg must be angles within +-{MAX_ANGLE_DEG:g} deg, got {short(self.q0_deg)}")
        speeds = self.divergence_speeds
        fast = np.flatnonzero(np.abs(self.qdot_initial) > speeds)
        if fast.size:  # a run that starts diverged
            j = int(fast[0])
            raise InputError(f"qdot0[{j}] = {self.qdot_initial[j]:.4g} rad/s is over the divergence speed of joint "
                             f"{j + 1}, {speeds[j]:.4g} rad/s (divergence_speed_factor x its URDF velocity limit, or "
                             f"max_joint_speed)")
        lower, upper = robot.position_limits
        outside = np.flatnonzero((self.q0 < lower - 1e-9) | (self.q0 > upper + 1e-9))
        if outside.size:  # the arm cannot be there (the UR5e's elbow at 200 deg had diverged at once)
            j = int(outside[0])
            raise InputError(f"q0_deg[{j}] = {self.q0_deg[j]:g} deg is outside joint {j + 1}'s limits "
                             f"[{np.rad2deg(lower[j]):.4g}, {np.rad2deg(upper[j]):.4g}] deg "
                             f"({robot.joints[j].name()} in {arm})")
        try:
            if robot.is_paper_arm:
                arm_model.check_regular(self.q0)
            elif np.linalg.svd(robot.jacobian(self.q0), compute_uv=False)[-1] < SIGMA_MIN_J:
                raise InputError(f"singular configuration q = {np.round(self.q0, 6).tolist()} rad "
                                 f"(the smallest singular value of J is below {SIGMA_MIN_J} m)")
        except ValueError as err:
            raise InputError(f"q0_deg: {err}") from None
        self.target.validate()
        try:
            robot.inverse_kinematics(self.x_d, self.q0, rotation=self.target.orientation)
        except ValueError as err:
            raise InputError(f"x_d: {err}") from None
        push = self.f_d_normal
        if not push > 0:
            raise InputError(f"f_d = {self.f_d} N must push into the surface (f_d . (-n) > 0, "
                             f"n = {np.round(plane.normal, 4).tolist()}); it is {push:.4g} N")
        tangential = self.f_d_tangential
        if tangential > TANGENTIAL_TOLERANCE * float(np.linalg.norm(self.f_d)):
            normal_only = np.round(push * -plane.normal, 4).tolist()
            if self.plane.friction == 0:  # nothing can push along the plane: f_d cannot be met
                raise InputError(f"f_d = {self.f_d} N has {tangential:.4g} N along the plane (n = "
                                 f"{np.round(plane.normal, 4).tolist()}): a frictionless contact pushes only along "
                                 f"its normal, so that part cannot be met; give f_d along -n ({normal_only} N for "
                                 f"its {push:.4g} N push), or plane.friction > 0")
            if tangential > self.plane.friction * push:
                raise InputError(f"f_d = {self.f_d} N has {tangential:.4g} N along the plane, over what friction "
                                 f"can carry (plane.friction {self.plane.friction:g} x its {push:.4g} N push = "
                                 f"{self.plane.friction * push:.4g} N)")
        for section in CONTROLLER_SECTIONS:  # magnitudes first: arithmetic on 1e308 overflows
            _check_magnitudes(section, getattr(self, section))
            getattr(self, section).validate(section)
        self.noise.validate()
        self.control.validate()
        self.plant.validate(self.control)
        self.ft_sensor.validate()
        if self.force_source not in FORCE_SOURCES:
            raise InputError(f"force_source must be one of {', '.join(FORCE_SOURCES)}; got {short(self.force_source)}")
        self.joint_torque_sensor.validate()
        if self.force_source == "ft_sensor" and self.ft_sensor.kind == "none":
            raise InputError("force_source = ft_sensor needs an F/T sensor: ft_sensor.kind = flange")
        if self.plane.contact_model == "hydroelastic" and not self.plant.discrete:
            raise InputError("plane.contact_model hydroelastic needs a discrete plant: plant.time_step > 0 (Drake "
                             "steps hydroelastic contact with SAP; continuous, its stiff mesh contact crawls)")
        if self.plane.relaxation_time > 0 and not (self.plant.discrete
                                                    and self.plant.discrete_contact_approximation == "sap"):
            raise InputError(f"plane.relaxation_time = {self.plane.relaxation_time:g} s is SAP's dissipation: it "
                             f"needs plant.time_step > 0 with plant.discrete_contact_approximation sap (else use "
                             f"plane.dissipation, Hunt-Crossley)")
        if self.control.robot_gravity and self.controller in GRAVITY_ADDING:
            raise InputError(f"control.robot_gravity: the robot adds its gravity model to every command, and "
                             f"{self.controller} adds its own estimate too (twice the gravity); use it with ref17 "
                             f"or a controller of your own that sends torque without gravity")
        self.plant_model.validate()
        self.joint_friction.validate(n, arm)
        self.reflexes.validate(n, arm)
        self.uncertainty.validate()
        if self.plant_model.urdf:  # the simulated arm must have the controller's joints
            try:
                plant_robot = _robot_model(str(self.plant_urdf_path), self.tool_frame, _mtime(self.plant_urdf_path))
            except RobotModelError as err:
                raise InputError(f"plant_model.urdf: {err}") from None
            if len(plant_robot.torque_limits) != len(robot.torque_limits):
                raise InputError(f"plant_model.urdf {self.plant_model.urdf}: {len(plant_robot.torque_limits)} "
                                 f"actuated joints; robot_urdf has {len(robot.torque_limits)}: they must match")
        self.target_path()  # a direction along the plane
        if self.actuator_rate_limit:
            if np.any(np.asarray(self.actuator_rate_limit, dtype=float) < 0):
                raise InputError(f"actuator_rate_limit must be [] or {n} numbers >= 0 N m/s (0 = unlimited), "
                                 f"got {short(self.actuator_rate_limit)}")
            if self.control.sample_period == 0:
                raise InputError("actuator_rate_limit needs control.sample_period > 0 (it limits the change "
                                 "per control sample, as libfranka's limitRate)")
        self._validate_simulator()
        self.budget.validate()
        self.check_cost()
        return self

    def _validate_simulator(self) -> None:
        sim = self.simulator
        schemes = GetIntegrationSchemes()
        if sim.integration_scheme not in schemes:
            raise InputError(f"simulator.integration_scheme must be one of {', '.join(schemes)}; "
                             f"got {short(sim.integration_scheme)}")
        for name in ("max_step_size", "accuracy"):
            v = getattr(sim, name)
            if not (np.isfinite(v) and v > 0):
                raise InputError(f"simulator.{name} must be a finite number > 0, got {short(v)}")
        if not MIN_ACCURACY <= sim.accuracy <= 1.0:
            raise InputError(f"simulator.accuracy must be in [{MIN_ACCURACY:g}, 1], got {short(sim.accuracy)}")
        if sim.start_time != 0:
            raise InputError(f"simulator.start_time must be 0 (runs start at t = 0), got {short(sim.start_time)}")
        rate = sim.target_realtime_rate
        if not (rate == 0 or (np.isfinite(rate) and 0.01 <= rate <= 1e6)):
            raise InputError(f"simulator.target_realtime_rate must be 0 (as fast as possible) or in "
                             f"[0.01, 1e6], got {short(rate)}")

    def check_cost(self) -> None:
        """Refuses a run whose least cost exceeds the budget (before simulating)."""
        b = self.budget
        log_samples = self.t_final / self.log_period + 1
        if log_samples > b.max_log_samples:
            raise InputError(
                f"t_final / log_period = {self.t_final:g} / {self.log_period:g} s logs {log_samples:.3g} "
                f"samples, over budget.max_log_samples = {b.max_log_samples}; lengthen log_period, "
                f"shorten t_final or raise it with --set budget.max_log_samples=N")
        noisy = self.noise.kind != "none"
        periods = {"noise.sample_period": self.noise.sample_period if noisy else 0,
                   "noise.force_sample_period": self.noise.force_sample_period if noisy else 0,
                   **({f"{self.controller}.sample_period": self.sample_period} if self.sample_period else {}),
                   "control.sample_period": self.control.sample_period}
        for name, period in periods.items():
            if period > 0 and self.t_final / period > b.max_discrete_samples:
                raise InputError(
                    f"t_final / {name} = {self.t_final:g} / {period:g} s is {self.t_final / period:.3g} "
                    f"samples, over budget.max_discrete_samples = {b.max_discrete_samples}; raise it "
                    f"with --set budget.max_discrete_samples=N")
        least_steps = self.t_final / self.simulator.max_step_size
        if least_steps > b.max_steps:
            raise InputError(
                f"t_final / simulator.max_step_size = {self.t_final:g} / {self.simulator.max_step_size:g} s "
                f"needs at least {least_steps:.3g} integrator steps, over budget.max_steps = "
                f"{b.max_steps}; raise it with --set budget.max_steps=N")

    @property
    def q0(self) -> np.ndarray:
        return np.deg2rad(self.q0_deg)

    @property
    def posture(self) -> np.ndarray:
        """q_n of the null-space term (rad): gsf.posture_deg, or q0 where it is []."""
        return np.deg2rad(self.gsf.posture_deg) if len(self.gsf.posture_deg) else self.q0

    @property
    def qdot_initial(self) -> np.ndarray:
        """qdot(0): qdot0, or at rest where it is []."""
        return np.asarray(self.qdot0, dtype=float) if len(self.qdot0) else np.zeros(len(self.q0_deg))

    def robot_model(self) -> RobotModel:
        """The arm, from robot_urdf ("" = the paper's) and tool_frame (built once per file)."""
        try:
            return _robot_model(str(self.urdf_path), self.tool_frame, _mtime(self.urdf_path))
        except RobotModelError as err:
            raise InputError(str(err)) from None

    @property
    def divergence_speeds(self) -> np.ndarray:
        """rad/s per joint: a |qdot_i| above it is a diverged run (max_joint_speed, or
        divergence_speed_factor times the joint's URDF velocity limit where that is lower)."""
        cap = np.full(self.robot_model().num_joints, float(self.max_joint_speed))
        if self.divergence_speed_factor > 0:
            cap = np.minimum(cap, self.divergence_speed_factor * self.robot_model().velocity_limits)
        return cap

    @property
    def urdf_path(self) -> Path:
        return _resolve_urdf(self.robot_urdf)

    def target_path(self):
        """x_d(t) (bounded_force.target.TargetPath)."""
        from bounded_force.target import TargetPath

        t = self.target
        try:
            return TargetPath(t.kind, self.x_d, self.plane.build().normal, speed=t.speed, direction=t.direction,
                              radius=t.radius, start=t.start, length=t.length)
        except ValueError as err:
            raise InputError(str(err)) from None

    @property
    def plant_urdf_path(self) -> Path:
        """The simulated arm's URDF: plant_model.urdf, or the controller's robot_urdf."""
        return _resolve_urdf(self.plant_model.urdf) if self.plant_model.urdf else self.urdf_path

    @property
    def T(self) -> np.ndarray:
        """The torque limits: torque_limits, or the URDF's effort limits when empty."""
        if len(self.torque_limits):
            return np.asarray(self.torque_limits, dtype=float)
        return self.robot_model().torque_limits.copy()

    @property
    def run_key(self) -> str:
        """gsf, gsf_noise, ref17 or ref17_noise (the keys of Table 2's runs)."""
        return self.controller + ("_noise" if self.noise.kind != "none" else "")

    @property
    def f_d_normal(self) -> float:
        """N: the push of f_d into the surface, f_d . (-n)."""
        return float(np.dot(self.f_d, -self.plane.build().normal))

    @property
    def f_d_tangential(self) -> float:
        """N: the part of f_d along the plane (a contact without friction cannot push it)."""
        n = self.plane.build().normal
        f_d = np.asarray(self.f_d, dtype=float)
        return float(np.linalg.norm(f_d - (f_d @ n) * n))

    @property
    def run_label(self) -> str:
        """The run as a reader names it: the controller, and its noise where it has some."""
        return self.controller + ("" if self.noise.kind == "none" else f" with {self.noise.kind} noise")

    @property
    def actuator_mode(self) -> str:
        """clipped (Eq. 2) or ideal."""
        if self.actuators != "paper":
            return self.actuators
        return resolve_controller(self.controller).paper_actuators

    @property
    def sample_period(self) -> float:
        """The controller's sample period (its section's sample_period; 0: continuous, or a
        controller without one)."""
        return getattr(self, self.controller).sample_period if self.controller in SAMPLED_CONTROLLERS else 0.0

    @property
    def tool_frame_is_contact_point(self) -> bool:
        """Whether the plane's push is k times the tool point's own penetration (the tool
        sphere centred on the tool frame, RobotModel.contact_at_tool_point)."""
        return self.robot_model().contact_at_tool_point

    @property
    def measures_ideal_force(self) -> bool:
        """Whether the station's force_measured is the ideal sensor's f_e, continuous."""
        return (self.noise.kind == "none" and self.noise.force_filter_cutoff == 0 and self.plane.ideal
                and not self.plant_model.urdf  # (another plant URDF: another x(q) than the controller's)
                and not self.plant.discrete  # (a discrete plant's force: what its contact solver applied)
                and self.force_source == "contact")


def _field(section, path: str):
    """The value at a dotted path ("ref17.K_p") of a scenario."""
    for key in path.split("."):
        section = getattr(section, key)
    return section


@functools.lru_cache(maxsize=8)
def _robot_model(path: str, tool_frame: str, mtime: float) -> RobotModel:
    return RobotModel(path, tool_frame=tool_frame)


def _mtime(path) -> float:
    try:
        return Path(path).stat().st_mtime
    except OSError:
        return 0.0


def paper_scenario_file() -> Path:
    return Path(str(files("bounded_force.scenarios") / "paper.yaml"))


def field_types(schema) -> dict:
    if dataclasses.is_dataclass(schema):
        return {f.name: f.type for f in dataclasses.fields(schema)}
    return {f.name: f.type for f in getattr(schema, "__fields__", ())}


def _type_error(where: str, want: str, value) -> InputError:
    return InputError(f"{where}: must be {want}, got {short(value)}")


def _check_scalar(where: str, kind, value) -> None:
    is_number = isinstance(value, (int, float)) and not isinstance(value, bool)
    if kind is float and not is_number:
        raise _type_error(where, "a number", value)
    if kind is int and (isinstance(value, bool) or not isinstance(value, int)):
        raise _type_error(where, "a whole number", value)
    if kind is bool and not isinstance(value, bool):
        raise _type_error(where, "true or false", value)
    if kind is str and not isinstance(value, str):
        raise _type_error(where, "a string", value)


MAX_KEY_LIST = 200  # characters of valid keys an unknown key's message lists; beyond, the nearest


def unknown_key(where: str, valid) -> InputError:
    """The one message for a key a schema lacks: `where` names it (its full path). Its valid
    keys, or where they are many, the nearest to it and how many more."""
    import difflib

    valid = list(valid)
    listed = ", ".join(valid)
    if len(listed) > MAX_KEY_LIST:
        key = where.rpartition(".")[2]
        near = difflib.get_close_matches(key, valid, n=3, cutoff=0.0)
        listed = (f"{', '.join(near)} and {len(valid) - len(near)} more (bounded-force scenario lists every "
                  f"field)")
    return InputError(f"{where}: unknown key; valid keys here: {listed}")


def refuse_unknown_keys(raw: dict, schema, where_of) -> None:
    """unknown_key for the first key of `raw` that the dataclass `schema` has no field of
    (where_of(key) names it)."""
    names = sorted(f.name for f in dataclasses.fields(schema))
    for key in raw:
        if key not in names:
            raise unknown_key(where_of(key), names)


def parse_yaml_value(text: str, *, invalid: str, where: str):
    """parse_yaml of one value: InputError(invalid) where it is not YAML, and its own
    refusal (too deep, duplicate keys) prefixed by `where`."""
    try:
        return parse_yaml(text)
    except yaml.YAMLError:
        raise InputError(invalid) from None
    except ValueError as err:
        raise InputError(f"{where}: {err}") from None


def check_keys(tree, schema=None, path: str = "") -> None:
    """Raises InputError naming the full path of the first key the schema lacks, or of
    the first value of the wrong type (before yaml_load_typed, whose errors name no field)."""
    schema = schema or Scenario
    if not isinstance(tree, dict):
        return
    fields = field_types(schema)
    for key, value in tree.items():
        where = f"{path}.{key}" if path else str(key)
        if key not in fields:
            raise unknown_key(where, fields)
        kind = fields[key]
        if kind is dict:  # free-form: any YAML mapping with string keys
            if not isinstance(value, dict) or not all(isinstance(k, str) for k in value):
                raise InputError(f"{where}: must be a mapping with string keys, got {short(value)}")
            continue
        if typing.get_origin(kind) in (list, list):
            if not isinstance(value, list):
                raise InputError(f"{where}: must be a list, got {short(value)}")
            if len(value) > MAX_LIST_LENGTH:
                raise InputError(f"{where}: a list of {len(value)} items; at most {MAX_LIST_LENGTH}")
            (item,) = typing.get_args(kind)
            for i, v in enumerate(value):
                _check_scalar(f"{where}[{i}]", item, v)
        elif field_types(kind):
            if not isinstance(value, dict):
                raise InputError(f"{where}: must be a mapping of {', '.join(field_types(kind))}")
            check_keys(value, kind, where)
        else:
            if kind is int and isinstance(value, float) and value.is_integer() and abs(value) <= 2**63 - 1:
                tree[key] = value = int(value)  # YAML reads 1e12 as a float: a whole number all the same
            _check_scalar(where, kind, value)


MAX_YAML_DEPTH = 16  # a scenario nests 3 levels; a study's values a few more


class _UniqueKeyLoader(yaml.SafeLoader):
    """SafeLoader that refuses a mapping with the same key twice, any alias (*name: a few
    bytes of aliases can stand for gigabytes) and nesting deeper than MAX_YAML_DEPTH."""

    def compose_node(self, parent, index):
        if self.check_event(yaml.AliasEvent):
            mark = self.peek_event().start_mark
            raise InputError(f"YAML aliases (*name) are not accepted (line {mark.line + 1})")
        self._depth = getattr(self, "_depth", 0) + 1
        try:
            if self._depth > MAX_YAML_DEPTH:
                mark = self.peek_event().start_mark
                raise InputError(f"nested deeper than {MAX_YAML_DEPTH} levels (line {mark.line + 1})")
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1

    def construct_mapping(self, node, deep=False):
        seen = set()
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=deep)
            if key in seen:
                raise InputError(f"duplicate key {short(key)} (line {key_node.start_mark.line + 1})")
            seen.add(key)
        return super().construct_mapping(node, deep=deep)


# YAML 1.2 floats: PyYAML (YAML 1.1) reads 1e-9, without a dot, as a string.
_UniqueKeyLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*)(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"),
    list("-+0123456789"))


def parse_yaml(text: str):
    try:
        return yaml.load(text, Loader=_UniqueKeyLoader)
    except RecursionError:
        raise InputError(f"nested deeper than {MAX_YAML_DEPTH} levels") from None


@functools.lru_cache(maxsize=32)
def _parse_yaml_cached(text: str):
    """parse_yaml, remembered per text. The tree is shared: callers never mutate it
    (_merge copies what it changes)."""
    return parse_yaml(text)


# LibYAML's emitter where PyYAML has it (the same representers: the same values back).
_DUMPER = getattr(yaml, "CSafeDumper", yaml.SafeDumper)


def read_scenario_text(filename) -> str:
    """The file's text, or a one-line InputError naming it (missing, a folder, unreadable,
    over MAX_SCENARIO_BYTES, not UTF-8)."""
    path = Path(filename)
    if path.is_dir():
        raise InputError(f"scenario file {filename} is a directory")
    if not path.exists():
        raise FileNotFoundError(f"scenario file not found: {filename}")
    if not path.is_file():
        raise InputError(f"scenario file {filename} is not a regular file (a FIFO, a device or a socket)")
    try:
        with path.open("rb") as f:
            data = f.read(MAX_SCENARIO_BYTES + 1)
    except OSError as err:
        raise InputError(f"scenario file {filename}: cannot read it: {err.strerror or err}") from None
    if len(data) > MAX_SCENARIO_BYTES:
        raise InputError(f"scenario file {filename} is larger than {MAX_SCENARIO_BYTES} bytes")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as err:
        raise InputError(f"scenario file {filename} is not UTF-8 text (byte {err.start})") from None


def override_text(key: str, value) -> str:
    """The --set text of one value: override_text('gsf.K_P', [600, 700, 40]) ->
    'gsf.K_P=[600, 700, 40]' (parse_override reads it back)."""
    return f"{key}={yaml.safe_dump(value, default_flow_style=True).strip().removesuffix('...').strip()}"


def parse_override(text: str):
    """'gsf.K_P=[600, 700, 40]' -> {'gsf': {'K_P': [600, 700, 40]}} (the value is YAML)."""
    path, sep, value = text.partition("=")
    if not sep or not path.strip():
        raise InputError(f"override {short(text)} must look like key.subkey=value")
    tree = parse_yaml_value(value, invalid=f"override {short(text)}: the value is not valid YAML",
                            where=f"override {short(text)}")
    for key in reversed(path.strip().split(".")):
        tree = {key: tree}
    return tree


def override_value(text: str) -> tuple[str, object]:
    """'gsf.K_P=[600, 700, 40]' -> ('gsf.K_P', [600, 700, 40]): the path and its value."""
    path, tree = text.partition("=")[0].strip(), parse_override(text)
    value = tree
    for key in path.split("."):
        value = value[key]
    return path, value


def _merge(base: dict, extra: dict) -> dict:
    out = dict(base)
    for key, value in extra.items():
        out[key] = _merge(out[key], value) if isinstance(value, dict) and isinstance(out.get(key), dict) else value
    return out


def load_scenario(filename: str | Path | None = None, *, data: str | None = None,
                  overrides=()) -> Scenario:
    """Loads and validates a scenario (default: the paper's); keys left out keep defaults.

    The Drake way, one layer at a time: the file (or `data`), then each override
    'key.subkey=YAML value', each read by yaml_load_typed with the layer below as its
    defaults; then one validation, at the edge. Raises FileNotFoundError or InputError
    (one line, naming the field).
    """
    try:
        return _load_scenario(filename, data, overrides)
    except InputError:
        raise
    except ValueError as err:  # the file's text, its keys and types, each override: the user's input
        raise InputError(str(err)) from None


def _load_scenario(filename, data, overrides) -> Scenario:
    if filename is None and data is None:
        filename = paper_scenario_file()
    where = filename or "scenario"
    text = read_scenario_text(filename) if filename is not None else data
    try:
        raw = _parse_yaml_cached(text)  # a sweep loads the same base text once per point
    except yaml.YAMLError as err:
        raise InputError(f"{where}: not valid YAML: {short(' '.join(str(err).split()), 200)}") from None
    except ValueError as err:
        raise InputError(f"{where}: {err}") from None
    if raw is not None and not isinstance(raw, dict):
        raise InputError(f"{where}: a scenario is a mapping of keys, got {type(raw).__name__}")
    if len(overrides) > MAX_LIST_LENGTH:
        raise InputError(f"at most {MAX_LIST_LENGTH} --set overrides, got {len(overrides)}")
    # an override is 'key=value' (said as --set key=value) or ('key=value', how the user said it)
    said = [o if isinstance(o, tuple) else (o, f"--set {short(o, 120)}") for o in overrides]
    layers = [(str(where), raw or {})] + [(f"{where} with {label}", parse_override(text)) for text, label in said]
    scenario = Scenario()
    for label, tree in layers:
        scenario = _load_layer(scenario, tree, label)
    if overrides:
        where = f"{where} with {' '.join(label for _, label in said)[:160]}"
    try:
        return scenario.validate()
    except ValueError as err:
        raise InputError(f"{where}: {err}") from None


def _load_layer(below: Scenario, tree: dict, where: str) -> Scenario:
    """One layer of YAML over `below` (its keys and types checked first, so that an error
    names the field; yaml_load_typed's own messages do not)."""
    try:
        check_keys(tree)
    except ValueError as err:
        raise InputError(f"{where}: {err}") from None
    # controller_config is free-form (yaml_load_typed has no schema for it): merged beside.
    config = _merge(below.controller_config, tree[FREE_FORM]) if FREE_FORM in tree else below.controller_config
    typed = {k: v for k, v in tree.items() if k != FREE_FORM}
    if not typed:
        return dataclasses.replace(below, controller_config=config)
    try:
        loaded = yaml_load_typed(schema=Scenario, data=yaml.dump(typed, Dumper=_DUMPER),
                                 defaults=dataclasses.replace(below, controller_config={}))
    except (RuntimeError, TypeError, KeyError, ValueError) as err:
        message = " ".join(str(err).split())
        raise InputError(f"{where}: {short(message, 200)}") from None
    loaded.controller_config = config
    return loaded


def with_overrides(scenario: Scenario, **changes) -> Scenario:
    """A validated copy with top-level fields replaced (None values are ignored)."""
    changes = {k: v for k, v in changes.items() if v is not None}
    return dataclasses.replace(scenario, **changes).validate()


FREE_FORM = "controller_config"
# The scenario without its free-form field, for yaml_dump_typed.
_TYPED_SCENARIO = dataclasses.make_dataclass(
    "Scenario", [(f.name, f.type, f) for f in dataclasses.fields(Scenario) if f.name != FREE_FORM])


def dump_scenario(scenario: Scenario) -> str:
    """The scenario as YAML that load_scenario reads back to an equal scenario."""
    typed = _TYPED_SCENARIO(**{f.name: getattr(scenario, f.name) for f in dataclasses.fields(_TYPED_SCENARIO)})
    text = yaml_dump_typed(typed)
    if scenario.controller_config:
        text += yaml.dump({FREE_FORM: scenario.controller_config}, Dumper=_DUMPER, sort_keys=True)
    return text
