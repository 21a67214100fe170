"""The comparator: the kinematic force/position controller of the paper's Ref. [17].

    x_r = x_d - K_Pf fbar - K_If * integral(fbar dt),  fbar = f_e - f_d     (Eq. 50)
    q_r = IK(x_r)            (closed form, elbow branch q3 < 0, as q(0))
    tau = K_p (q_r - q) + K_i * integral((q_r - q) dt) - K_d qdot    (joint PID, no gravity
                                                                      compensation)
Gains: SPEC.md 6 (K_Pf, K_If given by the paper; the PID gains chosen by this project).
"""

from dataclasses import dataclass, field
from typing import List

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, LeafSystem, ValueProducer

from bounded_force import arm_model
from bounded_force.errors import SimulationStopped
from bounded_force.systems.gsf_controller import diverged_message


def _vec(*values):
    return field(default_factory=lambda: list(values))


@dataclass
class Ref17Gains:
    K_Pf: List[float] = _vec(1e-3, 1e-3, 1e-3)  # m/N
    K_If: List[float] = _vec(1e-2, 1e-2, 1.2e-2)  # m/(N s)
    K_p: List[float] = _vec(300.0, 2000.0, 280.0)  # N m/rad
    K_i: List[float] = _vec(300.0, 3000.0, 300.0)  # N m/(rad s)
    K_d: List[float] = _vec(30.0, 150.0, 15.0)  # N m s/rad

    def validate(self) -> "Ref17Gains":
        for name in ("K_Pf", "K_If", "K_p", "K_i", "K_d"):
            v = np.asarray(getattr(self, name), dtype=float)
            if v.shape != (3,) or not np.all(np.isfinite(v)):
                raise ValueError(f"ref17.{name} must be 3 finite numbers, got {getattr(self, name)!r}")
            if np.any(v < 0) or (name in ("K_p", "K_d") and np.any(v <= 0)):
                bound = "> 0" if name in ("K_p", "K_d") else ">= 0"
                raise ValueError(f"ref17.{name} must be {bound} in every component, got {v.tolist()}")
        return self


class Ref17Controller(LeafSystem):
    """Inputs "state_measured", "force_measured"; outputs "torque_commanded" and
    "reference" (x_r, q_r). State: integral of fbar (3), integral of q_r - q (3)."""

    def __init__(self, gains: Ref17Gains | None = None, *, x_d, f_d,
                 max_joint_speed: float = float("inf")):
        """max_joint_speed (rad/s): a measured |qdot| above it stops the simulation."""
        super().__init__()
        g = (gains or Ref17Gains()).validate()
        self.gains = g
        self._K_Pf, self._K_If = np.asarray(g.K_Pf, float), np.asarray(g.K_If, float)
        self._K_p, self._K_i, self._K_d = (np.asarray(v, float) for v in (g.K_p, g.K_i, g.K_d))
        self._x_d = np.asarray(x_d, dtype=float)
        self._f_d = np.asarray(f_d, dtype=float)
        arm_model.inverse_kinematics(self._x_d)  # x_d itself must be reachable
        if not max_joint_speed > 0:
            raise ValueError(f"max_joint_speed must be > 0 rad/s, got {max_joint_speed!r}")
        self._v_max = float(max_joint_speed)
        self._state_in = self.DeclareVectorInputPort("state_measured", 6)
        self._force_in = self.DeclareVectorInputPort("force_measured", 3)
        self.DeclareContinuousState(BasicVector(np.zeros(6)))
        self._terms = self.DeclareCacheEntry(
            "ref17_terms", ValueProducer(allocate=AbstractValue.Make(_Terms()).Clone,
                                         calc=self._calc_terms),
            {self.all_input_ports_ticket(), self.xc_ticket()})
        deps = {self._terms.ticket()}
        self.DeclareVectorOutputPort("torque_commanded", 3, self._output_torque, deps)
        self.DeclareVectorOutputPort("reference", 6, self._output_reference, deps)

    def _calc_terms(self, context, value):
        terms = value.get_mutable_value()
        integral = context.get_continuous_state_vector().CopyToVector()
        state = self._state_in.Eval(context)
        q, qdot = state[:3], state[3:]
        if not np.all(np.abs(qdot) < self._v_max):
            raise SimulationStopped(diverged_message(self._v_max, qdot))
        fbar = self._force_in.Eval(context) - self._f_d
        x_r = self._x_d - self._K_Pf * fbar - self._K_If * integral[:3]  # (50)
        try:
            q_r = arm_model.inverse_kinematics(x_r)
        except ValueError as err:
            raise SimulationStopped(f"Ref. [17] reference at t = {context.get_time():.4f} s: {err}") from None
        error = np.angle(np.exp(1j * (q_r - q)))  # q_r - q, wrapped to (-pi, pi]
        terms.tau[:] = self._K_p * error + self._K_i * integral[3:] - self._K_d * qdot  # PID
        terms.reference[:3], terms.reference[3:] = x_r, q_r
        terms.derivatives[:3], terms.derivatives[3:] = fbar, error

    def _output_torque(self, context, output):
        output.SetFromVector(self._terms.Eval(context).tau)

    def _output_reference(self, context, output):
        output.SetFromVector(self._terms.Eval(context).reference)

    def DoCalcTimeDerivatives(self, context, derivatives):
        derivatives.get_mutable_vector().SetFromVector(self._terms.Eval(context).derivatives)


class _Terms:
    __slots__ = ("tau", "reference", "derivatives")

    def __init__(self):
        self.tau, self.reference, self.derivatives = np.zeros(3), np.zeros(6), np.zeros(6)
