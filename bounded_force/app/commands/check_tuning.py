"""The paper's tuning conditions, Eqs. (10), (11), (23)-(24), (28)-(29), (38)-(39).

The constants of Properties 5-8 (B_J, mu_m, mu_M, k_c, f_m, f_M) are computed from the
MultibodyPlant over a region of joint space around the task: the box spanned by q(0)
and IK(x_d), widened by `margin_deg` on every side (default 10 deg), sampled at random
(seeded) plus its corners. B_J is also given globally (its closed form holds for all q).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field

import numpy as np
from pydrake.multibody.tree import JacobianWrtVariable
from pydrake.systems.framework import DiagramBuilder

from bounded_force import arm_model
from bounded_force.diagrams.arm_plant import add_arm_and_plane
from bounded_force.robot_model import RobotModel, load_robot_model
from bounded_force.systems.gsf_controller import Adaptation, adaptation
from bounded_force.settings import GsfParams

PAPER_CONSTANTS = {"B_J": [0.93, 0.9, 0.45], "mu_m": 0.531, "mu_M": 3589.0, "k_c": 39925.0,
                   "f_m": 0.722, "f_M": 3295.0}


@dataclass
class Check:
    name: str
    holds: bool
    lhs: float
    rhs: float
    detail: str = ""
    advice: str = ""  # where it fails: which parameter to change, which way, to what

    @property
    def margin(self) -> float:
        return self.rhs - self.lhs


@dataclass
class TuningReport:
    checks: list = field(default_factory=list)
    constants: dict = field(default_factory=dict)
    region: dict = field(default_factory=dict)

    @property
    def all_hold(self) -> bool:
        return all(c.holds for c in self.checks)

    def format(self) -> str:
        lines = ["Tuning conditions of the GSF controller", ""]
        lines.append("Constants (Properties 5-8): ours, computed from the plant over the task region, "
                     "vs the paper's")
        for key, paper in PAPER_CONSTANTS.items():
            ours = self.constants[key]
            ours_s = ", ".join(f"{v:.4g}" for v in ours) if isinstance(ours, list) else f"{ours:.4g}"
            paper_s = ", ".join(f"{v:.4g}" for v in paper) if isinstance(paper, list) else f"{paper:.4g}"
            lines.append(f"  {key:5s} ours {ours_s:28s} paper {paper_s}")
        lines.append(f"  region: {self.region['description']}")
        lines.append("")
        for c in self.checks:
            mark = "holds " if c.holds else "FAILS "
            lines.append(f"  [{mark}] {c.name}: {c.lhs:.6g} < {c.rhs:.6g} (margin {c.margin:+.4g}) {c.detail}")
            if not c.holds and c.advice:
                lines.append(f"           to make it hold: {c.advice}")
        n_fail = sum(not c.holds for c in self.checks)
        lines.append("")
        lines.append("all conditions hold" if n_fail == 0 else f"{n_fail} condition(s) fail")
        if any(not c.holds and c.advice for c in self.checks):
            lines.append("")
            lines += ["The advice makes each condition hold: it buys torques bounded by construction at the price of "
                      "response. Smaller bounds and gains slow the force loop, so the run may no longer reach f_d or "
                      "settle by t_f; run the changed scenario (bounded-force run --scenario FILE) and read its "
                      "final normal force and force settling time before you adopt it."]
        return "\n".join(lines)


def task_region(robot: RobotModel, q0, x_d, margin_deg: float = 10.0, samples: int = 400, seed: int = 0):
    q_d = robot.inverse_kinematics(x_d, q0)
    lo = np.minimum(q0, q_d) - np.deg2rad(margin_deg)
    hi = np.maximum(q0, q_d) + np.deg2rad(margin_deg)
    rng = np.random.default_rng(seed)
    points = [np.array(c) for c in itertools.product(*zip(lo, hi))]
    points += list(rng.uniform(lo, hi, size=(samples, 3)))
    description = (f"joint box q in [{np.round(np.rad2deg(lo), 1).tolist()}, "
                   f"{np.round(np.rad2deg(hi), 1).tolist()}] deg (q(0) and IK(x_d) +- {margin_deg} deg), "
                   f"{len(points)} samples, seed {seed}")
    return points, description


def plant_constants(points, robot: RobotModel) -> dict:
    """mu_m, mu_M (H_x), k_c (C_x), f_m, f_M (F_x) and sampled B_J, from the plant."""
    builder = DiagramBuilder()
    handles = add_arm_and_plane(builder, urdf_path=robot.urdf_path, tool_frame=robot.tool_frame.name())
    plant = handles.plant
    context = plant.CreateDefaultContext()
    F = np.diag([j.default_damping() for j in sorted(robot.joints, key=lambda j: j.velocity_start())])
    tool, world = handles.tool_frame, plant.world_frame()
    directions = [d / np.linalg.norm(d) for d in itertools.product((-1.0, 0.0, 1.0), repeat=3) if any(d)]
    mu, f, k_c, b_j = [], [], 0.0, np.zeros(3)
    for q in points:
        plant.SetPositions(context, q)
        plant.SetVelocities(context, np.zeros(3))
        J = plant.CalcJacobianTranslationalVelocity(context, JacobianWrtVariable.kV, tool,
                                                    np.zeros(3), world, world)
        J_inv = np.linalg.inv(J)
        H_x = J_inv.T @ plant.CalcMassMatrix(context) @ J_inv  # Eq. (3)
        F_x = J_inv.T @ F @ J_inv
        mu.extend(np.linalg.eigvalsh(H_x)[[0, -1]])
        f.extend(np.linalg.eigvalsh(F_x)[[0, -1]])
        b_j = np.maximum(b_j, np.linalg.norm(J, axis=0))  # ||J_i^T|| = norm of column i
        for xdot in directions:
            plant.SetVelocities(context, J_inv @ xdot)
            Jdot_qdot = plant.CalcBiasTranslationalAcceleration(
                context, JacobianWrtVariable.kV, tool, np.zeros(3), world, world).ravel()
            # C_x xdot = J^-T C(q, qdot) qdot - H_x Jdot qdot (Eq. 3), |xdot| = 1
            Cx_xdot = J_inv.T @ plant.CalcBiasTerm(context) - H_x @ Jdot_qdot
            k_c = max(k_c, float(np.linalg.norm(Cx_xdot)))
    return {"mu_m": min(mu), "mu_M": max(mu), "k_c": k_c, "f_m": min(f), "f_M": max(f),
            "B_J_sampled": b_j.tolist()}


def global_jacobian_bound() -> list:
    """max over all q of ||J_i^T||: sqrt(d^2 + 4 a^2), 2 a, a (columns of J)."""
    A, D = arm_model.A, arm_model.D
    return [math.sqrt(D * D + 4 * A * A), 2 * A, A]


def gravity_regressor_bounds(robot: RobotModel, ad: Adaptation) -> np.ndarray:
    """B_G of Eq. (11): B_Gil = max over q of |G_il(q)| (the gravity columns). Exact on
    the paper's basis (sines and cosines: 1 or 0); sampled (4000 seeded q) otherwise."""
    if ad.mode == "paper":
        return np.array([[0, 0, 0, 0], [1, 1, 1, 1], [0, 0, 1, 1]], dtype=float)
    rng = np.random.default_rng(5)
    return np.max([np.abs(robot.gravity_regressor(q)) for q in rng.uniform(-np.pi, np.pi, (4000, 3))], axis=0)


def jacobian_bound(robot: RobotModel) -> list:
    """B_J: max over q of ||J_i^T|| (Property 5): the closed form on the paper's arm,
    sampled (4000 seeded q) on any other."""
    if robot.is_paper_arm:
        return global_jacobian_bound()
    rng = np.random.default_rng(6)
    return np.max([np.linalg.norm(robot.jacobian(q), axis=0)
                   for q in rng.uniform(-np.pi, np.pi, (4000, 3))], axis=0).tolist()


def check_tuning(params: GsfParams | None = None, *, q0=arm_model.Q0, x_d=(0.307, 0.658, -0.335),
                 plane: arm_model.Plane | None = None, torque_limits=None, robot: RobotModel | None = None,
                 margin_deg: float = 10.0, samples: int = 400, seed: int = 0,
                 constants: dict | None = None) -> TuningReport:
    p = (params or GsfParams()).validate()
    plane = plane or arm_model.Plane()
    robot = robot or load_robot_model()
    T = np.asarray(robot.torque_limits if torque_limits is None else torque_limits, dtype=float)
    ad = adaptation(p, robot, plane)
    report = TuningReport()
    theta, M_a = ad.theta_true, ad.M_a
    for l, (th, m) in enumerate(zip(theta, M_a)):
        if m == 0:
            if th != 0:
                report.checks.append(Check(f"Eq. (10) |theta_{l + 1}| < M_a{l + 1}", False, abs(th), m,
                                           "(component switched off but the true value is not 0)"))
            continue
        report.checks.append(Check(f"Eq. (10) |theta_{l + 1}| < M_a{l + 1}", abs(th) < m, abs(th), m,
                                   advice=f"raise gsf.M_a[{l}] from {m:.4g} to more than {abs(th):.4g} "
                                          f"(e.g. {1.1 * abs(th):.4g}, with L_a = 0.9 M_a)"))

    # Eq. (11): B_gi^Ma = sum_l B_Gil M_al with B_Gil = max_q |G_il(q)|.
    B_g = gravity_regressor_bounds(robot, ad) @ M_a[:ad.num_params - 3]
    for i in range(3):
        report.checks.append(Check(
            f"Eq. (11) B_g{i + 1}^Ma < T_{i + 1}", B_g[i] < T[i], B_g[i], T[i],
            advice=f"lower the gravity bounds gsf.M_a[:{ad.num_params - 3}] by the factor {T[i] / B_g[i]:.3f} or "
                   f"less, or raise torque limit {i + 1} above {B_g[i]:.4g} N m" if B_g[i] > 0 else ""))

    if constants is None:
        points, description = task_region(robot, np.asarray(q0), np.asarray(x_d), margin_deg, samples, seed)
        constants = plant_constants(points, robot)
        report.region = {"description": description}
    else:
        report.region = {"description": "constants given"}
    B_J = jacobian_bound(robot)
    constants = {**constants, "B_J": B_J}
    report.constants = constants

    lhs, per_joint = eq38_sides(p, T, robot=robot, plane=plane)
    for i in range(3):
        factor = per_joint[i] / lhs if lhs > 0 else float("inf")
        report.checks.append(Check(
            f"Eq. (38) at joint {i + 1}", lhs < per_joint[i], lhs, per_joint[i],
            f"((T_{i + 1} - B_g{i + 1}) / B_J{i + 1} = {per_joint[i]:.4g})",
            advice=(f"scale gsf.M_P, M_F and M_D (and M_e) down by the factor {factor:.3f} or less "
                    f"(the left side is proportional to them), or raise torque limit {i + 1} above "
                    f"{T[i] + B_J[i] * lhs - per_joint[i] * B_J[i]:.4g} N m" if factor > 0
                    else f"lower the gravity bounds: (T_{i + 1} - B_g{i + 1}) is not positive")))
    u_M = float(per_joint.min())
    report.checks.append(Check("Eq. (39) u_M from the limits vs Table 1's u_M", p.u_M <= u_M + 1e-3,
                               p.u_M, u_M, "(Table 1's u_M is the joint-2 value only)",
                               advice=f"set gsf.u_M to at most {u_M:.4g} (the smallest joint's bound)"))

    # Eqs. (23)-(24), (28)-(29), with ours and with the paper's constants.
    for label, c in (("ours", constants), ("paper's constants", PAPER_CONSTANTS)):
        eps1, eps2 = epsilon_bounds(p, plane, c)
        report.checks.append(Check(f"Eq. (29) epsilon < min(eps1, eps2) [{label}]",
                                   p.epsilon < min(eps1, eps2), p.epsilon, min(eps1, eps2),
                                   f"(eps1 = {eps1:.4g} (24), eps2 = {eps2:.4g} (28))",
                                   advice=f"lower gsf.epsilon below {min(eps1, eps2):.4g} "
                                          f"(e.g. {0.5 * min(eps1, eps2):.3g})"))
    return report


def eq38_sides(p: GsfParams, torque_limits, *, robot: RobotModel | None = None,
               plane: arm_model.Plane | None = None):
    """Eq. (38): sqrt(sum_j (M_Pj + M_Fj + M_Dj + M_a(p+j) M_ej)^2) < (T_i - B_gi^Ma) / B_Ji,
    the certificate that |u_i| < T_i for any measurement. Returns (lhs, rhs per joint)."""
    robot = robot or load_robot_model()
    ad = adaptation(p, robot, plane or arm_model.Plane())
    M_a = ad.M_a
    r = ad.num_params - 3
    per_axis = np.asarray(p.M_P) + np.asarray(p.M_F) + np.asarray(p.M_D) + M_a[r:] * np.asarray(p.M_e)
    lhs = float(np.sqrt(np.sum(per_axis ** 2)))
    B_g = gravity_regressor_bounds(robot, ad) @ M_a[:r]  # (11)
    return lhs, (np.asarray(torque_limits, dtype=float) - B_g) / np.asarray(jacobian_bound(robot))


def epsilon_bounds(p: GsfParams, plane: arm_model.Plane, c: dict):
    k_e = plane.stiffness_components
    beta_P = max(np.asarray(p.K_P))  # sigma'_M = 1 for every GSF used (Eqs. 45-48)
    beta_F = max(np.asarray(p.K_F) * k_e)
    kappa = max(np.asarray(p.K_D))
    eps1 = math.sqrt(c["mu_m"] / (c["mu_M"] ** 2 * (beta_P + beta_F)))  # (24)
    beta_M = (c["k_c"] * (math.sqrt(np.sum(np.square(p.M_P))) + math.sqrt(np.sum(np.square(p.M_F))))
              + c["mu_M"] * (beta_P + beta_F))
    eps2 = 4 * c["f_m"] / (4 * beta_M + (c["f_M"] + kappa) ** 2)  # (28)
    return eps1, eps2
