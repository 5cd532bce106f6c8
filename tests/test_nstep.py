"""n-step returns built at write time (``agent.n_step``, design.md §12): against a Python
reference, the one-step path unchanged, and the train step on the real arm."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from bgcb_jax.agent import losses as L
from bgcb_jax.agent import networks as nw
from bgcb_jax.agent import nstep
from bgcb_jax.agent.replay import Transition
from bgcb_jax.config import ConfigError, validate
from bgcb_jax.training.learner import init_state, iteration
from tests.tiny import TINY, random_batch

GAMMA = 0.9


def _reference(obs, rew, nxt, term, valid, done, n):
    """Python n-step transitions of a [T, N] sequence, in the order they close: a list of
    (closing step, env, start step, reward, bootstrap obs, terminal, discount)."""
    steps, n_env = rew.shape
    out = []
    for i in range(n_env):
        t0 = 0
        for t in range(steps + 1):
            closed = t == steps or not valid[t, i] or done[t, i]
            if not closed:
                continue
            last = t if t < steps and valid[t, i] else t - 1  # the segment's last valid step
            for s in range(t0, last + 1):
                m = min(n, last - s + 1)
                if m < n and t == steps:
                    continue  # window still open at the end of the sequence
                ret = sum(GAMMA**k * rew[s + k, i] for k in range(m))
                e = s + m - 1
                close_at = e if m == n else t
                out.append((close_at, i, s, ret, nxt[e, i], term[e, i], GAMMA**m))
            t0 = t + 1
    return sorted(out, key=lambda x: (x[0], x[1], x[2]))


def _sequence():
    """Two environments, 10 steps: env 0 ends an episode at its time limit at step 3 and
    diverges at step 6 (an invalid step, its numbers never used), env 1 reaches a true
    terminal state at step 5."""
    steps, n_env = 10, 2
    rng = np.random.default_rng(0)
    rew = rng.normal(size=(steps, n_env)).astype(np.float32)
    obs = np.stack([100.0 * np.arange(n_env)[None] + np.arange(steps)[:, None]] * 2, -1)
    nxt = obs + 0.5
    valid = np.ones((steps, n_env), bool)
    done = np.zeros((steps, n_env), bool)
    term = np.zeros((steps, n_env), bool)
    done[3, 0] = True
    valid[6, 0], done[6, 0], rew[6, 0], nxt[6, 0] = False, True, 1e6, 1e6
    done[5, 1] = term[5, 1] = True
    return obs.astype(np.float32), rew, nxt.astype(np.float32), term, valid, done


@pytest.mark.parametrize("n", [1, 3])
def test_nstep_returns_match_a_python_reference_across_resets(n):
    obs, rew, nxt, term, valid, done = _sequence()
    steps, n_env = rew.shape
    q = nstep.init(n, n_env, 2, 1)
    push = jax.jit(nstep.push)
    got = []
    for t in range(steps):
        tr = Transition(jnp.asarray(obs[t]), jnp.full((n_env, 1), float(t)), jnp.asarray(rew[t]),
                        jnp.asarray(nxt[t]), jnp.asarray(term[t]))
        q, out, store = push(q, tr, valid[t], done[t], GAMMA)
        assert out.obs.shape == (n_env * n, 2)
        for j in np.flatnonzero(np.asarray(store)):
            env, start = divmod(int(out.obs[j, 0]), 100)
            got.append((t, env, start, float(out.reward[j]), np.asarray(out.next_obs[j]),
                        bool(out.terminal[j]), float(out.discount[j])))
            assert float(out.action[j, 0]) == start
    want = _reference(obs, rew, nxt, term, valid, done, n)
    assert [g[:3] for g in got] == [w[:3] for w in want]
    for g, w in zip(got, want, strict=True):
        np.testing.assert_allclose(g[3], w[3], rtol=1e-5, atol=1e-6)
        np.testing.assert_array_equal(g[4], w[4])
        assert g[5] == w[5]
        np.testing.assert_allclose(g[6], w[6], rtol=1e-6)
    if n == 1:  # every valid step once, as itself
        assert [(g[1], g[2]) for g in got] == [(i, t) for t in range(steps) for i in range(n_env)
                                                if valid[t, i]]
        assert all(g[3] == rew[g[2], g[1]] and g[6] == np.float32(GAMMA) for g in got)


def test_one_step_path_keeps_the_state_and_the_critic_loss(env):
    """n = 1 keeps the state's structure (no queue, no discount column: checkpoints written
    before n-step returns restore), and a per-row discount γ gives the scalar γ's critic loss
    and |δ| exactly."""
    state = jax.eval_shape(lambda: init_state(TINY, env, jax.random.PRNGKey(0)))
    assert state.nstep is None and state.buffer.discount is None
    on = dataclasses.replace(TINY, agent=dataclasses.replace(TINY.agent, n_step=2))
    state = jax.eval_shape(lambda: init_state(on, env, jax.random.PRNGKey(0)))
    assert state.nstep.open.shape == (2, 1) and state.buffer.discount.shape == (256,)
    k = jax.random.split(jax.random.PRNGKey(1), 3)
    actor = nw.init_actor(k[0], env.obs_dim, env.action_dim, 16)
    critic = nw.init_twin_critic(k[1], env.obs_dim, env.action_dim, 16, True)
    target = nw.init_twin_critic(k[2], env.obs_dim, env.action_dim, 16, True)
    batch = random_batch(8, env.obs_dim, env.action_dim, seed=3)
    eps = L.draw_noise(jax.random.PRNGKey(2), batch.next_obs, env.action_dim)
    args = (critic, target, actor, batch, eps, 0.3)
    scalar = L.critic_loss(*args, jnp.float32(0.99))
    per_row = L.critic_loss(*args, jnp.full(8, 0.99, jnp.float32))
    jax.tree.map(np.testing.assert_array_equal, scalar, per_row)


def test_bad_values_are_refused():
    for agent, field in ((dict(n_step=0), "agent.n_step"), (dict(n_step=2.5), "agent.n_step"),
                         (dict(n_step=200), "agent.n_step")):
        cfg = dataclasses.replace(TINY, agent=dataclasses.replace(TINY.agent, **agent))
        with pytest.raises(ConfigError, match=field):
            validate(cfg)


@pytest.fixture(scope="module")
def trained(env):
    """The tiny learner with n = 3, 30 iterations on the arm (updates from iteration 10). One
    compile of the whole iteration, minutes on 2 shared cores: its tests are marked slow."""
    cfg = dataclasses.replace(TINY, agent=dataclasses.replace(TINY.agent, n_step=3))
    state = init_state(cfg, env, jax.random.PRNGKey(0))
    step = jax.jit(lambda s: iteration(cfg, env, s))
    metrics = []
    for _ in range(30):
        state, m = step(state)
        metrics.append(m)
    return state, metrics


@pytest.mark.slow
def test_nstep_train_step_is_finite_and_stores_whole_windows(trained):
    state, metrics = trained
    # 2 transitions an iteration from the third on: 16 stored after iteration 10
    assert [float(m["learning"]) for m in metrics] == [0.0] * 9 + [1.0] * 21
    for m in metrics:
        assert all(np.isfinite(float(v)) for v in m.values())
    assert int(state.agent.skipped_updates) == 0 and int(state.agent.num_updates) == 21
    assert all(np.all(np.isfinite(x)) for x in jax.tree.leaves(state))
    # windows of 3 steps; the two newest steps of each environment are still open
    n = int(state.buffer.size)
    assert n == int(state.inserted) == 30 * 2 - 2 * 2
    np.testing.assert_allclose(state.buffer.discount[:n], 0.99**3, rtol=1e-6)
