"""The explicit-force law the baselines share (issue 19's comparison): an impedance on the
plane's tangent directions, damping in every direction, a force PI along the normal.

    F    = Lambda(q) [S K_p (x_d - x) - K_d xdot] + f_d + n n^T [K_Pf (f_d - f_m) + K_If z]
    z    = integral of n^T (f_d - f_m) dt                       (stopped while anti-windup holds)
    tau* = J^T(q) F + g_hat(q)

with S = I - n n^T (n the plane's unit normal), Lambda = (J M^-1 J^T)^-1 from the
controller-side model, f_d and f_m forces of the robot on the surface (F the force the
tool exerts), and g_hat the gravity of the nominal parameters: the GSF's theta_hat(0),
never the true ones. A controller's command() (mixed in: clip, QP, direction scale) maps
tau* to the commanded torque and says when the integral stops.
"""


import numpy as np
from pydrake import math as pdmath
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector_, LeafSystem_, ValueProducer
from pydrake.systems.scalar_conversion import TemplateSystem

from bounded_force import arm_model
from bounded_force.chain_model import chain_model
from bounded_force.errors import SimulationStopped
from bounded_force.systems.explicit_force_law import explicit_force_terms
from bounded_force.systems.gsf_controller import adaptation, diverged_message
from bounded_force.settings import SIGMA_MIN_J, ExplicitForceGains


class _Terms:
    __slots__ = ("u", "zdot", "tau_star")

    def __init__(self):
        self.u, self.zdot, self.tau_star = np.zeros(3), 0.0, np.zeros(3)


class ExplicitForceBase:
    """Inputs state_measured (6), force_measured (3); output torque_commanded (3); state: z
    (continuous), or with gains.sample_period > 0 the discrete [z, u] updated every period
    (z by forward Euler) and u held between samples. A controller mixes in command().

    Scalar types: double (the law compiled with numba on the chain model) and, on the
    paper's arm, AutoDiffXd (the same law in Python on its closed form, M from the model's
    plant in AutoDiffXd; for analyze's linearization)."""

    # why analyze refuses it, where it does (None: AutoDiffXd on the paper's arm)
    double_only = None

    def _setup(self, T, gains: ExplicitForceGains, *, scenario, robot, name: str):
        self._scalar = T
        self._args = (gains, scenario, robot, name)
        self.gains = gains.validate(name)
        self.robot = robot
        plane = scenario.plane.build()
        n = plane.normal.copy()
        self._x_d, self._f_d = np.asarray(scenario.x_d, float), np.asarray(scenario.f_d, float)
        self.T = np.asarray(scenario.T, dtype=float)
        self._v_max = float(scenario.max_joint_speed)
        self._chain = chain_model(robot).packed()
        # g_hat(q) = G(q) theta_hat_g(0): the GSF's nominal gravity parameters, mapped to the
        # model's regressor basis where the GSF uses the paper's (G_paper = G_model B)
        ad = adaptation(scenario.gsf, robot, plane)
        theta_g = np.asarray(ad.theta_hat0[:ad.num_params - 3], float)
        self._theta_paper = theta_g if robot.is_paper_arm and ad.basis_map is not None else None
        self._theta_g = np.ascontiguousarray(theta_g if ad.basis_map is None else ad.basis_map @ theta_g)
        self._law = np.ascontiguousarray(np.vstack([
            self._x_d, self._f_d, n, np.asarray(gains.K_p, float), np.asarray(gains.K_d, float),
            [gains.K_Pf, gains.K_If, self._v_max], self.T]))
        if T is not float:
            if self._theta_paper is None:
                raise ValueError(f"{name} supports AutoDiffXd on the paper's arm only (its closed form); "
                                 f"elsewhere it is double only")
            self._plant_ad = robot.plant.ToAutoDiffXd()
            self._plant_ad_context = self._plant_ad.CreateDefaultContext()
        self._state_in = self.DeclareVectorInputPort("state_measured", 6)
        self._force_in = self.DeclareVectorInputPort("force_measured", 3)
        self._period = float(gains.sample_period)
        if self._period == 0:
            self.DeclareContinuousState(BasicVector_[T]([T(0.0)]))
            state_ticket = self.xc_ticket()
        else:
            self.DeclareDiscreteState(BasicVector_[T]([T(0.0)] * 4))  # [z, u]
            self.DeclarePeriodicDiscreteUpdateEvent(self._period, 0.0, self._discrete_update)
            state_ticket = self.xd_ticket()
        # a moving x_d(t) (scenario.target), read at the context's time into the law's row 0
        path = scenario.target_path()
        self._target = path if path.moving else None
        tickets = {self.all_input_ports_ticket(), state_ticket}
        if self._target is not None:
            tickets.add(self.time_ticket())
        self._terms = self.DeclareCacheEntry(
            "terms", ValueProducer(allocate=AbstractValue.Make(_Terms()).Clone, calc=self._calc_terms), tickets)
        if self._period == 0:
            self.DeclareVectorOutputPort("torque_commanded", 3, self._output_u, {self._terms.ticket()})
        else:  # the held sample: no feedthrough
            self.DeclareVectorOutputPort("torque_commanded", 3, self._output_u_held, {self.xd_ticket()})

    def nominal_gravity(self, q) -> np.ndarray:
        """g_hat(q) (the nominal parameters)."""
        return self.task_force(q, np.zeros(3), self._f_d, 0.0)[2]

    def task_force(self, q, qdot, f_m, z):
        """F, tau* and g_hat of the shared law (module docstring), J, J M^-1, n . (f_d - f_m),
        and whether |tau*| <= T (every joint)."""
        if self._scalar is not float:
            return self._task_force_autodiff(q, qdot, f_m, z)
        q, qdot = np.asarray(q, dtype=float), np.asarray(qdot, dtype=float)
        F, tau_star, g_hat, J, JMinv, force_error, det, inside, slow = explicit_force_terms(
            q, qdot, np.asarray(f_m, dtype=float), float(z), self.robot.mass_matrix(q),
            *self._chain, self._theta_g, self._law)
        if not slow:
            raise SimulationStopped(diverged_message(self._v_max, qdot))
        if -1e-6 < det < 1e-6 and np.linalg.svd(J, compute_uv=False)[-1] < SIGMA_MIN_J:
            raise SimulationStopped(f"singular configuration q = {np.round(q, 6).tolist()} rad: "
                                    f"the smallest singular value of J is below {SIGMA_MIN_J} m")
        return F, tau_star, g_hat, J, JMinv, force_error, inside

    def _task_force_autodiff(self, q, qdot, f_m, z):
        """The same law on AutoDiffXd, the paper's arm: x, J of arm_model.kinematics, G of
        Property 3 (paper basis), M of the model's plant (explicit_force_law's equations)."""
        x, J, *_ = arm_model.kinematics(*q, sin=pdmath.sin, cos=pdmath.cos)
        x, J = np.array(x, dtype=object), np.array(J, dtype=object)
        g_hat = arm_model.gravity_regressor(q, pdmath.sin, pdmath.cos) @ self._theta_paper  # Property 3
        self._plant_ad.SetPositions(self._plant_ad_context, np.asarray(q, dtype=object))
        M = self._plant_ad.CalcMassMatrix(self._plant_ad_context)
        JMinv = J @ pdmath.inv(M)
        Lambda = pdmath.inv(JMinv @ J.T)  # (J M^-1 J^T)^-1
        n, g = self._law[2], self.gains
        force_error = n @ (self._f_d - np.asarray(f_m, dtype=object))
        e = self._x_d - x
        e_t = e - n * (n @ e)  # S (x_d - x)
        K_p, K_d = np.asarray(g.K_p, float), np.asarray(g.K_d, float)
        F = Lambda @ (K_p * e_t - K_d * (J @ np.asarray(qdot, dtype=object))) + self._f_d + n * (
            g.K_Pf * force_error + g.K_If * z)
        tau_star = J.T @ F + g_hat
        inside = all(abs(v.value()) <= t for v, t in zip(tau_star, self.T))
        return F, tau_star, g_hat, J, JMinv, force_error, inside

    def command(self, tau_star, g_hat, JMinv, inside):
        """(u, integrate): the commanded torque and whether the force integral runs, given
        tau*, g_hat, J M^-1 and whether |tau*| <= T."""
        raise NotImplementedError

    def _z(self, context):
        if self._period == 0:
            return context.get_continuous_state_vector().GetAtIndex(0)
        return context.get_discrete_state_vector().GetAtIndex(0)

    def _calc_terms(self, context, value):
        terms = value.get_mutable_value()
        if self._target is not None:
            self._x_d = self._target.position(context.get_time())
            self._law[0] = self._x_d
        state = self._state_in.Eval(context)
        _, tau_star, g_hat, _, JMinv, force_error, inside = self.task_force(
            state[:3], state[3:], self._force_in.Eval(context), self._z(context))
        u, integrate = self.command(tau_star, g_hat, JMinv, inside)
        terms.u, terms.tau_star, terms.zdot = u, tau_star, force_error if integrate else 0.0 * force_error

    def _output_u(self, context, output):
        output.SetFromVector(self._terms.Eval(context).u)

    def _output_u_held(self, context, output):
        output.SetFromVector(context.get_discrete_state_vector().value()[1:])

    def DoCalcTimeDerivatives(self, context, derivatives):
        if self._period == 0:
            derivatives.get_mutable_vector().SetAtIndex(0, self._terms.Eval(context).zdot)

    def _discrete_update(self, context, discrete_state):
        terms = self._terms.Eval(context)
        discrete_state.get_mutable_vector().SetFromVector(
            np.concatenate([[self._z(context) + self._period * terms.zdot], terms.u]))


def explicit_force_template(name: str, command_mixin):
    """A TemplateSystem (double, AutoDiffXd) of the shared law with the controller's
    command() mixed in (osc, qp_dir): Drake's scalar conversion rebuilds it from its args."""
    @TemplateSystem.define(name)
    def Template(T):
        class Impl(command_mixin, ExplicitForceBase, LeafSystem_[T]):
            def _construct(self, gains, *, scenario, robot, name, converter=None):
                LeafSystem_[T].__init__(self, converter)
                self._setup(T, gains, scenario=scenario, robot=robot, name=name)

            def _construct_copy(self, other, converter=None):
                gains, scenario, robot, name = other._args
                Impl._construct(self, gains, scenario=scenario, robot=robot, name=name, converter=converter)
        return Impl
    return Template
