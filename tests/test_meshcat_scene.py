"""The Meshcat recording a researcher opens: at t = 0, the force as one visible arrow."""

import shutil
import subprocess

import numpy as np
import pytest
from pydrake.geometry import Meshcat

from bounded_force.diagrams.closed_loop import run
from bounded_force.diagrams.scenario import load_scenario
from bounded_force.diagrams.visualization import FORCE_RGBA, METERS_PER_NEWTON, _arrow_poses, replay


def test_arrow_geometry_ends_at_the_surface_and_scales_with_the_force():
    tip, f = np.array([0.3, 0.6, -0.3]), np.array([0.0, 5.0, -8.66])
    X_shaft, shaft, X_head = _arrow_poses(tip, f)
    length = METERS_PER_NEWTON * np.linalg.norm(f)
    assert length == pytest.approx(0.25, rel=1e-3)  # 10 N reads as 25 cm
    np.testing.assert_allclose(X_head.translation(), tip)  # the head at the tool point
    z = X_shaft.rotation().matrix()[:, 2]
    np.testing.assert_allclose(z, f / np.linalg.norm(f), atol=1e-12)  # along the force
    assert _arrow_poses(tip, np.zeros(3)) is None


def _screenshot(page, tmp_path):
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    if chromium is None:
        pytest.skip("Debian's chromium is not installed; cannot render the recording")
    import matplotlib.image as mpimg

    html, shot = tmp_path / "r.html", tmp_path / "shot.png"
    html.write_text(page)
    subprocess.run([chromium, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                    "--disable-background-networking", "--disable-component-update", "--disable-sync",
                    f"--user-data-dir={tmp_path / 'profile'}", "--window-size=900,650",
                    "--virtual-time-budget=8000", f"--screenshot={shot}", html.as_uri()],
                   capture_output=True, timeout=120)
    return mpimg.imread(shot)[:, :, :3]


def test_the_force_and_its_target_are_drawn_in_contrasting_colours(tmp_path):
    scenario = load_scenario(overrides=["t_final=2.0"])
    r = run(scenario=scenario)
    k = r.t >= 1.8  # in contact: the page opens on this replay's first frame
    page = replay(Meshcat(), r.t[k], r.q[k], r.qdot[k], plane=scenario.plane.build(), x=r.x[k],
                  f_e=r.f_e[k], x_d=scenario.x_d, f_d=scenario.f_d)
    img = _screenshot(page, tmp_path)
    rgb = np.array([FORCE_RGBA.r(), FORCE_RGBA.g(), FORCE_RGBA.b()])
    magenta = np.all(np.abs(img - rgb) < 0.25, axis=2)
    amber = (img[:, :, 0] > 0.7) & (img[:, :, 1] > 0.5) & (img[:, :, 2] < 0.25)
    assert magenta.sum() > 80 and amber.sum() > 40, (magenta.sum(), amber.sum())
