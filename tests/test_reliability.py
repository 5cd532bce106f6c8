"""Reliability: bad input fails fast (exit 2), exact resume, determinism, signals, guards."""

import dataclasses
import json
import os
import signal
import subprocess
import sys

import bounds
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from tiny import TINY, tiny_flags

from bgcb_jax import config as config_lib
from bgcb_jax.config import ConfigError
from bgcb_jax.env import make_env
from bgcb_jax.training import checkpoint, rundir, runner
from bgcb_jax.training.learner import init_state, iteration


def _cli(*args, seconds=120, env=None):
    return bounds.run([sys.executable, "-m", "bgcb_jax.train", *args], seconds, env=env)


@pytest.mark.parametrize(
    "args, field",
    [
        (["--agent.lr-actor", "-1e-4"], "agent.lr_actor"),
        (["--agent.lr-critic", "0"], "agent.lr_critic"),
        (["--num-envs", "0"], "num_envs"),
        (["--keep-checkpoints", "0"], "keep_checkpoints"),
        (["--agent.batch-size", "4096", "--agent.buffer-size", "1000"], "agent.batch_size"),
        (["laptop"], "preset"),
        (["--env.model-path", "/nonexistent/arm.xml"], "env.model_path"),
        (["--env.wrist-site", "hand"], "env.wrist_site"),
        (["--env.elbow-joint", "knee"], "env.elbow_joint"),
    ],
)
def test_bad_input_exits_2_naming_the_field(tmp_path, args, field):
    # JAX logs each compile: the learner chunk's is looked for, not a time that load stretches
    r = _cli(*args, "--run-dir", str(tmp_path / "run"),
             env={**os.environ, "JAX_LOG_COMPILES": "1"})
    assert r.returncode == 2, r.stderr[-1500:]
    assert field in r.stderr, r.stderr
    assert any(w in r.stderr for w in ("allowed", "not in the model", "does not exist"))
    assert not (tmp_path / "run").exists(), "nothing is written for a bad config"
    assert "Compiling jit(chunk)" not in r.stderr, "no compile happened"


def test_not_mjcf_and_resume_without_checkpoint(tmp_path):
    bad = tmp_path / "arm.xml"
    bad.write_text("<robot name='urdf'/>")
    r = _cli("--env.model-path", str(bad), "--run-dir", str(tmp_path / "r1"))
    assert r.returncode == 2 and "env.model_path" in r.stderr and "MJCF" in r.stderr
    empty = tmp_path / "empty"
    empty.mkdir()
    r = _cli("--resume", str(empty))
    assert r.returncode == 2 and "resume" in r.stderr
    config_lib.save(TINY, empty / "config.json")
    r = _cli("--resume", str(empty))
    assert r.returncode == 2 and "no complete checkpoint" in r.stderr


def _run(cfg, run_dir, **kw):
    return runner.run(cfg, run_dir, progress=False, tensorboard=False, **kw)


@pytest.fixture(scope="module")
def straight(tmp_path_factory):
    d = tmp_path_factory.mktemp("straight")
    _run(TINY, d)
    return d


def _final_state(run_dir, cfg=TINY):
    env = make_env(cfg.env)
    abstract = jax.eval_shape(lambda: init_state(cfg, env, jax.random.PRNGKey(cfg.seed)))
    return checkpoint.restore_state(run_dir, abstract)


def test_exact_resume_bit_for_bit(straight, tmp_path):
    d = tmp_path / "resumed"
    _run(TINY, d, max_chunks=1)
    assert checkpoint.latest_step(d) == 1
    _run(None, d, resume=True)
    (a, meta_a), (b, meta_b) = _final_state(straight), _final_state(d)
    assert meta_a["step"] == meta_b["step"] == 4
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    # the metrics log of the resumed run is the straight run's, line for line
    assert (d / "metrics.jsonl").read_text() == (straight / "metrics.jsonl").read_text()


def test_same_seed_same_metrics(straight, tmp_path):
    d = tmp_path / "again"
    _run(TINY, d)
    assert (d / "metrics.jsonl").read_bytes() == (straight / "metrics.jsonl").read_bytes()
    rows = [json.loads(x) for x in (d / "metrics.jsonl").read_text().splitlines()]
    assert [r["chunk"] for r in rows] == [1, 2, 3, 4]


def test_incompatible_checkpoint_refused(straight, tmp_path):
    import shutil

    d = tmp_path / "copy"
    shutil.copytree(straight, d)
    other = dataclasses.replace(TINY, agent=dataclasses.replace(TINY.agent, hidden=32))
    config_lib.save(other, d / "config.json")
    with pytest.raises(ConfigError, match="config"):
        rundir.prepare(None, d, resume=True)
    r = _cli("--resume", str(d))
    assert r.returncode == 2 and "resume" in r.stderr


def test_existing_run_dir_refused(straight):
    with pytest.raises(ConfigError, match="already holds a run"):
        rundir.prepare(TINY, straight, resume=False)


def test_divergence_counted_and_kept_out_of_replay():
    env = make_env(TINY.env)
    state = init_state(TINY, env, jax.random.PRNGKey(0))
    qvel = state.env_state.data.qvel.at[0, 1].set(jnp.inf)
    state = state.replace(env_state=state.env_state.replace(
        data=state.env_state.data.replace(qvel=qvel)))
    step = jax.jit(lambda s: iteration(TINY, env, s))
    t_before = np.asarray(state.env_state.t)
    s1, m = step(state)
    assert int(s1.diverged_resets) == 1 and float(m["diverged"]) == 1.0
    assert int(s1.buffer.size) == 1  # only the healthy environment's transition
    for leaf in jax.tree.leaves(s1.buffer):
        assert np.all(np.isfinite(np.asarray(leaf)))
    assert int(s1.env_state.t[0]) == 0 and int(s1.env_state.t[1]) == t_before[1] + 1
    assert np.all(np.isfinite(np.asarray(s1.env_state.data.qvel)))


def test_sigterm_checkpoints_and_exits_0(tmp_path):
    d = tmp_path / "term"
    cfg = dataclasses.replace(TINY, total_env_steps=2 * 10 * 1000, checkpoint_every=1000)
    d.mkdir()
    argv = [*tiny_flags(cfg), "--run-dir", str(d / "run")]
    metrics = d / "run" / "metrics.jsonl"
    # The bar on (stderr, merged into stdout in the order written), as a terminal shows it;
    # to a file, not a pipe: a pipe nobody reads while the test waits can fill and stall the
    # child.
    with open(d / "out.txt", "w") as log, bounds.started(
            [sys.executable, "-m", "bgcb_jax.train", *argv], stdout=log,
            stderr=subprocess.STDOUT,
            env={k: v for k, v in os.environ.items() if k != "TQDM_DISABLE"}) as p:
        two_chunks = bounds.wait_for(
            lambda: metrics.exists() and metrics.read_text().count("\n") >= 2, 240, child=p)
        assert two_chunks, (p.poll(), (d / "out.txt").read_text()[-2000:])
        p.send_signal(signal.SIGTERM)
        assert bounds.wait_for(lambda: p.poll() is not None, 120), "no exit after SIGTERM"
    out = (d / "out.txt").read_text()
    assert p.returncode == 0, out[-2000:]
    step = checkpoint.latest_step(d / "run")
    lines = metrics.read_text().count("\n")
    assert step is not None and step == lines, (step, lines)
    assert step < 1000
    shown = [x for x in out.splitlines() if x.strip()]  # splitlines: the bar's \r too
    assert shown[-1] == f"stopped by signal; checkpoint at chunk {step} is complete", shown[-3:]
    assert "step/s" in shown[-2]  # the closed bar, above the message
    assert [x[:30] for x in shown if x.startswith("compil")] == [
        "compiling the training program", "compiled the training program "]


@pytest.mark.slow
def test_kill_9_during_save_then_resume(tmp_path):
    """SIGKILL while a checkpoint is being written; --resume continues from the newest
    complete step, the half-written one is never listed and its temporary folder is removed.
    A 2·10^6-transition buffer (≈ 260 MB) widens the save window. Run: pytest -m slow."""
    run = tmp_path / "run"
    argv = ["--num-envs", "2", "--learning-starts", "16", "--total-env-steps", "200",
            "--iters-per-chunk", "10", "--eval-pairs", "0", "--checkpoint-every", "1",
            "--agent.hidden", "16", "--agent.batch-size", "8", "--agent.buffer-size",
            "2000000", "--run-dir", str(run)]
    env = {**os.environ, "TQDM_DISABLE": "1"}
    ckpts = run / "checkpoints"

    def saving():  # a temporary folder of a step not yet committed, after one complete step
        if not ckpts.is_dir():
            return False
        names = [x.name for x in ckpts.iterdir()]
        return any("tmp" in n for n in names) and any(n.isdigit() for n in names)

    with bounds.started([sys.executable, "-m", "bgcb_jax.train", *argv], env=env,
                        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL) as p:
        assert bounds.wait_for(saving, 600, child=p), "never saw a save in progress"
        p.kill()
        assert bounds.wait_for(lambda: p.poll() is not None, 60), "no exit after SIGKILL"
    complete = checkpoint.latest_step(run)
    assert complete is not None
    r = _cli("--resume", str(run), seconds=900)
    assert r.returncode == 0, r.stderr[-2000:]
    assert not any("tmp" in x.name for x in ckpts.iterdir()), "leftover temporary folders"
    assert checkpoint.latest_step(run) == 10  # 200 steps / (2 envs · 10 iterations)
    rows = [json.loads(x) for x in (run / "metrics.jsonl").read_text().splitlines()]
    assert [r["chunk"] for r in rows] == list(range(1, 11))


def test_a_checkpoint_from_before_a_new_config_field_is_still_compatible():
    saved = json.loads(json.dumps(config_lib.to_dict(TINY)))
    del saved["keep_checkpoints"]  # a run written before the field existed
    meta = {"version": checkpoint.package_version(), "config": saved}
    checkpoint.check_compatible(meta, TINY, "resume")
    for changed in ({**saved, "num_envs": 3}, {**saved, "no_such_field": 1}):
        with pytest.raises(ConfigError, match="config differs"):
            checkpoint.check_compatible({**meta, "config": changed}, TINY, "resume")
