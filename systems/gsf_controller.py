"""The paper's adaptive force/position controller with bounded inputs, Eqs. (7)-(9).

    u_x      = -s_P(K_P xbar) - s_F(K_F fbar) - s_D(K_D xdot) + Y_x theta_hat     (7)
    phi_dot  = -Gamma Y_x^T [xdot + eps (s_P(K_P xbar) + s_F(K_F fbar))]         (8)
    theta_hat = s_a(phi)                                                           (9)
    u        = J^T(q) u_x                                                 (Assumption 3)

with the GSFs of Eqs. (42)-(48) and the regressor Y_x = [J^-T G(q), F_e] of Eq. (49).
The arm is a RobotModel (from its URDF); the law is systems/gsf_law.py, compiled once, on
the arm's closed form (chain_model, checked against the plant). The controller is a
LawDiagram: one Python call per evaluation, phi integrated by Drake's Integrator.
"""

from dataclasses import dataclass

import numpy as np

from bounded_force import arm_model
from bounded_force.chain_model import chain_model
from bounded_force.compiled import saturate, table
from bounded_force.errors import SimulationStopped
from bounded_force.robot_model import RobotModel, load_robot_model
from bounded_force.gsf_bounds import linear_tanh_saturation_inverse
from bounded_force.uncertainty import gravity_bounds
from bounded_force.settings import (LINEAR_ZONE, NUM_STIFFNESS, SIGMA_MIN_J, URDF_BOUND_FACTOR, URDF_BOUND_FLOOR,
                                    URDF_GAMMA, GsfParams)
from bounded_force.systems.gsf_law import (DET_JJT_MIN, NEAR_SINGULAR, TOO_FAST, Adapt, Law, Null, Pose, Scalar,
                                           gsf_batch, gsf_terms)
from bounded_force.systems.law_system import LawDiagram, LawSystem



def true_parameters(plane: arm_model.Plane, theta_g=arm_model.THETA_G) -> np.ndarray:
    """theta = (theta_g, theta_e) of Eq. (32): theta_e = K_e's diagonal (0, 1000, 1732.05)."""
    return np.concatenate([theta_g, plane.stiffness_components])


@dataclass
class Adaptation:
    """The adaptive part for one arm: its gravity regressor's basis, the true parameters
    (the URDF's nominal gravity and the plane's stiffness) and the vectors of Eqs. (8)-(9)."""

    mode: str  # paper | urdf (the fallback rule) | stated (the uncertainty set's worst case) | given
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

    @property
    def num_gravity(self) -> int:
        """The gravity parameters' count: every one but the NUM_STIFFNESS stiffness ones, last."""
        return self.num_params - NUM_STIFFNESS

    def phi0(self) -> np.ndarray:
        """phi(0) = s_a^{-1}(theta_hat(0)) (docs/model.md §3)."""
        return linear_tanh_saturation_inverse(self.theta_hat0, self.L_a, self.M_a, name="gsf.theta_hat0")


def paper_basis_map(robot: RobotModel) -> np.ndarray:
    """B with arm_model.gravity_regressor(q) = robot.gravity_regressor(q) @ B (paper's arm)."""
    rng = np.random.default_rng(4)
    Q = rng.uniform(-np.pi, np.pi, (20, arm_model.NUM_JOINTS))
    G_model = np.vstack([robot.gravity_regressor(q) for q in Q])
    G_paper = np.vstack([arm_model.gravity_regressor(q) for q in Q])
    B, *_ = np.linalg.lstsq(G_model, G_paper, rcond=None)
    B[np.abs(B) < 1e-12] = 0.0
    if G_model.shape[1] != 4 or not np.allclose(G_model @ B, G_paper, atol=1e-9):
        raise ValueError("gsf.gravity_parameters: paper: the arm's gravity is not G(q) theta_g of docs/model.md §1")
    return B


def adaptation(params: GsfParams, robot: RobotModel, plane: arm_model.Plane, uncertainty=None) -> Adaptation:
    """Resolves gsf.gravity_parameters for `robot` (see GsfParams). uncertainty: the scenario's
    (settings.UncertaintyConfig); where stated, the urdf mode's gravity bounds are its worst case
    (Eq. 10, bounded_force/uncertainty.py), else the fallback rule."""
    p = params
    mode = p.gravity_parameters
    if mode == "auto":
        mode = "paper" if robot.is_paper_arm else "urdf"
    if mode == "urdf" and uncertainty is not None and uncertainty.kind == "stated":
        mode = "stated"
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
    if mode == "stated":  # Eq. (10): |theta_l| < M_al over the whole set, just above its worst case
        M_g = gravity_bounds(robot, uncertainty)
    else:  # the fallback rule (a scenario that states no uncertainty)
        M_g = URDF_BOUND_FACTOR * np.abs(nominal) + URDF_BOUND_FLOOR * float(np.abs(nominal).max())
    tail = slice(len(p.M_a) - NUM_STIFFNESS, None)
    M_a = np.concatenate([M_g, np.asarray(p.M_a, float)[tail]])
    L_a = np.concatenate([LINEAR_ZONE["a"] * M_g, p.lin("a")[tail]])
    theta_hat0 = np.concatenate([nominal, np.asarray(p.theta_hat0, float)[tail]])
    Gamma = np.concatenate([np.full(r, URDF_GAMMA), np.asarray(p.Gamma, float)[tail]])
    return Adaptation(mode, names, theta_true, theta_hat0, M_a, L_a, Gamma, None)


# On the paper's arm every near-singular q is named by arm_model.check_regular: |sin q3| or
# the shoulder radius below 1e-3 means |det J| < a^2 (2 a) 1e-3 < 2e-4, so det(J J^T) < 4e-8.
PAPER_ARM_CHECK_BELOW = 4e-8


class GsfLaw:
    """The compiled law's arguments for one arm, plane and set of gains, and its calls:
    calc (the LawSystem's), compute (one sample) and compute_batch (the logs' recompute)."""

    def __init__(self, params: GsfParams | None = None, *, x_d, f_d, robot: RobotModel | None = None,
                 plane: arm_model.Plane | None = None, max_joint_speed: float = float("inf"),
                 ideal_force_stiffness: float | None = None, target=None, orientation=None, posture=None,
                 uncertainty=None):
        """target: a moving x_d(t) (bounded_force.target.TargetPath), read at the context's
        time (None or fixed: x_d). max_joint_speed (rad/s): a measured |qdot| above it stops
        the simulation with an error (a diverging run). ideal_force_stiffness (N/m): compute
        the ideal sensor's f_e = k delta (-n) from the law's own x(q) instead of reading the
        force input (it equals the sensor's output; docs/model.md §2). orientation: R_d (3 x 3),
        the pose task (None: the position task). posture: q_n (n, rad) of the null-space term
        (None: no posture, the term off). uncertainty: the scenario's stated set (adaptation)."""
        self.params = p = (params or GsfParams()).validate()
        self.robot = robot or load_robot_model()
        self.x_d, self.f_d = _three(x_d, "x_d"), _three(f_d, "f_d")
        self.plane = plane or arm_model.Plane()
        self.adaptation = ad = adaptation(p, self.robot, self.plane, uncertainty)
        if not max_joint_speed > 0:
            raise ValueError(f"max_joint_speed must be > 0 rad/s, got {max_joint_speed!r}")
        self.max_joint_speed = float(max_joint_speed)
        self.ideal_force_stiffness = None if ideal_force_stiffness is None else float(ideal_force_stiffness)
        self.target = target if target is not None and target.moving else None
        self.num_joints = self.robot.num_joints
        self.table = table(Law, 3, x_d=self.x_d, f_d=self.f_d, K_P=p.K_P, L_P=p.lin("P"), M_P=p.M_P, K_F=p.K_F,
                           L_F=p.lin("F"), M_F=p.M_F, K_D=p.K_D, M_D=p.M_D, L_e=p.lin("e"), M_e=p.M_e,
                           normal=self.plane.normal, origin=self.plane.origin)  # its x_d follows a target
        n = self.num_joints
        self.orientation = None if orientation is None else np.asarray(orientation, dtype=float)
        self.task_axes = 3 if self.orientation is None else 6
        self.pose = np.zeros((0, 3)) if self.orientation is None else table(  # no rows: the position task
            Pose, 3, R_d_x=self.orientation[0], R_d_y=self.orientation[1], R_d_z=self.orientation[2], K_R=p.K_R,
            L_R=p.lin("R"), M_R=p.M_R, K_W=p.K_W, M_W=p.M_W)
        posture_on = posture is not None and n > self.task_axes  # off where n = task axes or no posture
        self.null = table(Null, n, q_n=posture if posture_on else 0.0, K_N=p.K_N if posture_on else 0.0,
                          L_N=LINEAR_ZONE["N"] * p.M_N if posture_on else 0.0, M_N=p.M_N if posture_on else 0.0,
                          K_Nd=p.K_Nd if posture_on else 0.0, M_Nd=p.M_Nd if posture_on else 0.0)
        r = ad.num_gravity
        basis = ad.basis_map if ad.basis_map is not None else np.eye(r)
        self._args = (*chain_model(self.robot).packed(), self.table, self.pose, self.null,
                      table(Adapt, ad.num_params, L_a=ad.L_a, M_a=ad.M_a, Gamma=ad.Gamma),
                      np.ascontiguousarray(basis, dtype=float),
                      table(Scalar, 1, epsilon=p.epsilon, max_joint_speed=self.max_joint_speed,
                            ideal_force_stiffness=self.ideal_force_stiffness or 0.0,
                            check_below=PAPER_ARM_CHECK_BELOW if self.robot.is_paper_arm else DET_JJT_MIN).ravel())
        self._theta = np.zeros(ad.num_params)
        # The compiled law loaded now (numba's cache), not inside the first simulation step.
        gsf_terms(np.zeros(2 * self.num_joints), np.zeros(3), ad.phi0(), *self._args,
                  np.zeros(self.num_joints + ad.num_params))
        self.compute_batch(np.zeros(self.num_joints), np.zeros(self.num_joints), np.zeros(3), ad.phi0())
        self.theta_hat(ad.phi0())

    # -- the law -----------------------------------------------------------------------
    def calc(self, t, state, force, phi, out) -> None:
        """out = [u (n), phi_dot (p)] (systems/law_system.LawSystem's calc)."""
        if self.target is not None:
            self.table[Law.x_d] = self.target.position(t)
        code = gsf_terms(state, force, phi, *self._args, out)
        if code:
            self._stop_or_go(code, state)

    def _stop_or_go(self, code, state) -> None:
        n = self.num_joints
        if code == TOO_FAST:
            raise SimulationStopped(diverged_message(self.max_joint_speed, state[n:2 * n].tolist()))
        if code == NEAR_SINGULAR:
            self.check_regular(state[:n])

    def check_regular(self, q) -> None:
        """SimulationStopped where q is a singular configuration (sigma_min(J) < SIGMA_MIN_J;
        on the paper's arm, the singularity named)."""
        if self.robot.is_paper_arm:
            stop_if_singular(q)
            return
        stop_if_jacobian_singular(self.robot, q)

    def compute(self, q, qdot, f_e, phi):
        """(u, phi_dot) at one sample (f_e None: the ideal sensor's, where the law computes it)."""
        state = np.ascontiguousarray(np.concatenate([q, qdot]), dtype=float)
        out = np.zeros(self.num_joints + self.adaptation.num_params)
        force = np.zeros(3) if f_e is None else np.ascontiguousarray(f_e, dtype=float)
        self.calc(0.0, state, force, np.ascontiguousarray(phi, dtype=float), out)
        return out[:self.num_joints], out[self.num_joints:]

    def compute_batch(self, q, qdot, f_e, phi):
        """u (N x n) and theta_hat (N x p) at N samples: what the loggers would have recorded,
        recomputed after a run from the logged states (the same compiled law)."""
        states = np.ascontiguousarray(np.hstack([np.atleast_2d(q), np.atleast_2d(qdot)]), dtype=float)
        phi = np.ascontiguousarray(np.atleast_2d(phi), dtype=float)
        u, theta = np.empty((len(states), self.num_joints)), np.empty(phi.shape)
        gsf_batch(states, np.ascontiguousarray(np.atleast_2d(f_e), dtype=float), phi, *self._args, u, theta)
        return u, theta

    def theta_hat(self, phi) -> np.ndarray:
        """theta_hat = s_a(phi) (9), (48)."""
        saturate(np.asarray(phi, dtype=float), self.adaptation.L_a, self.adaptation.M_a, self._theta)
        return self._theta.copy()


class GsfAdaptiveController(LawDiagram):
    """Inputs "state_measured" (q, qdot) and "force_measured" (f_e); outputs
    "torque_commanded" (u, before the actuators' Eq. 2), "theta_hat" (p) and "phi" (p).
    gsf.sample_period > 0: phi by forward Euler and u held, updated every period."""

    def __init__(self, params: GsfParams | None = None, **kwargs):
        law = GsfLaw(params, **kwargs)
        system = LawSystem(calc=law.calc, num_joints=law.num_joints, output_size=law.num_joints,
                           xc0=law.adaptation.phi0(), period=law.params.sample_period,
                           time_varying=law.target is not None, reads_force=law.ideal_force_stiffness is None)
        system.declare_output("theta_hat", law.adaptation.num_params,
                              lambda context: law.theta_hat(system.controller_state(context)), state_only=True)
        super().__init__(system, name="gsf_controller", output_name="torque_commanded", state_name="phi")
        self.gsf = law
        self.params, self.robot, self.adaptation = law.params, law.robot, law.adaptation

    @property
    def batchable(self) -> bool:
        """Whether compute_batch can recompute the logged outputs after a run (the continuous
        law at a fixed target: its "phi" output is the whole state)."""
        return self.gsf.params.sample_period == 0 and self.gsf.target is None

    def true_parameters(self) -> np.ndarray:
        """theta of this arm and plane, in the controller's parameter basis."""
        return self.adaptation.theta_true

    def compute(self, q, qdot, f_e, phi):
        return self.gsf.compute(q, qdot, f_e, phi)

    def compute_batch(self, q, qdot, f_e, phi):
        return self.gsf.compute_batch(q, qdot, f_e, phi)


def stop_if_singular(q) -> None:
    """Raises SimulationStopped where q is a singular configuration."""
    try:
        arm_model.check_regular(q)
    except arm_model.SingularConfigurationError as err:
        raise SimulationStopped(str(err)) from None


def stop_if_jacobian_singular(robot: RobotModel, q) -> None:
    """Raises SimulationStopped where sigma_min(J(q)) < SIGMA_MIN_J (the exact check behind
    the compiled laws' near-singular flag)."""
    if np.linalg.svd(robot.jacobian(q), compute_uv=False)[-1] < SIGMA_MIN_J:
        raise SimulationStopped(f"singular configuration q = {np.round(np.asarray(q), 6).tolist()} rad: "
                                f"the smallest singular value of J is below {SIGMA_MIN_J} m")


def diverged_message(v_max, qdot) -> str:
    return (f"diverged: measured |qdot| = {max(abs(v) for v in qdot):.4g} rad/s exceeds "
            f"max_joint_speed = {v_max:g} rad/s")


def _three(v, name):
    v = np.asarray(v, dtype=float)
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise ValueError(f"{name} must be 3 finite numbers, got {v.tolist()}")
    return v


def make_gsf_controller(scenario, robot: RobotModel):
    """The registry's factory: the GSF law of the scenario's gsf section. Where the station
    measures the ideal force and the tool sphere is centred on the tool point, the law
    computes that f_e itself from its own x(q) and leaves its force input unread."""
    fused = scenario.measures_ideal_force and scenario.tool_frame_is_contact_point
    return GsfAdaptiveController(scenario.gsf, x_d=scenario.x_d, f_d=scenario.f_d, robot=robot,
                                 plane=scenario.plane.build(), max_joint_speed=scenario.max_joint_speed,
                                 ideal_force_stiffness=scenario.plane.stiffness if fused else None,
                                 target=scenario.target_path(), orientation=scenario.target.orientation,
                                 posture=scenario.posture, uncertainty=scenario.uncertainty)
