"""Ideal contact-force sensor: f_e, the force of the robot on the surface (SPEC 2).

Computed from state only (SceneGraph's penetration query on the plant's geometry
poses, with the contact's own stiffness), so it has no direct feedthrough from the
plant's actuation and feeding it back to a controller is no algebraic loop.
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import LeafSystem


class ContactForceSensor(LeafSystem):
    """Input "geometry_query" (SceneGraph query object); output "contact_force" (3, N)."""

    def __init__(self, *, tool_geometry, plane_geometry, stiffness: float):
        super().__init__()
        if not stiffness > 0:
            raise ValueError(f"stiffness must be > 0 N/m, got {stiffness!r}")
        self._tool = tool_geometry
        self._plane = plane_geometry
        self._k = float(stiffness)
        self._query = self.DeclareAbstractInputPort(
            "geometry_query", _query_model_value())
        self.DeclareVectorOutputPort(
            "contact_force", 3, self._calc,
            prerequisites_of_calc={self._query.ticket()})

    def _calc(self, context, output):
        f = np.zeros(3)
        query = self._query.Eval(context)
        for pair in query.ComputePointPairPenetration():
            if pair.id_A == self._plane and pair.id_B == self._tool:
                # nhat_BA_W points from B (tool) into A (plane): the push on the plane.
                f += self._k * pair.depth * pair.nhat_BA_W
            elif pair.id_A == self._tool and pair.id_B == self._plane:
                f -= self._k * pair.depth * pair.nhat_BA_W
        output.SetFromVector(f)


def _query_model_value():
    from pydrake.common.value import AbstractValue
    from pydrake.geometry import QueryObject

    return AbstractValue.Make(QueryObject())
