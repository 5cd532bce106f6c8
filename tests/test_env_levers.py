"""The environment-side precision levers (each off by default) on the real arm: failure-weighted
training pairs (env.failure_sampling) and a control interval of k physics steps
(env.action_repeat)."""

import dataclasses

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from test_levers import CFG as LEVERS_CFG
from tiny import mjx_rollout

from bgcb_jax import config as config_lib
from bgcb_jax.agent.losses import deterministic_action
from bgcb_jax.agent.networks import init_actor
from bgcb_jax.config import AgentConfig, ConfigError, EnvConfig, TrainConfig
from bgcb_jax.env import make_env, observe, reset, reset_to, step
from bgcb_jax.training import curriculum
from bgcb_jax.training.evaluation import evaluate
from bgcb_jax.training.learner import budget_updates, init_state, iteration
from experiments.studies import sweep

KNOWN = np.array([[[0.15, 0.45], [0.20, 0.50]],
                  [[0.22, 0.40], [0.12, 0.47]],
                  [[0.18, 0.52], [0.17, 0.39]],
                  [[0.10, 0.46], [0.24, 0.44]]], np.float32)  # (start, target) pairs


def _with(env, **kw):
    """The same loaded arm with other task fields (no reload)."""
    return dataclasses.replace(env, cfg=dataclasses.replace(env.cfg, **kw))


def _known_memory(capacity: int = 16) -> curriculum.FailureMemory:
    mem = curriculum.init(capacity)
    return curriculum.record(mem, jnp.asarray(KNOWN[:, 0]), jnp.asarray(KNOWN[:, 1]),
                             jnp.ones(len(KNOWN), bool))


def _is_known(start, target) -> bool:
    return any(np.array_equal(start, s) and np.array_equal(target, t) for s, t in KNOWN)


# ------------------------------------------------------------------- configuration


def test_config_checks_and_env_step_accounting():
    base = config_lib.preset("cpu")
    for env_kw, field in [({"action_repeat": 3}, "env.action_repeat"),
                          ({"action_repeat": 0}, "env.action_repeat"),
                          ({"failure_sampling": 1.5}, "env.failure_sampling"),
                          ({"failure_sampling": -0.1}, "env.failure_sampling"),
                          ({"failure_memory": 0}, "env.failure_memory")]:
        bad = dataclasses.replace(base, env=dataclasses.replace(base.env, **env_kw))
        with pytest.raises(ConfigError, match=field):
            config_lib.validate(bad)
    # total_env_steps counts 1 ms physics steps: k = 2 halves the iterations and the updates
    cfg = TrainConfig(num_envs=4, learning_starts=0, total_env_steps=800,
                      env=EnvConfig(action_repeat=2))
    assert cfg.env_steps_per_iter == 8 and cfg.num_iterations == 100
    assert budget_updates(cfg) == 100 == budget_updates(dataclasses.replace(
        cfg, env=EnvConfig(), total_env_steps=400))
    config_lib.validate(cfg)
    assert config_lib.from_dict(config_lib.to_dict(cfg)).env.action_repeat == 2
    # both levers are off in every preset; failure_sampling is a sweepable HParams field
    for name in config_lib.PRESETS:
        e = config_lib.preset(name).env
        assert (e.action_repeat, e.failure_sampling) == (1, 0.0)
    assert sweep.variant_config(base, {"failure_sampling": 0.5}).env.failure_sampling == 0.5


# ------------------------------------------------------------------- failure memory


def test_failure_memory_ring_keeps_failures_in_order():
    mem = curriculum.init(3)
    pts = jnp.arange(8, dtype=jnp.float32).reshape(4, 2)
    mem = curriculum.record(mem, pts, pts + 100, jnp.array([True, False, True, False]))
    assert int(mem.count) == 2 and int(mem.size) == 2
    np.testing.assert_array_equal(mem.start[:2], pts[jnp.array([0, 2])])
    mem = curriculum.record(mem, pts + 10, pts + 110, jnp.array([False, True, True, True]))
    assert int(mem.count) == 5 and int(mem.size) == 3  # slots 2, 0, 1: the oldest replaced
    np.testing.assert_array_equal(mem.start, (pts + 10)[jnp.array([2, 3, 1])])
    np.testing.assert_array_equal(mem.target, (pts + 110)[jnp.array([2, 3, 1])])
    # more failures at once than it holds: the last `capacity` of them, each once
    mem = curriculum.record(curriculum.init(2), pts, pts, jnp.ones(4, bool))
    np.testing.assert_array_equal(mem.start, pts[jnp.array([2, 3])])
    mem = curriculum.record(mem, pts, pts, jnp.zeros(4, bool))
    assert int(mem.count) == 4


def test_failure_sampling_in_the_learner():
    """One learner iteration in which environments 0 and 1 end a failed episode of a known
    pair, environment 2 a successful one (start = target) and environment 3 goes on; the
    program is test_levers' (the persistent compile cache serves both)."""
    cfg = dataclasses.replace(LEVERS_CFG, learning_starts=0)
    env = make_env(cfg.env)
    state = init_state(cfg, env, jax.random.PRNGKey(0))
    step_fn = jax.jit(lambda s: iteration(cfg, env, s)[0])
    pairs = jnp.asarray(np.stack([KNOWN[0], KNOWN[1], [KNOWN[2, 0], KNOWN[2, 0]]]))
    keys = state.env_state.key[:3]
    ending = jax.vmap(lambda p, k: reset_to(env, p[0], p[1], k))(pairs, keys)
    ending = ending.replace(t=jnp.full(3, env.cfg.episode_steps - 1, jnp.int32))
    state = state.replace(env_state=jax.tree.map(lambda a, b: a.at[:3].set(b),
                                                 state.env_state, ending))
    cap = env.cfg.failure_memory
    other = curriculum.record(curriculum.init(cap), jnp.asarray(KNOWN[2:, 0]),
                              jnp.asarray(KNOWN[2:, 1]), jnp.ones(2, bool))

    def run(p, mem):
        hp = state.hparams.replace(failure_sampling=jnp.float32(p))
        return step_fn(state.replace(hparams=hp, failures=mem))

    uniform, remembered, drawn = run(0.0, curriculum.init(cap)), run(0.0, other), run(1.0, other)
    # only the two failures are remembered, in order, after what was there
    assert int(uniform.failures.count) == 2
    np.testing.assert_array_equal(uniform.failures.start[:2], KNOWN[:2, 0])
    np.testing.assert_array_equal(uniform.failures.target[:2], KNOWN[:2, 1])
    assert int(remembered.failures.count) == 4
    np.testing.assert_array_equal(remembered.failures.start[:4], KNOWN[[2, 3, 0, 1], 0])
    # p = 0: the uniform resets of the environment (its own key), whatever the memory holds
    es = uniform.env_state
    np.testing.assert_array_equal(es.t, [0, 0, 0, int(state.env_state.t[3]) + 1])
    for i in range(3):
        fresh = reset(env, state.env_state.key[i])
        np.testing.assert_allclose(es.start[i], fresh.start, rtol=1e-6)  # jit against eager
        np.testing.assert_allclose(es.target[i], fresh.target, rtol=1e-6)
    chex.assert_trees_all_equal((es, uniform.buffer), (remembered.env_state, remembered.buffer))
    # p = 1: each reset is to a remembered (here: known) pair, the others go on unchanged
    d = drawn.env_state
    for i in range(3):
        assert _is_known(np.asarray(d.start[i]), np.asarray(d.target[i]))
        assert not _is_known(np.asarray(es.start[i]), np.asarray(es.target[i]))
        np.testing.assert_array_equal(d.key[i], es.key[i])
    chex.assert_trees_all_equal(jax.tree.map(lambda x: x[3], d), jax.tree.map(lambda x: x[3], es))


# ------------------------------------------------------------------- action repeat


def test_action_repeat_holds_the_command(env):
    """k = 2 over one 50 ms episode of the deterministic policy: each environment step equals
    two 1 ms steps (test_gym_env's rollout program) under the same command, rewards summed;
    evaluation, stepped 1 ms at a time so every millisecond is recorded, scores the same
    episode; the Gymnasium env holds the command too."""
    env2 = _with(env, action_repeat=2, episode_steps=50)
    start, target = (0.10, 0.50), (0.25, 0.40)
    params = init_actor(jax.random.PRNGKey(4), env.obs_dim, env.action_dim, 16)

    @jax.jit
    def decide_and_step(p):
        s0 = reset_to(env2, jnp.float32(start), jnp.float32(target), jax.random.PRNGKey(0))

        def body(s, _):
            a = deterministic_action(p, observe(env2, s.data, s.target))
            s, tr = step(env2, s, a)
            return s, (a, tr.next_obs, tr.reward, tr.final_distance, tr.done, s.t)

        return jax.lax.scan(body, s0, None, 25)[1]

    acts, next_obs, rew, dist, done, t = map(np.asarray, decide_and_step(params))
    np.testing.assert_array_equal(t[:-1], np.arange(2, 50, 2))
    assert done[-1] and not done[:-1].any()  # the episode still lasts 50 physics steps
    _, obs_ms, rew_ms, _ = mjx_rollout(env, start, target, np.repeat(acts, 2, axis=0))
    np.testing.assert_allclose(next_obs, obs_ms[1::2], rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(rew, rew_ms[0::2] + rew_ms[1::2], rtol=1e-4, atol=1e-5)

    res = jax.jit(lambda p: evaluate(env2, p, jnp.float32([start]), jnp.float32([target]),
                                     record_states=True))(params)
    assert res.qpos.shape[:2] == (50, 1) and res.act.shape[:2] == (50, 1)
    np.testing.assert_allclose(res.final_error[0], dist[-1], rtol=1e-4, atol=1e-6)
    np.testing.assert_allclose(res.ep_return[0], rew.sum(), rtol=1e-4)

    gymnasium = pytest.importorskip("gymnasium")  # noqa: F841
    from bgcb_jax.env.gym import ArmReachEnv

    opts = {"start": start, "target": target}
    g1, g2 = ArmReachEnv(env.cfg), ArmReachEnv(env2.cfg)
    g1.reset(seed=0, options=opts)
    g2.reset(seed=0, options=opts)
    r1 = g1.step(acts[0])[1] + g1.step(acts[0])[1]
    o2, r2, _, trunc, _ = g2.step(acts[0])
    np.testing.assert_array_equal(o2, g1._observe())
    assert r2 == pytest.approx(r1, rel=1e-12) and g2.t == 2 and not trunc


# ------------------------------------------------------------------- the learner


CFG = TrainConfig(num_envs=4, updates_per_iter=1, learning_starts=24, total_env_steps=4 * 2 * 12,
                  iters_per_chunk=12, eval_pairs=0,
                  env=EnvConfig(episode_steps=10, action_repeat=2),
                  agent=AgentConfig(hidden=16, batch_size=8, buffer_size=256, recent_size=128))
ITERS = 12


@pytest.mark.slow
def test_learner_with_both_levers_in_one_vmapped_sweep():
    """Three agents in one vmapped program, k = 2, 5 decisions an episode: failure_sampling
    0 with an empty memory, 0 with a memory of known pairs, 1 with that memory (the sweep
    command's variants). At 0 the memory changes nothing; at 1 every reset draws a remembered
    pair; the memory holds exactly the failed episodes' pairs; the updates stay finite."""
    env = make_env(CFG.env)
    variants = sweep.build_variants((), ("off:failure_sampling=0", "off_mem:failure_sampling=0",
                                         "on:failure_sampling=1"))
    hps = sweep.batched_hparams(CFG, variants, n_seeds=1)
    keys = jnp.stack([jax.random.PRNGKey(0)] * 3)
    states = jax.vmap(lambda k, h: init_state(CFG, env, k, h))(keys, hps)
    np.testing.assert_array_equal(states.env_state.t[0], [0, 2, 4, 6])  # multiples of k
    mems = [curriculum.init(CFG.env.failure_memory), _known_memory(CFG.env.failure_memory),
            _known_memory(CFG.env.failure_memory)]
    states = states.replace(failures=jax.tree.map(lambda *x: jnp.stack(x), *mems))
    env0 = jax.tree.map(lambda x: x[0], states.env_state)

    def run(state):
        def body(s, _):
            s, m = iteration(CFG, env, s)
            e = s.env_state
            return s, (e.start, e.target, e.t, m, s.failures)
        return jax.lax.scan(body, state, None, ITERS)

    final, (start, target, t, m, mem) = jax.jit(jax.vmap(run))(states)
    start, target, t = np.asarray(start), np.asarray(target), np.asarray(t)
    m = jax.tree.map(np.asarray, m)
    assert all(np.all(np.isfinite(v)) for v in m.values())
    assert m["learning"].sum() > 0 and np.all(np.asarray(final.agent.num_updates) > 0)
    assert m["diverged"].sum() == 0
    reset = t == 0  # [agent, iteration, env]
    assert reset[0].sum() >= 8

    # p = 0: the memory's content changes nothing
    for a, b in [(start[0], start[1]), (target[0], target[1]), (t[0], t[1])]:
        np.testing.assert_array_equal(a, b)
    for k in m:
        np.testing.assert_array_equal(m[k][0], m[k][1])

    # the memory: each ended episode with its final error above the threshold, in order
    ended = []
    prev_s, prev_t = np.asarray(env0.start), np.asarray(env0.target)
    for i in range(ITERS):
        ended += [(prev_s[j], prev_t[j]) for j in range(CFG.num_envs) if reset[0, i, j]]
        prev_s, prev_t = start[0, i], target[0, i]
    fails = int(m["episodes"][0].sum() - m["success_sum"][0].sum())
    assert m["success_sum"][0].sum() == 0 and int(final.failures.count[0]) == fails
    assert len(ended) == fails
    np.testing.assert_array_equal(final.failures.start[0, :fails], [s for s, _ in ended])
    np.testing.assert_array_equal(final.failures.target[0, :fails], [g for _, g in ended])
    n = len(KNOWN)
    np.testing.assert_array_equal(final.failures.start[1, :n], KNOWN[:, 0])
    np.testing.assert_array_equal(final.failures.start[1, n:n + fails], [s for s, _ in ended])

    # p = 1: every reset is to a pair the memory held then; some are the known pairs
    mem_s, mem_t, size = np.asarray(mem.start[2]), np.asarray(mem.target[2]), np.asarray(
        np.minimum(mem.count[2], CFG.env.failure_memory))
    known = 0
    for i, j in zip(*np.nonzero(reset[2]), strict=True):
        s, g = start[2, i, j], target[2, i, j]
        held = [(mem_s[i, r], mem_t[i, r]) for r in range(size[i])]
        assert any(np.array_equal(s, a) and np.array_equal(g, b) for a, b in held)
        known += _is_known(s, g)
        assert not np.array_equal(s, start[0, i, j])  # not the uniform draw
    assert known >= 1
