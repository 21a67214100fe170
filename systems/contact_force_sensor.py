"""Ideal contact-force sensor: f_e, the force of the robot on the surface (SPEC 2).

Computed from state only (SceneGraph's penetration query on the plant's geometry
poses, with the contact's own stiffness), so it has no direct feedthrough from the
plant's actuation and feeding it back to a controller is no algebraic loop.
"""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import QueryObject
from pydrake.systems.framework import LeafSystem


class ContactForceSensor(LeafSystem):
    """Input "geometry_query" (SceneGraph query object); output "contact_force" (3, N)."""

    def __init__(self, *, plane_geometry, stiffness: float):
        super().__init__()
        if not stiffness > 0:
            raise ValueError(f"stiffness must be > 0 N/m, got {stiffness!r}")
        self._plane = plane_geometry
        self._k = float(stiffness)
        self._query = self.DeclareAbstractInputPort("geometry_query", AbstractValue.Make(QueryObject()))
        self.DeclareVectorOutputPort(
            "contact_force", 3, self._calc,
            prerequisites_of_calc={self._query.ticket()})

    def _calc(self, context, output):
        # The tool sphere and the plane are the only collision geometries
        # (diagrams/arm_plant.py enforces it), so there is at most one pair.
        pairs = self._query.Eval(context).ComputePointPairPenetration()
        if not pairs:
            output.SetFromVector(_ZERO)
            return
        (pair,) = pairs
        # nhat_BA_W points from B into A: along it when the plane is A (the push on the
        # plane), against it when the plane is B.
        scale = self._k * pair.depth
        output.SetFromVector((scale if pair.id_A == self._plane else -scale) * pair.nhat_BA_W)


_ZERO = np.zeros(3)

