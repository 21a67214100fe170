"""The comparator: the kinematic force/position controller of the paper's Ref. [17].

    x_r = x_d - K_Pf fbar - K_If * integral(fbar dt),  fbar = f_e - f_d     (Eq. 50)
    q_r = IK(x_r)            (closed form, elbow branch q3 < 0, as q(0); on any other arm
                              damped least squares from IK(x_d), and on the pose task the
                              6-D IK of (x_r, R_d): RobotModel.inverse_kinematics)
    tau = K_p (q_r - q) + K_i * integral((q_r - q) dt) - K_d qdot    (joint PID, no gravity
                                                                      compensation:
                                                                      Drake's PidController)
Gains: docs/model.md §6 (K_Pf, K_If given by the paper; the PID gains chosen by this project).
"""

import numpy as np
from pydrake.systems.controllers import PidController
from pydrake.systems.framework import Diagram

from bounded_force import arm_model
from bounded_force.robot_model import RobotModel, load_robot_model
from bounded_force.errors import SimulationStopped
from bounded_force.systems.gsf_controller import diverged_message
from bounded_force.systems.law_system import LawDiagram, LawSystem
from bounded_force.settings import Ref17Gains


class Ref17Reference:
    """Eq. (50) and the IK, as a LawSystem's calc: y = the PID's set point (q_r, 0), the state
    the integral of fbar (3)."""

    def __init__(self, gains: Ref17Gains, *, x_d, f_d, robot: RobotModel, q_branch,
                 max_joint_speed: float = float("inf"), target=None, orientation=None):
        """q_branch: the IK branch (the paper's arm: closed form, elbow q3 < 0; any other
        arm: damped Newton from IK(x_d) on the branch of q_branch)."""
        self._K_Pf, self._K_If = np.asarray(gains.K_Pf, float), np.asarray(gains.K_If, float)
        self._x_d = np.asarray(x_d, dtype=float)
        self._f_d = np.asarray(f_d, dtype=float)
        self._robot, self._n = robot, robot.num_joints
        self._R_d = orientation  # R_d of the pose task, or None
        self._q_branch = robot.inverse_kinematics(self._x_d, q_branch, rotation=orientation)  # x_d must be reachable
        if not max_joint_speed > 0:
            raise ValueError(f"max_joint_speed must be > 0 rad/s, got {max_joint_speed!r}")
        self._v_max = float(max_joint_speed)
        # target: a moving x_d(t) (bounded_force.target.TargetPath), read at the context's time
        self.target = target if target is not None and target.moving else None

    def reference(self, t, state, force, integral):
        """x_r (50) and q_r = IK(x_r)."""
        fbar = force - self._f_d
        x_d = self._x_d if self.target is None else self.target.position(t)
        x_r = x_d - self._K_Pf * fbar - self._K_If * integral  # (50)
        try:
            return x_r, self._robot.inverse_kinematics(x_r, self._q_branch, rotation=self._R_d), fbar
        except ValueError as err:
            raise SimulationStopped(f"Ref. [17] reference at t = {t:.4f} s: {err}") from None

    def calc(self, t, state, force, integral, out) -> None:
        n = self._n
        qdot = state[n:2 * n]
        if not np.all(np.abs(qdot) < self._v_max):
            raise SimulationStopped(diverged_message(self._v_max, qdot.tolist()))
        _, q_r, fbar = self.reference(t, state, force, integral)
        out[:n], out[n:2 * n], out[2 * n:] = q_r, 0.0, fbar


def make_ref17_controller(gains: Ref17Gains | None = None, *, x_d, f_d, robot: RobotModel | None = None,
                          q_branch=arm_model.Q0, max_joint_speed: float = float("inf"), target=None,
                          orientation=None) -> Diagram:
    """The comparator as one system: Eq. (50) and the IK, then Drake's PidController
    with q_r as the desired position and zero desired velocity,
    tau = K_p (q_r - q) + K_i * integral(q_r - q) - K_d qdot (no gravity compensation).
    Ports: "state_measured", "force_measured" in; "torque_commanded", "reference" (x_r, q_r)
    and "integral" out."""
    gains = (gains or Ref17Gains()).validate()
    robot = robot or load_robot_model()
    n = robot.num_joints
    reference = Ref17Reference(gains, x_d=x_d, f_d=f_d, robot=robot, q_branch=q_branch,
                               max_joint_speed=max_joint_speed, target=target, orientation=orientation)
    law = LawSystem(calc=reference.calc, num_joints=n, output_size=2 * n, xc0=np.zeros(3),
                    time_varying=reference.target is not None)

    def reference_output(context):
        x_r, q_r, _ = reference.reference(context.get_time(), law.GetInputPort("state_measured").Eval(context),
                                          law.GetInputPort("force_measured").Eval(context),
                                          law.controller_state(context))
        return np.concatenate([x_r, q_r])
    law.declare_output("reference", 3 + n, reference_output)

    def joint_pid(builder, law, desired_state):
        pid = builder.AddNamedSystem("joint_pid", PidController(
            kp=np.asarray(gains.K_p, float), ki=np.asarray(gains.K_i, float), kd=np.asarray(gains.K_d, float)))
        builder.Connect(desired_state, pid.get_input_port_desired_state())
        builder.ConnectInput("state_measured", pid.get_input_port_estimated_state())
        return pid.get_output_port_control()
    return LawDiagram(law, name="ref17_controller", output_name="torque_commanded", state_name="integral",
                      extra=joint_pid)


def make_ref17(scenario, robot: RobotModel) -> Diagram:
    """The registry's factory: Ref. [17] with the scenario's ref17 gains, the IK on the branch of q(0)."""
    return make_ref17_controller(scenario.ref17, x_d=scenario.x_d, f_d=scenario.f_d, robot=robot,
                                 q_branch=scenario.q0, max_joint_speed=scenario.max_joint_speed,
                                 target=scenario.target_path(), orientation=scenario.target.orientation)
