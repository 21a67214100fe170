"""A run's time series as a table: CSV, Parquet or npz, chosen by the file's extension.

Columns (units in the README): t, q_1..3, qdot_1..3, x_1..3, f_e_1..3, f_measured_1..3,
u_1..3, tau_1..3 and, for GSF runs, theta_hat_1..r; one row per log sample.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from bounded_force.app.output_paths import CSV_MARK, JSON_MARK_KEY, TOOL, tool_version, write_file_atomic

FORMATS = (".csv", ".parquet", ".npz")
SIGNALS = ("q", "qdot", "x", "f_e", "f_measured", "u", "tau", "theta_hat")


def check_format(path, field: str = "--timeseries") -> None:
    if Path(path).suffix not in FORMATS:
        raise ValueError(f"{field} {path}: the extension names the format: one of {', '.join(FORMATS)}")


def columns(result) -> dict:
    out = {"t": np.asarray(result.t)}
    for name in SIGNALS:
        values = getattr(result, name, None)
        if values is None:
            continue
        for i, column in enumerate(np.asarray(values).T, 1):
            out[f"{name}_{i}"] = column
    return out


def write_timeseries(result, path) -> Path:
    check_format(path)
    data = columns(result)
    suffix = Path(path).suffix
    if suffix == ".npz":
        buffer = io.BytesIO()
        np.savez(buffer, **data, **{JSON_MARK_KEY: np.array(f"{TOOL} {tool_version()}".encode())})
        return write_file_atomic(path, buffer.getvalue(), field="--timeseries")
    import pandas as pd  # heavy: only when writing a table

    frame = pd.DataFrame(data)
    if suffix == ".csv":
        return write_file_atomic(path, f"{CSV_MARK} {tool_version()}\n" + frame.to_csv(index=False),
                                 field="--timeseries")
    import pyarrow as pa
    import pyarrow.parquet as pq

    table = pa.Table.from_pandas(frame, preserve_index=False)
    table = table.replace_schema_metadata({**(table.schema.metadata or {}),
                                           JSON_MARK_KEY.encode(): f"{TOOL} {tool_version()}".encode()})
    buffer = io.BytesIO()
    pq.write_table(table, buffer)
    return write_file_atomic(path, buffer.getvalue(), field="--timeseries")
