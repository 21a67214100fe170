"""The paper's adaptive force/position controller with bounded inputs, Eqs. (7)-(9).

    u_x      = -s_P(K_P xbar) - s_F(K_F fbar) - s_D(K_D xdot) + Y_x theta_hat     (7)
    phi_dot  = -Gamma Y_x^T [xdot + eps (s_P(K_P xbar) + s_F(K_F fbar))]         (8)
    theta_hat = s_a(phi)                                                           (9)
    u        = J^T(q) u_x                                                 (Assumption 3)

with the GSFs of Eqs. (42)-(48) and the regressor Y_x = [J^-T G(q), F_e] of Eq. (49).
The arm is a RobotModel (from its URDF): x(q), J(q) and the gravity regressor G(q) come
from it. Two paths, tested equal to 1e-10: on the paper's arm the closed-form scalar
kernel (which also takes AutoDiffXd); on any other arm the generic path, the same law
compiled with numba on the arm's product-of-exponentials closed form (chain_model,
checked against the plant). compute_generic, on the plant's own kinematics, is the
reference both are tested against.
"""

from dataclasses import dataclass
from math import cos, sin

import numpy as np
import pydrake.math as pdmath
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector_, ContinuousStateIndex, LeafSystem_, ValueProducer
from pydrake.systems.scalar_conversion import TemplateSystem

from bounded_force import arm_model
from bounded_force.errors import SimulationStopped
from bounded_force.robot_model import RobotModel, load_robot_model
from bounded_force.gsf import (
    hard_saturation,
    linear_tanh_saturation,
    linear_tanh_saturation_inverse,
    linear_tanh_saturation_scalar as _sigma_s,
)
from bounded_force.settings import (LINEAR_ZONE, NUM_PARAMS, NUM_STIFFNESS, SIGMA_MIN_J, URDF_BOUND_FACTOR,
                                    URDF_BOUND_FLOOR, URDF_GAMMA, GsfParams)



def true_parameters(plane: arm_model.Plane, theta_g=arm_model.THETA_G) -> np.ndarray:
    """theta = (theta_g, theta_e) of Eq. (32): theta_e = K_e's diagonal (0, 1000, 1732.05)."""
    return np.concatenate([theta_g, plane.stiffness_components])


@dataclass
class Adaptation:
    """The adaptive part for one arm: its gravity regressor's basis, the true parameters
    (the URDF's nominal gravity and the plane's stiffness) and the vectors of Eqs. (8)-(9)."""

    mode: str  # paper | urdf | given
    names: list
    theta_true: np.ndarray
    theta_hat0: np.ndarray
    M_a: np.ndarray
    L_a: np.ndarray
    Gamma: np.ndarray
    basis_map: np.ndarray | None  # paper: G_paper(q) = G_model(q) @ basis_map

    @property
    def num_params(self) -> int:
        return len(self.M_a)

    def phi0(self) -> np.ndarray:
        """phi(0) = s_a^{-1}(theta_hat(0)) (docs/model.md §3)."""
        return linear_tanh_saturation_inverse(self.theta_hat0, self.L_a, self.M_a, name="gsf.theta_hat0")


def paper_basis_map(robot: RobotModel) -> np.ndarray:
    """B with arm_model.gravity_regressor(q) = robot.gravity_regressor(q) @ B (paper's arm)."""
    rng = np.random.default_rng(4)
    Q = rng.uniform(-np.pi, np.pi, (20, 3))
    G_model = np.vstack([robot.gravity_regressor(q) for q in Q])
    G_paper = np.vstack([arm_model.gravity_regressor(q) for q in Q])
    B, *_ = np.linalg.lstsq(G_model, G_paper, rcond=None)
    B[np.abs(B) < 1e-12] = 0.0
    if G_model.shape[1] != 4 or not np.allclose(G_model @ B, G_paper, atol=1e-9):
        raise ValueError("gsf.gravity_parameters: paper: the arm's gravity is not G(q) theta_g of docs/model.md §1")
    return B


def adaptation(params: GsfParams, robot: RobotModel, plane: arm_model.Plane) -> Adaptation:
    """Resolves gsf.gravity_parameters for `robot` (see GsfParams)."""
    p = params
    mode = p.gravity_parameters
    if mode == "auto":
        mode = "paper" if robot.is_paper_arm else "urdf"
    stiffness = plane.stiffness_components
    if mode == "paper":
        if not robot.is_paper_arm:
            raise ValueError(f"gsf.gravity_parameters: paper needs the paper's arm, not {robot.urdf_path.name}; "
                             f"use urdf or given")
        return Adaptation("paper", [f"theta_{i}" for i in range(1, 5)] + ["k_e1", "k_e2", "k_e3"],
                          true_parameters(plane), np.asarray(p.theta_hat0, float), np.asarray(p.M_a, float),
                          p.lin("a"), np.asarray(p.Gamma, float), paper_basis_map(robot))
    basis = robot.gravity_basis
    r = len(basis.theta)
    names = list(basis.names) + ["k_e1", "k_e2", "k_e3"]
    theta_true = np.concatenate([basis.theta, stiffness])
    if mode == "given":
        if len(p.M_a) != r + NUM_STIFFNESS:
            raise ValueError(f"gsf.M_a, L_a, Gamma, theta_hat0: {robot.urdf_path.name} has {r} gravity "
                             f"parameters ({', '.join(basis.names)}), so {r + NUM_STIFFNESS} components each")
        return Adaptation("given", names, theta_true, np.asarray(p.theta_hat0, float),
                          np.asarray(p.M_a, float), p.lin("a"), np.asarray(p.Gamma, float), None)
    nominal = basis.theta
    M_g = URDF_BOUND_FACTOR * np.abs(nominal) + URDF_BOUND_FLOOR * float(np.abs(nominal).max())
    tail = slice(len(p.M_a) - NUM_STIFFNESS, None)
    M_a = np.concatenate([M_g, np.asarray(p.M_a, float)[tail]])
    L_a = np.concatenate([LINEAR_ZONE["a"] * M_g, p.lin("a")[tail]])
    theta_hat0 = np.concatenate([nominal, np.asarray(p.theta_hat0, float)[tail]])
    Gamma = np.concatenate([np.full(r, URDF_GAMMA), np.asarray(p.Gamma, float)[tail]])
    return Adaptation("urdf", names, theta_true, theta_hat0, M_a, L_a, Gamma, None)


class _Terms:
    """Every quantity of one evaluation, computed once per context (a cache entry):
    u (3) and phidot (r), as tuples of floats."""

    __slots__ = ("u", "phidot")

    def __init__(self, num_params: int = NUM_PARAMS):
        self.u = (0.0,) * 3
        self.phidot = (0.0,) * num_params


_NO_FORCE = np.zeros(3)  # the force input, unread when the controller computes the ideal f_e


def _ad_sigma(s, L, M, W):
    """sigma_s of one AutoDiffXd: the scalar kernel's, with pydrake's tanh."""
    return _sigma_s(s, L, M, W, pdmath.tanh)


class _GsfAdaptiveControllerBase:
    """Inputs "state_measured" (q, qdot) and "force_measured" (f_e); outputs
    "torque_commanded" (u, before the actuators' Eq. 2) and "theta_hat" (r). Scalar types
    double (the fast path) and AutoDiffXd (for linearization: the paper's arm only)."""

    def _setup(self, T, params: GsfParams | None = None, *, x_d, f_d, robot: RobotModel | None = None,
               plane: arm_model.Plane | None = None, max_joint_speed: float = float("inf"),
               ideal_force_stiffness: float | None = None, generic: bool = False, target=None):
        """target: a moving x_d(t) (bounded_force.target.TargetPath), read at the context's
        time (None or fixed: x_d). generic: the compiled generic path even on the paper's arm (benchmarks, tests).
        robot: the arm (default: the paper's, from its URDF). max_joint_speed (rad/s): a
        measured |qdot| above it stops the simulation with an error (a diverging run).
        ideal_force_stiffness (N/m): in a noise-free run (double), compute the ideal
        sensor's f_e = k delta (-n) from the kernel's own x(q) instead of evaluating the
        force input (it equals the sensor's output; one Python call fewer per evaluation)."""
        self._T = T
        self._k_ideal = None if ideal_force_stiffness is None else float(ideal_force_stiffness)
        if T is float:
            self._sin, self._cos, self._sigma = sin, cos, _sigma_s
            self._values = tuple
            self._out = lambda values: values  # noqa: E731
        else:
            self._sin, self._cos, self._sigma = pdmath.sin, pdmath.cos, _ad_sigma
            self._values = lambda values: tuple(v.value() for v in values)  # noqa: E731
            self._out = lambda values: np.array(values, dtype=object)  # noqa: E731
        self.params = p = (params or GsfParams()).validate()
        self.robot = robot or load_robot_model()
        self._x_d = _three(x_d, "x_d")
        self._f_d = _three(f_d, "f_d")
        self._plane = plane or arm_model.Plane()
        self.adaptation = ad = adaptation(p, self.robot, self._plane)
        self._generic = bool(generic)
        self.fast_path = self.robot.is_paper_arm and ad.mode == "paper" and not generic
        if T is not float and not self.fast_path:
            raise ValueError("the GSF controller supports AutoDiffXd on the paper's arm only (its closed-form "
                             "kernel); the generic path is double only")
        n = self._n = ad.num_params
        self._K_P, self._K_F, self._K_D = (np.asarray(v, float) for v in (p.K_P, p.K_F, p.K_D))
        self._L_P, self._M_P = p.lin("P"), np.asarray(p.M_P, float)
        self._L_F, self._M_F = p.lin("F"), np.asarray(p.M_F, float)
        self._M_D = np.asarray(p.M_D, float)
        self._L_a, self._M_a = ad.L_a, ad.M_a
        self._L_e, self._M_e = p.lin("e"), np.asarray(p.M_e, float)
        self._Gamma = ad.Gamma
        self._Y = np.zeros((3, n))
        # Plain floats for the scalar kernel: (k, L, M, M - L) per axis, (L, M, M - L) per GSF.
        fl = lambda v: [float(e) for e in v]  # noqa: E731
        self._p = [(k, l, m, m - l) for k, l, m in zip(fl(p.K_P), fl(self._L_P), fl(p.M_P))]
        self._f = [(k, l, m, m - l) for k, l, m in zip(fl(p.K_F), fl(self._L_F), fl(p.M_F))]
        self._d = list(zip(fl(p.K_D), fl(p.M_D)))
        self._a = [(l, m, m - l) for l, m in zip(fl(ad.L_a), fl(ad.M_a))]
        self._e = [(l, m, m - l) for l, m in zip(fl(self._L_e), fl(p.M_e))]
        self._gamma, self._eps = fl(ad.Gamma), float(p.epsilon)
        self._xd, self._fd = fl(self._x_d), fl(self._f_d)
        self._n_vec, self._o = fl(self._plane.normal), fl(self._plane.origin)
        if not max_joint_speed > 0:
            raise ValueError(f"max_joint_speed must be > 0 rad/s, got {max_joint_speed!r}")
        self._v_max = float(max_joint_speed)

        self._state_in = self.DeclareVectorInputPort("state_measured", 6)
        self._force_in = self.DeclareVectorInputPort("force_measured", 3)
        phi0 = ad.phi0()
        self._period = p.sample_period
        if self._period == 0:
            self.DeclareContinuousState(BasicVector_[T]([T(v) for v in phi0]))
            state_ticket = self.xc_ticket()
        else:
            self._xd_index = self.DeclareDiscreteState(BasicVector_[T]([T(v) for v in np.concatenate([phi0, np.zeros(3)])]))
            self.DeclarePeriodicDiscreteUpdateEvent(self._period, 0.0, self._discrete_update)
            state_ticket = self.xd_ticket()
        self._target = target if target is not None and target.moving else None
        tickets = {self.all_input_ports_ticket(), state_ticket}
        if self._target is not None:
            tickets.add(self.time_ticket())
        self._terms = self.DeclareCacheEntry(
            "gsf_terms", ValueProducer(allocate=AbstractValue.Make(_Terms(n)).Clone,
                                       calc=self._calc_terms), tickets)
        if self._period == 0:
            self.DeclareVectorOutputPort("torque_commanded", 3, self._output_u,
                                         {self._terms.ticket()})
        else:  # the held sample: no feedthrough
            self.DeclareVectorOutputPort("torque_commanded", 3, self._output_u_held,
                                         {self.xd_ticket()})
        self.DeclareVectorOutputPort("theta_hat", n, self._output_theta_hat, {state_ticket})
        if self._period == 0:  # phi itself, copied in C++ (logging it costs no Python call)
            self.DeclareStateOutputPort("phi", ContinuousStateIndex(0))

    @property
    def batchable(self) -> bool:
        """Whether compute_batch can recompute the logged outputs after a run (the continuous
        law on the paper's arm: its "phi" output is the whole state)."""
        return self.fast_path and self._period == 0 and self._target is None

    def true_parameters(self) -> np.ndarray:
        """theta of this arm and plane, in the controller's parameter basis."""
        return self.adaptation.theta_true

    # -- the controller ------------------------------------------------------------
    def _phi(self, context):
        if self._period == 0:
            return context.get_continuous_state_vector().CopyToVector()
        return context.get_discrete_state(self._xd_index).value()[:self._n]

    def _task_terms(self, q):
        """x, J and G_x = J^-T G(q) from the robot model (the generic path)."""
        robot = self.robot
        J = robot.jacobian(q)
        if np.linalg.svd(J, compute_uv=False)[-1] < SIGMA_MIN_J:
            raise SimulationStopped(f"singular configuration q = {np.round(np.asarray(q), 6).tolist()} rad: "
                                    f"the smallest singular value of J is below {SIGMA_MIN_J} m")
        G = robot.gravity_regressor(q)
        if self.adaptation.basis_map is not None:
            G = G @ self.adaptation.basis_map
        return robot.position(q), J, np.linalg.solve(J.T, G)

    def _compiled(self):
        """The compiled generic law and its arguments for this arm (built on first use)."""
        if getattr(self, "_compiled_args", None) is None:
            from bounded_force.chain_model import chain_model
            from bounded_force.systems.gsf_generic_law import generic_terms

            p, ad = self.params, self.adaptation
            r = ad.num_params - 3
            basis = ad.basis_map if ad.basis_map is not None else np.eye(r)
            law = np.vstack([self._x_d, self._f_d, self._K_P, self._L_P, self._M_P, self._K_F, self._L_F,
                             self._M_F, self._K_D, self._M_D, self._L_e, self._M_e, self._plane.normal,
                             self._plane.origin])
            ideal = 0.0 if self._k_ideal is None else self._k_ideal  # > 0: f_e from x(q), f_e unread
            self._compiled_law = np.ascontiguousarray(law)  # row 0 follows a moving target
            self._compiled_args = generic_terms, (
                ideal, *chain_model(self.robot).packed(), self._compiled_law,
                np.ascontiguousarray(np.vstack([ad.L_a, ad.M_a, ad.Gamma])),
                np.ascontiguousarray(basis, dtype=float), float(p.epsilon))
        return self._compiled_args

    def compute_compiled(self, q, qdot, f_e, phi, terms: _Terms | None = None) -> _Terms:
        """compute_generic's equations on the arm's compiled closed form (chain_model): the
        generic path of the simulation (tested equal to compute_generic)."""
        terms = terms or _Terms(self._n)
        law, args = self._compiled()
        u, phidot, det = law(q, qdot, f_e, phi, *args)
        if -1e-6 < det < 1e-6:  # near singular: the exact check (sigma_min of J)
            self._task_terms(q)
        terms.u, terms.phidot = tuple(u.tolist()), tuple(phidot.tolist())
        return terms

    def compute_generic(self, q, qdot, f_e, phi, terms: _Terms | None = None) -> _Terms:
        """Eqs. (7)-(9) and (49) for one sample, in numpy, on the robot model: the path
        of any arm, and the reference the paper arm's scalar kernel is tested against."""
        terms = terms or _Terms(self._n)
        x, J, Gx = self._task_terms(q)
        xdot = J @ qdot
        xbar = x - self._x_d
        fbar = f_e - self._f_d
        # (49): Y_x = [G_x, F_e], F_e = diag(0, -sigma_e2(x_pe3), sigma_e3(x_pe3)) inside.
        Y = self._Y
        r = self._n - 3
        Y[:, :r] = Gx
        x_pe3 = self._plane.normal @ (x - self._plane.origin)  # (40)
        if x_pe3 < 0:
            se = linear_tanh_saturation(x_pe3, self._L_e, self._M_e)
            Y[0, r], Y[1, r + 1], Y[2, r + 2] = 0.0, -se[1], se[2]
        else:
            Y[0, r] = Y[1, r + 1] = Y[2, r + 2] = 0.0
        theta_hat = linear_tanh_saturation(phi, self._L_a, self._M_a)  # (9), (48)
        s_P = linear_tanh_saturation(self._K_P * xbar, self._L_P, self._M_P)  # (45)
        s_F = linear_tanh_saturation(self._K_F * fbar, self._L_F, self._M_F)  # (46)
        s_D = hard_saturation(self._K_D * xdot, self._M_D)  # (47)
        u_x = -s_P - s_F - s_D + Y @ theta_hat  # (7)
        terms.u = tuple(J.T @ u_x)  # u = J^T u_x
        terms.phidot = tuple(-self._Gamma * (Y.T @ (xdot + self.params.epsilon * (s_P + s_F))))  # (8)
        return terms

    def compute(self, q, qdot, f_e, phi, terms: _Terms | None = None) -> _Terms:
        """Eqs. (7)-(9) and (49) for one sample, on the path the simulation takes: the scalar
        kernel on the paper's arm (a handful of numpy calls would cost more than all of its
        arithmetic), the compiled generic path on any other. f_e None: the ideal sensor's."""
        if not self.fast_path:
            f_e = _NO_FORCE if f_e is None else f_e
            return self.compute_compiled(*(np.ascontiguousarray(v, dtype=float) for v in (q, qdot, f_e, phi)), terms)
        terms = terms or _Terms(self._n)
        f = (None, None, None) if f_e is None else tuple(map(float, f_e))
        terms.u, terms.phidot = self._kernel(*map(float, q), *map(float, qdot), *f, [float(v) for v in phi])
        return terms

    def _kernel(self, q1, q2, q3, qd1, qd2, qd3, f1, f2, f3, phi):
        v_max = self._v_max
        if not (-v_max < qd1 < v_max and -v_max < qd2 < v_max and -v_max < qd3 < v_max):
            raise SimulationStopped(diverged_message(v_max, self._values((qd1, qd2, qd3))))
        sig = self._sigma  # math on floats, pydrake.math on AutoDiff
        A = arm_model.A
        (x1, x2, x3), ((j11, j12, j13), (j21, j22, j23), (_, j32, j33)), S, s23, s3 = \
            arm_model.kinematics(q1, q2, q3, self._sin, self._cos)  # x(q), J (1)
        if abs(s3) < arm_model.SIN_Q3_MIN or abs(A * S) < arm_model.RADIUS_MIN:
            stop_if_singular(self._values((q1, q2, q3)))
        s2, c2, c23 = self._sin(q2), self._cos(q2), self._cos(q2 + q3)
        v1 = j11 * qd1 + j12 * qd2 + j13 * qd3  # xdot = J qdot
        v2 = j21 * qd1 + j22 * qd2 + j23 * qd3
        v3 = j32 * qd2 + j33 * qd3
        # G_x = J^-T G(q) (Eq. 33): G's first row is zero, so only rows 2, 3 of J^-1
        # (by cofactors, det J = -a^3 s sin q3) enter: a_j = (J^-1)_2j, b_j = (J^-1)_3j.
        inv = -1.0 / (A * A * A * S * s3)
        a1, a2, a3 = -j21 * j33 * inv, j11 * j33 * inv, (j13 * j21 - j11 * j23) * inv
        b1, b2, b3 = j21 * j32 * inv, -j11 * j32 * inv, (j11 * j22 - j12 * j21) * inv
        ab1, ab2, ab3 = a1 + b1, a2 + b2, a3 + b3
        # theta_hat = s_a(phi) (9), (48)
        a = self._a
        th = [p if -l <= p <= l else sig(p, l, m, w) for p, (l, m, w) in zip(phi, a)]
        t1, t2, t3, t4, _, t6, t7 = th
        # F_e of (49): diag(0, -sigma_e2(x_pe3), sigma_e3(x_pe3)) inside the surface
        n, o = self._n_vec, self._o
        x_pe3 = n[0] * (x1 - o[0]) + n[1] * (x2 - o[1]) + n[2] * (x3 - o[2])  # (40)
        if x_pe3 < 0:
            e2, e3 = self._e[1], self._e[2]
            fe2, fe3 = -sig(x_pe3, *e2), sig(x_pe3, *e3)
        else:
            fe2 = fe3 = 0.0
        if f1 is None:  # the ideal sensor, fused: the same f_e from the same x(q) (docs/model.md §2)
            f1, f2, f3 = arm_model.contact_force((x1, x2, x3), o, n, self._k_ideal)
        g1 = a1 * (s2 * t1 + c2 * t2) + ab1 * (s23 * t3 + c23 * t4)  # G_x theta_hat_g
        g2 = a2 * (s2 * t1 + c2 * t2) + ab2 * (s23 * t3 + c23 * t4)
        g3 = a3 * (s2 * t1 + c2 * t2) + ab3 * (s23 * t3 + c23 * t4)
        xd, fd, eps = self._xd, self._fd, self._eps
        (kp1, lp1, mp1, wp1), (kp2, lp2, mp2, wp2), (kp3, lp3, mp3, wp3) = self._p
        (kf1, lf1, mf1, wf1), (kf2, lf2, mf2, wf2), (kf3, lf3, mf3, wf3) = self._f
        (kd1, md1), (kd2, md2), (kd3, md3) = self._d
        sP1 = sig(kp1 * (x1 - xd[0]), lp1, mp1, wp1)  # (45)
        sP2 = sig(kp2 * (x2 - xd[1]), lp2, mp2, wp2)
        sP3 = sig(kp3 * (x3 - xd[2]), lp3, mp3, wp3)
        sF1 = sig(kf1 * (f1 - fd[0]), lf1, mf1, wf1)  # (46)
        sF2 = sig(kf2 * (f2 - fd[1]), lf2, mf2, wf2)
        sF3 = sig(kf3 * (f3 - fd[2]), lf3, mf3, wf3)
        sD1 = min(max(kd1 * v1, -md1), md1)  # (47), (42)
        sD2 = min(max(kd2 * v2, -md2), md2)
        sD3 = min(max(kd3 * v3, -md3), md3)
        ux1 = -sP1 - sF1 - sD1 + g1  # (7); F_e11 = 0
        ux2 = -sP2 - sF2 - sD2 + g2 + fe2 * t6
        ux3 = -sP3 - sF3 - sD3 + g3 + fe3 * t7
        u = (j11 * ux1 + j21 * ux2,  # u = J^T u_x
             j12 * ux1 + j22 * ux2 + j32 * ux3,
             j13 * ux1 + j23 * ux2 + j33 * ux3)
        w1, w2, w3 = v1 + eps * (sP1 + sF1), v2 + eps * (sP2 + sF2), v3 + eps * (sP3 + sF3)
        ga = a1 * w1 + a2 * w2 + a3 * w3
        gb = ab1 * w1 + ab2 * w2 + ab3 * w3
        gamma = self._gamma
        phidot = (-gamma[0] * s2 * ga, -gamma[1] * c2 * ga,  # (8): -Gamma Y_x^T w
                  -gamma[2] * s23 * gb, -gamma[3] * c23 * gb, 0.0,
                  -gamma[5] * fe2 * w2, -gamma[6] * fe3 * w3)
        return u, phidot

    def compute_batch(self, q, qdot, f_e, phi):
        """u (N x 3) and theta_hat (N x r) of Eqs. (7), (9), (49) for N samples at once,
        vectorized numpy on the paper's arm: what the loggers would have recorded, recomputed
        after a run from the logged states (tested equal to the kernel)."""
        if not self.fast_path:
            raise ValueError("compute_batch is the paper arm's closed form")
        q, qdot, f_e, phi = (np.atleast_2d(np.asarray(v, float)) for v in (q, qdot, f_e, phi))
        q1, q2, q3 = q.T
        s2, c2, c23 = np.sin(q2), np.cos(q2), np.cos(q2 + q3)
        xs, _, _, s23, _ = arm_model.kinematics(q1, q2, q3, np.sin, np.cos)
        x = np.column_stack(xs)
        J = arm_model.jacobian_batch(q)
        xdot = np.einsum("nij,nj->ni", J, qdot)
        G = np.zeros((len(q), 3, 4))
        G[:, 1] = np.column_stack([s2, c2, s23, c23])
        G[:, 2, 2], G[:, 2, 3] = s23, c23
        Gx = np.linalg.solve(np.transpose(J, (0, 2, 1)), G)  # J^-T G (Eq. 33)
        theta_hat = linear_tanh_saturation(phi, self._L_a, self._M_a)  # (9), (48)
        x_pe3 = (x - self._plane.origin) @ self._plane.normal  # (40)
        se = linear_tanh_saturation(np.minimum(x_pe3, 0.0)[:, None] * np.ones(3), self._L_e, self._M_e)
        inside = (x_pe3 < 0)[:, None]
        fe = np.where(inside, np.column_stack([np.zeros(len(q)), -se[:, 1], se[:, 2]]), 0.0)  # F_e (49)
        s_P = linear_tanh_saturation(self._K_P * (x - self._x_d), self._L_P, self._M_P)  # (45)
        s_F = linear_tanh_saturation(self._K_F * (f_e - self._f_d), self._L_F, self._M_F)  # (46)
        s_D = hard_saturation(self._K_D * xdot, self._M_D)  # (47)
        u_x = -s_P - s_F - s_D + np.einsum("nij,nj->ni", Gx, theta_hat[:, :4]) + fe * theta_hat[:, 4:]  # (7)
        return np.einsum("nji,nj->ni", J, u_x), theta_hat  # u = J^T u_x

    def _set_target(self, x_d) -> None:
        """x_d for this evaluation (a moving target): the kernel's, numpy's and the compiled law's."""
        self._x_d = np.asarray(x_d, dtype=float)
        self._xd = tuple(float(v) for v in x_d)
        if getattr(self, "_compiled_law", None) is not None:
            self._compiled_law[0] = self._x_d

    def _calc_terms(self, context, value):
        terms = value.get_mutable_value()
        if self._target is not None:
            self._set_target(self._target.position(context.get_time()))
        if not self.fast_path:
            state = self._state_in.Eval(context)
            v_max = self._v_max
            qd1, qd2, qd3 = state[3:].tolist()
            if not (-v_max < qd1 < v_max and -v_max < qd2 < v_max and -v_max < qd3 < v_max):
                raise SimulationStopped(diverged_message(v_max, (qd1, qd2, qd3)))
            force = self._force_in.Eval(context) if self._k_ideal is None else _NO_FORCE
            self.compute_compiled(state[:3], state[3:], force, self._phi(context), terms)
            return
        q1, q2, q3, qd1, qd2, qd3 = self._state_in.Eval(context).tolist()
        if self._k_ideal is None:
            f1, f2, f3 = self._force_in.Eval(context).tolist()
        else:  # noise-free: the ideal force from the same x(q), no sensor call
            f1 = f2 = f3 = None
        terms.u, terms.phidot = self._kernel(
            q1, q2, q3, qd1, qd2, qd3, f1, f2, f3, self._phi(context).tolist())

    # -- ports and state -----------------------------------------------------------
    def _output_u(self, context, output):
        if self._T is float:  # the hot path: no conversion
            output.SetFromVector(self._terms.Eval(context).u)
        else:
            output.SetFromVector(self._out(self._terms.Eval(context).u))

    def _output_u_held(self, context, output):
        output.SetFromVector(context.get_discrete_state(self._xd_index).value()[self._n:])

    def _output_theta_hat(self, context, output):
        output.SetFromVector(self._out(tuple(self._sigma(p, *a) for p, a in zip(self._phi(context).tolist(), self._a))))  # (9)

    def DoCalcTimeDerivatives(self, context, derivatives):
        if self._period > 0:
            return
        phidot = self._terms.Eval(context).phidot
        derivatives.get_mutable_vector().SetFromVector(phidot if self._T is float else self._out(phidot))

    def _discrete_update(self, context, discrete_state):
        terms = self._terms.Eval(context)
        phi = self._phi(context)
        value = discrete_state.get_mutable_vector(self._xd_index)
        value.SetFromVector(np.concatenate([phi + self._period * np.array(terms.phidot, dtype=phi.dtype),
                                            np.array(terms.u, dtype=phi.dtype)]))


@TemplateSystem.define("GsfAdaptiveController_")
def GsfAdaptiveController_(T):
    class Impl(_GsfAdaptiveControllerBase, LeafSystem_[T]):
        def _construct(self, params: GsfParams | None = None, *, x_d, f_d, robot: RobotModel | None = None,
                       plane: arm_model.Plane | None = None, max_joint_speed: float = float("inf"),
                       ideal_force_stiffness: float | None = None, generic: bool = False, target=None,
                       converter=None):
            LeafSystem_[T].__init__(self, converter)
            self._setup(T, params, x_d=x_d, f_d=f_d, robot=robot, plane=plane, max_joint_speed=max_joint_speed,
                        ideal_force_stiffness=ideal_force_stiffness, generic=generic, target=target)

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, other.params, x_d=other._x_d, f_d=other._f_d, robot=other.robot,
                            plane=other._plane, max_joint_speed=other._v_max,
                            ideal_force_stiffness=other._k_ideal, generic=other._generic, target=other._target,
                            converter=converter)
    return Impl


GsfAdaptiveController = GsfAdaptiveController_[None]  # double


def stop_if_singular(q) -> None:
    """Raises SimulationStopped where q is a singular configuration."""
    try:
        arm_model.check_regular(q)
    except arm_model.SingularConfigurationError as err:
        raise SimulationStopped(str(err)) from None


def diverged_message(v_max, qdot) -> str:
    return (f"diverged: measured |qdot| = {max(abs(v) for v in qdot):.4g} rad/s exceeds "
            f"max_joint_speed = {v_max:g} rad/s")


def _three(v, name):
    v = np.asarray(v, dtype=float)
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise ValueError(f"{name} must be 3 finite numbers, got {v.tolist()}")
    return v


def _gsf_from_scenario(scenario, robot: RobotModel, *, generic: bool):
    """The GSF law of the scenario's gsf section. Where the station measures the ideal force
    and the tool sphere is centred on the tool point, the controller computes that f_e itself
    from its own x(q) (the same closed form, tested equal; one Python call fewer per
    evaluation) and leaves its force input unread."""
    fused = scenario.measures_ideal_force and scenario.tool_frame_is_contact_point
    return GsfAdaptiveController(scenario.gsf, x_d=scenario.x_d, f_d=scenario.f_d, robot=robot,
                                 plane=scenario.plane.build(), max_joint_speed=scenario.max_joint_speed,
                                 ideal_force_stiffness=scenario.plane.stiffness if fused else None, generic=generic,
                                 target=scenario.target_path())


def make_gsf_controller(scenario, robot: RobotModel):
    """The registry's factory: the kernel on the paper's arm, the compiled path on any other."""
    return _gsf_from_scenario(scenario, robot, generic=False)


def make_gsf_generic(scenario, robot: RobotModel):
    """The GSF law on the compiled generic path even on the paper's arm (tested equal to the
    kernel): `--controller bounded_force.systems.gsf_controller:make_gsf_generic`, for the
    benchmark's comparison of the two paths."""
    return _gsf_from_scenario(scenario, robot, generic=True)


make_gsf_generic.title = "GSF adaptive (generic path)"
GENERIC_GSF = "bounded_force.systems.gsf_controller:make_gsf_generic"
