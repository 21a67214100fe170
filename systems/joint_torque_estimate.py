"""The external force as a Panda estimates it from its joint-torque sensors (FCI's tau_ext_hat,
then O_F_ext_hat_K), sampled every period and held:

    tau_J   = tau_applied - tau_f(qdot) - d qdot - I_r qddot + sigma_tau n_k
              (the link side of each drive: after its friction, the URDF's damping and its rotor
              inertia; n_k ~ N(0, I) per joint)
    tau_ext = tau_J - (M_l(q) qddot + C(q, qdot) qdot + g(q))      (the robot's model: robot_urdf,
              M_l its link-side inertia, M less the drives' I_r; held still,
              g = tau_J + J^T F for the surface's push F, so tau_ext = J^T (-F): what the robot
              exerts on its surroundings, libfranka's sign, as franka_ros's force example uses it)
    [m; f_e] = (J(q)^T)^+ tau_ext                   (J the tool point's 6 x n spatial Jacobian, world
                                                      frame: the wrench at the tool point, as FCI's
                                                      O_F_ext_hat_K at its K frame; f_e the robot's
                                                      force on the surface, wherever it acts)
    f_e      = (J_v(q)^T)^+ tau_ext                  (n < 6: an arm that cannot tell a force from a
                                                      moment; the force at the tool point)

qddot is the plant's own (decided: an observer of unlimited bandwidth; a robot's momentum
observer filters it, and a quasi-static estimate without M qddot was 0.6 N off the Panda's
true force at rest under the GSF law, whose null space still moves at 0.06 rad/s). With an exact
model the estimate is the true force; what the model does not know (a plant_model payload,
scaled links, another URDF) shows up in it, with the sensors' noise. The noise of sample k is
measurement_noise.GaussianDraws' (seed, stream 3). The outputs are state: no feedthrough,
no algebraic loop through the accelerations.
"""

from __future__ import annotations

import numpy as np
from pydrake.multibody.tree import JacobianWrtVariable
from pydrake.systems.framework import BasicVector, LeafSystem

from bounded_force.systems.measurement_noise import GaussianDraws

class JointTorqueForceEstimate(LeafSystem):
    def __init__(self, robot, *, period: float, sigma_tau: float, seed: int, reflected_inertia, damping):
        """robot: the controller's RobotModel (its plant, tool frame); reflected_inertia (kg m^2)
        and damping (N m s/rad): the plant's drives', per joint, which the link-side sensor does
        not see."""
        super().__init__()
        if not period > 0:
            raise ValueError(f"the joint-torque estimate's period must be > 0 s, got {period!r}")
        self._robot, n = robot, robot.num_joints
        self._n, self._period, self._sigma = n, float(period), float(sigma_tau)
        self._draws = GaussianDraws(seed, stream=3, size=n)
        self._I_r, self._d = np.asarray(reflected_inertia, float), np.asarray(damping, float)
        self._state = self.DeclareVectorInputPort("state", 2 * n)
        self._applied = self.DeclareVectorInputPort("torque_applied", n)
        self._friction = self.DeclareVectorInputPort("friction_torque", n)  # what the plant applies: -tau_f
        self._accel = self.DeclareVectorInputPort("acceleration", n)
        self._held = self.DeclareDiscreteState(BasicVector(np.zeros(3 + n)))  # [f_e; tau_ext]
        self.DeclarePeriodicDiscreteUpdateEvent(self._period, 0.0, self._sample)
        self.DeclareVectorOutputPort("force_measured", 3, self._force, {self.xd_ticket()})
        self.DeclareVectorOutputPort("tau_ext", n, self._tau_ext, {self.xd_ticket()})

    def estimate(self, q, qdot, qddot, tau_J) -> tuple[np.ndarray, np.ndarray]:
        """(f_e, tau_ext) of the module's equations for a link-side joint torque tau_J."""
        plant, context, tool = self._robot.plant, self._robot.context, self._robot.tool_frame
        plant.SetPositions(context, q)
        plant.SetVelocities(context, qdot)
        M_link = plant.CalcMassMatrix(context) - np.diag(self._robot.reflected_inertia)  # Drake's M holds I_r
        model = M_link @ qddot + plant.CalcBiasTerm(context) - plant.CalcGravityGeneralizedForces(context)
        tau_ext = tau_J - model
        if self._n >= 6:  # the wrench [m; f] at the tool point, FCI's O_F_ext_hat_K: its force part
            J = plant.CalcJacobianSpatialVelocity(context, JacobianWrtVariable.kV, tool, np.zeros(3),
                                                  plant.world_frame(), plant.world_frame())
            return (np.linalg.pinv(J.T) @ tau_ext)[3:], tau_ext
        J = plant.CalcJacobianTranslationalVelocity(context, JacobianWrtVariable.kV, tool, np.zeros(3),
                                                    plant.world_frame(), plant.world_frame())
        return np.linalg.pinv(J.T) @ tau_ext, tau_ext

    def _sample(self, context, discrete_state):
        n = self._n
        noise = self._sigma * self._draws.at(int(round(context.get_time() / self._period)))
        x, qddot = self._state.Eval(context), self._accel.Eval(context)
        tau_J = (self._applied.Eval(context) + self._friction.Eval(context) - self._d * x[n:]
                 - self._I_r * qddot + noise)
        f_e, tau_ext = self.estimate(x[:n], x[n:], qddot, tau_J)
        discrete_state.get_mutable_vector(self._held).SetFromVector(np.concatenate([f_e, tau_ext]))

    def _force(self, context, output):
        output.SetFromVector(context.get_discrete_state(self._held).value()[:3])

    def _tau_ext(self, context, output):
        output.SetFromVector(context.get_discrete_state(self._held).value()[3:])
