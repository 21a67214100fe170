"""What `run` writes besides its indices, `scenario`, `--version`, quiet Drake logs."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from conftest import cli_in_process

from bounded_force.diagrams.scenario import dump_scenario, load_scenario


def _cli(*args, cwd=None):
    return cli_in_process(*args, cwd=cwd)


def test_version_and_help_paragraphs():
    out = _cli("--version")
    assert out.returncode == 0 and out.stdout.startswith("bounded-force ")
    for command in ("run", "reproduce", "sweep", "analyze", "check-tuning", "demo", "scenario"):
        text = _cli(command, "--help").stdout
        assert len(text.split("\n\n")[1].split()) > 12, command  # a paragraph, not a phrase


def test_scenario_command_round_trips(tmp_path):
    out = _cli("scenario", "--set", "plane.stiffness=3000")
    assert out.returncode == 0 and "# N/m, normal stiffness" in out.stdout
    path = tmp_path / "s.yaml"
    path.write_text(out.stdout)
    expected = load_scenario(overrides=["plane.stiffness=3000"])
    # floats printed exactly: the file reads back to the very scenario (it moved the settling
    # time from 1.284 to 1.285 s when printed at 12 digits)
    assert dump_scenario(load_scenario(path)) == dump_scenario(expected)
    assert "rotation: [0.0, -0.9999999999999999, -1.1102230246251565e-16, 0.8660254037844386," in out.stdout
    assert "u_M: 96.6666  # N m" in out.stdout


@pytest.mark.parametrize("name", ["a.csv", "a.parquet", "a.npz"])
def test_timeseries_in_each_format_is_replaced_only_when_ours(tmp_path, name):
    for _ in range(2):  # the second run replaces the first one's file (it carries the mark)
        out = _cli("run", "--t-final", "0.3", "--quiet", "--timeseries", name, cwd=tmp_path)
        assert out.returncode == 0, out.stderr
    path = tmp_path / name
    if name.endswith(".csv"):
        table = pd.read_csv(path)  # plain data: the header is the first row
    elif name.endswith(".parquet"):
        table = pd.read_parquet(path)
    else:
        data = np.load(path)
        table = pd.DataFrame({k: data[k] for k in data.files if k != "written_by"})
    assert len(table) == 301 and table["t"].iloc[-1] == pytest.approx(0.3)
    for column in ("q_1", "qdot_3", "x_2", "f_e_3", "f_measured_1", "u_3", "tau_2", "theta_hat_7"):
        assert column in table.columns, column
    # the logged u and q are the run's (q(0) of docs/model.md §4)
    np.testing.assert_allclose(table[["q_1", "q_2", "q_3"]].iloc[0], np.deg2rad([-10, 110, -75]), atol=1e-12)
    other = tmp_path / f"user{path.suffix}"
    other.write_bytes(b"not ours")
    refused = _cli("run", "--t-final", "0.3", "--quiet", "--timeseries", other.name, cwd=tmp_path)
    assert refused.returncode == 2 and "was not written by bounded-force" in refused.stderr


def test_plot_folder_and_quiet_meshcat(tmp_path):
    out = _cli("run", "--t-final", "1.2", "--quiet", "--plot", "figs", "--html", "r.html", cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert sorted(p.name for p in (tmp_path / "figs").glob("*.png")) == sorted([
        "fig2_position_error_gsf.png", "fig3_force_error_gsf.png", "fig4_gravity_estimates.png",
        "fig5_stiffness_estimates.png", "fig6_torque_gsf.png", "fig10_contact_force.png",
        "fig_torque_rate_gsf.png"])  # and the commanded torques' rates against the reflex's (issue 38, item 8)
    assert "Meshcat listening" not in out.stderr + out.stdout


def test_live_meshcat_prints_its_url_once_and_keeps_the_realtime_rate():
    # A real process: the live view's diagram keeps its Meshcat alive until the program ends,
    # and a Meshcat destroyed later on another thread of a long-lived process aborts it.
    out = subprocess.run([sys.executable, "-m", "bounded_force.app.cli", "run", "--t-final", "0.4", "--quiet",
                          "--meshcat", "--realtime-rate", "0.5"], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert out.stdout.count("Meshcat: http://localhost:") == 1
    rtf = float(out.stdout.split("real-time factor ")[1].split(")")[0])
    # Drake's simulator waits to keep the target: never faster than half real time (the loop
    # alone runs 2-10x real time); a loaded machine could only make it slower
    assert rtf <= 0.52, rtf


def test_run_reports_each_joints_torque_rate_and_the_reflex_in_its_table_json_and_series(tmp_path):
    """Issue 38, item 6: `run` on the Panda (1 kHz link, rate limit) has a row per joint's largest
    commanded torque rate, the sent one and the reflex in its table; the same keys in --json;
    u_rate_i columns in --timeseries. Two accounts agree: the link's (each control sample) and
    the series' du/dt (its log period is the control period here)."""
    import json

    scenario = Path(__file__).resolve().parents[1] / "scenarios" / "panda_table.yaml"
    out = _cli("run", "--scenario", str(scenario), "--t-final", "0.3", "--quiet", "--json", "i.json",
               "--timeseries", "s.csv", "--plot", "figs", cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    for i in range(1, 8):
        assert f"torque rate {i} max, u (N m/s)" in out.stdout
    assert "torque rate max, sent (N m/s)" in out.stdout and "rate reflex 1000 N m/s at (s)" in out.stdout
    indices = json.loads((tmp_path / "i.json").read_text())
    for key in ("peak_torque_rate", "peak_sent_torque_rate", "reflex_stop", "reflex_torque_rate",
                *(f"torque_rate_{i}" for i in range(1, 8))):
        assert key in indices, key
    assert indices["peak_sent_torque_rate"] <= 1000 * (1 + 1e-9)  # libfranka's limitRate, the scenario's
    series = pd.read_csv(tmp_path / "s.csv")
    assert np.isnan(series["u_rate_1"].iloc[0])
    for i in range(1, 8):
        by_hand = np.abs(np.diff(series[f"u_{i}"])) / np.diff(series["t"])
        np.testing.assert_allclose(series[f"u_rate_{i}"].iloc[1:].abs(), by_hand, rtol=1e-9)
        assert by_hand.max() == pytest.approx(indices[f"torque_rate_{i}"], rel=1e-6)
    # the figures: Fig. 6 has a panel per joint (it drew u1-u3 only: item 8), and the rates' own
    for name, panels in (("fig6_torque_gsf.png", 7), ("fig_torque_rate_gsf.png", 7)):
        header = (tmp_path / "figs" / name).read_bytes()[:24]
        height = int.from_bytes(header[20:24], "big")  # the PNG's IHDR: 110 dpi, 1.4 in a panel beyond 4
        assert height >= 110 * (1.4 * panels + 0.9) - 2, (name, height)


def test_a_panda_runs_output_is_its_table_and_one_line_of_its_parameters(tmp_path):
    """Issue 38, item 10: the GSF's 15 estimated parameters on the Panda are one line after the
    table (--gravity-parameters lists them; --json holds them, names readable: 'a - 0.316 b');
    the run's name says its noise in words; `scenario` says which of gsf.theta_hat0 it reads."""
    import json

    scenario = str(Path(__file__).resolve().parents[1] / "scenarios" / "panda_table.yaml")
    out = _cli("run", "--scenario", scenario, "--t-final", "0.05", "--quiet", "--json", "i.json", cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert out.stdout.startswith("run gsf (GSF adaptive), white noise:") and "_noise" not in out.stdout
    assert "theta_hat(0) =" not in out.stdout
    said = [line for line in out.stdout.splitlines() if line.startswith("the GSF's parameters:")]
    assert len(said) == 1 and "15 (given: as the scenario gives them)" in said[0]
    assert "--gravity-parameters lists them" in said[0]
    rows = json.loads((tmp_path / "i.json").read_text())["gsf_parameters"]["rows"]
    assert len(rows) == 15 and rows[-1] == {"name": "k_e3", "theta_hat0": 10000.0, "M_a": 12000.0}
    assert rows[1]["name"].startswith("panda_link2.h_y - 0.316 panda_link3.m - panda_link3.h_z - 0.316")
    listed = _cli("run", "--scenario", scenario, "--t-final", "0.05", "--quiet", "--gravity-parameters", cwd=tmp_path)
    assert listed.stdout.count("theta_hat(0) =") == 15
    urdf_mode = ["--set", "gsf.gravity_parameters=urdf", "--set", "gsf.M_a=[58,1,3,1,0,0,12000]", "--set", "gsf.L_a=[]",
                 "--set", "gsf.Gamma=[25,3.5,24.5,6,1,1,5.2e7]", "--set", "gsf.theta_hat0=[51,0.1,1.2,0.4,0,0,10000]"]
    template = _cli("scenario", "--scenario", scenario, *urdf_mode, cwd=tmp_path).stdout  # the file gives all 15
    line = next(x for x in template.splitlines() if x.strip().startswith("theta_hat0:"))
    assert "only the last 3, the stiffness k_e, are read; its 12 gravity parameters" in line
