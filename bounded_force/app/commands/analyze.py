"""`bounded-force analyze`: the closed loop linearized at the end of a noise-free run.

The linearization is by central differences of the real closed loop's derivatives (any
controller, any arm: a controller needs no AutoDiffXd form). The report checks it against
the loop assembled from its parts: the station by AutoDiffXd, with the plane's push applied
by ContactSpring (the plant's own point contact cannot convert, drake#22312), and the
controller by central differences. It reports the eigenvalues, the fastest, least damped and slowest
modes, the stiffness ratio, which loop each mode belongs to (the gain whose 5 % change
moves it most), and the largest sample period of the controller (gsf, osc, qp_dir) at which
the sampled loop (u held, the plant discretized exactly, the controller's state by forward
Euler as its discrete version does) keeps every eigenvalue inside the unit circle.
"""

from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np
from pydrake.autodiffutils import ExtractGradient, InitializeAutoDiff
from bounded_force.diagrams import closed_loop
from bounded_force.diagrams.arm_station import make_arm_station
from bounded_force.diagrams.controllers import make_controller
from bounded_force.diagrams.scenario import SAMPLED_CONTROLLERS, Scenario

NEUTRAL = 1e-7  # |lambda| below this fraction of the fastest: a neutral (zero) mode
SENSITIVITY_STEP = 1.05
# The gains whose change identifies a mode's loop, per controller.
LOOPS = {
    "gsf": {"contact and force loop": [("gsf", "K_F"), ("plane", "stiffness")],
            "derivative gain on task inertia": [("gsf", "K_D")],
            "position loop": [("gsf", "K_P")],
            "adaptation": [("gsf", "Gamma")]},
    "ref17": {"force loop (Eq. 50)": [("ref17", "K_Pf"), ("ref17", "K_If"), ("plane", "stiffness")],
              "joint PD": [("ref17", "K_p"), ("ref17", "K_d")],
              "joint integral": [("ref17", "K_i")]},
}


def _scaled(scenario: Scenario, group: str, name: str, factor: float) -> Scenario:
    part = getattr(scenario, group)
    value = getattr(part, name)
    value = [v * factor for v in value] if isinstance(value, list) else value * factor
    return dataclasses.replace(scenario, **{group: dataclasses.replace(part, **{name: value})})


RELATIVE_STEP = 1e-6  # central differences: h_i = 1e-6 max(1, |x_i|)


def central_differences(f, x0) -> np.ndarray:
    """d f / d x at x0 by central differences, h_i = RELATIVE_STEP max(1, |x_i|) (truncation
    O(h^2), round-off O(eps / h): about 1e-10 of the entries here)."""
    x0 = np.asarray(x0, float)
    columns = []
    for i in range(len(x0)):
        h = RELATIVE_STEP * max(1.0, abs(x0[i]))
        e = np.zeros_like(x0)
        e[i] = h
        columns.append((np.asarray(f(x0 + e)) - np.asarray(f(x0 - e))) / (2 * h))
    return np.column_stack(columns)


def closed_loop_matrix(scenario: Scenario, x0) -> np.ndarray:
    """A = d xdot / d x of the closed loop at x0, by central differences (the plant's own contact)."""
    loop = closed_loop.build_closed_loop(scenario)
    context = loop.diagram.CreateDefaultContext()

    def f(x):
        context.SetContinuousState(x)
        return loop.diagram.EvalTimeDerivatives(context).CopyToVector()
    return central_differences(f, x0)


def assembled_matrix(parts) -> np.ndarray:
    """The continuous closed loop's A from its parts (plant_and_controller)."""
    A_p, B_p, C_y, A_c, B_c, C_c, D_c = parts
    return np.block([[A_p + B_p @ D_c @ C_y, B_p @ C_c], [B_c @ C_y, A_c]])


def _gradient(values, n: int) -> np.ndarray:
    """ExtractGradient with n columns (a value that does not depend on the variables has
    an empty gradient: e.g. the contact force before first contact)."""
    g = ExtractGradient(values)
    return g if g.shape[1] == n else np.zeros((len(values), n))


def _mode(lam: complex) -> dict:
    w = abs(lam)
    return {"re": float(lam.real), "im": float(lam.imag), "frequency_hz": float(abs(lam.imag) / (2 * np.pi)),
            "damping_ratio": float(-lam.real / w) if w > 0 else None,
            "time_constant_s": float(-1.0 / lam.real) if lam.real < 0 else None}


def _match(reference, moved):
    """For each reference eigenvalue, the nearest moved one (greedy)."""
    moved = list(moved)
    out = []
    for lam in reference:
        j = int(np.argmin([abs(m - lam) for m in moved]))
        out.append(moved.pop(j))
    return np.array(out)


def plant_and_controller(scenario: Scenario, x0):
    """The parts of the sampled-data loop at x0: the station with its measurements
    (xdot_p = A_p x_p + B_p u, y = C_y x_p, y = (q, qdot, f measured): a force filter's
    states are the station's too) and the scenario's continuous controller (the GSF's phi,
    a baseline's z: phidot = A_c phi + B_c y, u = C_c phi + D_c y)."""
    # The station with ideal actuators and the spring contact: u in, the measurements out.
    plant_diagram = make_arm_station(dataclasses.replace(scenario, actuators="ideal"), contact="spring")
    n_p = plant_diagram.CreateDefaultContext().num_continuous_states()
    x_p0, phi0 = np.asarray(x0[:n_p], float), np.asarray(x0[n_p:], float)
    measured = ("state_measured", "force_measured")  # y, what the controller reads
    robot = scenario.robot_model()
    n = robot.num_joints
    controller = make_controller(scenario, robot)
    cc = controller.CreateDefaultContext()
    n_c = len(phi0)
    # controller: variables (phi, y), by central differences
    f_double = plant_diagram.CreateDefaultContext()
    f_double.SetContinuousState(x_p0)
    plant_diagram.GetInputPort("torque_commanded").FixValue(f_double, np.zeros(n))
    y0 = np.concatenate([plant_diagram.GetOutputPort(name).Eval(f_double) for name in measured])

    def controller_terms(z):
        cc.SetContinuousState(z[:n_c])
        controller.GetInputPort("state_measured").FixValue(cc, z[n_c:n_c + 2 * n])
        controller.GetInputPort("force_measured").FixValue(cc, z[n_c + 2 * n:])
        return np.concatenate([controller.EvalTimeDerivatives(cc).CopyToVector(),
                               controller.GetOutputPort("torque_commanded").Eval(cc)])
    z0 = np.concatenate([phi0, y0])
    terms = central_differences(controller_terms, z0)
    A_c, B_c = terms[:n_c, :n_c], terms[:n_c, n_c:]
    C_c, D_c = terms[n_c:, :n_c], terms[n_c:, n_c:]
    u0 = controller_terms(z0)[n_c:]
    # station: variables (x_p, u)
    p_ad = plant_diagram.ToAutoDiffXd()
    pc = p_ad.CreateDefaultContext()
    w = InitializeAutoDiff(np.concatenate([x_p0, u0])).ravel()
    pc.SetContinuousState(w[:n_p])
    p_ad.GetInputPort("torque_commanded").FixValue(pc, w[n_p:])
    xdot = _gradient(p_ad.EvalTimeDerivatives(pc).CopyToVector(), len(w))
    A_p, B_p = xdot[:, :n_p], xdot[:, n_p:]
    C_y = np.vstack([_gradient(p_ad.GetOutputPort(name).Eval(pc), len(w))[:, :n_p] for name in measured])
    return A_p, B_p, C_y, A_c, B_c, C_c, D_c


def _held_input(A, B, T: float):
    """x' = A x + B u with u held over T, exactly: x+ = Phi x + Gam u."""
    from scipy.linalg import expm  # heavy (0.17 s): only when analyzing, not at every CLI start

    n, m = B.shape
    E = expm(np.block([[A, B], [np.zeros((m, n + m))]]) * T)
    return E[:n, :n], E[:n, n:]


def sampled_loop(parts, T: float) -> np.ndarray:
    """The sampled closed loop's matrix for period T: x_p held u, phi by forward Euler."""
    A_p, B_p, C_y, A_c, B_c, C_c, D_c = parts
    Phi, Gam = _held_input(A_p, B_p, T)
    return np.block([[Phi + Gam @ D_c @ C_y, Gam @ C_c],
                     [T * B_c @ C_y, np.eye(len(A_c)) + T * A_c]])


def held_loop(parts, T: float, delay: int = 0) -> np.ndarray:
    """The loop through the digital link (control.sample_period T, control.delay_samples k):
    plant and controller continuous between samples, s = (x_p, phi), s' = A_s s + B_s h with
    the held torque h_j = u(t_{j-k}), u = K s; exactly discretized, the k samples in flight
    part of the state: z_j = (s_j, u_{j-1}, ..., u_{j-k})."""
    A_p, B_p, C_y, A_c, B_c, C_c, D_c = parts
    n_p, m = B_p.shape
    n_c = A_c.shape[0]
    n = n_p + n_c
    A_s = np.block([[A_p, np.zeros((n_p, n_c))], [B_c @ C_y, A_c]])
    B_s = np.vstack([B_p, np.zeros((n_c, m))])
    K = np.hstack([D_c @ C_y, C_c])
    Phi, Gam = _held_input(A_s, B_s, T)
    if delay == 0:
        return Phi + Gam @ K
    M = np.zeros((n + delay * m, n + delay * m))
    M[:n, :n] = Phi
    M[:n, n + (delay - 1) * m:] = Gam  # h_j = u_{j-k}
    M[n:n + m, :n] = K  # u_j enters the line
    for i in range(1, delay):  # the line shifts
        M[n + i * m:n + (i + 1) * m, n + (i - 1) * m:n + i * m] = np.eye(m)
    return M


def max_stable_control_period(parts, delay: int = 0, low: float = 1e-6, high: float = 0.1,
                              growth: float = 0.0) -> float | None:
    """The largest control.sample_period (first crossing from below) at which the loop through
    the digital link with `delay` samples keeps every eigenvalue inside the unit circle."""
    return _first_unstable(lambda T: held_loop(parts, T, delay), low, high, growth)


def _first_unstable(matrix, low: float, high: float, growth: float) -> float | None:
    grid = np.geomspace(low, high, 120)
    previous = None
    for T in grid:
        if _unstable(matrix(T), T, growth):
            if previous is None:
                return None
            a, b = previous, T
            for _ in range(60):
                mid = 0.5 * (a + b)
                a, b = (a, mid) if _unstable(matrix(mid), mid, growth) else (mid, b)
            return float(a)
        previous = T
    return float(high)


def _unstable(M, T: float = 0.0, growth: float = 0.0) -> bool:
    """An eigenvalue outside the circle of radius exp(growth T): `growth` >= 0 allows for
    a continuous loop that itself grows that fast (a point off its equilibrium)."""
    return bool(np.max(np.abs(np.linalg.eigvals(M))) > np.exp(growth * T) + 1e-9)


def max_stable_sample_period(parts, low: float = 1e-6, high: float = 0.1, growth: float = 0.0) -> float | None:
    """The largest T (first crossing from below) with every eigenvalue inside the unit
    circle (widened by exp(growth T), see _unstable): the controller's own discretization."""
    return _first_unstable(lambda T: sampled_loop(parts, T), low, high, growth)


# The delay line is part of the linearized state (k x n numbers): beyond this many samples
# its eigenvalues cost more than the run (a 1000-sample delay: a 3000-state matrix, bisected).
MAX_LINEARIZED_DELAY = 50


def without_noise_or_link(scenario: Scenario) -> Scenario:
    """The paper's own setting: no noise, no digital link (so no rate limit), the continuous plant
    (a discrete plant's physics, without SAP's contact dissipation), and the paper's point contact
    on the surface's half-space at plane.stiffness (a hydroelastic table's controllers' nominal,
    the tip's secant at |f_d|; the links not colliding)."""
    return dataclasses.replace(scenario, noise=dataclasses.replace(scenario.noise, kind="none"),
                               control=dataclasses.replace(scenario.control, sample_period=0.0, delay_samples=0),
                               plant=dataclasses.replace(scenario.plant, time_step=0.0),
                               plane=dataclasses.replace(scenario.plane, relaxation_time=0.0, geometry="half_space",
                                                         contact_model="point", links_collide=False),
                               actuator_rate_limit=[])


def linearized_setting(scenario: Scenario) -> Scenario:
    """The scenario as analyze linearizes it: without noise or link, a continuous controller,
    and a fixed target at x_d (a moving target's loop is time-varying: its regulation loop at
    the path's start is what is linearized)."""
    plain = without_noise_or_link(scenario)  # the spring contact: frictionless and undamped
    scenario = dataclasses.replace(plain, target=dataclasses.replace(scenario.target, kind="fixed"),
                                   plane=dataclasses.replace(plain.plane, friction=0.0, dissipation=0.0))
    if scenario.controller in SAMPLED_CONTROLLERS:
        section = getattr(scenario, scenario.controller)
        continuous = dataclasses.replace(section, sample_period=0.0)
        scenario = dataclasses.replace(scenario, **{scenario.controller: continuous})
    return scenario


def analyze(scenario: Scenario) -> dict:
    """Runs the scenario noise-free, linearizes at its final state and reports (see module)."""
    delay = scenario.control.delay_samples
    moving = scenario.target.kind if scenario.target_path().moving else ""
    discrete = scenario.plant.time_step
    plane = scenario.plane
    table = " ".join(filter(None, ("hydroelastic" if plane.contact_model == "hydroelastic" else "",
                                   "box table" if plane.geometry == "box" else "",
                                   "with colliding links" if plane.links_collide else "")))
    stiffness = plane.stiffness
    lossy = [f"{name} {getattr(plane, name):g}" for name in ("friction", "dissipation") if getattr(plane, name)]
    scenario = linearized_setting(scenario).validate()
    logs = closed_loop.simulate(scenario=scenario)
    x0 = logs.final_state
    A = closed_loop_matrix(scenario, x0)
    parts = plant_and_controller(scenario, x0)
    A_parts = assembled_matrix(parts)
    lam = np.linalg.eigvals(A)
    scale = float(np.max(np.abs(lam)))
    neutral = np.abs(lam) < NEUTRAL * scale
    active = [complex(v) for v, z in zip(lam, neutral) if not z]
    loops = {}  # each mode's loop: the gain whose change moves it most
    reference = np.array(active)
    for loop_name, gains in LOOPS.get(scenario.controller, {}).items():
        moved = np.zeros(len(reference))
        for group, name in gains:
            lam2 = np.linalg.eigvals(closed_loop_matrix(_scaled(scenario, group, name, SENSITIVITY_STEP), x0))
            lam2 = lam2[np.abs(lam2) >= NEUTRAL * scale]
            if len(lam2) == len(reference):
                moved += np.abs(_match(reference, lam2) - reference) / np.abs(reference)
        loops[loop_name] = moved
    modes = []
    for i, value in enumerate(active):
        mode = _mode(value)
        if loops:
            mode["loop"] = max(loops, key=lambda k: loops[k][i])
            mode["sensitivity"] = {k: float(v[i]) for k, v in loops.items()}
        modes.append(mode)
    modes.sort(key=lambda m: m["re"])
    oscillatory = [m for m in modes if abs(m["im"]) > 0]
    n = scenario.robot_model().num_joints
    report = {
        "scenario": scenario.run_key, "t": float(logs.sim_s),
        "state": {"q": x0[:n].tolist(), "qdot": x0[n:2 * n].tolist(),
                  ("phi" if scenario.controller == "gsf" else "controller"): x0[2 * n:].tolist()},
        "eigenvalues": [[float(v.real), float(v.imag)] for v in lam],
        "neutral_modes": int(neutral.sum()),
        "fastest_mode": max(modes, key=lambda m: abs(complex(m["re"], m["im"]))) if modes else None,
        "least_damped_mode": min(oscillatory, key=lambda m: m["damping_ratio"]) if oscillatory else None,
        "slowest_mode": min(modes, key=lambda m: abs(m["re"])) if modes else None,
        "stiffness_ratio": (max(abs(m["re"]) for m in modes) / min(abs(m["re"]) for m in modes)) if modes else None,
        "modes": modes,
        "linearization_check": {"max_abs_difference": float(np.abs(A - A_parts).max()),
                                "max_abs_entry": float(np.abs(A).max())},
        "max_stable_sample_period": None, "controller": scenario.controller,
    }
    if scenario.controller in SAMPLED_CONTROLLERS:
        report["max_stable_sample_period"] = max_stable_sample_period(parts)
    report["control_delay_samples"] = delay
    report["max_stable_control_period"] = max_stable_control_period(parts, delay) \
        if delay <= MAX_LINEARIZED_DELAY else None
    report["notes"] = ([f"the target is fixed at x_d for the linearization (the scenario's {moving} target makes "
                        f"the loop time-varying)"] if moving else []) + \
        ([f"the loop through {delay} samples of delay is not linearized (at most {MAX_LINEARIZED_DELAY})"]
         if delay > MAX_LINEARIZED_DELAY else []) + \
        ([f"the scenario's discrete plant (plant.time_step {discrete:g} s) is linearized as its continuous physics "
          f"(undamped point contact), discretized exactly through the link; the plant's own time stepping and "
          f"SAP's contact dissipation are left out"] if discrete else []) + \
        ([f"the scenario's {table} is linearized as the paper's point contact on its top face at plane.stiffness "
          f"({stiffness:g} N/m)"] if table else []) + \
        ([f"the contact is linearized without its {' and '.join(lossy)} (the spring contact is frictionless and "
          f"undamped; a contact that sticks is stiffer along the surface than this)"] if lossy else [])
    return report


def format_report(r: dict) -> str:
    lines = [f"closed loop {r['scenario']} linearized at t = {r['t']:.3f} s (noise-free)",
             f"  q = {np.round(r['state']['q'], 5).tolist()} rad, qdot = {np.round(r['state']['qdot'], 6).tolist()} "
             f"rad/s",
             f"  A by central differences of the real loop vs A from its parts (the station by AutoDiffXd): "
             f"max |difference| "
             f"{r['linearization_check']['max_abs_difference']:.3g} of max |A| "
             f"{r['linearization_check']['max_abs_entry']:.3g}",
             f"  {len(r['eigenvalues'])} eigenvalues, {r['neutral_modes']} neutral (zero)"]

    def describe(label, m):
        if m is None:
            return f"  {label}: none"
        extra = f", {m['frequency_hz']:.2f} Hz, damping ratio {m['damping_ratio']:.3f}" if m["im"] else ""
        loop = f" [{m['loop']}]" if "loop" in m else ""
        return f"  {label}: {m['re']:.4g} {m['im']:+.4g}j{extra}{loop}"
    lines.append(describe("fastest mode", r["fastest_mode"]))
    lines.append(describe("least damped mode", r["least_damped_mode"]))
    lines.append(describe("slowest mode", r["slowest_mode"]))
    if r["stiffness_ratio"] is not None:
        lines.append(f"  stiffness ratio (fastest / slowest |Re|): {r['stiffness_ratio']:.4g}")
    lines.append("  modes (re, im, Hz, damping ratio, loop):")
    for m in r["modes"]:
        zeta = "-" if m["damping_ratio"] is None else f"{m['damping_ratio']:.3f}"
        lines.append(f"    {m['re']:12.5g} {m['im']:+12.5g}j  {m['frequency_hz']:8.2f}  {zeta:>6s}  "
                     f"{m.get('loop', '')}")
    T, k = r.get("max_stable_control_period"), r.get("control_delay_samples", 0)
    if T is not None:
        lines.append(f"  largest stable control.sample_period with {k} sample{'s' if k != 1 else ''} of delay "
                     f"(any controller, through the digital link): {1e3 * T:.4f} ms ({1 / T:.0f} Hz)")
    T = r["max_stable_sample_period"]
    if T is not None:
        lines.append(f"  largest stable sample period of the {r['controller']} controller: {1e3 * T:.4f} ms "
                     f"({1 / T:.0f} Hz)")
    lines += [f"  note: {n}" for n in r.get("notes", [])]
    return "\n".join(lines)


# Stability polynomials R(z) of the explicit fixed-step schemes (z = h lambda): a mode is
# stable when |R(z)| <= 1. Drake's RK2 (Heun) and RK3 have R = the Taylor polynomial of
# their order; for RK5 the degree-5 Taylor polynomial is used (an approximation).
_EXPLICIT = {"explicit_euler": 1, "semi_explicit_euler": 1, "runge_kutta2": 2, "runge_kutta3": 3,
             "bogacki_shampine3": 3, "runge_kutta5": 5}


def _amplification(z: np.ndarray, order: int) -> np.ndarray:
    return np.abs(sum(z ** k / math.factorial(k) for k in range(order + 1)))


@functools.lru_cache(maxsize=16)
def _rest_state(continuous_yaml: str) -> tuple:
    from bounded_force.diagrams.scenario import load_scenario

    return tuple(closed_loop.simulate(scenario=load_scenario(data=continuous_yaml)).final_state)


def rest_state(scenario: Scenario) -> np.ndarray:
    """The state `analyze` linearizes at: the end of the scenario run noise-free, with a
    continuous controller and error control (cached per scenario)."""
    from bounded_force.diagrams.scenario import default_simulator_config, dump_scenario

    continuous = dataclasses.replace(linearized_setting(scenario), simulator=default_simulator_config())
    return np.array(_rest_state(dump_scenario(continuous.validate())))


def discretization_warning(scenario: Scenario) -> str | None:
    """A one-line warning when the scenario's fixed integrator step, or the GSF
    controller's sample period, is beyond the stability bound of the loop linearized where
    `analyze` linearizes it (rest_state: one extra noise-free continuous run, cached);
    None when within it, or when it cannot tell (a continuous, error-controlled run; an
    implicit scheme)."""
    sim = scenario.simulator
    fixed = not sim.use_error_control and sim.integration_scheme in _EXPLICIT
    sampled = scenario.sample_period > 0
    held = scenario.control.sample_period > 0
    if not (fixed or sampled or held) or not scenario.robot_model().is_paper_arm \
            or not scenario.plane.ideal or not scenario.plant_model.exact:
        return None
    if (fixed or sampled) and not held and scenario.controller not in SAMPLED_CONTROLLERS:
        return None
    continuous = linearized_setting(scenario)  # analyze's loop: noise-free, continuous
    x0 = rest_state(scenario)
    try:
        lam = np.linalg.eigvals(closed_loop_matrix(continuous, x0))
    except ValueError:  # a loop that cannot be linearized: it cannot tell
        return None
    # Where the continuous loop itself grows (a point off its rest), only what the
    # discretization adds counts.
    growth = max(float(np.max(lam.real)), 0.0)
    if held and scenario.control.delay_samples > MAX_LINEARIZED_DELAY:
        return (f"control.delay_samples = {scenario.control.delay_samples}: the loop's stability through the link "
                f"is not checked (analyze linearizes delays of at most {MAX_LINEARIZED_DELAY} samples)")
    if held:
        k = scenario.control.delay_samples
        bound = max_stable_control_period(plant_and_controller(continuous, x0), k, growth=growth)
        if bound is not None and scenario.control.sample_period > bound:
            return (f"control.sample_period = {scenario.control.sample_period:g} s with {k} sample(s) of delay is "
                    f"above the largest stable one, {bound:.4g} s, of the loop (as `analyze` finds it): the result "
                    f"is not the controller's")
    if sampled:
        bound = max_stable_sample_period(plant_and_controller(continuous, x0), growth=growth)
        if bound is not None and scenario.sample_period > bound:
            return (f"{scenario.controller}.sample_period = {scenario.sample_period:g} s is above the largest stable "
                    f"sample period "
                    f"{bound:.4g} s of the loop (as `analyze` finds it): the result is not the controller's")
    if fixed:
        h, order = sim.max_step_size, _EXPLICIT[sim.integration_scheme]
        worst = float(np.max(_amplification(h * lam, order)))
        if worst > np.exp(growth * h) + 1e-9:
            fastest = float(np.max(np.abs(lam)))
            return (f"simulator.max_step_size = {h:g} s with a fixed step ({sim.integration_scheme}) is unstable "
                    f"for the loop as `analyze` linearizes it (fastest |lambda| = {fastest:.4g} 1/s, "
                    f"|R(h lambda)| = {worst:.3g} > 1): the result is the integrator's, not the loop's")
    return None
