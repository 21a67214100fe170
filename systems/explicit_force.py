"""The explicit-force law the baselines share (issue 19's comparison): an impedance on the
plane's tangent directions, damping in every direction, a force PI along the normal.

    F    = Lambda(q) [S K_p (x_d - x) - K_d xdot] + f_d + n n^T [K_Pf (f_d - f_m) + K_If z]
    z    = integral of n^T (f_d - f_m) dt                       (stopped while anti-windup holds)
    tau* = J^T(q) F + g_hat(q)

with S = I - n n^T (n the plane's unit normal), Lambda = (J M^-1 J^T)^-1 from the
controller-side model, f_d and f_m forces of the robot on the surface (F the force the
tool exerts), and g_hat the gravity of the nominal parameters: the GSF's theta_hat(0),
never the true ones. A subclass maps tau* to the commanded torque (clip, QP, ...) and says
when the integral stops.
"""


from dataclasses import dataclass, field
from typing import List

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, LeafSystem, ValueProducer

from bounded_force import arm_model
from bounded_force.errors import SimulationStopped
from bounded_force.systems.gsf_controller import adaptation, diverged_message


def _vec(*values):
    return field(default_factory=lambda: list(values))


@dataclass
class ExplicitForceGains:
    """Gains of the shared law (per task axis where a list). Defaults: see the README's
    baselines section for how they were chosen."""

    K_p: List[float] = _vec(100.0, 100.0, 100.0)  # 1/s^2, tangential impedance (times Lambda)
    K_d: List[float] = _vec(40.0, 40.0, 40.0)  # 1/s, damping in every direction (times Lambda)
    K_Pf: float = 0.5  # 1, force P along n
    K_If: float = 5.0  # 1/s, force I along n

    def validate(self, name: str) -> "ExplicitForceGains":
        for key in ("K_p", "K_d"):
            v = np.asarray(getattr(self, key), dtype=float)
            if v.shape != (3,) or not np.all(np.isfinite(v)) or np.any(v < 0):
                raise ValueError(f"{name}.{key} must be 3 finite numbers >= 0, got {getattr(self, key)!r}")
        for key in ("K_Pf", "K_If"):
            v = getattr(self, key)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (np.isfinite(v) and v >= 0):
                raise ValueError(f"{name}.{key} must be a finite number >= 0, got {v!r}")
        return self


class _Terms:
    __slots__ = ("u", "zdot", "tau_star")

    def __init__(self):
        self.u, self.zdot, self.tau_star = np.zeros(3), 0.0, np.zeros(3)


class ExplicitForceController(LeafSystem):
    """Inputs state_measured (6), force_measured (3); output torque_commanded (3); state: z.
    Subclasses define command(tau_star, context) -> (u, integrate)."""

    def __init__(self, gains: ExplicitForceGains, *, scenario, robot, name: str):
        super().__init__()
        self.gains = gains.validate(name)
        self.robot = robot
        plane = scenario.plane.build()
        self._n = plane.normal.copy()
        self._S = np.eye(3) - np.outer(self._n, self._n)
        self._x_d, self._f_d = np.asarray(scenario.x_d, float), np.asarray(scenario.f_d, float)
        self._K_p, self._K_d = np.asarray(gains.K_p, float), np.asarray(gains.K_d, float)
        self.T = np.asarray(scenario.T, dtype=float)
        self._v_max = float(scenario.max_joint_speed)
        # g_hat(q) = G(q) theta_hat_g(0): the GSF's nominal gravity parameters, in the arm's basis
        ad = adaptation(scenario.gsf, robot, plane)
        theta_g = np.asarray(ad.theta_hat0[:ad.num_params - 3], float)
        # the paper's basis (Property 3) on its arm; the model's own (G_paper = G_model B) elsewhere
        self._paper = robot.is_paper_arm and ad.basis_map is not None
        self._theta_g = theta_g if self._paper or ad.basis_map is None else ad.basis_map @ theta_g
        self._state_in = self.DeclareVectorInputPort("state_measured", 6)
        self._force_in = self.DeclareVectorInputPort("force_measured", 3)
        self.DeclareContinuousState(BasicVector([0.0]))
        self._terms = self.DeclareCacheEntry(
            "terms", ValueProducer(allocate=AbstractValue.Make(_Terms()).Clone, calc=self._calc_terms),
            {self.all_input_ports_ticket(), self.xc_ticket()})
        self.DeclareVectorOutputPort("torque_commanded", 3, self._output_u, {self._terms.ticket()})

    def nominal_gravity(self, q) -> np.ndarray:
        """g_hat(q) (the nominal parameters)."""
        if self._paper:
            return arm_model.gravity_regressor(q) @ self._theta_g
        return self.robot.gravity_regressor(q) @ self._theta_g

    def task_force(self, q, qdot, f_m, z):
        """F, tau* and g_hat of the shared law (module docstring), J, M and n . (f_d - f_m)."""
        robot = self.robot
        if self._paper:
            x, J = arm_model.forward_kinematics(q), arm_model.jacobian(q)
        else:
            x, J = robot.position(q), robot.jacobian(q)
        M = robot.mass_matrix(q)
        Lambda = np.linalg.inv(J @ np.linalg.solve(M, J.T))  # (J M^-1 J^T)^-1
        n, g = self._n, self.gains
        force_error = float(n @ (self._f_d - f_m))
        F = (Lambda @ (self._S @ (self._K_p * (self._x_d - x)) - self._K_d * (J @ qdot)) + self._f_d
             + n * (g.K_Pf * force_error + g.K_If * z))
        g_hat = self.nominal_gravity(q)
        return F, J.T @ F + g_hat, g_hat, J, M, force_error

    def command(self, tau_star, g_hat, J, M):
        """(u, integrate): the commanded torque and whether the force integral runs."""
        raise NotImplementedError

    def _calc_terms(self, context, value):
        terms = value.get_mutable_value()
        state = self._state_in.Eval(context)
        q, qdot = state[:3], state[3:]
        if not np.all(np.abs(qdot) < self._v_max):
            raise SimulationStopped(diverged_message(self._v_max, qdot))
        z = context.get_continuous_state_vector().GetAtIndex(0)
        _, tau_star, g_hat, J, M, force_error = self.task_force(q, qdot, self._force_in.Eval(context), z)
        u, integrate = self.command(tau_star, g_hat, J, M)
        terms.u, terms.tau_star, terms.zdot = u, tau_star, force_error if integrate else 0.0

    def _output_u(self, context, output):
        output.SetFromVector(self._terms.Eval(context).u)

    def DoCalcTimeDerivatives(self, context, derivatives):
        derivatives.get_mutable_vector().SetAtIndex(0, self._terms.Eval(context).zdot)
