"""The explicit-force law the baselines share (issue 19's comparison): an impedance on the
plane's tangent directions, damping in every direction, a force PI along the normal.

    F    = Lambda(q) [S K_p (x_d - x) - K_d xdot] + f_d + n n^T [K_Pf (f_d - f_m) + K_If z]
    z    = integral of n^T (f_d - f_m) dt                       (stopped while anti-windup holds)
    tau* = J^T(q) F + g_hat(q)

On the pose task (target.rpy_deg) J is 6 x n and Lambda 6 x 6, and F has the rows of an
orientation impedance, -K_R e_o - K_W omega (e_o the GSF law's quaternion error, docs/model.md
§3b). On a redundant arm (n > m) tau* adds (I - J^T Lambda J M^-1) M (K_N (q_n - q) - K_Nd qdot):
the posture q_n (q(0)) in the dynamically consistent null space, as robosuite's OSC does.

with S = I - n n^T (n the plane's unit normal), Lambda = (J M^-1 J^T)^-1 from the
controller-side model, f_d and f_m forces of the robot on the surface (F the force the
tool exerts), and g_hat the gravity of the nominal parameters: the GSF's theta_hat(0),
never the true ones. A controller's command (clip, QP, direction scale) maps tau* to the
commanded torque and says when the integral stops. Each is a LawDiagram: one Python call
per evaluation (systems/law_system.py).
"""

import numpy as np

from bounded_force.chain_model import chain_model
from bounded_force.errors import SimulationStopped
from bounded_force.compiled import table
from bounded_force.systems.explicit_force_law import Law, Pose, Scalar, explicit_force_terms
from bounded_force.systems.gsf_controller import adaptation, diverged_message, stop_if_jacobian_singular
from bounded_force.systems.law_system import LawDiagram, LawSystem
from bounded_force.settings import ExplicitForceGains


class ExplicitForceController(LawDiagram):
    """Inputs state_measured (2n), force_measured (3); outputs torque_commanded (n) and z (1);
    state: z (continuous), or with gains.sample_period > 0, z by forward Euler and u held,
    updated every period. A controller overrides command()."""

    def __init__(self, gains: ExplicitForceGains, *, scenario, robot, name: str):
        self.gains = gains.validate(name)
        self.robot = robot
        plane = scenario.plane.build()
        self._x_d, self._f_d = np.asarray(scenario.x_d, float), np.asarray(scenario.f_d, float)
        self.T = np.asarray(scenario.T, dtype=float)
        self._v_max = float(scenario.max_joint_speed)
        self._n = robot.num_joints
        chain = chain_model(robot)
        self._chain = (*chain.packed(), chain.body_inertials)
        # g_hat(q) = G(q) theta_hat_g(0): the GSF's nominal gravity parameters, mapped to the
        # model's regressor basis where the GSF uses the paper's (G_paper = G_model B)
        ad = adaptation(scenario.gsf, robot, plane, scenario.uncertainty)
        theta_g = np.asarray(ad.theta_hat0[:ad.num_gravity], float)
        self._theta_g = np.ascontiguousarray(theta_g if ad.basis_map is None else ad.basis_map @ theta_g)
        g = self.gains
        R_d = scenario.target.orientation
        self._law = (table(Law, 3, x_d=self._x_d, f_d=self._f_d, normal=plane.normal, K_p=g.K_p, K_d=g.K_d),
                     np.zeros((0, 3)) if R_d is None else table(Pose, 3, R_d_x=R_d[0], R_d_y=R_d[1], R_d_z=R_d[2],
                                                                K_R=g.K_R, K_W=g.K_W),  # no rows: the position task
                     table(Scalar, 1, K_Pf=g.K_Pf, K_If=g.K_If, v_max=self._v_max, K_N=g.K_N, K_Nd=g.K_Nd).ravel())
        self._posture = np.ascontiguousarray(scenario.posture, dtype=float)
        # a moving x_d(t) (scenario.target), read at the context's time into the law's x_d
        path = scenario.target_path()
        self._target = path if path.moving else None
        # The compiled law loaded now (numba's cache), not inside the first simulation step.
        explicit_force_terms(np.zeros(2 * self._n), np.zeros(3), 0.0, *self._chain, self._theta_g, *self._law,
                             self._posture, self.T)
        law = LawSystem(calc=self._calc, num_joints=self._n, output_size=self._n, xc0=[0.0],
                        period=float(g.sample_period), time_varying=self._target is not None)
        super().__init__(law, name=f"{name}_controller", output_name="torque_commanded", state_name="z")

    def nominal_gravity(self, q) -> np.ndarray:
        """g_hat(q) (the nominal parameters)."""
        state = np.concatenate([q, np.zeros(self._n)])
        return self.task_force(state, self._f_d, 0.0)[2]

    def task_force(self, state, f_m, z):
        """F, tau* and g_hat of the shared law (module docstring), J M^-1, n . (f_d - f_m),
        and whether |tau*| <= T (every joint)."""
        state = np.ascontiguousarray(state, dtype=float)
        q = state[:self._n]
        F, tau_star, g_hat, JMinv, force_error, near_singular, inside, slow = explicit_force_terms(
            state, np.ascontiguousarray(f_m, dtype=float), float(z), *self._chain, self._theta_g, *self._law,
            self._posture, self.T)
        if not slow:
            raise SimulationStopped(diverged_message(self._v_max, state[self._n:].tolist()))
        if near_singular:
            stop_if_jacobian_singular(self.robot, q)
        return F, tau_star, g_hat, JMinv, force_error, inside

    def command(self, tau_star, g_hat, JMinv, inside):
        """(u, integrate): the commanded torque and whether the force integral runs, given
        tau*, g_hat, J M^-1 and whether |tau*| <= T."""
        raise NotImplementedError

    def _calc(self, t, state, force, xc, out) -> None:
        if self._target is not None:
            self._law[0][Law.x_d] = self._target.position(t)
        _, tau_star, g_hat, JMinv, force_error, inside = self.task_force(state, force, xc[0])
        u, integrate = self.command(tau_star, g_hat, JMinv, inside)
        out[:self._n] = u
        out[self._n] = force_error if integrate else 0.0
