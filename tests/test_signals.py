"""Real `reproduce` processes, signalled: workers die with their parent, partial folders
go away, one line and the signal's exit status, and one writer per folder."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from conftest import child_processes as _children

# Long enough (about 5-10 s here) to be caught while its workers run.
SLOW = ["--t-final", "20", "--no-html", "--quiet", "--seeds", "2"]


def _start(work: Path, out: str, *extra):
    return subprocess.Popen([sys.executable, "-m", "bounded_force.app.cli", "reproduce", "--out", out,
                             *SLOW, *extra], cwd=work, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def _wait_for_workers(proc, n: int = 2, timeout: float = 30.0) -> list[int]:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        kids = _children(proc.pid)
        if len(kids) >= n:
            time.sleep(0.3)  # let them start their runs
            return kids
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.05)
    pytest.fail("the workers never started")


def _wait_dead(pids, timeout: float = 10.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and any(_alive(p) for p in pids):
        time.sleep(0.05)
    assert not any(_alive(p) for p in pids), [p for p in pids if _alive(p)]


def _partials(work: Path) -> list[str]:
    return sorted(p.name for p in work.iterdir() if ".partial-" in p.name)


@pytest.mark.skipif((os.cpu_count() or 1) < 2, reason="needs two worker processes")
@pytest.mark.parametrize("signum, code", [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_sigterm_and_sigint_stop_everything_and_leave_the_folder_as_it_was(tmp_path, signum, code):
    proc = _start(tmp_path, "res")
    workers = _wait_for_workers(proc)
    assert _partials(tmp_path)
    proc.send_signal(signum)
    out, err = proc.communicate(timeout=30)
    assert proc.returncode == code, err
    assert err.strip().splitlines() == ["bounded-force reproduce: interrupted; res left as it was"]
    _wait_dead(workers)
    assert sorted(p.name for p in tmp_path.iterdir()) == []  # no partial, no lock, no res


@pytest.mark.skipif((os.cpu_count() or 1) < 2, reason="needs two worker processes")
def test_sigkill_kills_the_workers_and_the_next_run_removes_the_partial_folder(tmp_path):
    proc = _start(tmp_path, "res")
    workers = _wait_for_workers(proc)
    proc.kill()
    proc.communicate(timeout=30)
    _wait_dead(workers)
    assert len(_partials(tmp_path)) == 1  # what a SIGKILL leaves
    done = subprocess.run([sys.executable, "-m", "bounded_force.app.cli", "reproduce", "--out", "res",
                           "--t-final", "0.2", "--no-html", "--quiet"], cwd=tmp_path,
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert _partials(tmp_path) == []
    assert (tmp_path / "res" / "table2.md").is_file()


def test_a_second_writer_of_the_same_folder_fails_at_once_naming_the_holder(tmp_path):
    first = _start(tmp_path, "res")
    try:
        deadline = time.monotonic() + 30
        while not _partials(tmp_path):
            assert time.monotonic() < deadline and first.poll() is None, first.communicate()
            time.sleep(0.05)
        start = time.monotonic()
        second = subprocess.run([sys.executable, "-m", "bounded_force.app.cli", "reproduce", "--out", "res",
                                 "--t-final", "0.2", "--no-html"], cwd=tmp_path,
                                capture_output=True, text=True, timeout=60)
        assert second.returncode == 2
        lines = second.stderr.strip().splitlines()
        assert len(lines) == 1 and f"another bounded-force (pid {first.pid}) is writing it" in lines[0]
        assert time.monotonic() - start < 15
    finally:
        first.send_signal(signal.SIGTERM)
        first.communicate(timeout=30)
