"""The drive's joint friction as the plant's applied generalized force: -tau_f(qdot)
(bounded_force/joint_friction.py). On the continuous plant a SymbolicVectorSystem, so Drake
evaluates it without a Python call and converts it to AutoDiffXd for linearization. On a
discrete plant, which reads the force once a step, a stateless LeafSystem: it adds no state
to the diagram, so a diagram otherwise discrete takes no integrator step at all."""

from __future__ import annotations

import numpy as np
from pydrake.symbolic import MakeVectorVariable, exp, tanh
from pydrake.systems.framework import LeafSystem
from pydrake.systems.primitives import SymbolicVectorSystem


class SteppedJointFriction(LeafSystem):
    """Input "state" (q, qdot: 2n); output "friction" (n): -tau_f(qdot), for a discrete plant."""

    def __init__(self, law, num_joints: int):
        super().__init__()
        self._law, self._n = law, num_joints
        self._state = self.DeclareVectorInputPort("state", 2 * num_joints)
        self.DeclareVectorOutputPort("friction", num_joints, self._calc)

    def _calc(self, context, output):
        qdot = self._state.Eval(context)[self._n:]
        output.SetFromVector(-self._law.torques(qdot))


def make_joint_friction(law, num_joints: int, time_step: float = 0.0):
    """Input: the plant's state (q, then qdot: 2n); output: the joints' friction torque, n.
    time_step > 0: the plant is discrete (SteppedJointFriction)."""
    if time_step > 0:
        return SteppedJointFriction(law, num_joints)
    x = MakeVectorVariable(2 * num_joints, "x")
    tau_f = law.torque(x[num_joints:], exp=exp, tanh=tanh)
    # One constant state: Drake's SymbolicVectorSystem asks for dynamics in a continuous
    # diagram even without state (symbolic_vector_system.cc, DoCalcTimeDerivatives); a discrete
    # one fails in a diagram with any continuous state (its DoCalcTimeDerivatives).
    z = MakeVectorVariable(1, "z")
    return SymbolicVectorSystem(state=z, dynamics=[0.0 * z[0]], input=x, output=np.array([-t for t in tau_f]))
