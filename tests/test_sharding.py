"""Data parallelism: a 2-device mesh computes what one device computes.

The main pytest process has already started JAX with one CPU device, so the 2-device half runs
in a subprocess started with ``--xla_force_host_platform_device_count=2`` (this file, run as a
script); it writes its results as ``.npz`` files that the tests here compare with one-device
results computed in this process. The environment (and so the persistent compilation cache of
``conftest.py``) is passed through.
"""

import contextlib
import dataclasses
import io
import json
import os
import sys
import warnings
from pathlib import Path

import bounds
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from tiny import TINY

from bgcb_jax.agent import replay
from bgcb_jax.agent import update as agent_lib
from bgcb_jax.agent.hparams import HParams
from bgcb_jax.config import AgentConfig, ConfigError
from bgcb_jax.env import make_env
from bgcb_jax.training import checkpoint, policy_file, rundir, runner
from bgcb_jax.training import sharding as sh
from bgcb_jax.training.learner import init_state, make_chunk

AGENT = AgentConfig(hidden=16, batch_size=16)
ITERATION = dataclasses.replace(TINY, updates_per_iter=2, agent=dataclasses.replace(
    TINY.agent, daer_scoring="iteration"))
"""TINY with two updates an iteration and DAER's B_o scored once an iteration."""
OBS_DIM, ACT_DIM = 11, 9


def _fixed_update():
    """(jit-able update, agent state, batch of 16, key): the same on any device count."""
    k = jax.random.split(jax.random.PRNGKey(0), 6)
    b = AGENT.batch_size
    state = agent_lib.init_agent(k[0], AGENT, OBS_DIM, ACT_DIM)
    batch = replay.Transition(
        obs=jax.random.normal(k[1], (b, OBS_DIM)),
        action=jax.random.uniform(k[2], (b, ACT_DIM), minval=-1.0, maxval=1.0),
        reward=jax.random.normal(k[3], (b,)),
        next_obs=jax.random.normal(k[4], (b, OBS_DIM)),
        terminal=jnp.zeros((b,), bool),
    )
    hp = HParams.from_config(AGENT)
    return (lambda s, bt, key: agent_lib.update(s, bt, key, hp, AGENT)), state, batch, k[5]


def _save_leaves(path, tree):
    np.savez(path, *[np.asarray(x) for x in jax.tree.leaves(tree)])


def _load_leaves(path):
    with np.load(path) as f:
        return [f[f"arr_{i}"] for i in range(len(f.files))]


def _run_quiet(cfg, run_dir, **kw):
    """runner.run without progress bar or TensorBoard; returns the warnings it raised."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        runner.run(cfg, run_dir, progress=False, tensorboard=False, **kw)
    return [str(w.message) for w in caught]


# ------------------------------------------------------------------ the 2-device subprocess


def _child(out: Path) -> None:
    assert jax.device_count() == 2, jax.devices()
    mesh = sh.make_mesh()
    rep, split = sh.replicated(mesh), sh.split(mesh)
    report: dict = {}

    # 1. one agent update, the global batch of 16 split 8 + 8 over the devices
    update, state, batch, key = _fixed_update()
    f = jax.jit(update, in_shardings=(rep, split, rep), out_shardings=rep)
    hlo = f.lower(state, batch, key).compile().as_text()
    report["update_all_reduces"] = hlo.count(" all-reduce(") + hlo.count(" all-reduce-start(")
    report["update_all_gathers"] = hlo.count(" all-gather(") + hlo.count(" all-gather-start(")
    placed = jax.device_put(batch, split)
    report["batch_shard_rows"] = [s.data.shape[0] for s in placed.obs.addressable_shards]
    new, metrics = f(jax.device_put(state, rep), placed, key)
    _save_leaves(out / "update.npz", (new, metrics))

    # 2. the runner on 2 devices: one chunk, then a resume for a second one (sharded restore)
    run_dir = out / "run"
    msgs = _run_quiet(TINY, run_dir, max_chunks=1)
    msgs += _run_quiet(None, run_dir, resume=True, max_chunks=1)
    report["warnings"] = msgs
    env = make_env(TINY.env)
    abstract = jax.eval_shape(lambda: init_state(TINY, env, jax.random.PRNGKey(TINY.seed)))
    shardings = sh.state_shardings(abstract, mesh, TINY.num_envs)
    restored, meta = checkpoint.restore_state(run_dir, abstract, shardings=shardings)
    report["step"] = meta["step"]

    def layout(x):
        return {"spec": [None if a is None else str(a) for a in x.sharding.spec],
                "devices": len(x.sharding.device_set),
                "replicated": bool(x.sharding.is_fully_replicated),
                "shard": list(x.addressable_shards[0].data.shape), "shape": list(x.shape)}

    report["layout"] = {
        "env_qpos": layout(restored.env_state.data.qpos),
        "env_t": layout(restored.env_state.t),
        "buffer_obs": layout(restored.buffer.obs),
        "buffer_ptr": layout(restored.buffer.ptr),
        "actor_kernel": layout(jax.tree.leaves(restored.agent.actor_params)[0]),
        "critic_opt": layout(jax.tree.leaves(restored.agent.critic_opt)[-1]),
        "key": layout(restored.key),
    }
    report["all_sharded_as_asked"] = all(
        x.sharding.is_equivalent_to(s, x.ndim)
        for x, s in zip(jax.tree.leaves(restored), jax.tree.leaves(shardings), strict=True))

    # 3. donation: the chunk consumes its input state (no 'donated buffers were not usable')
    chunk = jax.jit(make_chunk(TINY, env, with_eval=False, mesh=mesh),
                    in_shardings=(shardings,), out_shardings=(shardings, rep), donate_argnums=0)
    before = restored
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        after, _ = chunk(before)
        jax.block_until_ready(after)
    report["donation_warnings"] = [str(w.message) for w in caught]
    leaves = [x for x in jax.tree.leaves(before) if x.size > 0]
    report["donated"] = sum(x.is_deleted() for x in leaves)
    report["leaves"] = len(leaves)

    # 4. the runner on a mesh of the first device only (what bench_devices compares against)
    said = io.StringIO()
    with contextlib.redirect_stdout(said):
        _run_quiet(TINY, out / "first_device", devices=jax.devices()[:1], max_chunks=2)
    report["first_device_banner"] = said.getvalue()

    # 5. B_o scored once an iteration, on both devices
    _run_quiet(ITERATION, out / "iteration", max_chunks=2)
    (out / "report.json").write_text(json.dumps(report))


# ---------------------------------------------------------------------------------- tests


@pytest.fixture(scope="module")
def two_devices(tmp_path_factory):
    out = tmp_path_factory.mktemp("two_devices")
    env = {**os.environ, "JAX_PLATFORMS": "cpu", "TQDM_DISABLE": "1",
           "XLA_FLAGS": (os.environ.get("XLA_FLAGS", "")
                         + " --xla_force_host_platform_device_count=2").strip()}
    r = bounds.run([sys.executable, __file__, str(out)], 600, env=env,
                   cwd=Path(__file__).resolve().parents[1])
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-4000:]
    return out, json.loads((out / "report.json").read_text())


@pytest.fixture(scope="module")
def one_device_run(tmp_path_factory):
    """Two chunks of TINY in this (1-device) process; its warnings in warnings.json."""
    d = tmp_path_factory.mktemp("one_device") / "run"
    msgs = _run_quiet(TINY, d, max_chunks=2)
    (d / "warnings.json").write_text(json.dumps(msgs))
    return d


def _assert_same_state(dir_a: Path, dir_b: Path, cfg=TINY):
    """The newest checkpoints of two runs of ``cfg``, restored on one device: floats within
    rounding, keys, counters and flags equal. Returns them."""
    env = make_env(cfg.env)
    abstract = jax.eval_shape(lambda: init_state(cfg, env, jax.random.PRNGKey(cfg.seed)))
    one, _ = checkpoint.restore_state(dir_a, abstract)
    two, _ = checkpoint.restore_state(dir_b, abstract)
    for a, b in zip(jax.tree.leaves(one), jax.tree.leaves(two), strict=True):
        a, b = np.asarray(a), np.asarray(b)
        if np.issubdtype(a.dtype, np.floating):
            np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-5)
        else:  # keys, counters, replay pointer, terminal flags
            np.testing.assert_array_equal(a, b)
    return one, two


def _assert_same_metrics(dir_a: Path, dir_b: Path) -> None:
    rows = [rundir.read_jsonl(p / rundir.METRICS) for p in (dir_a, dir_b)]
    assert [r["chunk"] for r in rows[1]] == [1, 2]
    for r1, r2 in zip(*rows, strict=True):
        for k, v in r1.items():
            assert r2[k] == pytest.approx(v, rel=1e-4, abs=1e-5), k


def test_update_on_two_devices_equals_one(two_devices):
    out, report = two_devices
    assert report["batch_shard_rows"] == [8, 8]
    # gradients (batch means) are all-reduced across the devices; the batch is never gathered
    assert report["update_all_reduces"] > 0 and report["update_all_gathers"] == 0
    update, state, batch, key = _fixed_update()
    one = jax.jit(update)(state, batch, key)
    two = _load_leaves(out / "update.npz")
    ref = jax.tree.leaves(one)
    assert len(ref) == len(two)
    for a, b in zip(ref, two, strict=True):
        np.testing.assert_allclose(np.asarray(a), b, rtol=1e-5, atol=1e-6)


def test_sharded_training_layout_and_equality(two_devices, one_device_run):
    out, report = two_devices
    lay = report["layout"]
    assert report["step"] == 2
    for name in ("env_qpos", "env_t", "buffer_obs"):  # split over the two devices
        assert lay[name]["spec"][:1] == ["data"], (name, lay[name])
        assert lay[name]["devices"] == 2 and not lay[name]["replicated"]
        assert lay[name]["shard"][0] * 2 == lay[name]["shape"][0]
    for name in ("buffer_ptr", "actor_kernel", "critic_opt", "key"):  # replicated
        assert lay[name]["replicated"] and lay[name]["devices"] == 2, (name, lay[name])
    assert report["all_sharded_as_asked"]
    assert not [m for m in report["warnings"] if "donat" in m], report["warnings"]

    # the same two chunks on one device
    d, msgs = one_device_run, (one_device_run / "warnings.json").read_text()
    assert "donat" not in msgs, msgs
    # the 2-device checkpoint restored on one device
    one, two = _assert_same_state(d, out / "run")
    policy, _ = policy_file.restore_policy(out / "run")  # what evaluation reads, idem
    for a, b in zip(jax.tree.leaves(policy), jax.tree.leaves(two.agent.actor_params),
                    strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert int(one.agent.num_updates) > 0
    # the metrics logs agree too (the 2-device run wrote them once, resumed included)
    _assert_same_metrics(d, out / "run")


def test_scoring_once_an_iteration_on_two_devices_equals_one(two_devices, tmp_path):
    """DAER's B_o scored once an iteration (two updates an iteration) computes the same on a
    2-device mesh as on one: state and logs."""
    out, _ = two_devices
    d = tmp_path / "iteration"
    _run_quiet(ITERATION, d, max_chunks=2)
    one, _ = _assert_same_state(d, out / "iteration", ITERATION)
    assert int(one.agent.num_updates) > 0
    _assert_same_metrics(d, out / "iteration")


def test_runner_on_a_chosen_device_subset(two_devices, one_device_run):
    """``devices=`` gives a 1-device mesh inside a 2-device process, with the 1-device result;
    bench_devices reads the runs' logs."""
    from experiments.bench import (
        bench_devices,  # here: the 2-device child runs this file as a script
    )

    out, report = two_devices
    assert " on 1 × cpu " in report["first_device_banner"], report["first_device_banner"]
    d = one_device_run
    one, sub = bench_devices.read_run(d), bench_devices.read_run(out / "first_device")
    assert one["env_steps"] == sub["env_steps"] == [TINY.iters_per_chunk * TINY.num_envs * c
                                                    for c in (1, 2)]
    assert one["updates"] == sub["updates"] > 0
    assert sub["env_steps_per_s"] > 0 and sub["updates_per_s"] > 0
    _assert_same_metrics(d, out / "first_device")
    assert bench_devices.curve_gap([1.0, None, 5.0], [2.0, 3.0, 1.0]) == 4.0


def test_donation_consumes_the_whole_state(two_devices):
    _, report = two_devices
    assert report["donation_warnings"] == []
    assert report["donated"] == report["leaves"]


def test_device_count_check_names_the_field():
    sh.check_devices(TINY, 2)
    sh.check_devices(dataclasses.replace(TINY, num_envs=3), 1)  # one device: anything goes
    with pytest.raises(ConfigError, match=r"num_envs: got 3; allowed: a multiple of the 2"):
        sh.check_devices(dataclasses.replace(TINY, num_envs=3), 2)
    odd = dataclasses.replace(TINY, num_envs=4,
                              agent=dataclasses.replace(TINY.agent, batch_size=6))
    with pytest.raises(ConfigError, match=r"agent.batch_size: got 6; allowed: a multiple of"):
        sh.check_devices(odd, 4)


def test_state_shardings_on_one_device(env):
    mesh = sh.make_mesh()
    abstract = jax.eval_shape(lambda: init_state(TINY, env, jax.random.PRNGKey(0)))
    s = sh.state_shardings(abstract, mesh, TINY.num_envs)
    assert jax.tree.structure(s) == jax.tree.structure(abstract)
    assert s.env_state.t.spec == jax.sharding.PartitionSpec("data")
    assert s.buffer.obs.spec == jax.sharding.PartitionSpec("data")
    assert s.buffer.size.spec == jax.sharding.PartitionSpec()
    assert all(x.spec == jax.sharding.PartitionSpec() for x in jax.tree.leaves(s.agent))


@pytest.mark.parametrize("environ, expected", [
    ({}, None),
    ({"JAX_COORDINATOR_ADDRESS": "10.0.0.1:1234", "JAX_NUM_PROCESSES": "2",
      "JAX_PROCESS_ID": "1"}, "env"),
    ({"JAX_COORDINATOR_ADDRESS": "10.0.0.1:1234"}, None),  # count and id missing
    ({"SLURM_JOB_ID": "7", "SLURM_STEP_NODELIST": "n[1-2]", "SLURM_NTASKS": "2",
      "SLURM_PROCID": "0", "SLURM_LOCALID": "0"}, "slurm"),
    ({"SLURM_JOB_ID": "7", "SLURM_STEP_NODELIST": "n1", "SLURM_NTASKS": "1",
      "SLURM_PROCID": "0", "SLURM_LOCALID": "0"}, None),  # one task: not distributed
    ({"OMPI_MCA_orte_hnp_uri": "1.2.3.4:5", "OMPI_COMM_WORLD_SIZE": "4"}, "ompi"),
    ({"OMPI_MCA_orte_hnp_uri": "1.2.3.4:5", "OMPI_COMM_WORLD_SIZE": "1"}, None),
])
def test_distributed_detection(environ, expected):
    assert sh.distributed_requested(environ) == expected
    if expected is None:
        assert sh.maybe_initialize_distributed(environ) is False  # a no-op


if __name__ == "__main__":
    _child(Path(sys.argv[1]))
