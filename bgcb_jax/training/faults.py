"""What a failed checkpoint write or read reports, orbax's own report kept off the terminal,
and a learner that has diverged.

A save that fails (disk full, any OSError or orbax error) raises :class:`SaveError` (an
``OSError``) naming the step, the path and the OS error (:func:`os_error_text`); orbax's own
report of it (many tracebacks from its writer threads) goes to a log file instead of the
terminal (:class:`StderrToFile`, :func:`guarded`). A chunk whose every update the learner's
non-finite guard dropped raises :class:`Diverged`.
"""

from __future__ import annotations

import gc
import os
import re
import sys
import tempfile
import threading
import time
import traceback
from pathlib import Path


class SaveError(OSError):
    """A checkpoint step could not be written. ``details`` is the log file holding orbax's
    own report (None when it printed nothing)."""

    def __init__(self, step: int, path: str | Path, reason: str, details: str | None = None):
        super().__init__(reason)
        self.step, self.path, self.reason, self.details = int(step), str(path), reason, details

    def __str__(self) -> str:
        more = f" (orbax's report: {self.details})" if self.details else ""
        return f"saving checkpoint step {self.step} to {self.path} failed: {self.reason}{more}"


class Diverged(RuntimeError):
    """Every update of chunk ``chunk`` (``updates`` of them, one at every iteration's each
    n_g) was dropped by the learner's non-finite guard (``agent.update``): a loss, gradient or
    parameter was not finite each time. The agent is then the one the chunk started with, the
    one that made them so; no run seen so far recovered (docs/history.md §4). ``newest`` is the
    newest checkpoint step on disk (None: none yet)."""

    def __init__(self, chunk: int, updates: int, newest: int | None):
        super().__init__(chunk, updates, newest)
        self.chunk, self.updates, self.newest = int(chunk), int(updates), newest

    def __str__(self) -> str:
        return (f"the learner diverged: all {self.updates} updates of chunk {self.chunk} were "
                "dropped as non-finite (a loss, gradient or parameter), so the run stops "
                "without saving that chunk")


def os_error_text(e: BaseException) -> str:
    """The OS error behind ``e`` (``[Errno 28] No space left on device``), looked for along
    the exception chain and in tensorstore's ``os_error_code='N'``; else the first line of
    the innermost cause's message (tensorstore's own, e.g. ``OUT_OF_RANGE: ...``)."""
    seen, chain = set(), []
    x = e
    while x is not None and id(x) not in seen:
        seen.add(id(x))
        chain.append(x)
        x = x.__cause__ or x.__context__
    for x in chain:
        if isinstance(x, OSError) and x.errno:
            return f"[Errno {x.errno}] {os.strerror(x.errno)}"
        m = re.search(r"os_error_code='?(\d+)", str(x))
        if m:
            n = int(m.group(1))
            return f"[Errno {n}] {os.strerror(n)}"
    return first_line(chain[-1])


def first_line(e: BaseException, limit: int = 240) -> str:
    """The first line of an exception's message (its type when empty), at most ``limit``."""
    text = str(e).strip().splitlines()
    line = text[0] if text else type(e).__name__
    return line if len(line) <= limit else line[: limit - 1] + "…"


class StderrToFile:
    """Send file descriptor 2 (Python's stderr and that of C++ code and of every thread:
    orbax's writer threads, tensorstore, absl, asyncio) to a temporary file while orbax works.

    On success whatever was caught is written to stderr after all (unless ``replay`` is off).
    On failure (an exception, or ``failed`` set inside the block) the garbage that orbax's
    abandoned event loops left is collected first, while its complaints still go to the file
    (otherwise ``Event loop is closed`` and ``exception was never retrieved`` reports print
    when the objects die, at the latest at interpreter exit), and the file is kept as
    ``details`` (when ``keep`` and not empty)."""

    def __init__(self, replay: bool = True, keep: bool = True):
        self.replay, self.keep, self.details, self.failed = replay, keep, None, False

    def __enter__(self):
        sys.stderr.flush()
        try:
            self._file = tempfile.NamedTemporaryFile(prefix="bgcb_jax-orbax-", suffix=".log",
                                                     delete=False)
        except OSError:  # no room for even an empty file: drop the report
            self._file = open(os.devnull, "w+b")
        self._saved = os.dup(2)
        os.dup2(self._file.fileno(), 2)
        return self

    def _settle(self, quiet_s: float = 1.0, limit_s: float = 30.0) -> None:
        """After a failure: join orbax's threads, then wait until nothing more reaches the file
        for ``quiet_s`` (tensorstore's writes still in flight fail one by one and report into
        event loops orbax has closed), collecting garbage meanwhile; at most ``limit_s``."""
        t0 = time.monotonic()
        for t in threading.enumerate():
            if t is not threading.current_thread() and type(t).__module__.startswith("orbax"):
                try:  # orbax's threads re-raise their failure from join()
                    t.join(timeout=max(0.0, limit_s - (time.monotonic() - t0)))
                except Exception:  # noqa: BLE001
                    pass
        last, since = -1, time.monotonic()
        while time.monotonic() - t0 < limit_s:
            gc.collect()
            sys.stderr.flush()
            size = os.fstat(self._file.fileno()).st_size
            now = time.monotonic()
            if size != last:
                last, since = size, now
            elif now - since >= quiet_s:
                break
            time.sleep(0.1)

    def note(self, text: str) -> None:
        """Add ``text`` to the file (whatever ``sys.stderr`` is: a test may capture it)."""
        self._file.write(text.encode(errors="replace"))
        self._file.flush()

    def __exit__(self, exc_type, exc, tb):
        failed = self.failed or exc_type is not None
        if failed:
            self._settle()
        sys.stderr.flush()
        os.dup2(self._saved, 2)
        os.close(self._saved)
        name = self._file.name
        self._file.seek(0)
        data = self._file.read()
        self._file.close()
        if name == os.devnull:
            return False
        if not failed and data and self.replay:
            os.write(2, data)  # a step that went well keeps whatever orbax said
        if failed and data and self.keep:
            self.details = name
        else:
            os.unlink(name)
        return False


def guarded(fn, caught: StderrToFile) -> tuple[object, str | None]:
    """(``fn()``, None), or (None, the OS error / first line) when it raised. Runs inside
    ``caught``; the exception (and its traceback, with the frames that still hold orbax's
    futures) is written to the file and dropped before ``caught`` exits, so what it holds is
    collected while stderr still goes to the file."""
    with caught:
        try:
            return fn(), None
        except Exception as e:  # noqa: BLE001  (orbax raises ValueError, OSError, ...)
            reason = os_error_text(e)
            caught.failed = True
            caught.note("".join(traceback.format_exception(e)))
    return None, reason
