"""Contact-force sensor from the plant's own contact results: f_e, the force of the robot on
the surface, with whatever the contact model adds to k delta (Hunt-Crossley dissipation,
regularized Coulomb friction). Used where the plane has friction or dissipation. Drake
declares the plant's contact-results port dependent on its inputs, so fed back directly it
closes an algebraic loop: the station holds it (a sampled F/T sensor) before any controller.
"""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.multibody.plant import ContactResults
from pydrake.systems.framework import LeafSystem


class ContactResultsSensor(LeafSystem):
    """Input "contact_results" (the plant's); output "contact_force" (3, N, world)."""

    def __init__(self, *, tool_body_index):
        super().__init__()
        self._tool = tool_body_index
        self._results = self.DeclareAbstractInputPort("contact_results", AbstractValue.Make(ContactResults()))
        self.DeclareVectorOutputPort("contact_force", 3, self._calc, prerequisites_of_calc={self._results.ticket()})

    def _calc(self, context, output):
        results = self._results.Eval(context)
        f = np.zeros(3)
        for i in range(results.num_point_pair_contacts()):
            info = results.point_pair_contact_info(i)
            # contact_force(): the force on body B, world frame; the robot pushes the surface
            # with the opposite of what the surface applies to the tool
            on_b = info.contact_force()
            if info.bodyB_index() == self._tool:
                f -= on_b
            elif info.bodyA_index() == self._tool:
                f += on_b
        output.SetFromVector(f)
