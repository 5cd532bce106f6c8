"""One agent update (design.md §4): shapes, jit, the non-finite guard, ablations, learning.

Compilation dominates on a CPU, so the tests share two compiled updates: ``_update`` (full model)
and a vmapped update of ``NOCB`` (no cerebellum, fixed target entropy), which covers both the
ablation switches and the HParams sweep.
"""

import dataclasses

import chex
import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest
from tiny import random_batch

from bgcb_jax.agent import networks as nw
from bgcb_jax.agent import update as ag
from bgcb_jax.agent.hparams import HParams
from bgcb_jax.config import AgentConfig

OBS, ACT, B = 11, 9, 8
CFG = AgentConfig(hidden=16, batch_size=B, kappa=50)
NOCB = dataclasses.replace(CFG, use_cerebellum=False, adaptive_entropy=False, target_entropy=-4.0)
HP = HParams.from_config(CFG)

_TRACES = []


@jax.jit
@chex.assert_max_traces(n=1)
def _update(s, b, k, hp):
    _TRACES.append(1)
    return ag.update(s, b, k, hp, CFG)




def _batch(seed=0, terminal=False):
    return random_batch(B, OBS, ACT, seed, terminal)


def _state(cfg=CFG, seed=0):
    return ag.init_agent(jax.random.PRNGKey(seed), cfg, OBS, ACT)


def _leaves_equal(a, b) -> bool:
    """Whether two trees are equal, structure and every value (chex's check, as a bool)."""
    try:
        chex.assert_trees_all_equal(a, b)
    except AssertionError:
        return False
    return True


def test_init_state():
    s = _state()
    assert s.critic_params["VS1"]["kernel"].shape == (2, OBS + ACT, 16)
    assert _leaves_equal(s.critic_params, s.target_critic_params)
    assert s.actor_params["SNr_GPi"]["kernel"].shape == (32, 2 * ACT)
    assert s.cerebellum_params["MF"]["kernel"].shape == (16, 16)
    assert s.log_alpha.dtype == jnp.float32 and float(s.log_alpha) == 0.0
    assert float(s.rho) == pytest.approx(0.01)
    for f in (s.rho_counter, s.num_updates, s.skipped_updates):
        assert f.dtype == jnp.int32 and int(f) == 0
    # Keys split by name: different seeds, different networks; same seed, same networks.
    assert _leaves_equal(s.actor_params, _state().actor_params)
    assert not _leaves_equal(s.actor_params, _state(seed=1).actor_params)


def test_update_shapes_finite_and_jit_agrees():
    s, batch, key = _state(), _batch(), jax.random.PRNGKey(3)
    new_j, m_j = _update(s, batch, key, HP)
    new_n, m_n = ag.update(s, batch, key, HP, CFG)
    assert set(m_j) == set(ag.METRIC_NAMES)
    for k in ag.METRIC_NAMES:
        assert m_j[k].shape == () and np.isfinite(m_j[k]), k
        np.testing.assert_allclose(m_j[k], m_n[k], rtol=1e-4, atol=1e-5, err_msg=k)
    jax.tree.map(
        lambda a, b: np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-6), new_j, new_n
    )
    assert jax.tree.structure(new_j) == jax.tree.structure(s)
    assert int(new_j.num_updates) == 1 and int(new_j.skipped_updates) == 0
    assert float(m_j["skipped"]) == 0.0
    # Everything learned moved; targets moved by τ toward the critics.
    for f in ("actor_params", "critic_params", "target_critic_params", "cerebellum_params"):
        assert not _leaves_equal(getattr(new_j, f), getattr(s, f)), f
    assert float(new_j.log_alpha) != 0.0
    assert int(new_j.rho_counter) == 1 or float(new_j.rho) > CFG.rho_init
    want = jax.tree.map(lambda t, c: HP.tau * c + (1 - HP.tau) * t,
                        s.target_critic_params, new_j.critic_params)
    jax.tree.map(lambda a, b: np.testing.assert_allclose(a, b, rtol=1e-6, atol=1e-7),
                 new_j.target_critic_params, want)
    h_star = 9 * np.log(2) - 0.01 * (9 * np.log(2) + 9)
    assert float(m_j["target_entropy"]) == pytest.approx(h_star, rel=1e-6)


@pytest.mark.parametrize("field,value", [("reward", np.nan), ("obs", np.inf)])
def test_nonfinite_batch_skips_whole_update(field, value):
    s = _state()
    s, _ = _update(s, _batch(1), jax.random.PRNGKey(1), HP)  # non-trivial Adam state
    bad = _batch(2)
    bad = bad.replace(**{field: getattr(bad, field).at[3].set(value)})
    new, m = _update(s, bad, jax.random.PRNGKey(2), HP)
    assert float(m["skipped"]) == 1.0
    assert int(new.skipped_updates) == int(s.skipped_updates) + 1
    assert int(new.num_updates) == int(s.num_updates) + 1
    for f in dataclasses.fields(ag.AgentState):
        if f.name in ("num_updates", "skipped_updates"):
            continue
        assert _leaves_equal(getattr(new, f.name), getattr(s, f.name)), f.name
    # A finite batch afterwards learns again.
    new2, m2 = _update(new, _batch(3), jax.random.PRNGKey(3), HP)
    assert float(m2["skipped"]) == 0.0 and int(new2.skipped_updates) == 1
    assert not _leaves_equal(new2.actor_params, new.actor_params)


def test_no_retrace_on_new_values():
    s = _state()
    s, _ = _update(s, _batch(0), jax.random.PRNGKey(0), HP)
    n = len(_TRACES)
    hp2 = HP.replace(lr_actor=jnp.float32(1e-3), gamma=jnp.float32(0.9))
    s, m = _update(s, _batch(1), jax.random.PRNGKey(1), hp2)
    s, m = _update(s, _batch(2, terminal=True), jax.random.PRNGKey(2), HP)
    assert len(_TRACES) == n == 1  # chex.assert_max_traces would also raise
    assert int(s.num_updates) == 3 and np.isfinite(m["critic_loss"])


def test_cerebellum_only_moves_psi_beyond_the_actor_step():
    # λ_ν = 0 turns the cerebellar step into the identity within the same compiled update.
    s, batch, key = _state(), _batch(), jax.random.PRNGKey(0)
    with_cb, m1 = _update(s, batch, key, HP)
    without, m2 = _update(s, batch, key, HP.replace(lambda_nu=jnp.float32(0.0)))
    assert _leaves_equal(with_cb.critic_params, without.critic_params)
    assert _leaves_equal(with_cb.actor_params["SNr_GPi"], without.actor_params["SNr_GPi"])
    for name in nw.PSI_LAYERS:
        assert not _leaves_equal(with_cb.actor_params[name], without.actor_params[name]), name
    assert float(m1["cerebellum_loss"]) != 0.0
    # ω still learns at λ_ν = 0? No: ΔJ no longer depends on ω, so its gradient is zero.
    assert _leaves_equal(without.cerebellum_params, s.cerebellum_params)
    assert not _leaves_equal(with_cb.cerebellum_params, s.cerebellum_params)


def test_ablations_and_vmap_sweep_over_hparams():
    s, batch, key = _state(NOCB), _batch(), jax.random.PRNGKey(0)
    hps = jax.tree.map(lambda v: jnp.stack([v, v]), HP)
    hps = hps.replace(lr_critic=jnp.array([HP.lr_critic, 0.0], jnp.float32))
    states = jax.tree.map(lambda v: jnp.stack([v, v]), s)
    out, m = jax.jit(jax.vmap(lambda st, hp: ag.update(st, batch, key, hp, NOCB)))(states, hps)
    assert m["critic_loss"].shape == (2,)
    # The sweep: lr 0 leaves the critics as they were, the default lr moves them.
    k0 = out.critic_params["VS1"]["kernel"]
    np.testing.assert_array_equal(k0[1], s.critic_params["VS1"]["kernel"])
    assert not np.array_equal(k0[0], s.critic_params["VS1"]["kernel"])
    # The ablations: no cerebellum learning, fixed H*, ρ untouched; the actor still learns.
    new = jax.tree.map(lambda v: v[0], out)
    assert _leaves_equal(new.cerebellum_params, s.cerebellum_params)
    assert _leaves_equal(new.cerebellum_opt, s.cerebellum_opt)
    assert float(m["cerebellum_loss"][0]) == 0.0
    assert float(m["target_entropy"][0]) == -4.0
    assert float(new.rho) == float(s.rho) and int(new.rho_counter) == 0
    assert not _leaves_equal(new.actor_params, s.actor_params)


def test_optimizer_is_adam_then_the_injected_learning_rate():
    p = {"a": jnp.array([0.5, -1.0]), "b": jnp.array([[2.0]])}
    g = {"a": jnp.array([3.0, 4.0]), "b": jnp.array([[12.0]])}  # global norm 13
    lr = jnp.float32(1e-2)
    # Without clipping: exactly params − lr · Adam(g).
    u, _ = optax.scale_by_adam().update(g, optax.scale_by_adam().init(p), p)
    want = jax.tree.map(lambda x, d: x - lr * d, p, u)
    got, _ = ag._opt_step(p, g, ag.optimizer(0.0).init(p), lr)
    assert _leaves_equal(got, want)


def test_actor_ema():
    s, batch, key = _state(), _batch(), jax.random.PRNGKey(0)
    # r = 0: the evaluated policy is the actor itself, bit for bit.
    new, _ = _update(s, batch, key, HP)
    assert _leaves_equal(new.policy, new.actor_params)
    # r = 0.5: half the old copy, half the new actor.
    new_h, _ = _update(s, batch, key, HP.replace(actor_ema=jnp.float32(0.5)))
    want = jax.tree.map(lambda e, p: 0.5 * e + 0.5 * p, s.actor_ema_params, new_h.actor_params)
    chex.assert_trees_all_close(new_h.policy, want, rtol=1e-6)
    assert not _leaves_equal(new_h.policy, new_h.actor_params)


def test_td_abs_and_policy_action():
    s, batch = _state(), _batch()
    td = jax.jit(ag.td_abs)(s, batch, jax.random.PRNGKey(0), HP)
    assert td.shape == (B,) and np.all(np.isfinite(td)) and np.all(td >= 0)
    a = ag.policy_action(s.actor_params, batch.obs, jax.random.PRNGKey(0), deterministic=False)
    d1 = ag.policy_action(s.actor_params, batch.obs, jax.random.PRNGKey(0), deterministic=True)
    d2 = ag.policy_action(s.actor_params, batch.obs, jax.random.PRNGKey(1), deterministic=True)
    assert a.shape == (B, ACT) and np.all(np.abs(a) <= 1)
    np.testing.assert_array_equal(d1, d2)
    assert not np.allclose(a, d1)


def test_update_learns_on_a_fixed_batch():
    batch = _batch(5)
    hp = HP.replace(lr_critic=jnp.float32(3e-3), lr_actor=jnp.float32(1e-3))
    s = _state(seed=4)
    losses = []
    for k in jax.random.split(jax.random.PRNGKey(0), 200):
        s, m = _update(s, batch, k, hp)
        losses.append(m["critic_loss"])
    losses = np.asarray(jnp.stack(losses))
    first, last = losses[:10].mean(), losses[-10:].mean()
    assert np.all(np.isfinite(losses)) and int(s.skipped_updates) == 0
    assert last < 0.3 * first, (first, last)
    assert int(s.num_updates) == 200
