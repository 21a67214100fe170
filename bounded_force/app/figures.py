"""The paper's Figures 2-9 from run logs (matplotlib, PNG)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from bounded_force.systems.gsf_controller import true_parameters  # noqa: E402

STYLES = {"": dict(color="tab:blue", lw=1.4, label="noise-free"),
          "_noise": dict(color="tab:orange", lw=0.9, alpha=0.85, label="white noise")}


def _panel_figure(title, rows, ylabel_fmt, runs, signal, *, extra=None, overlay=None):
    """overlay: (label, signal) drawn dashed over each run's curve (e.g. applied torque)."""
    fig, axes = plt.subplots(rows, 1, figsize=(7.5, 2.1 * rows + 0.6), sharex=True)
    axes = np.atleast_1d(axes)
    for suffix, run in runs.items():
        data = signal(run)
        for i, ax in enumerate(axes):
            ax.plot(run["t"], data[:, i], **STYLES[suffix])
        if overlay:
            label, overlay_signal = overlay
            style = {**STYLES[suffix], "color": "k" if suffix == "" else "tab:red", "lw": 0.9,
                     "ls": "--", "label": f"{label}, {STYLES[suffix]['label']}"}
            data = overlay_signal(run)
            for i, ax in enumerate(axes):
                ax.plot(run["t"], data[:, i], **style)
    for i, ax in enumerate(axes):
        ax.set_ylabel(ylabel_fmt(i))
        ax.grid(alpha=0.3)
        if extra:
            extra(ax, i)
    axes[0].legend(loc="best", fontsize=8)
    axes[-1].set_xlabel("time t (s)")
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def write_figures(runs: dict, out: Path, *, x_d, f_d, torque_limits, plane) -> list[Path]:
    """runs: key (gsf, gsf_noise, ref17, ref17_noise) -> dict of logs. Returns the files."""
    out.mkdir(parents=True, exist_ok=True)
    x_d, f_d, T = np.asarray(x_d), np.asarray(f_d), np.asarray(torque_limits)
    gsf_runs = [r for k, r in runs.items() if k.startswith("gsf") and r.get("theta_true") is not None]
    theta = np.asarray(gsf_runs[0]["theta_true"]) if gsf_runs else true_parameters(plane)
    written = []

    def save(fig, name):
        path = out / name
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)

    axis = "xyz"
    for controller, figs, name in (("gsf", (2, 3, 6), "proposed GSF controller"),
                                   ("ref17", (7, 8, 9), "controller of Ref. [17]")):
        pair = {s: runs[controller + s] for s in ("", "_noise") if controller + s in runs}
        if not pair:
            continue
        save(_panel_figure(f"Fig. {figs[0]}: position errors, {name}", 3,
                           lambda i: f"x̄{i + 1} = {axis[i]} - {axis[i]}_d (m)", pair,
                           lambda r: r["x"] - x_d), f"fig{figs[0]}_position_error_{controller}.png")
        save(_panel_figure(f"Fig. {figs[1]}: force errors, {name}", 3,
                           lambda i: f"f̄{i + 1} (N)", pair, lambda r: r["f_e"] - f_d),
             f"fig{figs[1]}_force_error_{controller}.png")

        def limits(ax, i):
            ax.axhline(T[i], color="k", ls="--", lw=1)
            ax.axhline(-T[i], color="k", ls="--", lw=1, label=f"limit ±T{i + 1}")
        save(_panel_figure(f"Fig. {figs[2]}: commanded u (solid) and applied τ (dashed) torques, {name}", 3,
                           lambda i: f"u{i + 1}, τ{i + 1} (N m)", pair, lambda r: r["u"], extra=limits,
                           overlay=("applied τ", lambda r: r["tau"])),
             f"fig{figs[2]}_torque_{controller}.png")

    gsf = {s: runs["gsf" + s] for s in ("", "_noise") if "gsf" + s in runs}
    if gsf:
        def truth(indices):
            def draw(ax, i):
                ax.axhline(theta[indices[i]], color="k", ls=":", lw=1.2, label="true value")
            return draw
        grav = [0, 1, 2, 3]
        save(_panel_figure("Fig. 4: gravity parameter estimates", 4,
                           lambda i: f"θ̂{grav[i] + 1} (N m)", gsf,
                           lambda r: r["theta_hat"][:, grav], extra=truth(grav)),
             "fig4_gravity_estimates.png")
        stiff = [5, 6]
        save(_panel_figure("Fig. 5: stiffness estimates", 2,
                           lambda i: f"θ̂{stiff[i] + 1} (N/m)", gsf,
                           lambda r: r["theta_hat"][:, stiff], extra=truth(stiff)),
             "fig5_stiffness_estimates.png")
    return written
