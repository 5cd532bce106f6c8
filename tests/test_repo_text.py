"""The repository speaks of the project only: no words about how the work on it was organised.

Every tracked text file (and every tracked path) is searched for such words: work periods
("session", numbered calls), the machine the text was written on ("this machine", "this
CPU"), transient states ("as it is now") and tracker references ("issue #12", "the issue").
Results are dated and name their hardware instead (docs/results.md). pytest's own
``scope="session"`` is allowed. Skipped where git or the checkout's history is absent.
"""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SELF = Path(__file__).resolve().relative_to(ROOT).as_posix()

WORDS = {
    "a work period": re.compile(r"\bsessions?\b", re.I),
    "the machine it was written on": re.compile(r"\bthis (machine|cpu|laptop)\b", re.I),
    "a transient state": re.compile(r"\bas it is now\b", re.I),
    "a tracker issue": re.compile(r"\bissues? #?\d+|\bthe issue\b", re.I),
    "a numbered call": re.compile(r"\bcall\s?\d+\b", re.I),
    "the tool that ran the work": re.compile(r"\bdevice (tool|call|machine)s?\b", re.I),
}
PATH_WORDS = re.compile(r"session|(^|[/_.-])call\d+", re.I)
ALLOWED = re.compile(r"""scope\s*=\s*["']session["']""")


def _tracked() -> list[str]:
    if shutil.which("git") is None:
        pytest.skip("git is not installed")
    done = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True)
    if done.returncode != 0:
        pytest.skip("not a git checkout")
    return [p for p in done.stdout.decode().split("\0") if p]


def _text(path: Path) -> str | None:
    data = path.read_bytes() if path.is_file() else b""
    if b"\0" in data:
        return None
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError:
        return None


def test_tracked_paths_name_no_work_period():
    bad = [p for p in _tracked() if PATH_WORDS.search(p)]
    assert not bad, f"paths named after work periods: {bad}"


def test_tracked_text_speaks_of_the_project_only():
    found = []
    for rel in _tracked():
        if rel == SELF:
            continue
        text = _text(ROOT / rel)
        if text is None:
            continue
        for n, line in enumerate(text.splitlines(), 1):
            line = ALLOWED.sub("", line)
            for what, pattern in WORDS.items():
                m = pattern.search(line)
                if m:
                    found.append(f"{rel}:{n}: {m.group(0)!r} ({what})")
    assert not found, "\n".join(found)


EXAMPLES = {
    "a work period": "measured in session 3",
    "the machine it was written on": "on this CPU",
    "a transient state": "the preset as it is now",
    "a tracker issue": "the goal of issue #12",
    "a numbered call": "experiments/gpu/call2.sh",
    "the tool that ran the work": "through the device tool",
}


@pytest.mark.parametrize("what", sorted(WORDS))
def test_each_pattern_catches_its_example(what):
    assert WORDS[what].search(EXAMPLES[what])
    assert not WORDS[what].search(ALLOWED.sub("", '@pytest.fixture(scope="session")'))
