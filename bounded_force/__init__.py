"""bounded-force: the paper's adaptive GSF force/position controller, on Drake.

Import packages: `bounded_force` (model, metrics, scenario, CLI),
`bounded_force.systems` (the repository's systems/ folder: LeafSystems) and
`bounded_force.diagrams` (the diagrams/ folder: factories and scenarios).
"""

from pathlib import Path
from importlib.resources import files

def default_urdf() -> Path:
    """The arm's URDF, whether installed editable or as a wheel."""
    return Path(str(files("bounded_force.urdf") / "anthropomorphic_3dof.urdf"))
