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


def direction_scale(a, g, T):
    """The largest s in [0, 1] with |s a_i + g_i| <= T_i for every joint (0 if none)."""
    s = 1.0
    for a_i, g_i, T_i in zip(a, g, T):
        if abs(g_i) > T_i:
            return 0.0
        if a_i > 0.0:
            s = min(s, (T_i - g_i) / a_i)
        elif a_i < 0.0:
            s = min(s, (-T_i - g_i) / a_i)
    return max(s, 0.0)


class DirectionQpController(ExplicitForceController):
    def command(self, tau_star, g_hat, JMinv, inside):
        if inside:
            return tau_star, True
        a = tau_star - g_hat  # J^T F
        s = direction_scale(a, g_hat, self.T)
        return np.clip(s * a + g_hat, -self.T, self.T), s >= 1.0  # the clip: round-off, never a hair beyond T


def make_qp_dir(scenario, robot):
    """The registry's factory: the scenario's qp_dir gains."""
    return DirectionQpController(scenario.qp_dir, scenario=scenario, robot=robot, name="qp_dir")


make_qp_dir.title = "direction-keeping QP"
make_qp_dir.paper_actuators = "clipped"
