"""The batched MJX task: agreement with MuJoCo C, finiteness, formulas, resets, guards."""

import functools

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from bgcb_jax import env as E

N, T = 64, 500


@functools.cache
def _rollout_fn(env):
    """One compile: N environments, T steps, given actions, through the public step_batch."""

    @jax.jit
    def roll(state, actions):
        def body(s, a):
            s, tr = E.step_batch(env, s, a)
            return s, tr

        return jax.lax.scan(body, state, actions)

    return roll


@pytest.fixture(scope="module")
def rollout(env):
    key = jax.random.PRNGKey(3)
    k_reset, k_act = jax.random.split(key)
    state0 = E.reset_batch(env, k_reset, N)
    actions = jax.random.uniform(k_act, (T, N, env.action_dim), minval=-1.0, maxval=1.0)
    final, traj = _rollout_fn(env)(state0, actions)
    return state0, actions, final, traj


def test_random_rollout_stays_finite(rollout):
    _, _, final, traj = rollout
    for leaf in jax.tree.leaves(traj):
        assert np.all(np.isfinite(np.asarray(leaf)))
    assert bool(np.all(traj.valid))
    # Time limit: every environment finishes its episode exactly at step T, and resets.
    assert bool(np.all(traj.done[-1])) and not bool(np.any(traj.done[:-1]))
    assert np.all(np.asarray(final.t) == 0)
    assert traj.obs.shape == (T, N, E.OBS_DIM) and traj.action.shape == (T, N, 9)


def test_mjx_agrees_with_mujoco_c(env, rollout):
    state0, actions, _, traj = rollout
    m = env.arm.mj_model
    d = mujoco.MjData(m)
    for i in range(3):
        d.qpos[:] = np.asarray(state0.data.qpos[i], np.float64)
        d.qvel[:] = 0
        d.act[:] = 0
        err = []
        for t in range(T):
            d.ctrl[:] = (np.asarray(actions[t, i], np.float64) + 1) / 2
            mujoco.mj_step(m, d)
            mujoco.mj_kinematics(m, d)
            x_mjx = np.asarray(traj.next_obs[t, i, 6:8])
            err.append(np.linalg.norm(d.site("wrist").xpos[:2] - x_mjx))
        assert max(err) < 1e-3, f"env {i}: max wrist error {max(err) * 1e3:.3f} mm"


def test_episode_resets_sample_circle(env, rollout):
    _, _, final, _ = rollout
    c = np.asarray(env.cfg.center)
    x = np.asarray(jax.vmap(lambda d: E.task.wrist(env, d))(final.data))
    tgt = np.asarray(final.target)
    assert np.all(np.linalg.norm(x - c, axis=1) <= env.cfg.radius + 1e-4)
    assert np.all(np.linalg.norm(tgt - c, axis=1) <= env.cfg.radius + 1e-6)
    assert np.allclose(np.asarray(final.data.qvel), 0)
    assert np.allclose(np.asarray(final.data.act), 0)


def test_uniform_by_area():
    pts = jax.vmap(lambda k: E.sample_in_circle(k, (0.0, 0.0), 1.0))(
        jax.random.split(jax.random.PRNGKey(0), 20000))
    r = np.linalg.norm(np.asarray(pts), axis=1)
    assert r.max() <= 1.0
    # P(r < 1/√2) = 1/2 for a flat density over the disc.
    assert abs(np.mean(r < 2 ** -0.5) - 0.5) < 0.02


def _hand_state(env, q, qd, ctrl, target):
    d = E.task._initial_data(env, jnp.asarray(env.cfg.center))
    d = d.replace(qpos=jnp.asarray(q, jnp.float32), qvel=jnp.asarray(qd, jnp.float32),
                  ctrl=jnp.asarray(ctrl, jnp.float32))
    return d, jnp.asarray(target, jnp.float32)


def _fk_np(g, q):
    a1, a2 = g.beta1 + q[0], g.beta1 + g.beta2 + q[0] + q[1]
    return np.array([g.shoulder[0] + g.l1 * np.cos(a1) + g.l2 * np.cos(a2),
                     g.shoulder[1] + g.l1 * np.sin(a1) + g.l2 * np.sin(a2)])


def test_observation_formula(env):
    q, qd = [0.3, 1.1], [0.5, -2.0]
    ctrl = np.linspace(0, 1, 9)
    target = [0.2, 0.45]
    d, tgt = _hand_state(env, q, qd, ctrl, target)
    obs = np.asarray(E.observe(env, d, tgt))
    x = _fk_np(env.arm.geometry, np.asarray(q))
    expect = np.concatenate([q, qd, target, x, np.asarray(target) - x, [np.sum(ctrl**2)]])
    assert obs.shape == (11,)
    np.testing.assert_allclose(obs, expect, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("inside", [False, True])
def test_reward_formula(env, inside):
    q, qd = np.array([0.3, 1.1]), np.array([0.5, -2.0])
    x = np.asarray(E.forward_kinematics(env.arm.geometry, jnp.asarray(q)))
    offset = np.array([0.002, 0.001]) if inside else np.array([0.03, -0.04])
    target = x + offset
    u = np.linspace(0, 1, 9)
    d, tgt = _hand_state(env, q, qd, u, target)
    r = float(E.reward(env, d, tgt, jnp.asarray(u, jnp.float32)))
    # Wrist velocity by finite differences of the kinematics, independent of the code's J.
    h = 1e-6
    v = (_fk_np(env.arm.geometry, q + h * qd) - _fk_np(env.arm.geometry, q - h * qd)) / (2 * h)
    expect = -10 * np.linalg.norm(offset) - np.linalg.norm(v) - 0.01 * np.sum(u**2)
    expect += 1000.0 if inside else 0.0
    assert r == pytest.approx(expect, rel=1e-4, abs=1e-3)
    # A per-agent bonus (a sweep's HParams) replaces the config's inside δ only.
    r10 = float(E.reward(env, d, tgt, jnp.asarray(u, jnp.float32), jnp.float32(10.0)))
    assert r10 == pytest.approx(expect - (990.0 if inside else 0.0), rel=1e-4, abs=1e-3)


def test_diverged_environment_resets_and_is_invalid(env):
    n = 4
    state = E.reset_batch(env, jax.random.PRNGKey(1), n)
    qvel = state.data.qvel.at[2, 0].set(jnp.nan)
    bad = state.replace(data=state.data.replace(qvel=qvel))
    a = jnp.zeros((n, env.action_dim))
    step = jax.jit(lambda s, a: E.step_batch(env, s, a))
    good_next, good_tr = step(state, a)
    next_state, tr = step(bad, a)
    assert np.asarray(tr.valid).tolist() == [True, True, False, True]
    assert bool(tr.done[2]) and int(next_state.t[2]) == 0
    for leaf in jax.tree.leaves((tr, next_state)):
        if jnp.issubdtype(leaf.dtype, jnp.floating):
            assert np.all(np.isfinite(np.asarray(leaf)))
    for i in (0, 1, 3):
        np.testing.assert_array_equal(np.asarray(next_state.data.qpos[i]),
                                      np.asarray(good_next.data.qpos[i]))
        np.testing.assert_array_equal(np.asarray(tr.next_obs[i]), np.asarray(good_tr.next_obs[i]))
