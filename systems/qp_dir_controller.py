"""`qp_dir`: the shared explicit-force law with its task torque scaled down, not clipped, as
drake_torque_control_study's `QpWithDirConstraint` does:

    u = s J^T F + g_hat,   s = max { s in [0, 1] : |s J^T F + g_hat| <= T }

The QP with the direction constraint has this closed form: each joint bounds s by
(sign(a_i) T_i - g_i) / a_i, a = J^T F, and s is the least of them, clipped to [0, 1]. So u
keeps the direction of J^T F about g_hat and |u_i| <= T_i wherever |g_hat_i| <= T_i (where
the nominal gravity alone exceeds a limit, s = 0 and that joint is clipped to T_i). Anti-
windup: the force integral stops while s < 1.
"""

from __future__ import annotations

import numpy as np

from bounded_force.systems.explicit_force import ExplicitForceController
from bounded_force.systems.explicit_force_law import direction_scale


class DirectionQpController(ExplicitForceController):
    def command(self, tau_star, g_hat, JMinv, inside):
        if inside:
            return tau_star, True
        a = tau_star - g_hat  # J^T F
        s = direction_scale(a, g_hat, self.T)
        return np.clip(s * a + g_hat, -self.T, self.T), s >= 1.0


def make_qp_dir(scenario, robot) -> DirectionQpController:
    """The registry's factory: the scenario's qp_dir gains."""
    return DirectionQpController(scenario.qp_dir, scenario=scenario, robot=robot, name="qp_dir")


make_qp_dir.title = "direction-keeping QP"
make_qp_dir.paper_actuators = "clipped"
