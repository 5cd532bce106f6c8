"""The categorical (distributional) critic, ``agent.critic_atoms`` (design.md §16): the C51
projection against a NumPy reference, the cross-entropy loss against NumPy, one update with
the switch on, and the config's refusals."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from bgcb_jax import config as config_lib
from bgcb_jax.agent import losses as L
from bgcb_jax.agent import networks as nw
from bgcb_jax.agent import update as ag
from bgcb_jax.agent.hparams import HParams
from bgcb_jax.agent.replay import Transition
from bgcb_jax.config import AgentConfig, ConfigError

OBS, ACT, H, B, K = 11, 9, 16, 6, 7


def _project_reference(values, probs, support):
    """C51's projection written the usual way, one atom at a time: clip, b = (v − z_1)/Δz,
    mass (u − b) to ⌊b⌋ = l and (b − l) to ⌈b⌉ = u, all of it to l when l = u."""
    values, probs, support = (np.asarray(x, np.float64) for x in (values, probs, support))
    k = support.size
    dz = (support[-1] - support[0]) / (k - 1)
    out = np.zeros(values.shape[:-1] + (k,))
    for idx in np.ndindex(values.shape):
        b = (np.clip(values[idx], support[0], support[-1]) - support[0]) / dz
        lo, hi = int(np.floor(b)), int(np.ceil(b))
        row = idx[:-1]
        if lo == hi:
            out[row + (lo,)] += probs[idx]
        else:
            out[row + (lo,)] += probs[idx] * (hi - b)
            out[row + (hi,)] += probs[idx] * (b - lo)
    return out


def test_projection_matches_reference_with_clipped_edges_and_halfway_atoms():
    support = jnp.linspace(-2.0, 6.0, 5)  # z = −2, 0, 2, 4, 6; Δz = 2
    # below the support, exactly between two atoms, exactly on an atom, above, a quarter way
    values = jnp.array([[-5.0, 1.0, 2.0, 9.0, 4.5], [0.0, -2.0, 6.0, 3.0, 5.0]])
    probs = jnp.array([[0.1, 0.2, 0.3, 0.15, 0.25], [0.2, 0.2, 0.2, 0.2, 0.2]])
    got = np.asarray(jax.jit(L.project_onto_support)(values, probs, support))
    want = _project_reference(values, probs, support)
    np.testing.assert_allclose(got, want, atol=1e-6)
    # By hand, the first row: −5 → z_1; 1 halfway between 0 and 2; 2 on z_3; 9 → z_5; 4.5 a
    # quarter of the way from 4 to 6.
    np.testing.assert_allclose(got[0], [0.1, 0.1, 0.1 + 0.3, 0.25 * 0.75, 0.15 + 0.25 * 0.25],
                               atol=1e-6)
    np.testing.assert_allclose(got.sum(-1), 1.0, atol=1e-6)


def _filled(abstract, seed, scale=0.3):
    """Arrays of the shapes of ``abstract``: N(0, scale²) floats from NumPy, integer zeros (no
    compiled random initialisers: XLA's threefry code is most of a small program's compile)."""
    rng = np.random.default_rng(seed)
    return jax.tree.map(
        lambda a: jnp.asarray(rng.normal(0.0, scale, a.shape), a.dtype)
        if jnp.issubdtype(a.dtype, jnp.floating) else jnp.zeros(a.shape, a.dtype), abstract)


def _batch(seed, terminal=None):
    rng = np.random.default_rng(seed)
    f32 = lambda *shape: jnp.asarray(rng.normal(size=shape), jnp.float32)  # noqa: E731
    return Transition(obs=f32(B, OBS), action=jnp.tanh(f32(B, ACT)), reward=f32(B),
                      next_obs=f32(B, OBS),
                      terminal=jnp.zeros(B, bool) if terminal is None else terminal)


def _softmax(x):
    e = np.exp(x - x.max(-1, keepdims=True))
    return e / e.sum(-1, keepdims=True)


@jax.jit
def _loss_and_pieces(actor, critic, target, batch, eps, alpha, discount, support):
    """The loss, |δ|, Q, and what a NumPy reference needs: ln π(a′|s′), both twins' logits,
    J_π (one compiled call)."""
    loss, (td, q) = L.critic_loss(critic, target, actor, batch, eps, alpha, discount, support)
    a_next, logp_next = L.sample_action(actor, batch.next_obs, eps)
    j_pi, _ = L.actor_objective(actor, critic, batch.obs, eps, alpha, support)
    a, logp = L.sample_action(actor, batch.obs, eps)
    return (loss, td, q, logp_next, nw.twin_logits(target, batch.next_obs, a_next),
            nw.twin_logits(critic, batch.obs, batch.action), j_pi, logp,
            nw.twin_logits(critic, batch.obs, a))


def test_categorical_loss_is_numpy_cross_entropy_against_the_projected_target():
    support = jnp.linspace(-3.0, 3.0, K)
    key = jax.random.PRNGKey(0)
    actor = _filled(jax.eval_shape(lambda k: nw.init_actor(k, OBS, ACT, H), key), 0)
    twin = jax.eval_shape(lambda k: nw.init_twin_critic(k, OBS, ACT, H, False, K), key)
    critic, target = _filled(twin, 1), _filled(twin, 2)
    batch = _batch(1, terminal=jnp.arange(B) == 2)
    discount = jnp.linspace(0.9, 0.99, B)  # n-step rows: each its own γ^m
    eps, alpha = _filled(jax.ShapeDtypeStruct((B, ACT), jnp.float32), 3, 1.0), 0.3
    out = _loss_and_pieces(actor, critic, target, batch, eps, alpha, discount, support)
    loss, td, q, logp_next, logits_t, logits, j_pi, logp, logits_pi = (
        np.asarray(x, np.float64) for x in out)

    z = np.asarray(support, np.float64)
    p_t = _softmax(logits_t)
    lower = np.argmin(p_t @ z, axis=0)
    p_next = p_t[lower, np.arange(B)]
    not_done = 1.0 - np.asarray(batch.terminal, np.float64)
    d = np.asarray(discount, np.float64)
    atoms = np.asarray(batch.reward)[:, None] + (d * not_done)[:, None] * (
        z[None] - alpha * logp_next[:, None])
    assert (atoms < z[0]).any() and (atoms > z[-1]).any()  # both edges clip somewhere
    m = _project_reference(atoms, p_next, z)
    log_p = np.log(_softmax(logits))
    q_want = np.exp(log_p) @ z
    np.testing.assert_allclose(loss, np.mean(-np.sum(m[None] * log_p, -1)), rtol=1e-5)
    np.testing.assert_allclose(q, q_want, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(td, np.mean(np.abs(q_want - (m @ z)[None]), 0), rtol=1e-4,
                               atol=1e-5)
    # the terminal row's target is r itself, clipped to the support
    np.testing.assert_allclose(m[2] @ z, np.clip(float(batch.reward[2]), -3, 3), atol=1e-5)
    # the actor reads the smaller expected value of the twins
    q_pi = (_softmax(logits_pi) @ z).min(0)
    np.testing.assert_allclose(j_pi, np.mean(alpha * logp - q_pi), rtol=1e-5, atol=1e-5)
    # a categorical critic read without its support is refused, not misread
    with pytest.raises(ValueError, match="support"):
        jax.eval_shape(nw.twin_q, critic, batch.obs, batch.action)


def test_one_update_with_the_categorical_critic():
    # no cerebellum (its second-order program is the slow compile; it reads the critics
    # through actor_objective, checked above), fixed H*, LayerNorm critics
    cfg = AgentConfig(hidden=H, batch_size=B, critic_atoms=K, critic_v_min=-5.0,
                      critic_v_max=5.0, critic_layernorm=True, use_cerebellum=False,
                      adaptive_entropy=False)
    hp = HParams.from_config(cfg)
    abstract = jax.eval_shape(lambda k: ag.init_agent(k, cfg, OBS, ACT), jax.random.PRNGKey(0))
    state = _filled(abstract, 0, 0.0).replace(  # zero optimiser moments, counters, log α
        actor_params=_filled(abstract.actor_params, 1),
        critic_params=_filled(abstract.critic_params, 2),
        target_critic_params=_filled(abstract.target_critic_params, 3),
        rho=jnp.float32(cfg.rho_init))
    update = jax.jit(lambda s, b, k: ag.update(s, b, k, hp, cfg))
    new, m = update(state, _batch(0), jax.random.PRNGKey(1))
    for tree in (state.critic_params, state.target_critic_params, state.critic_opt[1].mu):
        assert tree["VS_out"]["kernel"].shape == (2, H, K)
        assert tree["VS_out"]["bias"].shape == (2, K)
    assert float(m["skipped"]) == 0.0
    assert all(np.isfinite(float(v)) for v in m.values())
    assert float(m["critic_loss"]) > 0.0
    assert jax.tree.map(jnp.shape, new) == jax.tree.map(jnp.shape, state)
    assert all(np.all(np.isfinite(x)) for x in jax.tree.leaves(new))
    assert not np.array_equal(new.critic_params["VS_out"]["kernel"],
                              state.critic_params["VS_out"]["kernel"])


@pytest.mark.parametrize("field,value,match", [
    ("critic_atoms", 1, r"^agent\.critic_atoms: got 1; allowed: 0 .* or an integer ≥ 2"),
    ("critic_atoms", -3, r"^agent\.critic_atoms: got -3"),
    ("critic_atoms", True, r"^agent\.critic_atoms: got True"),
    ("critic_v_max", -1000.0, r"^agent\.critic_v_max: got -1000\.0; allowed: a number > "
                              r"agent\.critic_v_min = -1000\.0"),
])
def test_config_refuses_bad_support(field, value, match):
    cfg = config_lib.preset("cpu")
    bad = dataclasses.replace(cfg, agent=dataclasses.replace(cfg.agent, **{field: value}))
    with pytest.raises(ConfigError, match=match):
        config_lib.validate(bad)
    ok = dataclasses.replace(cfg, agent=dataclasses.replace(cfg.agent, critic_atoms=101))
    assert config_lib.validate(ok) is ok
    assert all(config_lib.preset(p).agent.critic_atoms == 0 for p in config_lib.PRESETS)
