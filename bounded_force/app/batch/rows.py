"""The rows every batch command writes and reads (a run's indices as a flat JSON object),
and the small helpers their reports share: one home for each.

A row is DIR/rows/<run_id>.json, named by the hash of what it ran, read without following
links and at most 1 MiB, valid only with a status of "ok" or "failed"."""

from __future__ import annotations

import hashlib
import json
import math
import os
from pathlib import Path

import numpy as np

MAX_ROW_BYTES = 1 << 20


def run_id(text: str) -> str:
    """The name of a run's row: the first 16 hex digits of the SHA-256 of what it ran."""
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def json_default(value):
    """json.dumps(default=...) for numpy's scalars."""
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (np.floating,)):
        return float(value)
    raise TypeError(f"not JSON: {type(value).__name__}")


def row_text(row: dict) -> str:
    return json.dumps(row, default=json_default) + "\n"


def read_row(out: Path, name: str) -> dict | None:
    """DIR/rows/<name>.json, or None where it is missing, a link, too large or not a row."""
    path = Path(out) / "rows" / f"{name}.json"
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW)
        with os.fdopen(fd, "rb") as f:
            row = json.loads(f.read(MAX_ROW_BYTES))
    except (OSError, ValueError):
        return None
    return row if isinstance(row, dict) and row.get("status") in ("ok", "failed") else None


def number(row, key):
    """row[key] as a float; None where it is missing or NaN (a run that never settled)."""
    v = row.get(key) if row else None
    return None if v is None or (isinstance(v, float) and math.isnan(v)) else float(v)


def stats(values) -> dict:
    """n (the values present), missing (the Nones), and mean, std (ddof 1), min, max of the
    present ones (absent where none is)."""
    have = np.array([v for v in values if v is not None], dtype=float)
    out = {"n": int(have.size), "missing": int(len(values) - have.size)}
    if have.size:
        out.update(mean=float(have.mean()), std=float(have.std(ddof=1)) if have.size > 1 else 0.0,
                   min=float(have.min()), max=float(have.max()))
    return out


def fmt(value, digits: int = 3, *, fixed: bool = True, missing: str = "-") -> str:
    """A number for a report: `missing` for None; fixed-point with `digits` decimals (a value
    that would print as 0 to them, in `digits` significant digits), or `digits` significant
    digits (fixed False)."""
    if value is None:
        return missing
    if not fixed or (value != 0 and abs(value) < 0.5 * 10.0 ** -digits):
        return f"{value:.{digits}g}"
    return f"{value:.{digits}f}"
