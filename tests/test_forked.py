"""beadflow.forked: a child never outlives its use (it would hold its caller's open files, a run lock among them)."""
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from beadflow import forked

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.skipif(not forked.can_fork(), reason="no fork here, nothing is forked")


def _gone(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/status").read_text()
    except FileNotFoundError:
        return True
    return any(line.startswith("State:") and ("Z" in line or "X" in line) for line in state.splitlines())


def _wait_gone(pid: int, seconds: float = 60.0) -> bool:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        if _gone(pid):
            return True
        time.sleep(0.05)
    return False


def _pid(path: Path) -> int:
    end = time.monotonic() + 60
    while not (path.exists() and path.read_text()):
        assert time.monotonic() < end, "the child never started"
        time.sleep(0.05)
    return int(path.read_text())


ORPHAN = r"""
import os, sys, time
from beadflow import forked
def big():
    with open(sys.argv[1] + ".tmp", "w") as f:
        f.write(str(os.getpid()))
    os.replace(sys.argv[1] + ".tmp", sys.argv[1])
    return b"x" * 4_000_000  # far more than a pipe holds: sending waits for a reader
forked.start(big)
time.sleep(0.5)
os._exit(0)  # the caller dies without asking for the result (as under kill -9)
"""


def test_a_child_whose_caller_died_stops_once_computed(tmp_path):
    """Before the fix the orphan waited for ever to send its result down a pipe whose reading end it held
    itself."""
    pidfile = tmp_path / "pid"
    env = dict(os.environ, PYTHONPATH=str(ROOT / "src"))
    subprocess.run([sys.executable, "-c", ORPHAN, str(pidfile)], env=env, check=True, timeout=120)
    pid = _pid(pidfile)
    assert _wait_gone(pid), f"the orphaned child {pid} is still running"


def _sleeper(pidfile: Path):
    """A function that writes its process's id to ``pidfile`` and sleeps ten minutes."""
    def slow():
        pidfile.write_text(str(os.getpid()))
        time.sleep(600)
        return 1
    return slow


def test_cancel_stops_a_child_nobody_will_ask(tmp_path):
    pidfile = tmp_path / "pid"
    result = forked.start(_sleeper(pidfile))
    pid = _pid(pidfile)
    assert not _gone(pid)
    result.cancel()
    assert _gone(pid)


def test_running_stops_the_child_when_its_block_fails_and_gives_results_otherwise(tmp_path):
    pidfile = tmp_path / "pid"
    with pytest.raises(ZeroDivisionError):
        with forked.running(_sleeper(pidfile)):
            pid = _pid(pidfile)
            assert not _gone(pid)
            1 / 0
    assert _gone(pid)
    with forked.running(sum, [1, 2, 3]) as result:
        assert result() == 6


def test_a_result_is_the_same_forked_or_not(monkeypatch):
    assert forked.start(sum, [1, 2, 3])() == 6
    monkeypatch.setattr(forked, "can_fork", lambda: False)
    inline = forked.start(sum, [1, 2, 3])
    assert inline() == 6
    inline.cancel()  # nothing to stop


def _frozen_and_collected():
    import gc

    return gc.get_freeze_count(), gc.collect()


def test_the_child_collects_only_what_it_makes():
    """The parent's heap is frozen in the child: it holds objects, and the child's full collection finds none of
    the parent's cycles (this process's garbage cycle is still there for its own collector)."""
    import gc

    class Cycle:
        pass

    a = Cycle()
    a.me = a
    del a
    frozen, found = forked.start(_frozen_and_collected)()
    assert frozen > 1000
    assert found == 0
    assert gc.get_freeze_count() == 0
    assert gc.collect() >= 1
