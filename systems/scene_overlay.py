"""A publish-only system that hands the plant's state and the contact force to a drawing
callback at a fixed period: the live Meshcat view's arrows, target and clock."""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import LeafSystem


class SceneOverlay(LeafSystem):
    """Inputs `state` (q then qdot) and `contact_force` (3); every `period` s calls
    draw(t, q, f_e). It has no state and no output, so the loop's numbers do not depend
    on it (its publish events only cut the integrator's steps)."""

    def __init__(self, draw, *, num_positions: int, period: float):
        super().__init__()
        self._draw, self._n = draw, num_positions
        self.DeclareVectorInputPort("state", 2 * num_positions)
        self.DeclareVectorInputPort("contact_force", 3)
        self.DeclarePeriodicPublishEvent(period, 0.0, self._publish)
        self.DeclareForcedPublishEvent(self._publish)

    def _publish(self, context):
        state = self.get_input_port(0).Eval(context)
        self._draw(context.get_time(), np.asarray(state[:self._n]),
                   np.asarray(self.get_input_port(1).Eval(context)))
