"""The README is a door and docs/ holds the rest: every relative link and anchor in them
resolves, the layout page lists every module, and the README stays short."""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
LINK = re.compile(r"\[[^\]]*\]\(([^)\s]+)\)")


def _anchors(page: Path) -> set[str]:
    """GitHub's anchors of a page's headings (lower case, punctuation dropped, spaces to -)."""
    out = set()
    for line in page.read_text().splitlines():
        found = re.match(r"^#{1,6} (.*)", line)
        if found:
            out.add(re.sub(r"[^\w\- ]", "", found.group(1).strip().lower()).replace(" ", "-"))
    return out


def test_every_relative_link_and_anchor_resolves():
    broken = []
    for page in PAGES:
        text = re.sub(r"```.*?```", "", page.read_text(), flags=re.S)  # code is not prose
        for target in LINK.findall(text):
            if re.match(r"^[a-z]+:", target):
                continue
            path, _, anchor = target.partition("#")
            goal = (page.parent / path).resolve() if path else page
            if not goal.exists():
                broken.append(f"{page.name}: {target} (no such file)")
            elif anchor and goal.suffix == ".md" and anchor not in _anchors(goal):
                broken.append(f"{page.name}: {target} (no such anchor)")
    assert not broken, broken


def test_the_layout_page_lists_every_module():
    layout = (ROOT / "docs" / "layout.md").read_text()
    modules = [p.relative_to(ROOT).as_posix() for folder in ("bounded_force", "systems", "diagrams", "urdf",
                                                             "benchmarks") for p in (ROOT / folder).rglob("*.py")
               if "__pycache__" not in p.parts]
    assert len(modules) > 50
    assert not [m for m in modules if f"`{m}`" not in layout]


def test_the_readme_is_a_door():
    readme = (ROOT / "README.md").read_text()
    assert len(readme.splitlines()) <= 250
    for page in ("commands", "files", "scenario", "controllers", "tune", "conditions", "sweeps", "speed",
                 "layout", "decisions", "model"):
        assert f"(docs/{page}.md)" in readme, page


def test_the_schema_imports_no_system_numba_or_daqp():
    """Scenario and its sections are plain data: loading one imports no LeafSystem module,
    no numba and no daqp (it imported five systems modules, numba and daqp)."""
    import subprocess
    import sys

    code = ("import sys; from bounded_force.diagrams.scenario import load_scenario; load_scenario(); "
            "print(sorted(m for m in sys.modules if m.startswith('bounded_force.systems') or m in ('numba', 'daqp')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0 and out.stdout.strip() == "[]", out.stdout + out.stderr


def test_each_fields_unit_sits_beside_it():
    """The units lived in a table away from the fields (scenario_template.UNITS): now each
    field carries its own (field metadata), and `bounded-force scenario` and the docs' table read
    them; only Drake's SimulatorConfig, which cannot carry metadata, keeps a table."""
    import dataclasses

    from bounded_force.app.commands.scenario_template import SIMULATOR_UNITS, UNITS
    from bounded_force.diagrams.scenario import PlaneConfig
    from bounded_force.settings import ExplicitForceGains, GsfParams

    units = {f.name: f.metadata.get("unit") for f in dataclasses.fields(PlaneConfig)}
    allowed = {f.name: f.metadata.get("range") for f in dataclasses.fields(PlaneConfig)}
    assert units["stiffness"] == "N/m, normal stiffness"
    assert UNITS["plane.stiffness"] == f"N/m, normal stiffness; allowed {allowed['stiffness'].interval()}"
    assert allowed["stiffness"].interval() == "[1, 1e+07]"
    assert {f.name: f.metadata.get("unit") for f in dataclasses.fields(GsfParams)}["K_P"] == "N/m"
    by_name = {f.name: f for f in dataclasses.fields(ExplicitForceGains)}
    assert UNITS["qp_dir.K_If"] == by_name["K_If"].metadata["unit"] == "1/s, force I along n"
    assert set(SIMULATOR_UNITS) == {k for k in UNITS if k.startswith("simulator.")}
