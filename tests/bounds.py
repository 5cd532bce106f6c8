"""The suite's wall-clock bounds: one knob scales them all, waits poll for their event, and every
child process a test starts is ended when the test leaves it.

A bound is the most a test waits for something that does happen (a compile, a training chunk,
a process exit), so on a busy machine it only has to be large: a run that passes is never
slowed by it. Each bound is written as seconds on an idle 2-core machine and multiplied by
``BGCB_TEST_TIMEOUT_SCALE`` (default :data:`DEFAULT_SCALE`, generous enough for a 2-core machine
running ten jobs at once); raise it on slower machines, lower it to see a hang fail sooner.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import time
import warnings
from collections.abc import Callable, Iterator

ENV_VAR = "BGCB_TEST_TIMEOUT_SCALE"
DEFAULT_SCALE = 5.0


def scale() -> float:
    """The knob's value (a positive number); a bad value stops the suite at its start."""
    raw = os.environ.get(ENV_VAR, "").strip()
    if not raw:
        return DEFAULT_SCALE
    try:
        value = float(raw)
    except ValueError:
        value = 0.0
    if not value > 0:
        raise ValueError(f"{ENV_VAR}={raw!r}: allowed: a number > 0")
    return value


def scaled(seconds: float) -> float:
    """``seconds`` (a bound on an idle machine) times the knob."""
    return seconds * scale()


def wait_for(event: Callable[[], bool], seconds: float, child: subprocess.Popen | None = None,
             every: float = 0.2) -> bool:
    """Poll ``event()`` until it holds (True), ``scaled(seconds)`` have passed or ``child`` has
    exited (False): a child that died early fails the wait at once, not at the bound."""
    deadline = time.monotonic() + scaled(seconds)
    while True:
        if event():
            return True
        if child is not None and child.poll() is not None:
            return event()  # the event may have come just before the exit
        if time.monotonic() > deadline:
            return False
        time.sleep(every)


def end(p: subprocess.Popen) -> None:
    """Kill ``p``'s process group (``p`` and whatever it started) unless it has exited, reap it
    and close its pipes."""
    if p.poll() is None:
        with contextlib.suppress(ProcessLookupError):  # exited between the poll and the kill
            os.killpg(p.pid, signal.SIGKILL)
    p.wait()
    for f in (p.stdin, p.stdout, p.stderr):
        if f is not None:
            f.close()


@contextlib.contextmanager
def started(args: list[str], **kw) -> Iterator[subprocess.Popen]:
    """``subprocess.Popen(args, **kw)`` in a process group of its own, ended on the way out
    however the test leaves (a failed assertion, a timeout, Ctrl-C): a test never leaves a
    child running."""
    with warnings.catch_warnings():
        # JAX warns about any fork in a process that loaded it; Popen's fork is followed by an
        # exec at once, which the warning does not concern.
        warnings.filterwarnings("ignore", message=r"os\.fork\(\) was called",
                                category=RuntimeWarning)
        p = subprocess.Popen(args, start_new_session=True, **kw)
    try:
        yield p
    finally:
        end(p)


def run(args: list[str], seconds: float, **kw) -> subprocess.CompletedProcess:
    """``subprocess.run(args, capture_output=True, text=True, timeout=scaled(seconds), **kw)``,
    except that a timeout ends the child's whole process group (a pip or a bash script starts
    children of its own)."""
    limit = scaled(seconds)
    with started(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw) as p:
        try:
            out, err = p.communicate(timeout=limit)
        except subprocess.TimeoutExpired:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(p.pid, signal.SIGKILL)
            out, err = p.communicate()  # what it had written, for the failure's message
            raise subprocess.TimeoutExpired(args, limit, out, err) from None
    return subprocess.CompletedProcess(args, p.returncode, out, err)
