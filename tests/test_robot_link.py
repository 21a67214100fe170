"""The robot link (issue 30, in progress; docs/link.md): the paper's GSF controller as a node in
its own process against the simulated robot, over the loopback hub, for 1.5 s of wall time.
Timing is reported, never asserted beyond sanity: the machines are shared and noisy."""

import json

from conftest import cli_in_process


def test_a_short_link_run_writes_its_indices_and_its_timing(tmp_path):
    r = cli_in_process("robot-link", "--out", str(tmp_path / "link"), "--t-final", "1.5")
    code, out, err = r.returncode, r.stdout, r.stderr
    assert code == 0, err
    assert "robot-link gsf: 1500 steps of 1 ms" in out
    timing = json.loads((tmp_path / "link" / "timing.json").read_text())
    assert timing["robot_steps"] == 1500 and 0 < timing["node_ticks"] <= 1500
    assert timing["commands_received"] > 0 and timing["latency_status_to_command"]["p50_us"] > 0
    assert timing["malformed"] == {"at_the_robot": 0, "at_the_node": 0}
    indices = json.loads((tmp_path / "link" / "indices.json").read_text())
    assert indices["peak_contact_force"] > 0  # it reached the plane through the link
    assert not (tmp_path / "link.partial").exists()
    assert "| the node's compute per tick |" in (tmp_path / "link" / "timing.md").read_text()


def test_an_existing_folder_is_refused_in_one_line(tmp_path):
    (tmp_path / "link").mkdir()
    r = cli_in_process("robot-link", "--out", str(tmp_path / "link"))
    code, err = r.returncode, r.stderr
    assert code == 2 and len(err.strip().splitlines()) == 1 and "exists" in err
