"""The paper's adaptive force/position controller with bounded inputs, Eqs. (7)-(9).

    u_x      = -s_P(K_P xbar) - s_F(K_F fbar) - s_D(K_D xdot) + Y_x theta_hat     (7)
    phi_dot  = -Gamma Y_x^T [xdot + eps (s_P(K_P xbar) + s_F(K_F fbar))]         (8)
    theta_hat = s_a(phi)                                                           (9)
    u        = J^T(q) u_x                                                 (Assumption 3)

with the GSFs of Eqs. (42)-(48) and the regressor Y_x = [J^-T G(q), F_e] of Eq. (49).
"""


from dataclasses import dataclass, field
from typing import List

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, LeafSystem, ValueProducer

from bounded_force import arm_model
from bounded_force.systems.gsf import (
    check_bounds,
    hard_saturation,
    linear_tanh_saturation,
    linear_tanh_saturation_inverse,
)

NUM_PARAMS = 7  # r = p + m = 4 gravity + 3 stiffness parameters


def _vec(*values):
    return field(default_factory=lambda: list(values))


@dataclass
class GsfParams:
    """Gains and bounds of Eqs. (7)-(9); defaults are Table 1 as SPEC.md 3 reads it.

    Each list is per task axis (3) or per parameter (7). L_* are the linear-zone
    bounds of sigma_s (Eq. 43): 0.9 M for P, F and a, 0.7 M for e. A bound M of 0
    switches that component off.
    """

    K_P: List[float] = _vec(650.0, 700.0, 40.0)  # N/m
    K_F: List[float] = _vec(3500.0, 800.0, 1560.0)  # 1
    K_D: List[float] = _vec(1000.0, 150.0, 92.0)  # N s/m
    M_P: List[float] = _vec(15.0, 10.2, 25.0)  # N
    L_P: List[float] = _vec(13.5, 9.18, 22.5)
    M_F: List[float] = _vec(5.0, 8.0, 20.0)  # N
    L_F: List[float] = _vec(4.5, 7.2, 18.0)
    M_D: List[float] = _vec(3.0, 5.0, 30.0)  # N, hard saturation (Eq. 47)
    M_a: List[float] = _vec(58.0, 1.0, 3.0, 1.0, 0.0, 2400.0, 2400.0)
    L_a: List[float] = _vec(52.2, 0.9, 2.7, 0.9, 0.0, 2160.0, 2160.0)
    M_e: List[float] = _vec(0.0, 0.005, 0.005)  # m
    L_e: List[float] = _vec(0.0, 0.0035, 0.0035)
    Gamma: List[float] = _vec(25.0, 3.5, 24.5, 6.0, 1.0, 5.4e7, 5.2e7)
    epsilon: float = 5.8e-11
    theta_hat0: List[float] = _vec(51.0, 0.1, 1.2, 0.4, 0.0, 1500.0, 2200.0)
    u_M: float = 96.6666  # Table 1; used by the tuning check of Eqs. (38)-(39) only
    # 0: the paper's continuous controller. > 0: discrete, u held and phi integrated
    # (forward Euler) once per period, as a deployment would run it.
    sample_period: float = 0.0

    def validate(self) -> "GsfParams":
        """Raises ValueError naming the first field out of range."""
        for name, n in (("K_P", 3), ("K_F", 3), ("K_D", 3), ("M_P", 3), ("L_P", 3),
                        ("M_F", 3), ("L_F", 3), ("M_D", 3), ("M_e", 3), ("L_e", 3),
                        ("M_a", NUM_PARAMS), ("L_a", NUM_PARAMS), ("Gamma", NUM_PARAMS),
                        ("theta_hat0", NUM_PARAMS)):
            value = np.asarray(getattr(self, name), dtype=float)
            if value.shape != (n,):
                raise ValueError(f"gsf.{name} must have {n} components, got {value.size}")
            if not np.all(np.isfinite(value)):
                raise ValueError(f"gsf.{name} must be finite, got {value.tolist()}")
        for name in ("K_P", "K_F", "K_D", "M_P", "M_F", "M_D", "Gamma"):
            value = np.asarray(getattr(self, name))
            if np.any(value <= 0):
                raise ValueError(f"gsf.{name} must be > 0 in every component, got {value.tolist()}")
        check_bounds(self.L_P, self.M_P, name="gsf.L_P/M_P")
        check_bounds(self.L_F, self.M_F, name="gsf.L_F/M_F")
        check_bounds(self.L_a, self.M_a, name="gsf.L_a/M_a")
        check_bounds(self.L_e, self.M_e, name="gsf.L_e/M_e")
        if not (np.isfinite(self.epsilon) and self.epsilon > 0):
            raise ValueError(f"gsf.epsilon must be > 0, got {self.epsilon!r}")
        if not (np.isfinite(self.sample_period) and self.sample_period >= 0):
            raise ValueError(f"gsf.sample_period must be >= 0 s (0 = continuous), got {self.sample_period!r}")
        linear_tanh_saturation_inverse(self.theta_hat0, self.L_a, self.M_a, name="gsf.theta_hat0")
        return self

    def phi0(self) -> np.ndarray:
        """phi(0) = s_a^{-1}(theta_hat(0)) (SPEC.md 3)."""
        return linear_tanh_saturation_inverse(self.theta_hat0, self.L_a, self.M_a, name="gsf.theta_hat0")


def true_parameters(plane: arm_model.Plane, theta_g=arm_model.THETA_G) -> np.ndarray:
    """theta = (theta_g, theta_e) of Eq. (32): theta_e = K_e's diagonal (0, 1000, 1732.05)."""
    return np.concatenate([theta_g, plane.stiffness_components])


class _Terms:
    """Every quantity of one evaluation, computed once per context (a cache entry)."""

    __slots__ = ("u", "phidot", "diagnostics")

    def __init__(self):
        self.u = np.zeros(3)
        self.phidot = np.zeros(NUM_PARAMS)
        self.diagnostics = np.zeros(12)


class GsfAdaptiveController(LeafSystem):
    """Inputs "state_measured" (q, qdot) and "force_measured" (f_e); outputs
    "torque_commanded" (u, before the actuators' Eq. 2), "theta_hat" (7) and
    "diagnostics" (x, xbar, fbar, xdot: 12)."""

    def __init__(self, params: GsfParams | None = None, *, x_d, f_d,
                 plane: arm_model.Plane | None = None):
        super().__init__()
        self.params = p = (params or GsfParams()).validate()
        self._x_d = _three(x_d, "x_d")
        self._f_d = _three(f_d, "f_d")
        self._plane = plane or arm_model.Plane()
        self._K_P, self._K_F, self._K_D = (np.asarray(v, float) for v in (p.K_P, p.K_F, p.K_D))
        self._L_P, self._M_P = np.asarray(p.L_P, float), np.asarray(p.M_P, float)
        self._L_F, self._M_F = np.asarray(p.L_F, float), np.asarray(p.M_F, float)
        self._M_D = np.asarray(p.M_D, float)
        self._L_a, self._M_a = np.asarray(p.L_a, float), np.asarray(p.M_a, float)
        self._L_e, self._M_e = np.asarray(p.L_e, float), np.asarray(p.M_e, float)
        self._Gamma = np.asarray(p.Gamma, float)
        self._Y = np.zeros((3, NUM_PARAMS))

        self._state_in = self.DeclareVectorInputPort("state_measured", 6)
        self._force_in = self.DeclareVectorInputPort("force_measured", 3)
        phi0 = p.phi0()
        self._period = p.sample_period
        if self._period == 0:
            self.DeclareContinuousState(BasicVector(phi0))
            state_ticket = self.xc_ticket()
        else:
            self._xd_index = self.DeclareDiscreteState(np.concatenate([phi0, np.zeros(3)]))
            self.DeclarePeriodicDiscreteUpdateEvent(self._period, 0.0, self._discrete_update)
            state_ticket = self.xd_ticket()
        self._terms = self.DeclareCacheEntry(
            "gsf_terms", ValueProducer(allocate=AbstractValue.Make(_Terms()).Clone,
                                       calc=self._calc_terms),
            {self.all_input_ports_ticket(), state_ticket})
        if self._period == 0:
            self.DeclareVectorOutputPort("torque_commanded", 3, self._output_u,
                                         {self._terms.ticket()})
        else:  # the held sample: no feedthrough
            self.DeclareVectorOutputPort("torque_commanded", 3, self._output_u_held,
                                         {self.xd_ticket()})
        self.DeclareVectorOutputPort("theta_hat", NUM_PARAMS, self._output_theta_hat,
                                     {state_ticket})
        self.DeclareVectorOutputPort("diagnostics", 12, self._output_diagnostics,
                                     {self._terms.ticket()})

    # -- the controller ------------------------------------------------------------
    def _phi(self, context):
        if self._period == 0:
            return context.get_continuous_state_vector().CopyToVector()
        return context.get_discrete_state(self._xd_index).value()[:NUM_PARAMS]

    def compute(self, q, qdot, f_e, phi, terms: _Terms | None = None) -> _Terms:
        """Eqs. (7)-(9) and (49) for one sample; usable without a context."""
        terms = terms or _Terms()
        x, J, Gx = arm_model.task_terms(q)
        xdot = J @ qdot
        xbar = x - self._x_d
        fbar = f_e - self._f_d
        # (49): Y_x = [G_x, F_e], F_e = diag(0, -sigma_e2(x_pe3), sigma_e3(x_pe3)) inside.
        Y = self._Y
        Y[:, :4] = Gx
        x_pe3 = self._plane.normal @ (x - self._plane.origin)  # (40)
        if x_pe3 < 0:
            se = linear_tanh_saturation(x_pe3, self._L_e, self._M_e)
            Y[0, 4], Y[1, 5], Y[2, 6] = 0.0, -se[1], se[2]
        else:
            Y[0, 4] = Y[1, 5] = Y[2, 6] = 0.0
        theta_hat = linear_tanh_saturation(phi, self._L_a, self._M_a)  # (9), (48)
        s_P = linear_tanh_saturation(self._K_P * xbar, self._L_P, self._M_P)  # (45)
        s_F = linear_tanh_saturation(self._K_F * fbar, self._L_F, self._M_F)  # (46)
        s_D = hard_saturation(self._K_D * xdot, self._M_D)  # (47)
        u_x = -s_P - s_F - s_D + Y @ theta_hat  # (7)
        terms.u[:] = J.T @ u_x  # u = J^T u_x
        terms.phidot[:] = -self._Gamma * (Y.T @ (xdot + self.params.epsilon * (s_P + s_F)))  # (8)
        d = terms.diagnostics
        d[0:3], d[3:6], d[6:9], d[9:12] = x, xbar, fbar, xdot
        return terms

    def _calc_terms(self, context, value):
        state = self._state_in.Eval(context)
        self.compute(state[:3], state[3:], self._force_in.Eval(context), self._phi(context),
                     value.get_mutable_value())

    # -- ports and state -----------------------------------------------------------
    def _output_u(self, context, output):
        output.SetFromVector(self._terms.Eval(context).u)

    def _output_u_held(self, context, output):
        output.SetFromVector(context.get_discrete_state(self._xd_index).value()[NUM_PARAMS:])

    def _output_theta_hat(self, context, output):
        output.SetFromVector(linear_tanh_saturation(self._phi(context), self._L_a, self._M_a))

    def _output_diagnostics(self, context, output):
        output.SetFromVector(self._terms.Eval(context).diagnostics)

    def DoCalcTimeDerivatives(self, context, derivatives):
        if self._period > 0:
            return
        derivatives.get_mutable_vector().SetFromVector(self._terms.Eval(context).phidot)

    def _discrete_update(self, context, discrete_state):
        terms = self._terms.Eval(context)
        phi = self._phi(context)
        value = discrete_state.get_mutable_vector(self._xd_index)
        value.SetFromVector(np.concatenate([phi + self._period * terms.phidot, terms.u]))

    def set_initial_phi(self, context, phi0) -> None:
        if self._period == 0:
            context.SetContinuousState(phi0)
        else:
            context.SetDiscreteState(self._xd_index, np.concatenate([phi0, np.zeros(3)]))


def _three(v, name):
    v = np.asarray(v, dtype=float)
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise ValueError(f"{name} must be 3 finite numbers, got {v.tolist()}")
    return v
