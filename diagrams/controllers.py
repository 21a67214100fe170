"""The controllers a scenario can name, and the interface every one of them meets.

A controller is a Drake System with
    inputs  state_measured (2n: q then qdot, as measured) and force_measured (3: the force
            of the robot on the surface, world frame, as measured); optionally wrench_measured
            (6: the F/T sensor's, diagrams.closed_loop.WRENCH_PORT),
    output  torque_commanded (n),
built by a factory make(scenario, robot) -> System, where robot is the controller-side
RobotModel (position(q), jacobian(q), gravity(q), ...) and scenario the loaded Scenario
(a controller's own settings: its typed section, or the free-form scenario.controller_config).

`scenario.controller` names one of:
    a built-in (BUILTINS below: one ControllerSpec record each),
    a factory of an installed package's entry-point group `bounded_force.controllers`,
    package.module:factory (importable here and in every Dask worker), or
    path/to/file.py:factory (a file, relative to the working folder).

A user's factory may carry attributes: `title` (its name in tables, figures and the run
header), `paper_actuators` ("clipped" or "ideal": what `actuators: paper` means for it; by
default "clipped", the torque-limited actuators of Eq. (2)) and `marker` (its figure marker).
"""

from __future__ import annotations

import functools
import hashlib
import importlib
import importlib.util
import re
import sys
from dataclasses import dataclass
from importlib.metadata import entry_points
from pathlib import Path
from bounded_force.errors import InputError

ENTRY_POINT_GROUP = "bounded_force.controllers"
PAPER_ACTUATORS = ("clipped", "ideal")
_MODULE_FACTORY = re.compile(r"[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*:[A-Za-z_][A-Za-z0-9_]*")
MAX_NAME = 300


@dataclass(frozen=True)
class ControllerSpec:
    """Everything the tool knows of one controller, in one record: the commands, the schema,
    the figures and the benchmark iterate these."""

    name: str
    factory: object  # make(scenario, robot) -> System, or "module:function" (imported when first built)
    title: str  # its name in tables, figures and the run header
    paper_actuators: str = "clipped"  # what "actuators: paper" means for it (Eq. 2's sat_T, or ideal)
    section: str | None = None  # the Scenario field holding its gains (a built-in's typed section)
    sampled: bool = False  # its section has a sample_period of its own
    tuned: bool = False  # `tune` searches its gains
    baseline: bool = False  # `tune-baselines` chooses its gains
    marker: str = "P"  # its marker in figures

    def make(self, scenario, robot):
        factory = _import(self.factory) if isinstance(self.factory, str) else self.factory
        return factory(scenario, robot)


# The built-ins, one record each.
BUILTINS = (
    ControllerSpec("gsf", "bounded_force.systems.gsf_controller:make_gsf_controller", "GSF adaptive",
                   section="gsf", sampled=True, tuned=True, marker="o"),
    ControllerSpec("ref17", "bounded_force.systems.ref17_controller:make_ref17", "Ref. [17]", paper_actuators="ideal",
                   section="ref17", marker="s"),
    ControllerSpec("osc", "bounded_force.systems.osc_controller:make_osc", "clipped OSC", section="osc", sampled=True,
                   tuned=True, baseline=True, marker="^"),
    ControllerSpec("qp", "bounded_force.systems.qp_controller:make_qp", "torque-limited QP", section="qp",
                   sampled=True, tuned=True, baseline=True, marker="v"),
    ControllerSpec("qp_dir", "bounded_force.systems.qp_dir_controller:make_qp_dir", "direction-keeping QP",
                   section="qp_dir", sampled=True, tuned=True, baseline=True, marker="D"),
)
REGISTRY = {spec.name: spec for spec in BUILTINS}


def builtins_where(**flags) -> tuple:
    """The built-ins' names whose spec has every given flag: builtins_where(tuned=True)."""
    return tuple(s.name for s in BUILTINS if all(getattr(s, k) == v for k, v in flags.items()))


def builtin_names() -> tuple:
    return tuple(REGISTRY)


@functools.lru_cache(maxsize=1)
def _entry_points() -> dict:
    return {ep.name: ep for ep in entry_points(group=ENTRY_POINT_GROUP)}


def _choices() -> str:
    installed = [n for n in _entry_points() if n not in REGISTRY]
    names = ", ".join(list(REGISTRY) + installed)
    return f"{names}, package.module:factory or path/to/file.py:factory"


def _load_file(path: Path, mtime: float):
    """The module of a user's .py file (one per path and modification time)."""
    name = "bounded_force_user_" + hashlib.sha256(f"{path}:{mtime}".encode()).hexdigest()[:12]
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    try:
        spec.loader.exec_module(module)
    except BaseException:
        del sys.modules[name]
        raise
    return module


def _import(name: str):
    """The factory `name` names (module:attr or file.py:attr), or ValueError in one line
    (UserCodeError, naming the user's file and line, when the module itself raises)."""
    from bounded_force.errors import UserCodeError
    from bounded_force.signals import Interrupted
    from bounded_force.user_code import describe, exit_guarded, raised_by_code

    where, _, attr = name.rpartition(":")
    path = None
    try:
        if where.endswith(".py"):
            path = Path(where).resolve()
            if not path.is_file():
                raise InputError(f"controller {name!r}: no such file: {where}")
            with exit_guarded():
                module = _load_file(path, path.stat().st_mtime)
        else:
            with exit_guarded():
                module = importlib.import_module(where)
    except (ValueError, Interrupted):
        raise
    except ModuleNotFoundError as err:
        if err.name and where.split(".")[0] == err.name.split(".")[0]:
            raise InputError(f"controller {name!r}: no module named {err.name!r} here: a module must be importable "
                             f"(its folder on PYTHONPATH, or installed), or name its file as path/to/file.py:{attr}") \
                from None
        raise UserCodeError(f"controller {name!r}: cannot import {where}: {describe(err, path)}", err) from None
    except BaseException as err:  # a user's module may raise anything on import, sys.exit too
        if not raised_by_code(err):
            raise
        raise UserCodeError(f"controller {name!r}: cannot import {where}: {describe(err, path)}", err) from None
    factory = getattr(module, attr, None)
    if not callable(factory):
        raise InputError(f"controller {name!r}: {where} has no function {attr!r}")
    return factory


def _spec(name: str, factory) -> ControllerSpec:
    """A user's controller: its factory's attributes say its title, what "actuators: paper"
    means for it and its figure marker."""
    title = getattr(factory, "title", None) or name
    actuators = getattr(factory, "paper_actuators", "clipped")
    if actuators not in PAPER_ACTUATORS:
        raise InputError(f"controller {name!r}: its paper_actuators must be one of "
                         f"{', '.join(PAPER_ACTUATORS)}, got {actuators!r}")
    return ControllerSpec(name=name, factory=factory, title=str(title), paper_actuators=actuators,
                          marker=str(getattr(factory, "marker", "P")))


@functools.lru_cache(maxsize=64)
def resolve(name: str) -> ControllerSpec:
    """The controller `name` names (a built-in's module is imported only when it is built);
    ValueError (one line) when it names none."""
    if not isinstance(name, str) or not name or len(name) > MAX_NAME:
        raise InputError(f"controller must be one of {_choices()}; got {str(name)[:80]!r}")
    if name in REGISTRY:
        return REGISTRY[name]
    if ":" in name:
        where = name.rpartition(":")[0]
        if where.endswith(".py") or _MODULE_FACTORY.fullmatch(name):
            return _spec(name, _import(name))
    if name in _entry_points():
        try:
            factory = _entry_points()[name].load()
        except Exception as err:
            raise InputError(f"controller {name!r}: its entry point cannot be loaded: "
                             f"{type(err).__name__}: {' '.join(str(err).split())[:200]}") from None
        return _spec(name, factory)
    hint = f" (a file names its factory too: {name}:make)" if name.endswith(".py") else ""
    raise InputError(f"controller must be one of {_choices()}; got {name[:80]!r}{hint}")


def title(name: str) -> str:
    """A controller's name in tables and figures (its spec's title; the name itself where it
    names no controller)."""
    try:
        return resolve(name).title
    except (ValueError, RuntimeError):
        return name


def make_controller(scenario, robot):
    """The scenario's controller, built and checked against the interface. A user's factory
    that raises is one line naming its file and line, and its settings."""
    from bounded_force.errors import UserCodeError
    from bounded_force.signals import Interrupted
    from bounded_force.user_code import describe, exit_guarded, raised_by_code

    spec = resolve(scenario.controller)
    try:
        with exit_guarded():
            system = spec.make(scenario, robot)
    except Interrupted:
        raise
    except BaseException as err:  # a user's factory may raise anything: one line
        if (isinstance(err, ValueError) and is_builtin(spec.name)) or not raised_by_code(err):
            raise  # the built-ins' own one-line checks, and a real Ctrl-C
        config = f" (controller_config = {scenario.controller_config})" if scenario.controller_config else ""
        raise UserCodeError(f"controller {spec.name!r}: its factory raised {describe(err, user_file(spec.name))}"
                            f"{config}", err) from None
    check_interface(system, spec.name, n=len(scenario.q0))
    return system


def is_builtin(name: str) -> bool:
    return name in REGISTRY


def user_file(name: str) -> Path | None:
    """The file of a file.py:factory controller (where its errors are looked for first)."""
    where = name.rpartition(":")[0]
    return Path(where).resolve() if where.endswith(".py") else None


def controller_raised(err: BaseException, name: str, where: str = ""):
    """The one-line UserCodeError of a user's controller that raised while it ran (its file and
    line; `where` said after), or None: a built-in's own exception is a bug and stays itself,
    and a Ctrl-C is no error of the controller's."""
    from bounded_force.errors import UserCodeError
    from bounded_force.user_code import describe, raised_by_code

    if is_builtin(name) or not raised_by_code(err):
        return None
    return UserCodeError(f"controller {name!r} raised {describe(err, user_file(name))}{where}", err)


def check_interface(system, name: str, *, n: int) -> None:
    """ValueError naming what a controller's system lacks (ports and sizes)."""
    if not hasattr(system, "HasInputPort"):
        raise InputError(f"controller {name!r}: its factory returned {type(system).__name__}, not a Drake System")
    for kind, port, size in (("input", "state_measured", 2 * n), ("input", "force_measured", 3),
                             ("output", "torque_commanded", n)):
        has = system.HasInputPort(port) if kind == "input" else system.HasOutputPort(port)
        if not has:
            raise InputError(f"controller {name!r}: its system has no {kind} port {port!r} "
                             f"(a controller has inputs state_measured, force_measured and the output "
                             f"torque_commanded)")
        got = (system.GetInputPort(port) if kind == "input" else system.GetOutputPort(port)).size()
        if got != size:
            raise InputError(f"controller {name!r}: its {kind} port {port!r} has size {got}; it must be {size}")


def file_slug(name: str) -> str:
    """A controller name as part of a file name (gsf stays gsf; pkg.mod:make -> pkg_mod_make)."""
    return re.sub(r"[^A-Za-z0-9_]+", "_", Path(name).name if name.count(":") == 1 and
                  name.rpartition(":")[0].endswith(".py") else name).strip("_") or "controller"
