"""Storage and memory faults: a failed save (disk full), a corrupted checkpoint, a config that
cannot fit memory, XLA running out of memory, ``--resume-step`` and ``--deterministic``.

Each fault gives one clear message, a distinct exit code and loses no complete checkpoint
(docs/reliability.md)."""

import dataclasses
import errno
import json
import os
import re
import shutil
import sys
from pathlib import Path

import bounds
import chex
import jax
import numpy as np
import pytest
from tiny import TINY, tiny_flags

from bgcb_jax import config as config_lib
from bgcb_jax import train
from bgcb_jax.config import ConfigError
from bgcb_jax.env import make_env
from bgcb_jax.training import (
    checkpoint,
    diskio,
    memory,
    policy_file,
    rundir,
    runner,
    saving,
    sharding,
)
from bgcb_jax.training.learner import init_state


def _cli(*args, seconds=300, module="bgcb_jax.train"):
    return bounds.run([sys.executable, "-m", module, *args], seconds,
                      env={**os.environ, "TQDM_DISABLE": "1"})


def _run(cfg, run_dir, **kw):
    return runner.run(cfg, run_dir, progress=False, tensorboard=False, **kw)


def _abstract(cfg=TINY):
    env = make_env(cfg.env)
    return jax.eval_shape(lambda: init_state(cfg, env, jax.random.PRNGKey(cfg.seed)))


def _leaves(run_dir, step=None):
    state, meta = checkpoint.restore_state(run_dir, _abstract(), step)
    return [np.asarray(x) for x in jax.tree.leaves(state)], meta


def _assert_same(a, b):
    chex.assert_trees_all_equal(a, b)


def _errors(stderr: str) -> list[str]:
    return [ln for ln in stderr.splitlines() if ln.startswith("error:")]


def _take_report(line: str) -> None:
    """The log file an error line names holds orbax's report of the failure; removed."""
    m = re.search(r"\(orbax's report: (\S+)\)", line)
    assert m, line
    report = Path(m.group(1))
    assert "No space left on device" in report.read_text(errors="replace")
    report.unlink()


def _two_chunks(run_dir: Path) -> Path:
    """A run directory holding complete steps 1 and 2 of TINY's 4 chunks."""
    _run(TINY, run_dir, max_chunks=2)
    assert checkpoint.all_steps(run_dir) == [1, 2]
    return run_dir


def test_run_keeps_the_newest_keep_checkpoints(tmp_path):
    _run(dataclasses.replace(TINY, keep_checkpoints=2), tmp_path / "run")
    assert checkpoint.all_steps(tmp_path / "run") == [3, 4]


# --------------------------------------------------------------------------- disk full


@pytest.fixture
def small_fs(tmp_path):
    """A 16 MiB tmpfs mounted for the test (root only), unmounted afterwards."""
    mnt = tmp_path / "fs"
    mnt.mkdir()
    if os.geteuid() != 0:
        pytest.skip("mounting a small tmpfs needs root (test_injected_write_error runs instead)")
    r = bounds.run(["mount", "-t", "tmpfs", "-o", "size=16m", "tmpfs", str(mnt)], 60)
    if r.returncode != 0:
        pytest.skip(f"mount -t tmpfs not permitted here ({r.stderr.strip()}); "
                    "test_injected_write_error runs instead")
    yield mnt
    bounds.run(["umount", "-l", str(mnt)], 60)


def _fill(fs: Path, leave: int) -> Path:
    """Fill the file system of ``fs`` until ``leave`` bytes are free."""
    filler = fs / "filler"
    with open(filler, "wb") as f:
        while (room := shutil.disk_usage(fs).free - leave) > 0:
            try:
                f.write(b"\0" * min(room, 1 << 20))
                f.flush()
            except OSError as e:
                assert e.errno == errno.ENOSPC
                break
    return filler


# ≈ 50 s on a real full filesystem; exit 3 itself is tested by the injected write error
@pytest.mark.slow
def test_disk_full_save_exits_3_and_keeps_older_checkpoints(small_fs):
    run = _two_chunks(small_fs / "run")
    before, _ = _leaves(run, 2)
    step_bytes = diskio.disk_bytes(run / "checkpoints" / "2")
    filler = _fill(small_fs, step_bytes // 4)  # room for a quarter of the next checkpoint

    r = _cli("--resume", str(run))
    assert r.returncode == 3, r.stderr[-3000:]
    assert "Traceback" not in r.stderr, r.stderr[-3000:]
    err = _errors(r.stderr)
    assert len(err) == 1, r.stderr[-3000:]
    assert "step 3" in err[0] and str(run / "checkpoints" / "3") in err[0]
    assert "[Errno 28] No space left on device" in err[0]
    _take_report(err[0])
    hint = r.stderr[r.stderr.index(err[0]) + len(err[0]):]
    assert "newest complete checkpoint is step 2" in hint
    assert f"python -m bgcb_jax.train --resume {run}" in hint
    # the free-space check warned ahead of the save, with both sizes
    warn = [ln for ln in r.stderr.splitlines() if "warning:" in ln and "MiB free" in ln]
    assert len(warn) == 1 and "step 2" in warn[0], r.stderr[-3000:]

    # nothing complete was lost, no half-written step left behind
    assert checkpoint.all_steps(run) == [1, 2]
    assert not [p for p in (run / "checkpoints").iterdir() if "tmp" in p.name]
    after, meta = _leaves(run, 2)
    assert meta["step"] == 2
    _assert_same(before, after)

    filler.unlink()  # room again: the resume the message gave finishes the run
    with open(run / rundir.METRICS, "a") as f:  # and a log line torn by a failed write
        f.write('{"chunk": 4, "actor_lo')
    _run(None, run, resume=True)
    assert checkpoint.latest_step(run) == 4
    assert [r["chunk"] for r in rundir.read_jsonl(run / rundir.METRICS)] == [1, 2, 3, 4]


def test_injected_write_error_exits_3(tmp_path, monkeypatch, capfd):
    """A failing write inside orbax (the OSError a full disk raises, injected where orbax
    writes its metadata files) gives the same two lines and exit code 3."""
    from etils.epath import abstract_path

    run = _two_chunks(tmp_path / "run")
    real = abstract_path.Path.write_text

    def write_text(self, *a, **kw):
        if ".orbax-checkpoint-tmp" in str(self):
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(self))
        return real(self, *a, **kw)

    monkeypatch.setattr(abstract_path.Path, "write_text", write_text)
    monkeypatch.setenv("TQDM_DISABLE", "1")
    assert train.main(["--resume", str(run)]) == 3
    err = capfd.readouterr().err
    assert "Traceback" not in err, err[-3000:]
    lines = _errors(err)
    assert len(lines) == 1 and "step 3" in lines[0], err[-3000:]
    assert "[Errno 28] No space left on device" in lines[0]
    _take_report(lines[0])
    assert "newest complete checkpoint is step 2" in err
    assert checkpoint.all_steps(run) == [1, 2]


# --------------------------------------------------------------------------- corruption


def _truncate_all(step_dir: Path, item: str) -> None:
    """Cut every data file of one item of a step, so that no read of it can miss the damage
    (which file holds what is the storage layer's choice)."""
    for f in (step_dir / item).glob("ocdbt.process_*/d/*"):
        os.truncate(f, min(1000, f.stat().st_size // 2))


def test_corrupt_newest_checkpoint_falls_back_bit_for_bit(tmp_path):
    bad = _two_chunks(tmp_path / "bad")
    good = tmp_path / "good"
    shutil.copytree(bad, good)
    _truncate_all(bad / "checkpoints" / "2", "state")

    r = _cli("--resume", str(bad))
    assert r.returncode == 0, r.stderr[-3000:]
    assert "Traceback" not in r.stderr, r.stderr[-3000:]
    said = [ln for ln in r.stderr.splitlines() if ln.startswith("resume:")]
    assert len(said) == 1 and "step 2" in said[0] and "resuming from step 1" in said[0], said
    assert (bad / saving.SET_ASIDE / "2").is_dir()  # kept, out of the way

    # the same resume from step 1 of the intact copy, chosen by hand
    _run(None, good, resume=True, resume_step=1)
    a, meta_a = _leaves(bad)
    b, meta_b = _leaves(good)
    assert meta_a["step"] == meta_b["step"] == 4
    _assert_same(a, b)
    rows_a = rundir.read_jsonl(bad / rundir.METRICS)
    rows_b = rundir.read_jsonl(good / rundir.METRICS)
    assert [r["chunk"] for r in rows_a] == [1, 2, 3, 4]
    assert rows_a[1]["resumed_from_step"] == 1 and rows_a[1]["skipped_bad_steps"] == [2]
    assert rows_b[1]["resumed_from_step"] == 1 and rows_b[1]["skipped_bad_steps"] == []
    assert all("resumed_from_step" not in r for r in rows_a[:1] + rows_a[2:])
    strip = lambda r: {k: v for k, v in r.items() if k not in ("resumed_from_step",  # noqa: E731
                                                               "skipped_bad_steps")}
    assert [strip(r) for r in rows_a] == [strip(r) for r in rows_b]


def test_no_checkpoint_restores_exits_2_listing_steps(tmp_path):
    run = _two_chunks(tmp_path / "run")
    for s in (1, 2):
        _truncate_all(run / "checkpoints" / str(s), "state")
    r = _cli("--resume", str(run))
    assert r.returncode == 2, r.stderr[-3000:]
    assert "Traceback" not in r.stderr
    err = _errors(r.stderr)
    assert len(err) == 1 and "no checkpoint" in err[0], r.stderr[-3000:]
    assert "step 2 (" in err[0] and "step 1 (" in err[0]
    assert checkpoint.all_steps(run) == [1, 2]  # nothing moved when nothing restores

    # evaluation (it reads the policy item): a corrupted step folder exits 2 naming it
    _truncate_all(run / "checkpoints" / "2", "policy")
    r = _cli("--checkpoint", str(run / "checkpoints" / "2"), "--pairs", "2",
             "--out", str(tmp_path / "ev"), module="bgcb_jax.eval")
    assert r.returncode == 2 and "step 2" in r.stderr and "Traceback" not in r.stderr


# Reads a policy in a fresh process: in the process that wrote a checkpoint, tensorstore may
# still serve its data from its cache, whatever became of the files.
_LOAD_POLICY = """
import json, sys
import jax
from bgcb_jax.eval import abstract_policy
from bgcb_jax.training import policy_file
params, meta, skipped = policy_file.load_policy(sys.argv[1], abstract_policy)
print(json.dumps({"step": meta["step"], "skipped": [e.step for e in skipped],
                  "leaves": [x.tolist() for x in jax.tree.leaves(params)]}))
"""


def test_eval_restore_verifies_and_falls_back(tmp_path):
    from bgcb_jax.eval import abstract_policy

    run = _two_chunks(tmp_path / "run")
    _truncate_all(run / "checkpoints" / "2", "policy")
    r = bounds.run([sys.executable, "-c", _LOAD_POLICY, str(run)], 120)
    assert r.returncode == 0, r.stderr[-3000:]
    got = json.loads(r.stdout.splitlines()[-1])
    assert got["step"] == 1 and got["skipped"] == [2]
    want = jax.tree.leaves(_leaves(run, 1)[0][:len(got["leaves"])])
    _assert_same([np.asarray(x, np.float32) for x in got["leaves"]], want)
    # a policy of other shapes than its config implies is refused, not evaluated
    wide = dataclasses.replace(TINY, agent=dataclasses.replace(TINY.agent, hidden=32))
    with pytest.raises(ConfigError, match="expected float32"):
        policy_file.load_policy(run / "checkpoints" / "1", lambda meta: abstract_policy(
            {**meta, "config": config_lib.to_dict(wide)}))


def test_resume_step(tmp_path):
    run = _two_chunks(tmp_path / "run")
    r = _cli("--resume", str(run), "--resume-step", "7")
    assert r.returncode == 2 and "Traceback" not in r.stderr
    err = _errors(r.stderr)
    assert len(err) == 1 and "resume_step" in err[0] and "[1, 2]" in err[0], r.stderr
    r = _cli("--resume-step", "1")
    assert r.returncode == 2 and "resume_step" in r.stderr and "--resume" in r.stderr
    # a good value: continue from step 1, step 2 set aside (kept), then written again
    _run(None, run, resume=True, resume_step=1, max_chunks=1)
    assert checkpoint.all_steps(run) == [1, 2]
    assert (run / saving.SET_ASIDE / "2").is_dir()
    rows = rundir.read_jsonl(run / rundir.METRICS)
    assert [r["chunk"] for r in rows] == [1, 2] and rows[1]["resumed_from_step"] == 1


# --------------------------------------------------------------------------- memory


def test_buffer_that_cannot_fit_is_refused_before_allocating(tmp_path):
    run = tmp_path / "run"
    r = _cli("--num-envs", "2", "--agent.hidden", "16", "--agent.batch-size", "8",
             "--agent.buffer-size", str(10**11), "--run-dir", str(run), seconds=120)
    assert r.returncode == 2, r.stderr[-3000:]
    assert "Traceback" not in r.stderr
    err = _errors(r.stderr)
    assert len(err) == 1, r.stderr
    for field in ("num_envs", "agent.batch_size", "agent.buffer_size", "memory"):
        assert field in err[0], err[0]
    assert not run.exists(), "a refused config leaves no run directory"


def test_memory_estimate_parts_and_refusal(monkeypatch):
    mesh = sharding.make_mesh()
    a = _abstract()
    sh = sharding.state_shardings(a, mesh, TINY.num_envs)
    parts = memory.estimate(a, sh, TINY)
    rows = TINY.agent.buffer_size
    row = sum(x.dtype.itemsize * int(np.prod(x.shape[1:])) for x in jax.tree.leaves(a.buffer)
              if x.ndim)
    assert rows * row <= parts["replay buffer"] <= rows * row + 64
    big = dataclasses.replace(TINY, num_envs=8,
                              agent=dataclasses.replace(TINY.agent, batch_size=64))
    a8 = jax.eval_shape(lambda: init_state(big, make_env(big.env), jax.random.PRNGKey(0)))
    p8 = memory.estimate(a8, sharding.state_shardings(a8, mesh, 8), big)
    assert p8["environment states"] == 4 * parts["environment states"]
    assert p8["minibatch update"] == 8 * parts["minibatch update"]
    # a device with less free memory than the estimate: refused, naming the fields
    need = sum(parts.values())
    monkeypatch.setattr(memory, "free_memory", lambda dev: (need, "free on the test device"))
    with pytest.raises(ConfigError, match="agent.buffer_size"):
        memory.check(a, sh, TINY)
    monkeypatch.setattr(memory, "free_memory", lambda dev: (2 * need, "free"))
    memory.check(a, sh, TINY)


def test_xla_out_of_memory_is_reported_in_a_few_lines(tmp_path, monkeypatch, capsys):
    def oom(*a, **kw):
        raise jax.errors.JaxRuntimeError("RESOURCE_EXHAUSTED: Out of memory while trying to "
                                         "allocate 68719476736 bytes.\nBufferAssignment ...")

    monkeypatch.setattr(runner, "execute", oom)
    assert train.main(["--num-envs", "2", "--agent.hidden", "16", "--agent.batch-size", "8",
                       "--agent.buffer-size", "256", "--run-dir", str(tmp_path / "r")]) == 4
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) <= 3 and "Traceback" not in err
    assert "68719476736 bytes" in err and "BufferAssignment" not in err
    for field in ("num_envs (2)", "agent.batch_size (8)", "agent.buffer_size (256)"):
        assert field in err


def test_a_chunk_whose_every_update_is_dropped_ends_the_run_with_exit_5(tmp_path, capfd):
    """A critic learning rate of 10^30 makes every update non-finite, so the learner's guard
    drops each one. Chunk 1 is warm-up only; chunk 2 starts updating part-way (its dropped
    updates get a line, and it is saved); chunk 3 updates at every iteration and drops them
    all: it is logged, not saved, and the command exits 5 naming step 2 as the newest
    checkpoint."""
    run = tmp_path / "run"
    cfg = dataclasses.replace(TINY, updates_per_iter=2, learning_starts=20, total_env_steps=80)
    code = train.main([*tiny_flags(cfg), "--agent.n-step", "3", "--agent.lr-critic", "1e30",
                       "--run-dir", str(run)])
    out, err = capfd.readouterr()
    assert code == 5, err[-3000:]
    rows = rundir.read_jsonl(run / rundir.METRICS)
    assert [r["chunk"] for r in rows] == [1, 2, 3] and rows[0]["updates"] == 0
    part = rows[1]["updates"]
    assert 0 < part < 20 and rows[1]["skipped_updates"] == part
    assert rows[2]["updates"] - part == 20 and rows[2]["skipped_updates"] - part == 20
    assert f"chunk 2: {part} of {part} updates dropped as non-finite" in out + err
    assert "chunk 3: 20 of 20 updates dropped as non-finite" in out + err
    lines = _errors(err)
    assert len(lines) == 1 and "all 20 updates of chunk 3 were dropped" in lines[0], err[-3000:]
    assert "Traceback" not in err and "the newest checkpoint is step 2" in err
    assert "a tighter cerebellar bound (--agent.cerebellum-max-step" in err
    assert checkpoint.all_steps(run) == [1, 2]


# --------------------------------------------------------------------------- determinism


# Runs the train command with ``runner.execute`` replaced by a report of XLA_FLAGS: the
# flag's plumbing, without a compile under other XLA flags. The stub goes in once the
# command has set the flags (importing the runner starts JAX's backend).
_NO_EXECUTE = """
import os, sys
from bgcb_jax import config as config_lib
from bgcb_jax import train
from bgcb_jax.training import sharding
start = sharding.maybe_initialize_distributed
def started():
    start()
    from bgcb_jax.training import runner
    runner.execute = lambda *a, **k: print("XLA_FLAGS seen:", os.environ["XLA_FLAGS"],
                                           file=sys.stderr)
sharding.maybe_initialize_distributed = started
raise SystemExit(train.main(sys.argv[1:]))
"""


def _no_execute(*args):
    env = {**os.environ, "XLA_FLAGS": "--xla_force_host_platform_device_count=1"}
    return bounds.run([sys.executable, "-c", _NO_EXECUTE, *args], 120, env=env)


def test_deterministic_flag_appends_and_is_kept_on_resume(tmp_path):
    assert sharding.with_deterministic_ops(None) == sharding.DETERMINISTIC_FLAG
    assert sharding.with_deterministic_ops(
        "--xla_cpu_use_thunk_runtime=true --xla_gpu_deterministic_ops=false") == (
        "--xla_cpu_use_thunk_runtime=true " + sharding.DETERMINISTIC_FLAG)
    with pytest.raises(RuntimeError, match="before JAX starts"):
        sharding.enable_deterministic_ops()  # this process's backend is running already

    want = f"XLA_FLAGS seen: --xla_force_host_platform_device_count=1 " \
           f"{sharding.DETERMINISTIC_FLAG}"
    run = tmp_path / "new"
    r = _no_execute("paper", "--num-envs", "2", "--agent.batch-size", "8",
                    "--agent.buffer-size", "256",
                    "--run-dir", str(run), "--deterministic")
    assert r.returncode == 0, r.stderr[-3000:]
    assert want in r.stderr.splitlines()
    assert json.loads((run / train.LAUNCH).read_text()) == {"deterministic": True}
    r = _no_execute("paper", "--num-envs", "2", "--agent.batch-size", "8",
                    "--agent.buffer-size", "256",
                    "--run-dir", str(tmp_path / "plain"))
    assert r.returncode == 0 and "XLA_FLAGS seen: --xla_force_host_platform_device_count=1\n" \
        in r.stderr, r.stderr[-3000:]
    assert json.loads((tmp_path / "plain" / train.LAUNCH).read_text()) == {
        "deterministic": False}

    # a resume uses the setting the run recorded, without the flag being given again
    resumed = _two_chunks(tmp_path / "resumed")
    (resumed / train.LAUNCH).write_text(json.dumps({"deterministic": True}))
    r = _no_execute("--resume", str(resumed))
    assert r.returncode == 0, r.stderr[-3000:]
    assert want in r.stderr.splitlines()
