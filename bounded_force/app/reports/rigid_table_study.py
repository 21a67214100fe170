"""The rigid-table study's table (issue 40, item 6; `make rigid-table-study`): one `compare`
folder per condition (friction mu, force source), each over white-noise seeds and the tip's
effective stiffness; per controller and condition, what a Panda user asks of a real contact.

    python -m bounded_force.app.reports.rigid_table_study FOLDER...   (writes FOLDER/../rigid_table.md)

Every count is over the runs that ran (failed runs are counted apart, never as a pass).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pandas as pd

from bounded_force.app.output_paths import write_file_atomic

HEADING = "# The rigid table: every controller, friction and force source"
BAND_N = 0.1  # holds 10 +- 0.1 N: the last 0.5 s' mean
COLUMNS = ("condition", "controller", "runs", "failed", "holds 10 +- 0.1 N", "impact peak (N)", "bounce",
           "stick-slip", "stuck (mean fraction)", "max u/T", "max torque rate (N m/s)", "a reflex fired")


def _max(frame, key):
    return f"{frame[key].max():.3g}" if key in frame and frame[key].notna().any() else "-"


def _count(frame, mask):
    return f"{int(mask.sum())}/{len(frame)}"


def rows_of(folder: Path) -> list[list[str]]:
    runs = pd.read_parquet(folder / "runs.parquet")
    out = []
    for study in ("white_noise", "noise_free", "stiffness"):
        for controller, group in runs[runs["study"] == study].groupby("controller", sort=False):
            ok = group[group["status"] == "ok"]
            failed = len(group) - len(ok)
            if study == "stiffness" or study == "noise_free":
                for k, one in ok.groupby("stiffness"):
                    out.append(_row(f"{folder.name}, k {k:g} N/m noise-free", controller, one, 0))
                continue
            out.append(_row(f"{folder.name}, {len(group)} seeds", controller, ok, failed))
    return out


def _row(condition, controller, ok, failed) -> list[str]:
    if ok.empty:
        return [condition, controller, "0", str(failed)] + ["-"] * (len(COLUMNS) - 4)
    holds = ok["final_force_offset"].abs().fillna(np.inf) <= BAND_N  # along f_d: the push, not the friction
    bounce = ok["contact_losses"].fillna(0) > 0 if "contact_losses" in ok else pd.Series(False, index=ok.index)
    slip = ok["slide_stick_slip"].fillna(0) > 0 if "slide_stick_slip" in ok else pd.Series(False, index=ok.index)
    stuck = f"{ok['slide_stick_fraction'].mean():.2f}" if "slide_stick_fraction" in ok else "-"
    fired = ok["reflexes_fired"].fillna(0) > 0 if "reflexes_fired" in ok else pd.Series(False, index=ok.index)
    return [condition, controller, str(len(ok)), str(failed), _count(ok, holds), _max(ok, "peak_contact_force"),
            _count(ok, bounce), _count(ok, slip), stuck, _max(ok, "peak_u_over_T"), _max(ok, "peak_torque_rate"),
            _count(ok, fired)]


def markdown(folders) -> str:
    lines = [HEADING, "",
             "One `bounded-force compare` per condition (its folder's compare.md has every index). "
             f"Holds: the mean push along f_d over the last 0.5 s within {BAND_N} N of |f_d| (friction's tangential "
             "force apart). Bounce: the contact lost after the first "
             "touch. Stick-slip: the tip sticks again after it first slid. A reflex: any the scenario models "
             "(counted, the run not stopped). 'k/n' counts the runs that ran; failed runs are apart.", "",
             "| " + " | ".join(COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
    for folder in folders:
        lines += ["| " + " | ".join(row) + " |" for row in rows_of(Path(folder))]
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    folders = [Path(f) for f in (argv if argv is not None else sys.argv[1:])]
    if not folders:
        print("usage: python -m bounded_force.app.reports.rigid_table_study FOLDER...", file=sys.stderr)
        return 2
    missing = [str(f) for f in folders if not (f / "runs.parquet").is_file()]
    if missing:
        print(f"rigid_table_study: no runs.parquet in {', '.join(missing)} (run compare there first)", file=sys.stderr)
        return 2
    target = folders[0].parent / "rigid_table.md"
    if target.exists() and (not target.is_file() or not target.read_text(errors="replace").startswith(HEADING)):
        print(f"rigid_table_study: {target} exists and was not written by this study; remove it or move it",
              file=sys.stderr)
        return 2
    write_file_atomic(target, markdown(folders), field="rigid_table.md")
    print(f"wrote {target}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
