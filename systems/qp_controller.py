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

from bounded_force.systems.explicit_force import ExplicitForceController
from bounded_force.settings import QpGains


class TorqueLimitedQpController(ExplicitForceController):
    def __init__(self, gains: QpGains, *, scenario, robot, name: str):
        super().__init__(gains, scenario=scenario, robot=robot, name=name)
        self._rho = float(gains.rho)
        n = self._n
        self._eye = np.eye(n)
        self._qp = daqp.Model()
        self._qp.setup(np.eye(n), np.zeros(n), np.zeros((0, n)), self.T.copy(), -self.T.copy(),
                       np.zeros(n, dtype=c_int))

    def solve(self, tau_star, JMinv) -> np.ndarray:
        """The QP's u (module docstring); JMinv = J M^-1."""
        H = JMinv.T @ JMinv + self._rho * self._eye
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
