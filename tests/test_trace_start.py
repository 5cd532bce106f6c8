"""experiments/bench/trace_start.py: the timestamped start of the train command."""

from __future__ import annotations

import re
import sys

import bounds
import pytest
from test_compile_cache import TINY_ARGS

from experiments.bench import trace_start


def test_install_wraps_the_runners_steps_and_each_call_passes_through(monkeypatch, capsys):
    """Every step the trace names is still an attribute of the runner's modules (a rename
    would break the trace, not the trainer), and a wrapped call returns the original's result
    between its two lines."""
    import jax

    from bgcb_jax.training import rundir, runner, saving, startup

    targets = [(rundir, "start"), (startup.Startup, "init_state"), (runner, "_compile"),
               (jax, "device_get"), (rundir.Logger, "log"), (saving.Saver, "save")]
    for owner, name in targets:
        monkeypatch.setattr(owner, name, getattr(owner, name))  # restored after the test
    originals = [getattr(owner, name) for owner, name in targets]
    trace_start.install(calls=1)
    assert all(getattr(owner, name) is not orig
               for (owner, name), orig in zip(targets, originals, strict=True))
    assert jax.device_get({"a": 1}) == {"a": 1}
    assert jax.device_get({"a": 2}) == {"a": 2}  # past --calls: no more lines
    err = capsys.readouterr().err.splitlines()
    assert [re.sub(r"^\[ *[\d.]+ s\] ", "", line) for line in err] == [
        "device_get #1", "device_get #1 returned"]


@pytest.mark.slow
def test_a_traced_start_names_its_steps_in_order(tmp_path):
    """A tiny run with an evaluation, traced: the steps of its start and of its first chunk
    come in the order the runner takes them, and the run ends as the train command does."""
    r = bounds.run([sys.executable, "-m", "experiments.bench.trace_start", *TINY_ARGS,
                    "--eval-pairs", "2", "--run-dir", str(tmp_path / "run")], 600)
    assert r.returncode == 0, r.stderr[-2000:]
    events = [m.group(1) for m in re.finditer(r"^\[ *[\d.]+ s\] (.*)$", r.stderr, re.M)]
    want = ["python up", "jax imported", "backend up", "bgcb_jax imported", "start-up checks #1",
            "initial state (waited for) #1 returned", "compile the chunk",
            "chunk compiled (the evaluation's thread started)", "chunk call #1 returned",
            "evaluation call #1 returned", "log a chunk #1", "save a checkpoint #1", "done"]
    at = [events.index(w) for w in want]
    assert at == sorted(at), events
    assert (tmp_path / "run" / "checkpoints").is_dir()
