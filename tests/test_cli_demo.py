import subprocess
import sys

import pytest


@pytest.mark.parametrize("extra", [[], ["--free-fall"]])
def test_demo_writes_a_meshcat_recording(tmp_path, extra):
    html = tmp_path / "demo.html"
    out = subprocess.run([sys.executable, "-m", "bounded_force.app.cli", "demo", "--duration", "1.5",
                          "--html", str(html), *extra], capture_output=True, text=True, check=True)
    assert "wrote" in out.stdout
    if not extra:
        assert "the GSF controller pressed" in out.stdout
    text = html.read_text()
    assert "<html" in text.lower() and "animation" in text and len(text) > 100_000


def test_demo_default_output_is_its_own_file(tmp_path):
    out = subprocess.run([sys.executable, "-m", "bounded_force.app.cli", "demo", "--duration", "0.2"],
                         capture_output=True, text=True, cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["demo.html"]


def test_demo_rejects_nonpositive_duration(tmp_path):
    out = subprocess.run([sys.executable, "-m", "bounded_force.app.cli", "demo", "--duration", "-1",
                          "--html", str(tmp_path / "x.html")], capture_output=True, text=True)
    assert out.returncode == 2 and "--duration: must be a number in (0, 60]" in out.stderr


def test_coexists_with_an_unrelated_top_level_diagrams_package(tmp_path):
    # PyPI's `diagrams` is unrelated; ours installs as bounded_force.diagrams.
    fake = tmp_path / "diagrams"
    fake.mkdir()
    (fake / "__init__.py").write_text("UNRELATED = True\n")
    code = ("import diagrams; assert diagrams.UNRELATED; "
            "from bounded_force.app.experiment import run; "
            "import bounded_force.systems.gsf_controller; print('ok')")
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True,
                         env={"PYTHONPATH": str(tmp_path), "PATH": "/usr/bin:/bin"})
    assert out.returncode == 0 and "ok" in out.stdout, out.stderr
