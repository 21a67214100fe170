"""The closed loop's drawing: Drake's Graphviz text rendered by graphviz's `dot` where it is
installed, else the drawing shipped beside the notebook (notebooks/closed_loop_diagram.svg,
the paper's closed loop, made by `make diagram`), so that the notebook draws it anywhere.

    python -m bounded_force.app.reports.diagram_svg OUT.svg   # renders the paper's loop (needs dot)
"""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
from pathlib import Path

SHIPPED = Path(__file__).resolve().parents[3] / "notebooks" / "closed_loop_diagram.svg"


def labels(dot_text: str) -> set[str]:
    """The names a drawing must show: every system's name and every port's."""
    names = set(re.findall(r"name=([A-Za-z0-9_]+)", dot_text))
    ports = set(re.findall(r'PORT="[uy]\d+" BORDER="1"[^>]*>([A-Za-z0-9_]+)<', dot_text))
    return names | ports


def render(dot_text: str) -> bytes:
    return subprocess.run(["dot", "-Tsvg"], input=dot_text.encode(), capture_output=True, check=True,
                          timeout=60).stdout


def closed_loop_svg(diagram, shipped: Path = SHIPPED) -> tuple[bytes, str]:
    """(SVG, how it was drawn) of `diagram` one level deep."""
    dot_text = diagram.GetGraphvizString(max_depth=1)
    if shutil.which("dot"):
        return render(dot_text), "drawn by graphviz's dot"
    return shipped.read_bytes(), (f"graphviz's dot is not installed: the shipped drawing of the paper's loop "
                                  f"({shipped.name}); `apt-get install graphviz` draws the loop you built")


def main(argv=None) -> int:
    from bounded_force.diagrams.closed_loop import build_closed_loop
    from bounded_force.diagrams.scenario import load_scenario

    out = Path((argv or sys.argv[1:] or [str(SHIPPED)])[0])
    out.write_bytes(render(build_closed_loop(load_scenario()).diagram.GetGraphvizString(max_depth=1)))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
