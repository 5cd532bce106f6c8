"""experiments/tools/remote_gpu.sh: carried wheels installed offline, the command's output and exit
status, the environment record and the named outputs copied (on a CPU: no nvidia-smi here)."""

from __future__ import annotations

import os
import shutil
import sys
import tarfile
import zipfile
from pathlib import Path

import bounds
import pytest

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "experiments" / "tools" / "remote_gpu.sh"

pytestmark = pytest.mark.skipif(shutil.which("bash") is None, reason="needs bash")


def _wheel(folder: Path) -> None:
    """A minimal pure-Python wheel holding one module, ``carried_probe``."""
    dist = "carried_probe-1.0.dist-info"
    with zipfile.ZipFile(folder / "carried_probe-1.0-py3-none-any.whl", "w") as z:
        z.writestr("carried_probe.py", "VALUE = 42\n")
        z.writestr(f"{dist}/METADATA", "Metadata-Version: 2.1\nName: carried-probe\n"
                   "Version: 1.0\n")
        z.writestr(f"{dist}/WHEEL", "Wheel-Version: 1.0\nGenerator: test\n"
                   "Root-Is-Purelib: true\nTag: py3-none-any\n")
        z.writestr(f"{dist}/RECORD", "")


def _run(tmp_path: Path, *args: str, wheels: bool = False):
    """Run the script from a copy of the checkout's layout (experiments/tools/, .whl/)."""
    checkout = tmp_path / "checkout"
    (checkout / "experiments" / "tools").mkdir(parents=True)
    shutil.copy(SCRIPT, checkout / "experiments" / "tools" / SCRIPT.name)
    if wheels:
        (checkout / ".whl").mkdir()
        _wheel(checkout / ".whl")
    env = {k: v for k, v in os.environ.items() if k != "OUT"}
    env.update(PYTHON=sys.executable, SITE=str(tmp_path / "site"))
    return bounds.run(["bash", str(checkout / "experiments" / "tools" / SCRIPT.name), *args],
                      120, cwd=tmp_path, env=env)


def test_installs_the_carried_wheels_runs_the_command_and_copies_its_outputs(tmp_path):
    out = tmp_path / "out"
    work = tmp_path / "work"
    code = ("import os, pathlib, carried_probe; "
            f"d = pathlib.Path({str(work)!r}); (d / 'run').mkdir(parents=True); "
            "(d / 'result.json').write_text(str(carried_probe.VALUE)); "
            "(d / 'run' / 'metrics.jsonl').write_text('{}'); "
            "(d / 'run' / 'state').write_text('big'); "
            "print('unbuffered', os.environ['PYTHONUNBUFFERED'])")
    done = _run(tmp_path, "-o", str(out), "-n", "probe", "-f", str(work / "result.json"),
                "-f", str(work / "run"), "-x", "state", "--", sys.executable, "-c", code,
                wheels=True)
    assert done.returncode == 0, done.stderr
    assert "unbuffered 1" in done.stdout
    assert (out / "probe.log").read_text().strip() == "unbuffered 1"
    assert (out / "result.json").read_text() == "42"
    with tarfile.open(out / "run.tgz") as t:
        assert sorted(t.getnames()) == ["run", "run/metrics.jsonl"]
    record = (out / "probe.env.txt").read_text()
    for key in ("date", "command", "wheels    1 from .whl/", "gpu", "python", "jax"):
        assert key in record, record


def test_passes_the_command_exit_status_and_names_missing_outputs(tmp_path):
    out = tmp_path / "out"
    done = _run(tmp_path, "-o", str(out), "-f", str(tmp_path / "never"), "--",
                sys.executable, "-c", "raise SystemExit(3)")
    assert done.returncode == 3
    assert "was not written" in (out / "run.log").read_text()
    assert "wheels    0 from .whl/" in (out / "run.env.txt").read_text()


def test_without_a_command_it_prints_its_usage_and_exits_2(tmp_path):
    done = _run(tmp_path, "-o", str(tmp_path / "out"))
    assert done.returncode == 2
    assert "no COMMAND given" in done.stderr and "-f PATH" in done.stderr
