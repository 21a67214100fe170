"""Table 2's performance indices (docs/model.md §4), from logged samples."""

from __future__ import annotations

import numpy as np

# Table 2 as published (docs/model.md §7): run -> index -> value.
PAPER_TABLE2 = {
    "gsf": {"position_error_l2_ts": 0.075, "position_error_l2_ss": 0.022, "force_error_l2_ts": 8.759,
            "force_error_l2_ss": 0.002, "commanded_torque_linf": [14.59, 68.43, 4.94]},
    "gsf_noise": {"position_error_l2_ts": 0.068, "position_error_l2_ss": 0.022, "force_error_l2_ts": 7.866,
                  "force_error_l2_ss": 0.071, "commanded_torque_linf": [14.86, 74.89, 7.15]},
    "ref17": {"position_error_l2_ts": 0.039, "position_error_l2_ss": 0.021, "force_error_l2_ts": 5.839,
              "force_error_l2_ss": 0.083, "commanded_torque_linf": [28.63, 518.57, 51.65]},
    "ref17_noise": {"position_error_l2_ts": 0.042, "position_error_l2_ss": 0.020, "force_error_l2_ts": 7.489,
                    "force_error_l2_ss": 0.102, "commanded_torque_linf": [29.75, 591.31, 78.35]},
}
INDEX_LABELS = {
    "position_error_l2_ts": "position error L2, TS (m)",
    "position_error_l2_ss": "position error L2, SS (m)",
    "force_error_l2_ts": "force error L2, TS (N)",
    "force_error_l2_ss": "force error L2, SS (N)",
}

TS = (0.0, 1.0)  # transient window, s
SS_START = 1.0  # the steady window is [1, t_f]


def l2_norm(t, e, t0: float, t1: float) -> float:
    """||e||_L2 over [t0, t1] = sqrt((1/(t1 - t0)) * integral e^T e dt), trapezoidal.

    t: (N,) sample times; e: (N, k) or (N,) error samples. Samples outside the window
    are ignored; the window must hold at least two samples.
    """
    t = np.asarray(t, dtype=float)
    e = np.asarray(e, dtype=float).reshape(len(t), -1)
    if not t1 > t0:
        raise ValueError(f"window must have t1 > t0, got [{t0}, {t1}]")
    inside = (t >= t0 - 1e-12) & (t <= t1 + 1e-12)
    if inside.sum() < 2:
        raise ValueError(f"window [{t0}, {t1}] s holds fewer than two samples")
    ti = t[inside]
    sq = np.sum(e[inside] ** 2, axis=1)
    return float(np.sqrt(np.trapezoid(sq, ti) / (ti[-1] - ti[0])))


def linf_norm(signal) -> np.ndarray:
    """||tau_i||_Linf = max over the run of |tau_i|, per component."""
    return np.max(np.abs(np.asarray(signal, dtype=float)), axis=0)


def torque_rates(t, u) -> np.ndarray:
    """du/dt between samples (N m/s; (N - 1) x n): the torque rate a run's log shows, one home
    for its reflex check without a link, its time series and its figure."""
    return np.diff(np.asarray(u, dtype=float), axis=0) / np.diff(np.asarray(t, dtype=float))[:, None]


CONTACT_N = 1e-9  # N: a normal force above it is contact (first contact, bounce)


def first_contact_time(t, f_normal, threshold: float = CONTACT_N) -> float | None:
    """The first sample at which the normal force exceeds `threshold` N (None if never)."""
    idx = np.flatnonzero(np.asarray(f_normal) > threshold)
    return float(np.asarray(t)[idx[0]]) if idx.size else None


def bounce_indices(t, f_normal, threshold: float = CONTACT_N) -> dict:
    """Bounce: after the first contact, how many times the contact is lost (the normal force
    falls to `threshold` N or below) and for how long in all (s); None where it never touched."""
    t, on = np.asarray(t), np.asarray(f_normal) > threshold
    first = np.flatnonzero(on)
    if not first.size:
        return {"contact_losses": None, "contact_lost_s": None}
    after = slice(first[0], None)
    losses = int(np.count_nonzero(on[after][:-1] & ~on[after][1:]))
    dt = np.diff(t[after], append=t[-1])
    return {"contact_losses": losses, "contact_lost_s": float(dt[~on[after]].sum())}


SETTLE_DWELL_S = 0.1  # a signal must stay in its band at least this long before t_f


def settling_time(t, signal, target: float, band: float, dwell: float = SETTLE_DWELL_S) -> float | None:
    """The first time after which |signal - target| stays within `band` to the end, for
    at least `dwell` seconds before it (else None: it never settled)."""
    t = np.asarray(t)
    outside = np.flatnonzero(np.abs(np.asarray(signal) - target) > band)
    if outside.size == 0:
        return float(t[0])
    if outside[-1] == len(t) - 1:
        return None
    settled = float(t[outside[-1] + 1])
    return settled if t[-1] - settled >= dwell else None


def trailing_mean(t, signal, window: float) -> np.ndarray:
    """The mean of `signal` over the trailing `window` seconds at each sample (over what there is
    at the start): a moving mean on the log grid, causal, by cumulative sums."""
    t, signal = np.asarray(t, dtype=float), np.asarray(signal, dtype=float)
    first = np.searchsorted(t, t - window + 1e-12, side="left")
    total = np.r_[0.0, np.cumsum(signal)]
    return (total[1:] - total[first]) / (np.arange(1, len(t) + 1) - first)


def mean_settling_time(t, f_e, f_d, normal, window: float) -> float | None:
    """The 2 % settling time of the normal force's trailing mean over `window` s (scenario
    settling_window): the band judged on a moving mean, so that a force swinging about f_d
    with a sensor's noise is settled where its mean is (issue 39, item 8). Same band and
    dwell as force_settling_time, which stays beside it."""
    f_n = np.asarray(f_e) @ -np.asarray(normal)
    target = float(np.linalg.norm(f_d))
    return settling_time(t, trailing_mean(t, f_n, window), target, 0.02 * target)


def table2_indices(t, x, x_d, f_e, f_d, normal, t_final: float, *, u_linf, tau_linf) -> dict:
    """The indices of Table 2 and the extra rows, as plain floats and lists; the torque
    peaks are given (they are taken over every integrator step, not the log grid)."""
    ex = np.asarray(x) - np.asarray(x_d)
    ef = np.asarray(f_e) - np.asarray(f_d)
    f_n = np.asarray(f_e) @ -np.asarray(normal)  # normal push of the robot on the surface
    ts = (TS[0], min(TS[1], t_final))
    steady = t_final > SS_START  # a horizon of 1 s or less has no steady window: None
    return {
        "position_error_l2_ts": l2_norm(t, ex, *ts),
        "position_error_l2_ss": l2_norm(t, ex, SS_START, t_final) if steady else None,
        "force_error_l2_ts": l2_norm(t, ef, *ts),
        "force_error_l2_ss": l2_norm(t, ef, SS_START, t_final) if steady else None,
        "commanded_torque_linf": np.asarray(u_linf, dtype=float).tolist(),
        "applied_torque_linf": np.asarray(tau_linf, dtype=float).tolist(),
        "peak_contact_force": float(np.max(np.linalg.norm(f_e, axis=1))),
        "final_contact_force": np.asarray(f_e)[-1].tolist(),
        "final_normal_force": float(f_n[-1]),
        "time_to_first_contact": first_contact_time(t, f_n),
        "force_settling_time": settling_time(t, f_n, float(np.linalg.norm(f_d)),
                                             0.02 * float(np.linalg.norm(f_d))),
    }


STICK_SPEED = 1e-3  # m/s: the tip sticks while its speed along the surface is below it (2 % of 5 cm/s)
SLIDE_KEYS = ("slide_force_error_mean", "slide_force_error_max", "slide_friction_force_mean",
              "slide_friction_ratio", "slide_stick_fraction", "slide_stick_slip")


def slide_indices(t, f_e, f_d, normal, start: float, end: float, *, x) -> dict:
    """The force while a moving target slides along the surface, over [start, end] (s): the
    mean and the largest |f_n - |f_d|| (N), f_n the normal push; the friction, the mean |f_t|
    (N, f_t the tangential part of f_e) and its ratio to the mean f_n (mu while it slides); the
    fraction of the slide's samples at which the tip sticks (its speed along the surface, from
    the tool's positions x, under STICK_SPEED) and stick-slip, how many times it sticks again
    after it first slid. None where the run does not reach the slide."""
    t, f_e, n = np.asarray(t), np.asarray(f_e), np.asarray(normal, dtype=float)
    f_n = f_e @ -n
    during = (t >= start - 1e-12) & (t <= end + 1e-12)
    if during.sum() < 2:
        return dict.fromkeys(SLIDE_KEYS)
    error = np.abs(f_n[during] - float(np.linalg.norm(f_d)))
    out = {"slide_force_error_mean": float(error.mean()), "slide_force_error_max": float(error.max())}
    along = np.eye(3) - np.outer(n, n)  # the projection onto the surface
    f_t = np.linalg.norm(f_e[during] @ along, axis=1)
    speed = np.linalg.norm(np.gradient(np.asarray(x), t, axis=0)[during] @ along, axis=1)
    stuck = speed < STICK_SPEED
    slid = np.flatnonzero(~stuck)
    # a stick episode's start after the first slipping sample
    restarts = int(np.count_nonzero(stuck[1:] & ~stuck[:-1] & (np.arange(1, stuck.size) > slid[0]))) \
        if slid.size else 0
    mean_fn = float(f_n[during].mean())
    out.update(slide_friction_force_mean=float(f_t.mean()),
               slide_friction_ratio=float(f_t.mean() / mean_fn) if mean_fn > 0 else None,
               slide_stick_fraction=float(stuck.mean()), slide_stick_slip=restarts)
    return out


ORIENTATION_BAND_DEG = 1.0  # the pose task's settling band


def orientation_error_deg(R, R_d) -> np.ndarray:
    """The angle of R R_d^T (deg) at every sample of R (N x 3 x 3)."""
    cos = (np.einsum("nij,ij->n", np.asarray(R), np.asarray(R_d)) - 1.0) / 2.0  # (tr(R R_d^T) - 1) / 2
    return np.rad2deg(np.arccos(np.clip(cos, -1.0, 1.0)))


def orientation_indices(t, angle_deg, t_final: float) -> dict:
    """The pose task's indices: the final and the steady-window largest orientation error
    (deg), and when it settles inside ORIENTATION_BAND_DEG (None: never)."""
    t, angle = np.asarray(t), np.asarray(angle_deg)
    steady = t >= SS_START - 1e-12
    return {"orientation_error_final_deg": float(angle[-1]),
            "orientation_error_ss_max_deg": float(angle[steady].max()) if t_final > SS_START else None,
            "orientation_settling_time": settling_time(t, angle, 0.0, ORIENTATION_BAND_DEG)}


def run_indices(logs, *, x_d, f_d, normal, t_final: float) -> dict:
    """Table 2's indices of one run's logs (closed_loop.RunLogs), torque peaks over every
    integrator step, the final estimates, simulated and wall seconds."""
    indices = table2_indices(logs.t, logs.x, x_d, logs.f_e, f_d, normal, t_final,
                             u_linf=logs.step_peaks["torque_commanded"]["run"],
                             tau_linf=logs.step_peaks["torque_applied"]["run"])
    if logs.theta_hat is not None:
        indices["final_theta_hat"] = logs.theta_hat[-1].tolist()
    indices["sim_s"] = float(logs.sim_s)
    indices["wall_s"] = float(logs.wall_s)
    return indices


def reflex_rows(indices: dict, n: int) -> list[str]:
    """The torque rates and the torque-rate reflex (experiment.reflex_extras), as table rows."""
    if "peak_torque_rate" not in indices:
        return []
    rows = [f"{f'torque rate {i + 1} max, u (N m/s)':34s} {indices[f'torque_rate_{i + 1}']:10.0f} {'-':>10s}"
            for i in range(n)]
    rows.append(f"{'torque rate max, sent (N m/s)':34s} {indices['peak_sent_torque_rate']:10.0f} {'-':>10s}")
    limit = indices.get("reflex_torque_rate", 0.0)
    said = ("unchecked" if not limit else f"{indices['reflex_time']:.3f}" if indices["reflex_stop"] else "never")
    rows.append(f"{f'rate reflex {limit:g} N m/s at (s)':34s} {said:>10s} {'-':>10s}")
    for name, label in REFLEX_LABELS.items():  # the scenario's other reflexes (bounded_force/reflexes.py)
        if f"reflex_{name}" in indices:
            at = indices.get(f"reflex_{name}_time")
            rows.append(f"{label + ' reflex at (s)':34s} {'never' if at is None else f'{at:.3f}':>10s} {'-':>10s}")
    return rows


SLIDE_ROWS = {"slide_force_error_mean": "slide: mean |f_n - f_d| (N)",
              "slide_force_error_max": "slide: max |f_n - f_d| (N)",
              "slide_friction_force_mean": "slide: mean tangential force (N)",
              "slide_friction_ratio": "slide: tangential / normal force",
              "slide_stick_fraction": "slide: time stuck",
              "slide_stick_slip": "slide: stick-slip (sticks again)"}
REFLEX_LABELS = {"joint_position": "joint position", "joint_velocity": "joint velocity",
                 "collision_joint": "collision, joint", "collision_cartesian": "collision, Cartesian",
                 "communication": "missed commands"}


def format_against_paper(indices: dict, run_key: str, not_the_paper: str = "") -> str:
    """A two-column text table: this run's indices next to the paper's (Table 2; "-" for a
    controller the paper did not run). not_the_paper: why the scenario is not the paper's
    experiment; then the paper's column is left out and the table says why."""
    paper = None if not_the_paper else PAPER_TABLE2.get(run_key)

    def theirs(key, i=None, digits=3):
        if paper is None:
            return f"{'-':>10s}"
        return f"{(paper[key] if i is None else paper[key][i]):10.{digits}f}"
    rows = [f"{'index':34s} {'ours':>10s} {'paper':>10s}"]
    for key, label in INDEX_LABELS.items():
        ours = "-" if indices[key] is None else f"{indices[key]:.4f}"
        rows.append(f"{label:34s} {ours:>10s} {theirs(key)}")
    n = len(indices["commanded_torque_linf"])
    for i in range(n):
        rows.append(f"{f'commanded torque {i + 1} Linf (N m)':34s} "
                    f"{indices['commanded_torque_linf'][i]:10.2f} {theirs('commanded_torque_linf', i, 2)}")
    for i in range(n):
        rows.append(f"{f'applied torque {i + 1} Linf (N m)':34s} {indices['applied_torque_linf'][i]:10.2f} {'-':>10s}")
    rows.append(f"{'peak contact force (N)':34s} {indices['peak_contact_force']:10.3f} {'-':>10s}")
    rows.append(f"{'final normal force (N)':34s} {indices['final_normal_force']:10.4f} {'-':>10s}")
    for key, label in (("time_to_first_contact", "time to first contact (s)"),
                       ("contact_losses", "contact lost after first touch"),
                       ("contact_lost_s", "out of contact after it (s)"),
                       ("force_settling_time", "force settling time, 2 % (s)"),
                       ("force_settling_time_mean", "settling, 2 % of its mean (s)")):
        if key not in indices:
            continue
        v = indices[key]
        rows.append(f"{label:34s} {f'{v:10.3f}' if v is not None else 'never':>10s} {'-':>10s}")
    for key, label in SLIDE_ROWS.items():  # a moving target's slide
        if key in indices:
            v = indices[key]
            rows.append(f"{label:34s} {'-' if v is None else f'{v:.4g}':>10s} {'-':>10s}")
    rows += reflex_rows(indices, n)
    if not_the_paper:
        rows = [row[:45].rstrip() for row in rows]
        rows.append(f"(the paper's Table 2 is not beside it: {not_the_paper})")
    return "\n".join(rows)
