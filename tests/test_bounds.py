"""tests/bounds.py: the knob scales every bound, and a child (with what it started) is ended
whichever way a test leaves it."""

import subprocess
import sys
from pathlib import Path

import bounds
import pytest

# a shell that starts a long sleep of its own, prints its pid and waits for it
SHELL_WITH_CHILD = ["bash", "-c", "sleep 300 & echo $!; wait"]


def _gone(pid: int) -> bool:
    """No such process, or only its zombie (killed, waiting for whoever adopted it to reap)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().split(")")[-1].split()[0] == "Z"
    except FileNotFoundError:
        return True


def test_the_knob(monkeypatch):
    monkeypatch.delenv(bounds.ENV_VAR, raising=False)
    assert bounds.scaled(10) == 10 * bounds.DEFAULT_SCALE
    monkeypatch.setenv(bounds.ENV_VAR, "0.5")
    assert bounds.scaled(10) == 5
    for bad in ("0", "-1", "fast"):
        monkeypatch.setenv(bounds.ENV_VAR, bad)
        with pytest.raises(ValueError, match=bounds.ENV_VAR):
            bounds.scale()


def test_a_timeout_ends_the_whole_process_group(monkeypatch):
    monkeypatch.setenv(bounds.ENV_VAR, "1")
    with pytest.raises(subprocess.TimeoutExpired) as e:
        bounds.run(SHELL_WITH_CHILD, 2)
    pid = int(e.value.output.split()[0])
    assert bounds.wait_for(lambda: _gone(pid), 10), "the shell's sleep outlived the timeout"


def test_a_failing_test_leaves_no_child():
    with pytest.raises(AssertionError):
        with bounds.started(SHELL_WITH_CHILD, stdout=subprocess.PIPE, text=True) as p:
            pid = int(p.stdout.readline())
            raise AssertionError("the test failed here")
    assert p.returncode is not None
    assert bounds.wait_for(lambda: _gone(pid), 10)


def test_a_wait_ends_when_its_child_exits():
    with bounds.started([sys.executable, "-c", "pass"]) as p:
        assert not bounds.wait_for(lambda: False, 600, child=p)  # at the exit, not at 600 s
    assert p.returncode == 0
