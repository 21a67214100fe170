"""What `bounded-force tune` searches: the gains and bounds of one controller, as an optuna
trial's suggestions, and the paper's tuning steps 1-3 (section 4.3) as rules.

GSF law (Eqs. 7-9):
- step 1 (Eqs. 10-11): M_a = (1 + rho_g) |theta_g| for the gravity parameters of the robot
  model (its URDF) and (1 + rho_k) k |n_j| for the stiffness ones (the plane's stiffness
  bound k_max = (1 + rho_k) k); raised to 1.05 |theta_hat(0)| where the scenario's initial
  estimate would lie outside (-M_a, M_a); L_a = 0.9 M_a (Table 1's rule).
- step 2: M_e = the largest deformation expected, |f_d| / k_min with k_min = k / (1 + rho_k),
  on the axes where the plane has stiffness; L_e = 0.7 M_e (Table 1's rule).
- step 3 (Eq. 38): the bounds M_P, M_F, M_D by construction: a fraction `room` of the right
  side min_i (T_i - B_gi) / B_Ji is shared over the axes (weights w_j) and, on each axis, among
  D, F and P (shares); room <= 1 - margin is certified, above it is not (the search reaches
  there so that it can say how far from certified the regulating tunings are). u_M (Eq. 39)
  is set to that right side.
- steps 4-9 are the search: K_P, K_F, K_D per axis and the gravity and stiffness adaptation
  gains as factors of the scenario's Gamma. L_P, L_F stay Table 1's 0.9 M; epsilon (step 8)
  is half of Eq. (29)'s bound, with our constants and, on the paper's arm, the paper's (its effect
  over t_f is nil at that size: Gamma_e eps sigma_e ~ 1e-3 1/s).
- an axis the plane's normal does not reach has no force error: M_F there is a token 0.1 %.
- step 9 for the start trials (tune --no-start-refinement leaves them as designed): each one's
  stiffness adaptation factor where its first seed run's final force meets f_d (GsfSpace.refined).

Baselines (osc, qp, qp_dir): the shared law's K_p, K_d (the same on every axis), K_Pf, K_If.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from bounded_force.app.commands import check_tuning
from bounded_force.diagrams.scenario import Scenario
from bounded_force.systems.gsf_controller import adaptation
from bounded_force.diagrams.controllers import builtins_where
from bounded_force.settings import NUM_STIFFNESS, LINEAR_ZONE, GsfParams
from bounded_force.uncertainty import covers, gravity_bounds
from bounded_force.errors import InputError

TUNABLE = builtins_where(tuned=True)
TOKEN_SHARE = 1e-3  # M_F on an axis without force, of that axis's share
EPSILON_FRACTION = 0.5  # epsilon = half of Eq. (29)'s bound
THETA_HAT0_ROOM = 1.05  # M_a at least 1.05 |theta_hat(0)|: the initial estimate inside (-M_a, M_a)
GAMMA_E = "Gamma_stiffness_factor"  # log10 of the stiffness adaptation's factor of the scenario's Gamma
REFINE_STEPS = (-0.4, -0.2, 0.0, 0.2, 0.4)  # step 9's grid, decades around a start trial's factor


@dataclass(frozen=True)
class Margins:
    """The tuner's documented margins (README, "Certified gains"), each a CLI flag."""

    certificate: float = 0.02  # Eq. (38): LHS <= (1 - 0.02) min_i RHS_i
    period: float = 1.5  # the loop through the link stays stable up to 1.5 x the sample period
    parameter: float = 0.2  # rho_g: the gravity parameters' bounds 20 % above the model's
    stiffness: float = 0.2  # rho_k: the plane's stiffness known within a factor 1.2


class _Space:
    """One table of the trial's parameters: `ranges` name -> (low, high) as optuna sees them
    (log10 of the value for the names in `logs`), read by suggest and by the start trials."""

    ranges: dict = {}
    logs: frozenset = frozenset()

    def _set_ranges(self, linear: dict, log: dict) -> None:
        self.ranges = {**linear, **{k: (math.log10(lo), math.log10(hi)) for k, (lo, hi) in log.items()}}
        self.logs = frozenset(log)

    def _suggest(self, trial, name: str) -> float:
        x = trial.suggest_float(name, *self.ranges[name])
        return 10.0 ** x if name in self.logs else x

    def refinement_grid(self, params: dict) -> list[float]:
        """Step 9's grid for a start trial: none (the GSF space has one)."""
        return []

    def _clip(self, params: dict) -> dict:
        """A start trial inside the ranges (in the trial's own scale)."""
        return {k: float(min(max(v, self.ranges[k][0]), self.ranges[k][1])) for k, v in params.items()}


class GsfSpace(_Space):
    """The GSF law's search space on one scenario (steps 1-3 fixed by the rules above)."""

    # log ranges of the gains; Table 1's K_F (800-3500) lies above: such a force loop needs a
    # controller faster than 1.5 kHz (analyze), so its start trial is clipped to 100
    K_P, K_F, K_D = (10.0, 1000.0), (0.5, 100.0), (10.0, 1000.0)
    GAMMA_GRAVITY, GAMMA_STIFFNESS = (0.3, 3.0), (0.1, 3.0)  # factors of the scenario's Gamma
    # With a stated uncertainty set the gravity is known to within it: its adaptation may be slowed
    # down to nearly fixed (with epsilon at Eq. 29's bound, Eq. 8 integrates xdot, so theta_hat
    # drifts with every displacement, and a certified M_P cannot overcome that drift's torque)
    GAMMA_GRAVITY_STATED = (1e-4, 3.0)
    ROOM = (0.3, 1.3)

    def __init__(self, scenario: Scenario, margins: Margins = Margins()):
        self.scenario, self.margins = scenario, margins
        self.robot = scenario.robot_model()
        self.plane = scenario.plane.build()
        self.T = np.asarray(scenario.T, dtype=float)
        self.base = scenario.gsf
        self.bounds, self.rules = paper_steps(scenario, margins)
        params = dataclasses.replace(self.base, **self.bounds)
        self.ad = adaptation(params, self.robot, self.plane, scenario.uncertainty)
        r = self.ad.num_gravity
        self.contact = np.asarray(self.bounds["M_a"][r:]) * np.asarray(self.bounds["M_e"])  # M_a(p+j) M_ej
        self.pose = scenario.target.orientation is not None  # the pose task: its bounds stay the scenario's
        self.box = check_tuning.region_box(self.robot, scenario.q0, check_tuning.scenario_targets(scenario),
                                           scenario.uncertainty)  # B_g's region
        self.rhs = check_tuning.eq38_rhs(self.robot, self.ad, self.bounds["M_a"], self.T,  # (38n)'s right side
                                         *check_tuning.orientation_and_null_bounds(self.base, self.robot, self.pose),
                                         box=self.box)
        if not np.all(self.rhs > 0):  # no bound M_P + M_F + M_D fits at some joints: say which, and why
            U_o, B_N = check_tuning.orientation_and_null_bounds(self.base, self.robot, self.pose)
            B_g = check_tuning.gravity_bound(self.robot, self.ad, self.bounds["M_a"], self.box)
            why = "; ".join(check_tuning.impossible_at(i, self.T[i], B_g[i], U_o, B_N)
                            for i in np.flatnonzero(~(self.rhs > 0)))
            raise InputError(f"the certificate (Eq. 38n) on {self.robot.urdf_path.name}, with tune's step-1 gravity "
                             f"bounds: {why}")
        self.u_M = float(self.rhs.min())
        self.force_axes = np.abs(self.plane.normal) > 1e-9
        # room below what the contact term alone takes builds nothing: start a little above it
        self.room_range = (min(max(self.ROOM[0], float(np.linalg.norm(self.contact)) / self.u_M + 0.05),
                               self.ROOM[1] - 0.1), self.ROOM[1])
        stated = covers(self.robot, scenario.uncertainty)
        self._set_ranges({"room": self.room_range, **{f"w_{j}": (0.05, 1.0) for j in (1, 2, 3)},
                          "share_D": (0.05, 0.9), "share_F": (0.05, 0.9)},
                         {**{f"K_{n}_{j}": getattr(self, f"K_{n}") for n in "PFD" for j in (1, 2, 3)},
                          "Gamma_gravity_factor": self.GAMMA_GRAVITY_STATED if stated else self.GAMMA_GRAVITY,
                          "Gamma_stiffness_factor": self.GAMMA_STIFFNESS})
        points, _ = check_tuning.task_region(self.robot, np.asarray(scenario.q0), np.asarray(scenario.x_d))
        self.constants = check_tuning.plant_constants(points, self.robot, pose=self.pose,
                                                      friction=scenario.joint_friction.law(self.robot.num_joints))
        if not self.constants["f_m"] > 0:  # Eq. (28): eps2 = 4 f_m / (...) = 0 whatever the gains
            raise InputError(f"the certificate (Eq. 29) is impossible on {self.robot.urdf_path.name}: f_m = "
                             f"{self.constants['f_m']:.3g}: no joint friction in its URDF's damping or in "
                             f"joint_friction (Property 8 needs f_m > 0), so Eq. (28) leaves no epsilon > 0")

    def epsilon_bound(self, p: GsfParams) -> float:
        """min(eps1, eps2) of Eqs. (24), (28), with our constants (and the paper's, on its arm) (29)."""
        return min(min(check_tuning.epsilon_bounds(p, self.plane, c))
                   for _, c in check_tuning.epsilon_constants(self.constants, self.robot))

    def bounds_for(self, room: float, w, share_D: float, share_F: float):
        """M_P, M_F, M_D with sqrt(sum_j (M_Pj + M_Fj + M_Dj + c_j)^2) = room u_M (Eq. 38),
        b_j = lam w_j the axis j's P + F + D; None when the contact term alone exceeds it."""
        w, c = np.asarray(w, float), self.contact
        R = room * self.u_M
        a, b, cc = w @ w, 2 * w @ c, c @ c - R * R
        disc = b * b - 4 * a * cc
        if cc >= 0 or disc < 0:
            return None
        lam = (-b + math.sqrt(disc)) / (2 * a)
        total = lam * w
        M_D = share_D * total
        # an axis the plane's normal does not reach has no force error: a token F bound there
        M_F = np.where(self.force_axes, share_F, TOKEN_SHARE) * (total - M_D)
        return {"M_P": (total - M_D - M_F).tolist(), "M_F": M_F.tolist(), "M_D": M_D.tolist()}

    def suggest(self, trial) -> tuple[Scenario | None, dict]:
        """The trial's scenario (None when no bounds fit) and what it was built from."""
        K_P, K_F, K_D = ([self._suggest(trial, f"K_{n}_{j}") for j in (1, 2, 3)] for n in "PFD")
        room = self._suggest(trial, "room")
        w = [self._suggest(trial, f"w_{j}") for j in (1, 2, 3)]
        share_D, share_F = self._suggest(trial, "share_D"), self._suggest(trial, "share_F")
        gamma_g = self._suggest(trial, "Gamma_gravity_factor")
        gamma_e = self._suggest(trial, "Gamma_stiffness_factor")
        bounds = self.bounds_for(room, w, share_D, share_F)
        info = {"room": room}
        if bounds is None:
            return None, {**info, "why": "the contact term M_a M_e alone exceeds the room of Eq. (38)"}
        r = self.ad.num_gravity
        gamma = np.asarray(self.ad.Gamma, float) * np.r_[np.full(r, gamma_g), np.full(NUM_STIFFNESS, gamma_e)]
        p = dataclasses.replace(self.base, **{
            **self.bounds, **bounds, "K_P": K_P, "K_F": K_F, "K_D": K_D, "Gamma": gamma.tolist(),
            "L_P": [], "L_F": [], "u_M": math.floor(self.u_M * 1e4) / 1e4})  # L: Table 1's 0.9 M
        # step 8: epsilon inside Eq. (29), a fixed fraction of its bound
        p = dataclasses.replace(p, epsilon=float(EPSILON_FRACTION * self.epsilon_bound(p)))
        return dataclasses.replace(self.scenario, gsf=p), info

    def initial(self) -> list[dict]:
        """Trials to start from: Table 1's gains with its bounds' proportions brought inside
        the certificate, a slow, well-damped design, and the scenario's own where certified."""
        table1 = self._from_base(1 - self.margins.certificate, np.ones(len(self.force_axes), dtype=bool))
        # a slow approach (small M_P), a damped force loop at K_F = 8, half Table 1's stiffness adaptation
        damped = {"K_P_1": 2.0, "K_P_2": 2.0, "K_P_3": 2.0, "K_F_1": 0.0, "K_F_2": 0.9, "K_F_3": 0.9,
                  "K_D_1": 1.78, "K_D_2": 1.78, "K_D_3": 1.78, "room": 1 - self.margins.certificate - 0.005,
                  "w_1": 0.29, "w_2": 0.81, "w_3": 1.0, "share_D": 0.45, "share_F": 0.7,
                  "Gamma_gravity_factor": 0.0, "Gamma_stiffness_factor": -0.3}
        own = self._own_gains()
        return [self._clip(table1), self._clip(damped)] + ([self._clip(own)] if own is not None else [])

    def refinement_grid(self, params: dict) -> list[float]:
        """Step 9's grid for a start trial: its stiffness-adaptation factor (log10) REFINE_STEPS
        decades around its own, inside the range (see refined)."""
        lo, hi = self.ranges[GAMMA_E]
        return sorted({float(min(max(params[GAMMA_E] + d, lo), hi)) for d in REFINE_STEPS})

    @staticmethod
    def refined(params: dict, grid: list[float], offsets: list[float | None], keep_within: float = 0.0) -> dict:
        """The start trial with its stiffness-adaptation factor where the final force offset of
        its first seed run (signed, over the grid; None: a run that failed) crosses 0, interpolated
        between the crossing nearest its own factor; without a crossing, the grid's smallest
        |offset|. The start as it is when its own offset is within keep_within (N), or when no
        run of the grid held.

        Why: with epsilon at Eq. (29)'s bound, Eq. (8) integrates Y_e^T xdot, so theta_hat_e ends
        where the path takes it, and the steady force offset is set by Gamma_e: the feasible set is
        a thin sheet across that factor, which a search over 16 dimensions rarely hits."""
        pts = [(x, e) for x, e in zip(grid, offsets) if e is not None and math.isfinite(e)]
        if not pts:
            return params
        x0 = params[GAMMA_E]
        own = [e for x, e in pts if abs(x - x0) < 1e-12]
        if own and abs(own[0]) <= keep_within:
            return params
        crossings = [(a, b) for a, b in zip(pts, pts[1:]) if a[1] == 0 or a[1] * b[1] < 0]
        if crossings:
            (xa, ea), (xb, eb) = min(crossings, key=lambda ab: abs((ab[0][0] + ab[1][0]) / 2 - x0))
            x = xa if ea == eb else xa + (xb - xa) * ea / (ea - eb)
        else:
            x = min(pts, key=lambda p: abs(p[1]))[0]
        return {**params, GAMMA_E: float(x)}

    def _base_totals(self) -> np.ndarray:
        b = self.base
        return np.asarray(b.M_P) + np.asarray(b.M_F) + np.asarray(b.M_D)

    def _from_base(self, room: float, axes) -> dict:
        """The scenario's gains, its bounds' proportions at `room` (their per-axis totals as w_j,
        the mean shares; share_F's mean over `axes`), its Gamma (factors 1), as a trial's params."""
        b, total = self.base, self._base_totals()
        share_F = np.asarray(b.M_F)[axes] / (total - np.asarray(b.M_D))[axes]
        return {**{f"K_{n}_{j}": math.log10(v) for n in ("P", "F", "D") for j, v in enumerate(getattr(b, f"K_{n}"), 1)},
                "room": room, **{f"w_{j}": float(v / total.max()) for j, v in enumerate(total, 1)},
                "share_D": float(np.mean(np.asarray(b.M_D) / total)), "share_F": float(np.mean(share_F)),
                "Gamma_gravity_factor": 0.0, "Gamma_stiffness_factor": 0.0}

    def _own_gains(self) -> dict | None:
        """The scenario's own gains and bounds as they are, where they fit the certificate's room
        (a file tune wrote, say): a rerun then starts from what it found. None otherwise."""
        total = self._base_totals()
        room = float(np.linalg.norm(total + self.contact)) / self.u_M
        if not (room <= 1 - self.margins.certificate and np.all(total > 0)):
            return None
        force = self.force_axes if np.any(self.force_axes) else np.ones(len(total), dtype=bool)
        return self._from_base(room, force)

    def certificate(self, scenario: Scenario) -> dict:
        """Eq. (38)'s LHS / u_M and whether every condition of check_tuning holds."""
        lhs, rhs = check_tuning.eq38_sides(scenario.gsf, self.T, robot=self.robot, plane=self.plane, pose=self.pose,
                                           uncertainty=scenario.uncertainty, box=self.box)
        report = check_tuning.check_tuning(scenario.gsf, q0=scenario.q0, x_d=scenario.x_d, plane=self.plane,
                                           torque_limits=self.T, robot=self.robot, constants=self.constants,
                                           pose=self.pose, uncertainty=scenario.uncertainty,
                                           targets=check_tuning.scenario_targets(scenario))
        return {"lhs_over_u_M": float(lhs / rhs.min()),
                "others_hold": all(c.holds for c in report.checks if not c.name.startswith("Eq. (38)")),
                "checks": [{"name": c.name, "lhs": c.lhs, "rhs": c.rhs, "margin": c.margin, "holds": c.holds}
                           for c in report.checks]}


def paper_steps(scenario: Scenario, margins: Margins) -> tuple[dict, list[str]]:
    """Steps 1-2: M_a, L_a, M_e, L_e from the robot model, the plane and f_d (module text)."""
    robot, plane = scenario.robot_model(), scenario.plane.build()
    ad = adaptation(scenario.gsf, robot, plane, scenario.uncertainty)
    r = ad.num_gravity
    theta, theta0 = np.abs(ad.theta_true), np.abs(ad.theta_hat0)
    scale = np.r_[np.full(r, 1 + margins.parameter), np.full(NUM_STIFFNESS, 1 + margins.stiffness)]
    M_a = np.maximum(scale * theta, THETA_HAT0_ROOM * theta0)
    M_a[(theta == 0) & (theta0 == 0)] = 0.0  # an identically zero component stays off
    stated = covers(robot, scenario.uncertainty)
    if stated:  # the gravity bounds: the stated set's worst case (given or not), nonzero wherever a
        # member's parameter is (a payload off the tool axis moves first moments the URDF has at 0)
        M_a[:r] = gravity_bounds(robot, scenario.uncertainty)
    if ad.mode == "paper":
        M_a[r] = 0.0  # F_e11 = 0 in Eq. (49)
    k = plane.stiffness
    delta_max = float(np.linalg.norm(scenario.f_d)) * (1 + margins.stiffness) / k
    stiff = np.asarray(plane.stiffness_components) > 0
    M_e = np.where(stiff, delta_max, 0.0)
    M_e[0] = 0.0  # F_e11 = 0
    M_a[r:][M_e == 0] = 0.0
    bounds = {"M_a": M_a.tolist(), "L_a": (LINEAR_ZONE["a"] * M_a).tolist(), "M_e": M_e.tolist(),
              "L_e": (LINEAR_ZONE["e"] * M_e).tolist()}
    if ad.mode != "paper":  # the arm's own parameters, given explicitly
        bounds.update(gravity_parameters="given", Gamma=np.asarray(ad.Gamma, float).tolist(),
                      theta_hat0=np.asarray(ad.theta_hat0, float).tolist())
    gravity = ("1.01 x the worst |theta_g| over the stated uncertainty set (bounded_force/uncertainty.py)"
               if stated else f"(1 + {margins.parameter:g}) |theta_g| of the robot model")
    rules = [f"M_a (Eq. 10): {gravity}, (1 + {margins.stiffness:g}) k |n_j| "
             f"for the stiffness; at least {THETA_HAT0_ROOM:g} |theta_hat(0)|; L_a = {LINEAR_ZONE['a']:g} M_a",
             f"M_e: the largest expected deformation |f_d| (1 + {margins.stiffness:g}) / k = {delta_max * 1e3:.3g} mm; "
             f"L_e = {LINEAR_ZONE['e']:g} M_e"]
    return bounds, rules


class BaselineSpace(_Space):
    """The shared law's gains of osc, qp and qp_dir (the same on the three task axes)."""

    RANGES = {"K_p": (10.0, 1000.0), "K_d": (1.0, 300.0), "K_Pf": (0.01, 30.0), "K_If": (0.1, 100.0)}  # log

    def __init__(self, scenario: Scenario, controller: str, margins: Margins = Margins()):
        self.scenario, self.controller, self.margins = scenario, controller, margins
        self.base = getattr(scenario, controller)
        self._set_ranges({}, self.RANGES)

    def suggest(self, trial) -> tuple[Scenario, dict]:
        g = {k: self._suggest(trial, k) for k in self.RANGES}
        part = dataclasses.replace(self.base, K_p=[g["K_p"]] * 3, K_d=[g["K_d"]] * 3, K_Pf=g["K_Pf"], K_If=g["K_If"])
        return dataclasses.replace(self.scenario, **{self.controller: part}), {}

    def initial(self) -> list[dict]:
        b = self.base
        start = {"K_p": b.K_p[0], "K_d": b.K_d[0], "K_Pf": b.K_Pf, "K_If": b.K_If}
        return [self._clip({k: math.log10(v) for k, v in start.items()})]

    def certificate(self, scenario: Scenario) -> dict:
        return {"lhs_over_u_M": None, "others_hold": True, "checks": []}


class UserSpace(_Space):
    """A user's controller: the controller_config numbers its factory declares tunable
    (bounded_force/tunable.py), pinned keys left out. It has no certificate: its trials are
    judged by the measured constraints only."""

    certificate_note = ("A user controller has no certificate: its trials are ranked by the measured constraints "
                        "only (the torque bound is checked over the seeds, not proven).")
    PROBE_S = 0.05  # s the controller runs on fixed inputs to tell whether a declared key moves its torque
    PROBE_SPEED = 0.1  # rad/s every joint moves at in the probe, and the force reads half f_d: errors to act on

    def __init__(self, scenario: Scenario, margins: Margins = Margins(), pinned=()):
        from bounded_force.diagrams.controllers import resolve, user_file
        from bounded_force.tunable import declared

        path = user_file(scenario.controller)
        if path is not None:  # tuned.yaml names the file wherever it is run from
            scenario = dataclasses.replace(scenario, controller=f"{path}:{scenario.controller.rpartition(':')[2]}")
        self.scenario, self.margins = scenario, margins
        self.params = declared(resolve(scenario.controller).factory, scenario.controller_config, pinned)
        self._set_ranges({r.name: (r.low, r.high) for r in self.params if not r.log},
                         {r.name: (r.low, r.high) for r in self.params if r.log})
        self.warnings = self._unmoved()

    def scenario_of(self, values: dict) -> Scenario:
        from bounded_force.tunable import config_of

        return dataclasses.replace(self.scenario, controller_config=config_of(self.params, values,
                                                                              self.scenario.controller_config))

    def suggest(self, trial) -> tuple[Scenario, dict]:
        return self.scenario_of({r.name: self._suggest(trial, r.name) for r in self.params}), {}

    def _given(self) -> dict | None:
        """The scenario's own controller_config values of every searched number, or None."""
        out = {}
        for r in self.params:
            v = self.scenario.controller_config.get(r.key)
            v = v[r.index] if r.index is not None and isinstance(v, list) and r.index < len(v) else \
                (v if r.index is None else None)
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                return None
            out[r.name] = float(v)
        return out

    def initial(self) -> list[dict]:
        given = self._given()
        if given is None or any(r.log and given[r.name] <= 0 for r in self.params):
            return []
        return [self._clip({k: math.log10(v) if k in self.logs else v for k, v in given.items()})]

    def certificate(self, scenario: Scenario) -> dict:
        return {"lhs_over_u_M": None, "others_hold": True, "checks": []}

    def _torque_after(self, values: dict):
        """The controller alone, its inputs fixed (q0 moving at PROBE_SPEED, half of f_d measured), its
        torque after PROBE_S."""
        from pydrake.systems.analysis import Simulator

        from bounded_force.diagrams.controllers import make_controller

        scenario = self.scenario_of(values)
        system = make_controller(scenario, scenario.robot_model())
        simulator = Simulator(system)
        context = simulator.get_mutable_context()
        probe = {"state_measured": np.concatenate([scenario.q0, np.full(len(scenario.q0), self.PROBE_SPEED)]),
                 "force_measured": 0.5 * np.asarray(scenario.f_d, dtype=float), "wrench_measured": np.zeros(6)}
        for name, value in probe.items():
            if system.HasInputPort(name):
                system.GetInputPort(name).FixValue(context, value)
        simulator.AdvanceTo(self.PROBE_S)
        return np.array(system.GetOutputPort("torque_commanded").Eval(context), dtype=float)

    def _unmoved(self) -> list[str]:
        """A warning for each declared key whose whole range leaves the torque as it is (the factory
        never reads it, or it acts only beyond what the probe sees): the search cannot move it."""
        middle = {r.name: (math.sqrt(r.low * r.high) if r.log else 0.5 * (r.low + r.high)) for r in self.params}
        out = []
        for key in dict.fromkeys(r.key for r in self.params):
            mine = [r for r in self.params if r.key == key]
            lows = self._torque_after({**middle, **{r.name: r.low for r in mine}})
            highs = self._torque_after({**middle, **{r.name: r.high for r in mine}})
            if np.array_equal(lows, highs):
                out.append(f"tunable key {key!r}: from its low to its high end it leaves the controller's torque "
                           f"unchanged (moving at {self.PROBE_SPEED:g} rad/s, half of f_d measured, after "
                           f"{self.PROBE_S:g} s): the factory may never read it, and then the search cannot move it")
        return out


def make_space(scenario: Scenario, margins: Margins = Margins(), pinned=()):
    from bounded_force.diagrams.controllers import is_builtin

    if not is_builtin(scenario.controller):
        return UserSpace(scenario, margins, pinned)
    if scenario.controller not in TUNABLE:
        raise InputError(f"--controller: tune knows the gains of {', '.join(TUNABLE)} and of a user's controller "
                         f"that declares them (make.tunable); got {scenario.controller!r}")
    if scenario.controller == "gsf":
        return GsfSpace(scenario, margins)
    return BaselineSpace(scenario, scenario.controller, margins)
