"""`qp`: the shared explicit-force law's torque made to fit the limits by a QP, as TSID's
`TaskActuationBounds` and dairlib's `InverseDynamicsQp` do: the torque inside the limits that
best keeps the commanded task acceleration,

    min over u of |J M^-1 (u - tau*)|^2 + rho |u - tau*|^2   subject to  -T <= u <= T

solved at every evaluation by daqp (a dense active-set QP solver): its workspace is built
once and updated per evaluation, so each solve starts from the previous active set (warm
start). Why daqp: per solve of this 3-variable box QP, measured here, daqp 19-37 us, quadprog
36 us, proxsuite 88 us, and Drake's MathematicalProgram with OSQP 173 us or Clarabel 315 us
(the benchmark's qp goal is 3x real time: at ~15,000 evaluations per 5 s run, at most ~100 us
for the whole controller). Anti-windup: the force integral stops while a bound is active.
"""

from ctypes import c_int

import daqp
import numpy as np

from bounded_force.errors import SimulationStopped
from pydrake.systems.framework import LeafSystem

from bounded_force.systems.explicit_force import ExplicitForceBase
from bounded_force.settings import QpGains


class TorqueLimitedQpController(ExplicitForceBase, LeafSystem):
    double_only = "its QP is solved by daqp, in double only"

    def __init__(self, gains: QpGains, *, scenario, robot, name: str):
        LeafSystem.__init__(self)
        self._setup(float, gains, scenario=scenario, robot=robot, name=name)
        self._rho = float(gains.rho)
        self._qp = daqp.Model()
        self._qp.setup(np.eye(3), np.zeros(3), np.zeros((0, 3)), self.T.copy(), -self.T.copy(),
                       np.zeros(3, dtype=c_int))

    def solve(self, tau_star, JMinv) -> np.ndarray:
        """The QP's u (module docstring); JMinv = J M^-1."""
        H = JMinv.T @ JMinv + self._rho * np.eye(3)
        self._qp.update(H=H, f=-H @ tau_star)
        u, _, flag, _ = self._qp.solve()
        if flag < 1:
            raise SimulationStopped(f"the qp controller's QP failed (daqp exit flag {flag})")
        return np.clip(u, -self.T, self.T)  # the solver's tolerance: never a hair beyond T

    def command(self, tau_star, g_hat, JMinv, inside):
        return (tau_star.copy() if inside else self.solve(tau_star, JMinv)), inside


def make_qp(scenario, robot) -> TorqueLimitedQpController:
    """The registry's factory: the scenario's qp gains."""
    return TorqueLimitedQpController(scenario.qp, scenario=scenario, robot=robot, name="qp")


make_qp.title = "torque-limited QP"
make_qp.paper_actuators = "clipped"
