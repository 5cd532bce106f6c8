"""Past one host: the train command as two processes joined by ``jax.distributed``.

Both processes run on the CPU, over the loopback, with gloo CPU collectives, started as a
user would start them on two hosts (``JAX_COORDINATOR_ADDRESS``, ``JAX_NUM_PROCESSES``,
``JAX_PROCESS_ID``). A run is stopped by a SIGTERM to both processes, then resumed in two
processes from the step before the one the signal saved: the resumed step must equal it
bit for bit, and the metrics log the first run's line for line.
"""

import dataclasses
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import bounds
import jax
import numpy as np
import pytest
from tiny import TINY, tiny_flags

from bgcb_jax import config as config_lib
from bgcb_jax.env import make_env
from bgcb_jax.training import checkpoint, rundir, runner
from bgcb_jax.training.learner import init_state
from bgcb_jax.training.saving import SET_ASIDE

PROCESSES = 2
# The tiny learner of tests/tiny.py with N = 4 (a multiple of the two processes' devices) and
# a budget far past what the test runs: the run ends by the signal, not by its budget.
ARGS = [*tiny_flags(dataclasses.replace(TINY, num_envs=4, total_env_steps=4 * 10 * 1000)),
        "--keep-checkpoints", "1000"]
LIMIT_S = bounds.scaled(180)  # for each launch: compiling on two busy cores takes minutes


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Launch:
    """The two processes of one train command; their output in ``log_dir``."""

    def __init__(self, argv: list[str], log_dir: Path, name: str):
        port = _free_port()
        self.logs = [log_dir / f"{name}.{i}.log" for i in range(PROCESSES)]
        self.procs = []
        for i, log in enumerate(self.logs):
            env = {**os.environ, "JAX_PLATFORMS": "cpu", "TQDM_DISABLE": "1",
                   "JAX_COORDINATOR_ADDRESS": f"127.0.0.1:{port}",
                   "JAX_NUM_PROCESSES": str(PROCESSES), "JAX_PROCESS_ID": str(i),
                   "JAX_CPU_COLLECTIVES_IMPLEMENTATION": "gloo"}
            with open(log, "w") as f:
                self.procs.append(subprocess.Popen(
                    [sys.executable, "-m", "bgcb_jax.train", *argv], env=env, stdout=f,
                    stderr=subprocess.STDOUT))

    def output(self) -> str:
        return "\n".join(f"--- process {i}:\n{log.read_text()[-3000:]}"
                         for i, log in enumerate(self.logs))

    def wait(self, limit_s: float = LIMIT_S) -> list[int]:
        """The exit codes, once both processes have ended; as soon as one fails the other is
        killed (it would wait for its peer's collectives until the coordinator gives up)."""
        deadline = time.monotonic() + limit_s
        while time.monotonic() < deadline:
            codes = [p.poll() for p in self.procs]
            if None not in codes:
                return codes
            if any(c not in (None, 0) for c in codes):
                break
            time.sleep(0.5)
        self.kill()
        raise AssertionError(f"not both ended with 0 within {limit_s} s: "
                             f"{[p.poll() for p in self.procs]}\n{self.output()}")

    def signal(self, sig) -> None:
        for p in self.procs:
            p.send_signal(sig)

    def kill(self) -> None:
        for p in self.procs:
            if p.poll() is None:
                p.kill()
        for p in self.procs:
            p.wait()


def _lines(path: Path) -> int:
    return path.read_text().count("\n") if path.exists() else 0  # complete lines only


def _wait_for(pred, launch: Launch, limit_s: float = LIMIT_S) -> None:
    deadline = time.monotonic() + limit_s
    while not pred():
        codes = [p.poll() for p in launch.procs]
        assert codes == [None] * PROCESSES, f"ended early: {codes}\n{launch.output()}"
        assert time.monotonic() < deadline, f"not within {limit_s} s\n{launch.output()}"
        time.sleep(0.2)


def _state(run_dir: Path, step: int):
    cfg = config_lib.load(run_dir / "config.json")
    env = make_env(cfg.env)
    abstract = jax.eval_shape(lambda: init_state(cfg, env, jax.random.PRNGKey(cfg.seed)))
    state, meta = checkpoint.restore_state(run_dir, abstract, step)
    assert meta["step"] == step
    return state


@pytest.fixture(scope="module")
def stopped(tmp_path_factory):
    """A new run in two processes, stopped by a SIGTERM to both once two chunks are logged;
    (its directory, the launch) after both ended."""
    tmp = tmp_path_factory.mktemp("two_processes")
    run = tmp / "run"
    launch = Launch([*ARGS, "--run-dir", str(run)], tmp, "stopped")
    try:
        _wait_for(lambda: _lines(run / rundir.METRICS) >= 2, launch)
        launch.signal(signal.SIGTERM)
        assert launch.wait() == [0, 0], launch.output()
    finally:
        launch.kill()
    return run, launch


def test_two_processes_write_one_run_and_stop_on_sigterm(stopped):
    run, launch = stopped
    rows = rundir.read_jsonl(run / rundir.METRICS)
    chunks = [r["chunk"] for r in rows]
    assert chunks == list(range(1, len(rows) + 1)), chunks  # written once, by process 0
    for name in (rundir.METRICS, checkpoint.CKPT_DIR):  # one of each, in the run directory
        assert [p.relative_to(run.parent) for p in run.parent.rglob(name)] == [
            Path("run") / name]
    assert 2 <= len(rows) < 1000
    # the signal's checkpoint is the chunk logged last, complete on disk
    assert checkpoint.all_steps(run) == chunks
    out = [log.read_text() for log in launch.logs]
    assert all("stopped by signal" in o for o in out), launch.output()
    assert "(2 process(es))" in out[0]


def test_two_processes_resume_exactly(stopped, tmp_path):
    first, _ = stopped
    run = tmp_path / "run"
    shutil.copytree(first, run)  # resumed here; the stopped run stays as it was, to compare
    last = checkpoint.latest_step(run)
    resumed_from = last - 1
    launch = Launch(["--resume", str(run), "--resume-step", str(resumed_from),
                     "--max-seconds", "0.001"], tmp_path, "resumed")
    try:
        assert launch.wait() == [0, 0], launch.output()
    finally:
        launch.kill()
    out = [log.read_text() for log in launch.logs]
    assert all(f"reached; checkpoint at chunk {last} is complete" in o for o in out), \
        launch.output()
    # one chunk past the step resumed from: the step the signal saved, again, bit for bit
    assert checkpoint.all_steps(run) == list(range(1, last + 1))
    assert (run / SET_ASIDE / str(last)).is_dir()
    a, b = _state(first, last), _state(run, last)
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    # the log is cut back to the step resumed from, then continues as the first run did
    got = (run / rundir.METRICS).read_text().splitlines()
    want = (first / rundir.METRICS).read_text().splitlines()
    assert got[:-1] == want[:last - 1]
    g, w = json.loads(got[-1]), json.loads(want[last - 1])
    assert g.pop("resumed_from_step") == resumed_from and g.pop("skipped_bad_steps") == []
    assert g == w


def test_a_signal_to_another_process_stops_this_one_at_the_same_chunk(tmp_path, monkeypatch,
                                                                      capsys):
    """The runner acts on what any process saw: with another process signalled from its
    first chunk on (and none here), this one saves and stops at that chunk too."""
    def with_another_signalled(**flags):
        return {**flags, "signal": True} if "signal" in flags else flags

    monkeypatch.setattr(runner.sharding, "any_process", with_another_signalled)
    run = tmp_path / "run"
    runner.run(TINY, run, progress=False, tensorboard=False)
    assert [r["chunk"] for r in rundir.read_jsonl(run / rundir.METRICS)] == [1]
    assert checkpoint.all_steps(run) == [1]
    assert "stopped by signal" in capsys.readouterr().out
