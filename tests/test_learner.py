"""The learner on the real arm: scan = Python loop, vmap = single run, checkpoints, eval."""

import dataclasses
import sys

import bounds
import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from bgcb_jax.agent.hparams import HParams
from bgcb_jax.config import AgentConfig, TrainConfig
from bgcb_jax.env import make_env
from bgcb_jax.training import checkpoint, policy_file
from bgcb_jax.training.learner import init_state, iteration, make_chunk, make_train

TINY = TrainConfig(
    num_envs=2,
    updates_per_iter=2,
    learning_starts=30,
    total_env_steps=2 * 40,
    iters_per_chunk=20,
    eval_pairs=0,
    agent=AgentConfig(hidden=16, batch_size=8, buffer_size=512, recent_size=256),
)


def _leaves_equal(a, b, exact=True):
    """Equal trees (structure, shapes, dtypes), value for value or to float rounding."""
    chex.assert_trees_all_equal_shapes_and_dtypes(a, b)
    if exact:
        chex.assert_trees_all_equal(a, b)
    else:
        chex.assert_trees_all_close(a, b, rtol=2e-4, atol=2e-5)


@pytest.fixture(scope="module")
def env():
    return make_env(TINY.env)


@pytest.fixture(scope="module")
def trained(env):
    state, metrics = jax.jit(make_train(TINY, env))(jax.random.PRNGKey(0))
    return state, metrics


def test_train_runs_and_updates(trained):
    state, metrics = trained
    assert int(state.iteration) == 40
    # learning starts after 30 transitions = 15 iterations; 2 updates per iteration after that
    assert int(state.agent.num_updates) == 2 * (40 - 14)
    assert metrics["critic_loss"].shape == (2,)
    for k, v in metrics.items():
        assert np.all(np.isfinite(np.asarray(v))), k
    assert int(state.buffer.size) == 80


def test_scan_equals_python_loop(env, trained):
    state_scan, _ = trained
    step = jax.jit(lambda s: iteration(TINY, env, s)[0])
    state = init_state(TINY, env, jax.random.PRNGKey(0))
    for _ in range(40):
        state = step(state)
    # Same program order; XLA may fuse the scanned body differently, so floats agree to
    # rounding while keys, counters and the random warm-up actions agree exactly.
    _leaves_equal(state, state_scan, exact=False)
    np.testing.assert_array_equal(np.asarray(state.key), np.asarray(state_scan.key))
    np.testing.assert_array_equal(np.asarray(state.buffer.action[:30]),
                                  np.asarray(state_scan.buffer.action[:30]))
    assert int(state.agent.num_updates) == int(state_scan.agent.num_updates)


def test_vmap_over_seeds_and_hparams(env, trained):
    state_one, _ = trained
    hp = HParams.from_config(TINY.agent)
    hp2 = jax.tree.map(lambda x: jnp.stack([x, x]), hp)
    hp2 = hp2.replace(lr_actor=jnp.array([TINY.agent.lr_actor, 1e-3]))
    keys = jnp.stack([jax.random.PRNGKey(0), jax.random.PRNGKey(1)])
    states, metrics = jax.jit(jax.vmap(make_train(TINY, env)))(keys, hp2)
    first = jax.tree.map(lambda x: x[0], states)
    _leaves_equal(first, state_one, exact=False)
    # the second agent really is another agent (other seed, other learning rate)
    assert not np.allclose(np.asarray(states.buffer.obs[0]), np.asarray(states.buffer.obs[1]))
    assert metrics["critic_loss"].shape == (2, 2)


def _scoring(cfg: TrainConfig, how: str, **changes) -> TrainConfig:
    return dataclasses.replace(cfg, agent=dataclasses.replace(cfg.agent, daer_scoring=how),
                               **changes)


@pytest.mark.parametrize("how", ["update", "iteration"])
def test_traced_use_daer_off_is_uniform_replay(env, how):
    """An agent whose HParams turn DAER off (a sweep's ``use_daer=0``) trains as a run whose
    config has it off: the same state from the same seed, under either daer_scoring."""
    cfg = _scoring(TINY, how)
    off = dataclasses.replace(cfg, agent=dataclasses.replace(cfg.agent, use_daer=False))
    state_off, _ = jax.jit(make_train(off, env))(jax.random.PRNGKey(0))
    hp = HParams.from_config(cfg.agent).replace(use_daer=jnp.float32(0.0))
    state_traced, _ = jax.jit(make_train(cfg, env))(jax.random.PRNGKey(0), hp)
    _leaves_equal(state_traced.agent, state_off.agent, exact=False)


def test_daer_scored_once_an_iteration_is_the_same_at_one_update(env):
    """At n_g = 1, B_o scored once an iteration is B_o scored before the update: the same
    training, bit for bit."""
    one = dataclasses.replace(TINY, updates_per_iter=1)
    per_update, _ = jax.jit(make_train(one, env))(jax.random.PRNGKey(0))
    per_iter, _ = jax.jit(make_train(_scoring(one, "iteration"), env))(jax.random.PRNGKey(0))
    assert int(per_iter.agent.num_updates) == 40 - 14
    _leaves_equal(per_iter, per_update, exact=True)


def _top_k_sites(jaxpr, in_scan: bool = False) -> list[bool]:
    """For each ``top_k`` (B_o's ranking) in ``jaxpr`` and the programs inside it: whether it
    lies inside a ``scan``, the loop over an iteration's n_g updates."""
    sites = []
    for eqn in jaxpr.eqns:
        if eqn.primitive.name == "top_k":
            sites.append(in_scan)
        inner = in_scan or eqn.primitive.name == "scan"
        for v in eqn.params.values():
            for sub in v if isinstance(v, (tuple, list)) else (v,):
                sub = getattr(sub, "jaxpr", sub)
                if hasattr(sub, "eqns"):
                    sites += _top_k_sites(sub, inner)
    return sites


@pytest.mark.parametrize("how,sites", [("update", [True]), ("iteration", [False])])
def test_daer_scoring_once_an_iteration_lifts_the_ranking_out_of_the_updates(env, trained,
                                                                              how, sites):
    """"update" ranks B_o inside the loop over the n_g updates, once per update; "iteration"
    ranks it once, before that loop; and the n_g updates of that program train."""
    from bgcb_jax.training import learner

    cfg = _scoring(TINY, how)
    state, _ = trained
    jaxpr = jax.make_jaxpr(
        lambda s: learner._updates(cfg, s, s.buffer, jax.random.PRNGKey(1)))(state)
    assert _top_k_sites(jaxpr.jaxpr) == sites
    agent, m = jax.jit(lambda s: learner._updates(cfg, s, s.buffer, jax.random.PRNGKey(1)))(state)
    assert int(agent.num_updates) == int(state.agent.num_updates) + cfg.updates_per_iter
    assert all(np.isfinite(np.asarray(v)).all() for v in m.values())


def test_hparams_rho_init_reaches_the_state(env):
    hp = HParams.from_config(TINY.agent, TINY.env).replace(rho_init=jnp.float32(1.0))
    state = init_state(TINY, env, jax.random.PRNGKey(0), hp)
    assert float(state.agent.rho) == 1.0  # the fixed target entropy −|A| from the start
    base = init_state(TINY, env, jax.random.PRNGKey(0))
    assert float(base.agent.rho) == pytest.approx(TINY.agent.rho_init)


def test_daer_scored_once_an_iteration_under_a_sweeps_vmap(env, trained):
    """Under a sweep's vmap the scoring's cond on ``use_daer`` runs both ways: an agent with DAER
    and one without, batched, update as each does alone."""
    from bgcb_jax.training import learner

    cfg = _scoring(TINY, "iteration")
    state, _ = trained

    def updates(s):
        return learner._updates(cfg, s, s.buffer, jax.random.PRNGKey(1))[0]

    flags = (1.0, 0.0)
    alone = [jax.jit(updates)(state.replace(hparams=state.hparams.replace(
        use_daer=jnp.float32(f)))) for f in flags]
    batch = jax.tree.map(lambda x: jnp.stack([x, x]), state)
    batch = batch.replace(hparams=batch.hparams.replace(use_daer=jnp.array(flags, jnp.float32)))
    together = jax.jit(jax.vmap(updates))(batch)
    for i, one in enumerate(alone):
        _leaves_equal(jax.tree.map(lambda x, i=i: x[i], together), one, exact=False)
    diffs = [float(np.max(np.abs(np.asarray(a) - np.asarray(b)))) for a, b in
             zip(jax.tree.leaves(alone[0].critic_params),
                 jax.tree.leaves(alone[1].critic_params), strict=True)]
    assert max(diffs) > 0  # DAER's minibatches are not the uniform ones


def test_checkpoint_roundtrip_bit_for_bit(env, trained, tmp_path):
    state, _ = trained
    mngr = checkpoint.manager(tmp_path)
    checkpoint.save(mngr, 2, state, TINY)
    mngr.close()
    abstract = jax.eval_shape(lambda: init_state(TINY, env, jax.random.PRNGKey(0)))
    restored, meta = checkpoint.restore_state(tmp_path, abstract)
    _leaves_equal(restored, state, exact=True)
    assert jax.tree.structure(restored) == jax.tree.structure(state)
    assert meta["step"] == 2 and meta["env_steps"] == 80
    params, meta2 = policy_file.restore_policy(tmp_path / "checkpoints" / "2")
    _leaves_equal(params, state.agent.actor_params, exact=True)


def test_eval_from_checkpoint_in_fresh_process(env, trained, tmp_path):
    state, _ = trained
    run = tmp_path / "run"
    run.mkdir()
    mngr = checkpoint.manager(run)
    checkpoint.save(mngr, 2, state, TINY)
    mngr.close()
    before = sorted(p.relative_to(run) for p in run.rglob("*"))
    out = tmp_path / "eval"
    r = bounds.run([sys.executable, "-m", "bgcb_jax.eval", str(run), "--pairs", "4",
                    "--out", str(out)], 600)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "pairs_4" in r.stdout and "final error" in r.stdout
    assert (out / "results.json").is_file() and (out / "trajectories.png").is_file()
    assert sorted(p.relative_to(run) for p in run.rglob("*")) == before  # read-only


def test_chunk_metrics_has_eval(env):
    cfg = dataclasses.replace(TINY, eval_pairs=3, iters_per_chunk=2)
    chunk = make_chunk(cfg, env)
    shapes = jax.eval_shape(chunk, jax.eval_shape(lambda: init_state(cfg, env,
                                                                     jax.random.PRNGKey(0))))
    assert {"eval_error_mm", "eval_success_rate", "rho_state"} <= set(shapes[1])


def test_a_chunk_traces_once_over_its_chunks_and_new_hparams(env, trained):
    """The whole chunk (iterations and updates) compiles once: chunk after chunk, and for new
    values of the traced hyperparameters, nothing is traced again."""
    state, _ = trained
    chunk = jax.jit(chex.assert_max_traces(make_chunk(TINY, env, with_eval=False), n=1))
    state, _ = chunk(state)
    state, _ = chunk(state)
    state = state.replace(hparams=state.hparams.replace(lr_actor=jnp.float32(1e-3),
                                                        use_daer=jnp.float32(0.0)))
    state, m = chunk(state)
    assert np.isfinite(np.asarray(m["critic_loss"])).all()
