"""Every ``python -m`` command that README.md's code blocks show runs and exits 0.

The commands are read from the README itself, so a changed option or a moved path fails
here. Each runs as shown, from the repository root, with a tiny budget appended (the train
command's options override the preset's, so the same tiny learner serves every preset),
its run directory and outputs in a temporary folder, and the README's placeholder run
directories (``runs/...``) replaced by a tiny run this module trains first. A path the
README names inside the repository (``experiments/results/...``) is used as it is.
"""

from __future__ import annotations

import dataclasses
import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import bounds
import pytest
import tiny
from tiny import gl_ok, tiny_flags

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"

TINY = tiny_flags(dataclasses.replace(tiny.TINY, total_env_steps=40))
"""Appended to every new training run: 2 chunks of the tiny learner of tests/tiny.py."""
PAIRS = ["--pairs", "3"]
"""Appended to every evaluation: one protocol of 3 pairs (the README's videos show 3)."""
SKIP = {"pytest": "the suite itself: it is what runs this test"}
"""Modules not run, with the reason."""


def readme_commands(text: str) -> list[str]:
    """The ``python -m`` commands of the README's ```` ```bash ```` blocks, in order, without
    comments; a line that chains commands (``a && b``) gives its ``python -m`` parts."""
    out = []
    for block in re.findall(r"```bash\n(.*?)```", text, flags=re.S):
        for line in block.splitlines():
            lex = shlex.shlex(line, posix=True, punctuation_chars=True)
            lex.whitespace_split, lex.commenters = True, "#"
            words: list[str] = []
            for w in [*lex, "&&"]:
                if w not in ("&&", ";", "||", "|"):
                    words.append(w)
                    continue
                if len(words) >= 3 and words[0].endswith("python") and words[1] == "-m":
                    out.append(shlex.join(words))
                words = []
    return out


COMMANDS = readme_commands(README.read_text())


def _module(cmd: str) -> str:
    return shlex.split(cmd)[2]


def _kind(cmd: str) -> str:
    """The module, and whether the command resumes: CI runs the first command of each kind,
    the others (the same code path over other options) are ``slow``."""
    return _module(cmd) + (" --resume" if "--resume" in shlex.split(cmd) else "")


FIRST_TRAIN = next(c for c in COMMANDS if _kind(c) == "bgcb_jax.train")
"""The setup line's train command: the tiny run the other commands read."""


def _params() -> list:
    seen: set[str] = set()
    out = []
    for c in COMMANDS:
        marks = [pytest.mark.slow] if _kind(c) in seen else []
        seen.add(_kind(c))
        out.append(pytest.param(c, marks=marks))
    return out



def _env() -> dict:
    return {**os.environ, "TQDM_DISABLE": "1"}


def _run(args: list[str], seconds: float = 600) -> subprocess.CompletedProcess:
    return bounds.run([sys.executable, *args], seconds, cwd=ROOT, env=_env())


def _placeholder(arg: str, run: Path) -> str:
    """``runs/NAME[/checkpoints/STEP]`` → the tiny run (its newest step for STEP)."""
    parts = Path(arg).parts
    if len(parts) < 2 or parts[0] != "runs":
        return arg
    rest = parts[2:]
    if len(rest) == 2 and rest[0] == "checkpoints":
        steps = sorted(int(p.name) for p in (run / "checkpoints").iterdir() if p.name.isdigit())
        rest = ("checkpoints", str(steps[-1]))
    return str(run.joinpath(*rest))


def prepare(cmd: str, run: Path | None, tmp: Path) -> list[str]:
    """The README command as run here: interpreter arguments from ``-m`` on, placeholders
    replaced, outputs under ``tmp``, tiny budgets appended."""
    words = shlex.split(cmd)[1:]
    module = words[1]
    args = []
    for i, w in enumerate(words):
        if run is not None:
            w = _placeholder(w, run)
        if i > 0 and words[i - 1] == "--video":
            w = str(tmp / Path(w).name)
        args.append(w)
    if module == "bgcb_jax.train" and "--resume" not in words:
        args += [*TINY, "--run-dir", str(tmp / "run")]
    elif module == "bgcb_jax.eval":
        args += [*PAIRS, "--out", str(tmp / "eval")]
    return args


def test_the_readme_shows_commands_of_every_kind():
    modules = {_module(c) for c in COMMANDS}
    assert {"bgcb_jax.train", "bgcb_jax.eval", "pytest"} <= modules, COMMANDS
    assert any("--resume" in c for c in COMMANDS)


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory) -> Path:
    """The README's first train command (the setup line's), tiny and stopped after its first
    chunk of two (``--max-seconds``): the run the README's placeholders stand for, which a
    resume can finish."""
    tmp = tmp_path_factory.mktemp("first")
    r = _run([*prepare(FIRST_TRAIN, None, tmp), "--max-seconds", "0.001"])
    assert r.returncode == 0, f"{FIRST_TRAIN}\n{r.stderr[-3000:]}"
    return tmp / "run"


@pytest.mark.parametrize("cmd", _params())
def test_readme_command_runs(cmd, tiny_run, tmp_path):
    module = _module(cmd)
    if module in SKIP:
        pytest.skip(SKIP[module])
    if cmd == FIRST_TRAIN:  # the fixture ran it
        assert (tiny_run / "checkpoints" / "1").is_dir() and (tiny_run / "metrics.jsonl").is_file()
        return
    if "--video" in shlex.split(cmd) and not gl_ok() and not os.environ.get("CI"):
        pytest.skip("no GL backend for MuJoCo (apt-get install libosmesa6); CI installs it")
    run = tiny_run
    if "--resume" in shlex.split(cmd):  # on a copy: the other commands read the run as it is
        import shutil

        run = tmp_path / "resumed"
        shutil.copytree(tiny_run, run)
    args = prepare(cmd, run, tmp_path)
    r = _run(args)
    assert r.returncode == 0, f"{cmd}\nran as: {shlex.join(args)}\n{r.stderr[-3000:]}"
    if "--resume" in args:
        assert (run / "checkpoints" / "2").is_dir(), "the resume trained the second chunk"
