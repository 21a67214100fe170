"""The comparator: the kinematic force/position controller of the paper's Ref. [17].

    x_r = x_d - K_Pf fbar - K_If * integral(fbar dt),  fbar = f_e - f_d     (Eq. 50)
    q_r = IK(x_r)            (closed form, elbow branch q3 < 0, as q(0))
    tau = K_p (q_r - q) + K_i * integral((q_r - q) dt) - K_d qdot    (joint PID, no gravity
                                                                      compensation:
                                                                      Drake's PidController)
Gains: docs/model.md §6 (K_Pf, K_If given by the paper; the PID gains chosen by this project).
"""

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.controllers import PidController
from pydrake.systems.framework import BasicVector_, Diagram, DiagramBuilder, LeafSystem_, ValueProducer
from pydrake.systems.scalar_conversion import TemplateSystem

from bounded_force import arm_model
from bounded_force.robot_model import RobotModel, load_robot_model
from bounded_force.errors import SimulationStopped
from bounded_force.systems.gsf_controller import diverged_message
from bounded_force.settings import Ref17Gains


class _Ref17ReferenceBase:
    """Eq. (50) and the IK: inputs "state_measured", "force_measured"; outputs
    "desired_state" (q_r, 0), the PID's set point, and "reference" (x_r, q_r).
    State: the integral of fbar (3). Scalar types double and AutoDiffXd (the paper's arm)."""

    def _setup(self, T, gains: Ref17Gains, *, x_d, f_d, robot: RobotModel, q_branch,
               max_joint_speed: float = float("inf"), target=None):
        """q_branch: the IK branch (the paper's arm: closed form, elbow q3 < 0; any other
        arm: damped Newton from IK(x_d) on the branch of q_branch)."""
        self._T, self._gains, self._q_branch0 = T, gains, np.asarray(q_branch, dtype=float)
        if T is not float and not robot.is_paper_arm:
            raise ValueError("Ref. [17] supports AutoDiffXd on the paper's arm only (closed-form IK)")
        self._ik = (lambda x: robot.inverse_kinematics(x, self._q_branch)) if T is float \
            else arm_model.inverse_kinematics_autodiff
        self._K_Pf, self._K_If = np.asarray(gains.K_Pf, float), np.asarray(gains.K_If, float)
        self._x_d = np.asarray(x_d, dtype=float)
        self._f_d = np.asarray(f_d, dtype=float)
        self._robot = robot
        self._q_branch = robot.inverse_kinematics(self._x_d, q_branch)  # x_d must be reachable
        if not max_joint_speed > 0:
            raise ValueError(f"max_joint_speed must be > 0 rad/s, got {max_joint_speed!r}")
        self._v_max = float(max_joint_speed)
        self._state_in = self.DeclareVectorInputPort("state_measured", 6)
        self._force_in = self.DeclareVectorInputPort("force_measured", 3)
        self.DeclareContinuousState(BasicVector_[T]([T(0.0)] * 3))
        # target: a moving x_d(t) (bounded_force.target.TargetPath), read at the context's time
        self._target = target if target is not None and target.moving else None
        tickets = {self.all_input_ports_ticket(), self.xc_ticket()}
        if self._target is not None:
            tickets.add(self.time_ticket())
        self._terms = self.DeclareCacheEntry(
            "ref17_terms", ValueProducer(allocate=AbstractValue.Make(_Terms(T)).Clone,
                                         calc=self._calc_terms), tickets)
        deps = {self._terms.ticket()}
        self.DeclareVectorOutputPort("desired_state", 6, self._output_desired, deps)
        self.DeclareVectorOutputPort("reference", 6, self._output_reference, deps)

    def _calc_terms(self, context, value):
        terms = value.get_mutable_value()
        integral = context.get_continuous_state_vector().CopyToVector()
        qdot = self._state_in.Eval(context)[3:]
        if not all(-self._v_max < v < self._v_max for v in qdot):
            raise SimulationStopped(diverged_message(self._v_max, [v if isinstance(v, float) else v.value()
                                                                   for v in qdot]))
        fbar = self._force_in.Eval(context) - self._f_d
        x_d = self._x_d if self._target is None else self._target.position(context.get_time())
        x_r = x_d - self._K_Pf * fbar - self._K_If * integral  # (50)
        try:
            q_r = self._ik(x_r)
        except ValueError as err:
            raise SimulationStopped(f"Ref. [17] reference at t = {context.get_time():.4f} s: {err}") from None
        terms.reference[:3], terms.reference[3:] = x_r, q_r
        terms.desired[:3] = q_r
        terms.derivatives[:] = fbar

    def _output_desired(self, context, output):
        output.SetFromVector(self._terms.Eval(context).desired)

    def _output_reference(self, context, output):
        output.SetFromVector(self._terms.Eval(context).reference)

    def DoCalcTimeDerivatives(self, context, derivatives):
        derivatives.get_mutable_vector().SetFromVector(self._terms.Eval(context).derivatives)


class _Terms:
    __slots__ = ("desired", "reference", "derivatives")

    def __init__(self, T=float):
        zeros = (lambda n: np.zeros(n)) if T is float else (lambda n: np.array([T(0.0)] * n, dtype=object))
        self.desired, self.reference, self.derivatives = zeros(6), zeros(6), zeros(3)


@TemplateSystem.define("Ref17Reference_")
def Ref17Reference_(T):
    class Impl(_Ref17ReferenceBase, LeafSystem_[T]):
        def _construct(self, gains: Ref17Gains, *, x_d, f_d, robot: RobotModel, q_branch, target=None,
                       max_joint_speed: float = float("inf"), converter=None):
            LeafSystem_[T].__init__(self, converter)
            self._setup(T, gains, x_d=x_d, f_d=f_d, robot=robot, q_branch=q_branch,
                        max_joint_speed=max_joint_speed, target=target)

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, other._gains, x_d=other._x_d, f_d=other._f_d, robot=other._robot,
                            q_branch=other._q_branch0, max_joint_speed=other._v_max, target=other._target,
                            converter=converter)
    return Impl


Ref17Reference = Ref17Reference_[None]  # double


def make_ref17_controller(gains: Ref17Gains | None = None, *, x_d, f_d, robot: RobotModel | None = None,
                          q_branch=arm_model.Q0, max_joint_speed: float = float("inf"), target=None) -> Diagram:
    """The comparator as one system: Eq. (50) and the IK, then Drake's PidController
    with q_r as the desired position and zero desired velocity,
    tau = K_p (q_r - q) + K_i * integral(q_r - q) - K_d qdot (no gravity compensation).
    Ports: "state_measured", "force_measured" in; "torque_commanded", "reference" out."""
    gains = (gains or Ref17Gains()).validate()
    robot = robot or load_robot_model()
    builder = DiagramBuilder()
    reference = builder.AddNamedSystem("ref17_reference", Ref17Reference(
        gains, x_d=x_d, f_d=f_d, robot=robot, q_branch=q_branch, max_joint_speed=max_joint_speed, target=target))
    pid = builder.AddNamedSystem("joint_pid", PidController(
        kp=np.asarray(gains.K_p, float), ki=np.asarray(gains.K_i, float), kd=np.asarray(gains.K_d, float)))
    builder.Connect(reference.GetOutputPort("desired_state"), pid.get_input_port_desired_state())
    builder.ExportInput(reference.GetInputPort("state_measured"), "state_measured")
    builder.ConnectInput("state_measured", pid.get_input_port_estimated_state())
    builder.ExportInput(reference.GetInputPort("force_measured"), "force_measured")
    builder.ExportOutput(pid.get_output_port_control(), "torque_commanded")
    builder.ExportOutput(reference.GetOutputPort("reference"), "reference")
    diagram = builder.Build()
    diagram.set_name("ref17_controller")
    return diagram


def make_ref17(scenario, robot: RobotModel) -> Diagram:
    """The registry's factory: Ref. [17] with the scenario's ref17 gains, the IK on the branch of q(0)."""
    return make_ref17_controller(scenario.ref17, x_d=scenario.x_d, f_d=scenario.f_d, robot=robot,
                                 q_branch=scenario.q0, max_joint_speed=scenario.max_joint_speed,
                                 target=scenario.target_path())
