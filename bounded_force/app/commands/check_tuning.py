"""The paper's tuning conditions, Eqs. (10), (11), (23)-(24), (28)-(29), (38)-(39), on any arm.

The constants of Properties 5-8 (B_J, mu_m, mu_M, k_c, f_m, f_M) are computed from the
MultibodyPlant over a region of joint space around the task: the box spanned by q(0)
and IK(x_d), widened by `margin_deg` on every side (default 10 deg), sampled at random
(seeded) plus its corners. B_J is also given globally (its closed form holds for all q).

On an arm of n joints (docs/model.md §3b) the task inertia is Lambda = (J M^-1 J^T)^-1, the
paper's H_x where J is square, and Eq. (38) at joint i becomes

    sqrt(sum_j (M_Pj + M_Fj + M_Dj + M_a(p+j) M_ej)^2) < (T_i - B_gi - B_Wi U_o - B_Ni) / B_Ji    (38n)

with U_o = sqrt(sum_a (M_Ra + M_Wa)^2) the orientation terms' bound (pose task; 0 otherwise),
B_Wi = 1 the norm of an angular Jacobian column (a unit axis), and B_Ni = sqrt(n) (M_N + M_Nd)
the null-space term's (0 where it is off). Off the paper's arm, B_J and B_g (Eq. 11n) are maxima over the
joint-limit box (within +-pi where a joint turns freely): BOX_SAMPLES seeded uniform samples,
then L-BFGS-B (box-bounded, finite-difference gradients) from the REFINE_STARTS best. A local
search can miss a larger maximum elsewhere: the bounds are estimates, not proofs.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field

import numpy as np
from pydrake.multibody.tree import JacobianWrtVariable
from pydrake.systems.framework import DiagramBuilder

from bounded_force import arm_model
from bounded_force.chain_model import chain_model
from bounded_force.diagrams.arm_plant import add_arm_and_plane
from bounded_force.robot_model import RobotModel, load_robot_model
from bounded_force.systems.gsf_controller import Adaptation, adaptation
from bounded_force.settings import GsfParams
from bounded_force.uncertainty import covers, worst_case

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
    envelope: dict | None = None  # payload_envelope's, where the scenario states an uncertainty set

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
        if self.envelope is not None:
            lines.append(envelope_line(self.envelope))
        if any(not c.holds and c.advice for c in self.checks):
            lines.append("")
            lines += ["The advice makes each condition hold: it buys torques bounded by construction at the price of "
                      "response. Smaller bounds and gains slow the force loop, so the run may no longer reach f_d or "
                      "settle by t_f; run the changed scenario (bounded-force run --scenario FILE) and read its "
                      "final normal force and force settling time before you adopt it."]
        return "\n".join(lines)


BOX_SAMPLES = 4000
ON_AXIS = 1e-9  # m: a B_J below it is a joint whose axis holds the tool point
REFINE_STARTS = 3


def joint_box(robot: RobotModel):
    """The joint-limit box, within +-pi where a joint turns freely (lower, upper)."""
    return np.maximum(robot.position_limits[0], -np.pi), np.minimum(robot.position_limits[1], np.pi)


def box_maxima(robot: RobotModel, values, seed: int, found_at: list | None = None, box=None) -> np.ndarray:
    """The largest value of each component of values(q) (nonnegative, any shape) over the
    joint-limit box (or `box`, (lower, upper)): sampled, then refined by L-BFGS-B from the best
    samples (module text). found_at: a list that receives the samples and every refined point."""
    from scipy.optimize import minimize

    lo, hi = joint_box(robot) if box is None else (np.asarray(box[0], float), np.asarray(box[1], float))
    Q = np.random.default_rng(seed).uniform(lo, hi, (BOX_SAMPLES, robot.num_joints))
    V = np.array([values(q) for q in Q])
    best = V.max(axis=0)
    flat, flat_best = V.reshape(len(Q), -1), best.ravel()
    for k in np.flatnonzero(flat_best > 0):
        for start in np.argsort(flat[:, k])[-REFINE_STARTS:]:
            found = minimize(lambda q, k=k: -values(q).ravel()[k], Q[start], method="L-BFGS-B",
                             bounds=list(zip(lo, hi)))
            flat_best[k] = max(flat_best[k], -float(found.fun))
            if found_at is not None:
                found_at.append(np.asarray(found.x))
    if found_at is not None:
        found_at.extend(Q)
    return flat_best.reshape(best.shape)


def task_box(robot: RobotModel, q0, x_d, margin_deg: float = 10.0):
    """The task region's joint box: spanned by q(0) and IK of x_d (a point, or the rows of an
    array: a moving target's ends), widened by margin_deg, inside the joint limits (lower, upper)."""
    targets = np.atleast_2d(np.asarray(x_d, dtype=float))
    q = [np.asarray(q0, dtype=float)]
    for x in targets:
        q.append(robot.inverse_kinematics(x, q[-1]))
    lower, upper = joint_box(robot)
    lo = np.maximum(np.min(q, axis=0) - np.deg2rad(margin_deg), lower)
    hi = np.minimum(np.max(q, axis=0) + np.deg2rad(margin_deg), upper)
    return lo, hi


def scenario_targets(scenario) -> np.ndarray:
    """x_d, and where the target moves the ends of its path (a circle's or an endless line's
    over t_final): the points the task region spans."""
    path = scenario.target_path()
    if not path.moving:
        return np.atleast_2d(np.asarray(scenario.x_d, dtype=float))
    t = np.linspace(path.start, min(path.start + path.duration, scenario.t_final), 9)
    return np.vstack([np.asarray(scenario.x_d, dtype=float), path.positions(t)])


def task_region(robot: RobotModel, q0, x_d, margin_deg: float = 10.0, samples: int = 400, seed: int = 0):
    q_d = robot.inverse_kinematics(x_d, q0)
    lo = np.minimum(q0, q_d) - np.deg2rad(margin_deg)
    hi = np.maximum(q0, q_d) + np.deg2rad(margin_deg)
    rng = np.random.default_rng(seed)
    points = [np.array(c) for c in itertools.product(*zip(lo, hi))]
    points += list(rng.uniform(lo, hi, size=(samples, len(q0))))
    description = (f"joint box q in [{np.round(np.rad2deg(lo), 1).tolist()}, "
                   f"{np.round(np.rad2deg(hi), 1).tolist()}] deg (q(0) and IK(x_d) +- {margin_deg} deg), "
                   f"{len(points)} samples, seed {seed}")
    return points, description


def plant_constants(points, robot: RobotModel, *, pose: bool = False, progress=None, friction=None) -> dict:
    """mu_m, mu_M (H_x), k_c (C_x), f_m, f_M (F_x) and sampled B_J, from the plant; on the pose
    task (6 x n J) and a redundant arm, H_x = Lambda = (J M^-1 J^T)^-1 and F_x = Lambda J M^-1 F
    M^-1 J^T Lambda (the paper's J^-T M J^-1 and J^-T F J^-1 where J is square).

    F is the URDF's viscous damping plus, with `friction` (a joint_friction.FrictionLaw), the
    drive's friction as its viscous envelope over the joints' speed limits: f_m from the least
    tau_f,i / qdot_i, f_M from the largest (Property 8 on the speeds the robot can reach; docs/model.md)."""
    builder = DiagramBuilder()
    handles = add_arm_and_plane(builder, urdf_path=robot.urdf_path, tool_frame=robot.tool_frame.name())
    plant = handles.plant
    context = plant.CreateDefaultContext()
    n = robot.num_joints
    damping = np.array([j.default_damping() for j in sorted(robot.joints, key=lambda j: j.velocity_start())])
    low, high = friction.viscous_envelope(robot.velocity_limits) if friction is not None else (0.0, 0.0)
    F_low, F_high = np.diag(damping + low), np.diag(damping + high)  # Property 8's two sides
    tool, world = handles.tool_frame, plant.world_frame()
    m = 6 if pose else 3
    directions = [d / np.linalg.norm(d) for d in itertools.product((-1.0, 0.0, 1.0), repeat=3) if any(d)]
    if pose:  # unit task velocities: the linear directions, then the angular ones
        directions = [np.r_[d, np.zeros(3)] for d in directions] + [np.r_[np.zeros(3), d] for d in directions]
    mu, f_low, f_high, k_c, b_j = [], [], [], 0.0, np.zeros(n)
    for done, q in enumerate(points):
        if progress is not None and done % 100 == 0:
            progress(done, len(points))
        plant.SetPositions(context, q)
        plant.SetVelocities(context, np.zeros(n))
        if pose:
            J_s = plant.CalcJacobianSpatialVelocity(context, JacobianWrtVariable.kV, tool, np.zeros(3), world, world)
            J = np.vstack([J_s[3:], J_s[:3]])
        else:
            J = plant.CalcJacobianTranslationalVelocity(context, JacobianWrtVariable.kV, tool,
                                                        np.zeros(3), world, world)
        M_inv = np.linalg.inv(plant.CalcMassMatrix(context))
        H_x = np.linalg.inv(J @ M_inv @ J.T)  # Eq. (3); Lambda off a square J
        JMH = M_inv @ J.T @ H_x  # J^-1 on a square J (the dynamically consistent inverse)
        mu.extend(np.linalg.eigvalsh(H_x)[[0, -1]])
        f_low.append(np.linalg.eigvalsh(JMH.T @ F_low @ JMH)[0])  # f_m I <= F_x (Property 8)
        f_high.append(np.linalg.eigvalsh(JMH.T @ F_high @ JMH)[-1])  # F_x <= f_M I
        b_j = np.maximum(b_j, np.linalg.norm(J[:3], axis=0))  # ||J_i^T|| = norm of column i
        J_plus = J.T @ np.linalg.inv(J @ J.T)
        for xdot in directions:
            plant.SetVelocities(context, J_plus @ xdot)
            if pose:
                bias = plant.CalcBiasSpatialAcceleration(context, JacobianWrtVariable.kV, tool, np.zeros(3),
                                                         world, world)
                Jdot_qdot = np.r_[bias.translational(), bias.rotational()]
            else:
                Jdot_qdot = plant.CalcBiasTranslationalAcceleration(
                    context, JacobianWrtVariable.kV, tool, np.zeros(3), world, world).ravel()
            # C_x xdot = J^-T C(q, qdot) qdot - H_x Jdot qdot (Eq. 3), |xdot| = 1
            Cx_xdot = JMH.T @ plant.CalcBiasTerm(context) - H_x @ Jdot_qdot
            k_c = max(k_c, float(np.linalg.norm(Cx_xdot)))
    assert len(J) == m
    return {"mu_m": min(mu), "mu_M": max(mu), "k_c": k_c, "f_m": min(f_low), "f_M": max(f_high),
            "B_J_sampled": b_j.tolist()}


def global_jacobian_bound() -> list:
    """max over all q of ||J_i^T||: sqrt(d^2 + 4 a^2), 2 a, a (columns of J)."""
    A, D = arm_model.A, arm_model.D
    return [math.sqrt(D * D + 4 * A * A), 2 * A, A]


def gravity_bound(robot: RobotModel, ad: Adaptation, M_a, box=None) -> np.ndarray:
    """B_g^Ma per joint, the bound of |(G(q) theta_hat)_i| for any theta_hat inside its bounds.
    The paper's arm: Eq. (11), sum_l B_Gil M_al with B_Gil = max over q of |G_il(q)| (its sines
    and cosines: 1 or 0). Any other arm: Eq. (11n), max over the joint-limit box (or `box`, the
    task region's: with a stated uncertainty set, region_box) of sum_l |G_il(q)| M_al, the exact
    worst case, which Eq. (11)'s sum of maxima bounds from above."""
    M_g = np.asarray(M_a, dtype=float)[:ad.num_gravity]
    if ad.mode == "paper":
        return np.array([[0, 0, 0, 0], [1, 1, 1, 1], [0, 0, 1, 1]], dtype=float) @ M_g  # (11)
    chain = chain_model(robot)
    key = ("B_g", tuple(M_g), None if box is None else (tuple(box[0]), tuple(box[1])))
    return _cached(robot, key, lambda: box_maxima(robot, lambda q: np.abs(chain.terms(q)[2]) @ M_g, seed=5,
                                                  box=box))  # (11n)


def region_box(robot: RobotModel, scenario_q0, x_d, uncertainty, margin_deg: float = 10.0):
    """Where Eq. (11n)'s B_g is taken: with a stated uncertainty set, the task region's joint box
    (the certificate then holds while the arm stays in it: the user states the task, as its
    payload); else None, the joint-limit box."""
    if not covers(robot, uncertainty):
        return None
    return task_box(robot, np.asarray(scenario_q0, float), np.asarray(x_d, float), margin_deg)


def jacobian_bound(robot: RobotModel) -> list:
    """B_J: max over q of ||J_i^T|| (Property 5, the tool point's 3 x n J): the closed form on
    the paper's arm, over the joint-limit box on any other."""
    if robot.is_paper_arm:
        return global_jacobian_bound()
    return _cached(robot, "B_J", lambda: box_maxima(
        robot, lambda q: np.linalg.norm(chain_model(robot).terms(q)[1], axis=0), seed=6)).tolist()


def _cached(robot: RobotModel, key: str, compute):
    """A bound of this robot model, computed once (it depends on the URDF only)."""
    store = robot.__dict__.setdefault("_box_bounds", {})  # (a few per tuning: B_J, B_g at some M_a)
    if key not in store:
        store[key] = compute()
    return store[key]


def orientation_and_null_bounds(p: GsfParams, robot: RobotModel, pose: bool) -> tuple[float, float]:
    """(U_o, B_N) of Eq. (38n): the orientation terms' and the null-space term's bounds."""
    U_o = float(np.sqrt(np.sum((np.asarray(p.M_R) + np.asarray(p.M_W)) ** 2))) if pose else 0.0
    null = robot.num_joints > (6 if pose else 3) and (p.M_N + p.M_Nd) > 0
    return U_o, float(np.sqrt(robot.num_joints) * (p.M_N + p.M_Nd)) if null else 0.0


def check_tuning(params: GsfParams | None = None, *, q0=arm_model.Q0, x_d=(0.307, 0.658, -0.335),
                 plane: arm_model.Plane | None = None, torque_limits=None, robot: RobotModel | None = None,
                 margin_deg: float = 10.0, samples: int = 400, seed: int = 0,
                 constants: dict | None = None, pose: bool = False, progress=None,
                 friction=None, uncertainty=None, envelope: bool = False, targets=None) -> TuningReport:
    """pose: the 6-D pose task (target.rpy_deg given), counted in Eq. (38n) and the constants.
    progress(done, total): the region's samples, every 100. friction: the drive's
    (scenario.joint_friction.law), in f_m and f_M. uncertainty: the stated set
    (scenario.uncertainty): the gravity bounds M_a are its worst case, and B_g is taken over the
    task region spanned by q0 and IK of `targets` (scenario_targets; None: x_d); with `envelope`, the
    report has the payload envelope too (payload_envelope: a few seconds more)."""
    p = (params or GsfParams()).validate()
    plane = plane or arm_model.Plane()
    robot = robot or load_robot_model()
    T = np.asarray(robot.torque_limits if torque_limits is None else torque_limits, dtype=float)
    ad = adaptation(p, robot, plane, uncertainty)
    report = TuningReport()
    # Eq. (11n)'s region: with a stated set the task's (region_box), else the joint-limit box
    box = region_box(robot, q0, x_d if targets is None else targets, uncertainty, margin_deg)
    if envelope and ad.mode == "stated":
        report.envelope = payload_envelope(p, T, robot=robot, plane=plane, pose=pose, uncertainty=uncertainty,
                                           box=box)
    theta, M_a = np.abs(ad.theta_true), ad.M_a
    over_set = np.zeros(len(theta), dtype=bool)
    if covers(robot, uncertainty):  # Eq. (10) for every member of the set (its exact worst case), whatever M_a's source
        r = ad.num_gravity
        worst = worst_case(robot, uncertainty)
        over_set[:r] = worst > theta[:r]
        theta = np.r_[np.maximum(theta[:r], worst), theta[r:]]
    for l, (th, m) in enumerate(zip(theta, M_a)):
        where = " (its worst case over the stated set)" if over_set[l] else ""
        if m == 0:
            if th > 1e-12:
                report.checks.append(Check(f"Eq. (10) |theta_{l + 1}| < M_a{l + 1}", False, abs(th), m,
                                           f"(component switched off but the true value{where} is not 0)"))
            continue
        report.checks.append(Check(f"Eq. (10) |theta_{l + 1}| < M_a{l + 1}", abs(th) < m, abs(th), m, where.strip(),
                                   advice=f"raise gsf.M_a[{l}] from {m:.4g} to more than {abs(th):.4g} "
                                          f"(e.g. {1.1 * abs(th):.4g}, with L_a = 0.9 M_a)"))

    # Eq. (11): B_gi^Ma = sum_l B_Gil M_al with B_Gil = max_q |G_il(q)| (Eq. 11n off the paper's arm).
    B_g = gravity_bound(robot, ad, M_a, box)
    n = robot.num_joints
    for i in range(n):
        report.checks.append(Check(
            f"Eq. (11) B_g{i + 1}^Ma < T_{i + 1}", B_g[i] < T[i], B_g[i], T[i],
            advice=f"lower the gravity bounds gsf.M_a[:{ad.num_gravity}] by the factor {T[i] / B_g[i]:.3f} or "
                   f"less, or raise torque limit {i + 1} above {B_g[i]:.4g} N m" if B_g[i] > 0 else ""))

    if constants is None:
        points, description = task_region(robot, np.asarray(q0), np.asarray(x_d), margin_deg, samples, seed)
        constants = plant_constants(points, robot, pose=pose, progress=progress, friction=friction)
        report.region = {"description": description}
    else:
        report.region = {"description": "constants given"}
    B_J = jacobian_bound(robot)
    constants = {**constants, "B_J": B_J}
    report.constants = constants

    lhs, per_joint = eq38_sides(p, T, robot=robot, plane=plane, pose=pose, uncertainty=uncertainty, box=box)
    U_o, B_N = orientation_and_null_bounds(p, robot, pose)
    for i in range(n):
        factor = per_joint[i] / lhs if lhs > 0 else float("inf")
        terms = (" - U_o" if U_o else "") + (f" - B_N{i + 1}" if B_N else "")
        if B_J[i] < ON_AXIS:  # the tool point on the joint's axis: no lever for the position terms
            others = B_g[i] + U_o + B_N
            report.checks.append(Check(
                f"Eq. (38) at joint {i + 1}", others < T[i], others, T[i],
                f"(B_g{i + 1}{' + U_o' if U_o else ''}{f' + B_N{i + 1}' if B_N else ''} < T_{i + 1}: the tool point "
                f"is on its axis, B_J{i + 1} = 0)", advice=impossible_at(i, T[i], B_g[i], U_o, B_N)))
            continue
        report.checks.append(Check(
            f"Eq. (38) at joint {i + 1}", lhs < per_joint[i], lhs, per_joint[i],
            f"((T_{i + 1} - B_g{i + 1}{terms}) / B_J{i + 1} = {per_joint[i]:.4g})",
            advice=(f"scale gsf.M_P, M_F and M_D (and M_e) down by the factor {factor:.3f} or less "
                    f"(the left side is proportional to them), or raise torque limit {i + 1} above "
                    f"{T[i] + B_J[i] * lhs - per_joint[i] * B_J[i]:.4g} N m" if factor > 0
                    else impossible_at(i, T[i], B_g[i], U_o, B_N))))
    u_M = float(per_joint[np.asarray(B_J) >= ON_AXIS].min())
    report.checks.append(Check("Eq. (39) u_M from the limits vs Table 1's u_M", p.u_M <= u_M + 1e-3,
                               p.u_M, u_M, "(Table 1's u_M is the joint-2 value only)",
                               advice=f"set gsf.u_M to at most {u_M:.4g} (the smallest joint's bound)"))

    # Eqs. (23)-(24), (28)-(29), with ours and, on the paper's arm, with the paper's constants
    for label, c in epsilon_constants(constants, robot):
        eps1, eps2 = epsilon_bounds(p, plane, c)
        bound = min(eps1, eps2)
        advice = (f"lower gsf.epsilon below {bound:.4g} (e.g. {0.5 * bound:.3g})" if bound > 0 else
                  f"impossible: f_m = {c['f_m']:.3g}, the arm has no joint friction in its URDF's damping or in "
                  f"joint_friction (Property 8 needs f_m > 0), so Eq. (28) leaves no epsilon > 0")
        report.checks.append(Check(f"Eq. (29) epsilon < min(eps1, eps2) [{label}]",
                                   p.epsilon < bound, p.epsilon, bound,
                                   f"(eps1 = {eps1:.4g} (24), eps2 = {eps2:.4g} (28))", advice=advice))
    return report


def epsilon_constants(constants: dict, robot: RobotModel | None) -> list[tuple[str, dict]]:
    """The constants Eq. (29) is checked with: ours, and on the paper's arm the paper's too (they
    are its 3-DOF arm's, and say nothing about another)."""
    paper = robot is None or robot.is_paper_arm
    return [("ours", constants)] + ([("paper's constants", PAPER_CONSTANTS)] if paper else [])


ENVELOPE_TOLERANCE_KG = 0.01
ENVELOPE_MAX_KG = 1000.0


def payload_envelope(p: GsfParams, torque_limits, *, robot: RobotModel, plane, pose: bool, uncertainty,
                     box=None) -> dict:
    """The largest payload (kg; its centre of mass within uncertainty.payload_com_radius of the
    tool point, the links within their band) for which the gains keep Eqs. (10), (11) and (38)
    (the checks the payload moves; the constants of Eq. 29 are the nominal plant's), by
    bisection to ENVELOPE_TOLERANCE_KG, and the check that binds just beyond it."""
    import dataclasses

    T = np.asarray(torque_limits, dtype=float)
    U_o, B_N = orientation_and_null_bounds(p, robot, pose)
    B_J = np.asarray(jacobian_bound(robot))
    # Eq. (11n)'s box maximum once, at the stated set (its samples and refined maximizers kept),
    # then over those points for every mass the search tries (B_g moves little with the payload)
    chain, points = chain_model(robot), []
    stated = adaptation(p, robot, plane, dataclasses.replace(uncertainty, kind="stated"))
    r = stated.num_gravity
    box_maxima(robot, lambda q: np.abs(chain.terms(q)[2]) @ stated.M_a[:r], seed=5, found_at=points, box=box)
    G = np.abs(np.array([chain.terms(q)[2] for q in points]))  # (points, n, r)

    def failing(mass: float):
        config = dataclasses.replace(uncertainty, kind="stated", payload_mass_max=mass)
        ad = adaptation(p, robot, plane, config)
        B_g = (G @ ad.M_a[:r]).max(axis=0)
        rhs = eq38_rhs(robot, ad, ad.M_a, T, U_o, B_N, B_g=B_g)
        margins = np.where(B_J >= ON_AXIS, rhs - eq38_lhs(p, ad.M_a, r), T - B_g - U_o - B_N)
        margins = np.minimum(margins, T - B_g)  # Eq. (11)
        i = int(np.argmin(margins))
        return None if margins[i] > 0 else i
    if failing(0.0) is not None:
        return {"mass": None, "binding_joint": failing(0.0) + 1, "radius": uncertainty.payload_com_radius}
    low, high = 0.0, 1.0
    while failing(high) is None and high < ENVELOPE_MAX_KG:
        low, high = high, 2 * high
    if failing(high) is None:
        return {"mass": ENVELOPE_MAX_KG, "binding_joint": None, "radius": uncertainty.payload_com_radius}
    while high - low > ENVELOPE_TOLERANCE_KG:
        mid = 0.5 * (low + high)
        low, high = (mid, high) if failing(mid) is None else (low, mid)
    return {"mass": low, "binding_joint": failing(high) + 1, "radius": uncertainty.payload_com_radius}


def envelope_line(envelope: dict) -> str:
    """payload_envelope's result in one line."""
    r = f"its centre of mass within {envelope['radius']:g} m of the tool point"
    if envelope["mass"] is None:
        return (f"payload envelope: not certified even with no payload (joint {envelope['binding_joint']} binds: "
                f"Eq. 38 or 11 fails there at 0 kg)")
    if envelope["binding_joint"] is None:
        return f"payload envelope: certified for any payload up to {envelope['mass']:g} kg ({r})"
    return (f"payload envelope: these gains stay certified (Eqs. 10, 11, 38) for a payload up to "
            f"{envelope['mass']:.2f} kg ({r}); beyond it joint {envelope['binding_joint']} binds")


def impossible_at(i: int, T_i: float, B_g_i: float, U_o: float, B_N: float) -> str:
    """Why Eq. (38n)'s right side at joint i is not positive, naming its largest term."""
    terms = {"the gravity bound B_g": B_g_i, "the orientation terms' bound U_o (gsf.M_R + M_W)": U_o,
             "the null-space term's bound B_N (gsf.M_N + M_Nd)": B_N}
    name = max(terms, key=terms.get)
    return (f"impossible at joint {i + 1}: T_{i + 1} = {T_i:.4g} N m leaves nothing after B_g + U_o + B_N = "
            f"{B_g_i + U_o + B_N:.4g} N m; the largest is {name} ({terms[name]:.4g} N m): lower it")


def eq38_sides(p: GsfParams, torque_limits, *, robot: RobotModel | None = None,
               plane: arm_model.Plane | None = None, pose: bool = False, uncertainty=None, box=None):
    """Eq. (38): sqrt(sum_j (M_Pj + M_Fj + M_Dj + M_a(p+j) M_ej)^2) < (T_i - B_gi^Ma) / B_Ji,
    the certificate that |u_i| < T_i for any measurement; with the pose task and the
    null-space term, Eq. (38n) (module text). Returns (lhs, rhs per joint)."""
    robot = robot or load_robot_model()
    ad = adaptation(p, robot, plane or arm_model.Plane(), uncertainty)
    lhs = eq38_lhs(p, ad.M_a, ad.num_gravity)
    return lhs, eq38_rhs(robot, ad, ad.M_a, torque_limits, *orientation_and_null_bounds(p, robot, pose), box=box)


def eq38_lhs(p: GsfParams, M_a, r: int) -> float:
    """Eq. (38)'s left side, sqrt(sum_j (M_Pj + M_Fj + M_Dj + M_a(r+j) M_ej)^2) (r gravity parameters)."""
    per_axis = np.asarray(p.M_P) + np.asarray(p.M_F) + np.asarray(p.M_D) + np.asarray(M_a)[r:] * np.asarray(p.M_e)
    return float(np.sqrt(np.sum(per_axis ** 2)))


def eq38_rhs(robot: RobotModel, ad: Adaptation, M_a, torque_limits, U_o: float = 0.0, B_N: float = 0.0,
             box=None, B_g=None):
    """(T_i - B_gi - B_Wi U_o - B_Ni) / B_Ji per joint (Eqs. 38, 38n; B_Wi = 1); B_g: Eq. (11n)'s,
    where already taken (else gravity_bound over `box`)."""
    if B_g is None:
        B_g = gravity_bound(robot, ad, M_a, box)  # (11), (11n)
    room, B_J = np.asarray(torque_limits, dtype=float) - B_g - U_o - B_N, np.asarray(jacobian_bound(robot))
    with np.errstate(divide="ignore"):  # on the axis (B_J = 0): any position bound, or none
        return np.where(B_J >= ON_AXIS, room / np.maximum(B_J, ON_AXIS), np.where(room > 0, np.inf, -np.inf))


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
