"""Contact-force sensor from the plant's own contact results: f_e, the force of the robot on
the surface, with whatever the contact model adds to k delta (Hunt-Crossley dissipation,
regularized Coulomb friction, a discrete solver's contact, a hydroelastic tip's pressure).
Only the tool geometry's contacts count (not a link's on the table). Drake declares the
plant's contact-results port dependent on its inputs, so fed back directly it closes an
algebraic loop: the station holds it (a sampled F/T sensor) before any controller.
"""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.multibody.plant import ContactResults
from pydrake.systems.framework import LeafSystem


def force_on_surface(results: ContactResults, tool_geometry) -> np.ndarray:
    """f_e (3, N, world): the force the tool geometry exerts on what it touches, summed over its
    point and hydroelastic contacts in `results` (a plant's ContactResults)."""
    f = np.zeros(3)
    for i in range(results.num_point_pair_contacts()):
        info = results.point_pair_contact_info(i)
        # contact_force(): the force on body B (geometry id_B), world frame; the robot
        # pushes the surface with the opposite of what the surface applies to the tool
        pair = info.point_pair()
        if pair.id_B == tool_geometry:
            f -= info.contact_force()
        elif pair.id_A == tool_geometry:
            f += info.contact_force()
    for i in range(results.num_hydroelastic_contacts()):
        info = results.hydroelastic_contact_info(i)
        # F_Ac_W: the force on the body of geometry id_M, at the surface's centroid
        surface = info.contact_surface()
        if surface.id_M() == tool_geometry:
            f -= info.F_Ac_W().translational()
        elif surface.id_N() == tool_geometry:
            f += info.F_Ac_W().translational()
    return f


class ContactResultsSensor(LeafSystem):
    """Input "contact_results" (the plant's); output "contact_force" (3, N, world)."""

    def __init__(self, *, tool_geometry):
        super().__init__()
        self._tool = tool_geometry
        self._results = self.DeclareAbstractInputPort("contact_results", AbstractValue.Make(ContactResults()))
        self.DeclareVectorOutputPort("contact_force", 3, self._calc, prerequisites_of_calc={self._results.ticket()})

    def _calc(self, context, output):
        output.SetFromVector(force_on_surface(self._results.Eval(context), self._tool))
