"""A user controller's tunable gains (issue 41): what its factory declares, in the user's own file,

    make.tunable = {"kp": (100.0, 2000.0, "log"), "kd": (5.0, 200.0, "log"), "ki": (0.0, 50.0)}

Each value is the controller_config key's search range, (low, high) or (low, high, "log") (a log
range needs low > 0). A list-valued key takes a list of ranges, one per element; or one range,
which then applies to every element of that key's list in the scenario's controller_config, each
element searched on its own (without a list there, the key is one number). A key given with
`--set controller_config.KEY=...` is pinned: it stays outside the search.
"""

from __future__ import annotations

import inspect
import math
from dataclasses import dataclass

from bounded_force.errors import InputError

MAX_DIMENSIONS = 64  # numbers one search may move


@dataclass(frozen=True)
class TunableRange:
    """One number the search moves: controller_config[key] (index None) or its element index."""

    key: str
    low: float
    high: float
    log: bool
    index: int | None = None

    @property
    def name(self) -> str:
        return self.key if self.index is None else f"{self.key}[{self.index}]"


def where_declared(factory) -> str:
    """The factory's file and line (where its `tunable` is looked for), for the one-line errors."""
    try:
        return f"{inspect.getsourcefile(factory)}:{inspect.getsourcelines(factory)[1]}"
    except (TypeError, OSError):
        return getattr(factory, "__module__", None) or repr(factory)


def _range(where: str, key: str, spec) -> tuple[float, float, bool]:
    def bad(what: str) -> InputError:
        return InputError(f"{where}: tunable[{key!r}] = {spec!r}: {what}; give (low, high) or (low, high, \"log\")")
    if not isinstance(spec, (tuple, list)) or len(spec) not in (2, 3):
        raise bad("not a range")
    low, high = spec[0], spec[1]
    for value in (low, high):
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise bad("its bounds must be finite numbers")
    if not low < high:
        raise bad("low must be below high")
    log = len(spec) == 3
    if log and spec[2] != "log":
        raise bad(f"its third element must be \"log\", got {spec[2]!r}")
    if log and low <= 0:
        raise bad("a log range needs low > 0")
    return float(low), float(high), log


def declared(factory, config: dict, pinned=()) -> list[TunableRange]:
    """The numbers the search moves: the factory's `tunable`, element by element, less the
    pinned keys. InputError, one line naming the file, the key and what is wrong."""
    where = where_declared(factory)
    table = getattr(factory, "tunable", None)
    if table is None:
        raise InputError(f"{where}: the factory declares no tunable gains; add, e.g., "
                         f"make.tunable = {{\"kp\": (100.0, 2000.0, \"log\")}} (docs/tune.md, \"Your controller\")")
    if not isinstance(table, dict) or not table:
        raise InputError(f"{where}: tunable must be a non-empty dict of controller_config key -> range, got "
                         f"{str(table)[:80]!r}")
    out = []
    for key, spec in table.items():
        if not isinstance(key, str) or not key.isidentifier():
            raise InputError(f"{where}: tunable key {key!r} must be a controller_config key (a name)")
        if key in pinned:
            continue
        given = config.get(key)
        if isinstance(spec, list) and spec and all(isinstance(s, (tuple, list)) for s in spec):
            if isinstance(given, list) and len(given) != len(spec):
                raise InputError(f"{where}: tunable[{key!r}] has {len(spec)} ranges, and controller_config.{key} "
                                 f"{len(given)} numbers: give one range per element, or one range for all")
            out += [TunableRange(key, *_range(where, key, s), index=i) for i, s in enumerate(spec)]
        elif isinstance(given, list):
            low, high, log = _range(where, key, spec)
            out += [TunableRange(key, low, high, log, index=i) for i in range(len(given))]
        else:
            out.append(TunableRange(key, *_range(where, key, spec)))
    if len(out) > MAX_DIMENSIONS:
        raise InputError(f"{where}: tunable declares {len(out)} numbers to search; at most {MAX_DIMENSIONS}")
    if not out:
        raise InputError(f"{where}: every tunable key is pinned by --set controller_config (nothing left to search)")
    return out


def config_of(ranges: list[TunableRange], values: dict, base: dict) -> dict:
    """controller_config with the search's values (by TunableRange.name) put in."""
    config = {k: (list(v) if isinstance(v, list) else v) for k, v in base.items()}
    for r in ranges:
        if r.index is None:
            config[r.key] = float(values[r.name])
        else:
            items = config.get(r.key)
            items = list(items) if isinstance(items, list) else []
            items += [None] * (r.index + 1 - len(items))
            items[r.index] = float(values[r.name])
            config[r.key] = items
    return config
