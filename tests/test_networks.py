"""Shapes, names and the twin-critic layout of the three networks."""

import jax
import jax.numpy as jnp
import numpy as np

from bgcb_jax.agent import networks as nw

OBS, ACT, H, B = 11, 9, 16, 8

# Compiled once each: cheaper on a CPU than compiling every primitive eagerly.
init_actor = jax.jit(nw.init_actor, static_argnums=(1, 2, 3))
init_twin_critic = jax.jit(nw.init_twin_critic, static_argnums=(1, 2, 3, 4))
init_cerebellum = jax.jit(nw.init_cerebellum, static_argnums=(1, 2))
actor_apply = jax.jit(nw.actor_apply)
actor_features = jax.jit(nw.actor_features)
twin_q = jax.jit(nw.twin_q)
cerebellum_apply = jax.jit(nw.cerebellum_apply)


def _obs(key=0):
    return jax.random.normal(jax.random.PRNGKey(key), (B, OBS))


def test_actor_layers_shapes_and_features():
    p = init_actor(jax.random.PRNGKey(0), OBS, ACT, H)
    assert set(p) == {"DS", "GPe", "STN", "SNr_GPi"}
    # SNr/GPi reads STN (indirect) and DS (direct) together.
    assert p["SNr_GPi"]["kernel"].shape == (2 * H, 2 * ACT)
    mean, log_std = actor_apply(p, _obs())
    assert mean.shape == log_std.shape == (B, ACT)
    assert np.all(np.isfinite(mean)) and np.all(np.isfinite(log_std))
    x = actor_features(p, _obs())
    assert x.shape == (B, H) and np.all(x >= 0)


def test_actor_log_std_clipped():
    p = init_actor(jax.random.PRNGKey(0), OBS, ACT, H)
    p = jax.tree.map(lambda v: v * 1e4, p)
    _, log_std = actor_apply(p, _obs() * 100)
    assert float(log_std.min()) >= nw.LOG_STD_MIN and float(log_std.max()) <= nw.LOG_STD_MAX
    assert float(log_std.max()) == nw.LOG_STD_MAX


def test_log_std_bounds_clip_and_soft():
    """Both bounds hold log σ in [−20, 2]; the soft one is close to the identity inside and
    passes gradient past the bounds, where the clip passes none."""
    x = jnp.linspace(-40.0, 20.0, 601)
    for kind in ("clip", "soft"):
        y = nw.bound_log_std(x, kind)
        assert float(y.min()) >= nw.LOG_STD_MIN and float(y.max()) <= nw.LOG_STD_MAX
        assert bool(jnp.all(jnp.diff(y) >= 0))
    np.testing.assert_array_equal(nw.bound_log_std(x, "clip"), jnp.clip(x, -20.0, 2.0))
    inside = jnp.linspace(-17.0, -1.0, 161)
    assert float(jnp.max(jnp.abs(nw.bound_log_std(inside, "soft") - inside))) < 0.05
    for kind, past_zero in (("clip", True), ("soft", False)):
        g = jax.vmap(jax.grad(lambda v, k=kind: nw.bound_log_std(v, k)))(jnp.array([5.0, -25.0]))
        assert bool(jnp.all(g == 0)) == past_zero, (kind, g)
    assert float(jax.grad(lambda v: nw.bound_log_std(v, "soft"))(5.0)) > 0.04
    _, soft = nw.actor_apply(init_actor(jax.random.PRNGKey(0), OBS, ACT, H), _obs(), "soft")
    assert soft.shape == (B, ACT)


def test_features_depend_on_psi_only():
    p = init_actor(jax.random.PRNGKey(0), OBS, ACT, H)
    psi, rest = nw.split_psi(p)
    assert set(psi) == set(nw.PSI_LAYERS) and set(rest) == {"SNr_GPi"}
    rest2 = jax.tree.map(lambda v: v + 1.0, rest)
    x1 = actor_features(p, _obs())
    x2 = actor_features(nw.merge_psi(psi, rest2), _obs())
    np.testing.assert_array_equal(x1, x2)
    assert jax.tree.structure(nw.merge_psi(psi, rest)) == jax.tree.structure(p)


def test_twin_critic_stacked_and_independent():
    p = init_twin_critic(jax.random.PRNGKey(1), OBS, ACT, H)
    assert set(p) == {"VS1", "VS2", "VS_out"}
    assert p["VS1"]["kernel"].shape == (2, OBS + ACT, H)
    a = jnp.tanh(jax.random.normal(jax.random.PRNGKey(2), (B, ACT)))
    q = twin_q(p, _obs(), a)
    assert q.shape == (2, B) and np.all(np.isfinite(q))
    assert not np.allclose(q[0], q[1])  # two keys, two different networks
    # The fused call equals running each critic alone.
    q0 = nw.Critic(H).apply({"params": jax.tree.map(lambda v: v[0], p)}, _obs(), a)
    np.testing.assert_allclose(q[0], q0, rtol=1e-5, atol=1e-6)


def test_twin_critic_layernorm():
    p = init_twin_critic(jax.random.PRNGKey(1), OBS, ACT, H, True)
    assert {"VS1_ln", "VS2_ln"} <= set(p)
    q = twin_q(p, _obs(), jnp.zeros((B, ACT)))
    assert q.shape == (2, B) and np.all(np.isfinite(q))


def test_cerebellum_shape_and_structure():
    p = init_cerebellum(jax.random.PRNGKey(3), H, 8)
    assert set(p) == {"MF", "GC", "PC", "DCN"}
    assert p["DCN"]["kernel"].shape == (8, 1)  # DCN reads MF − PC, both 8 wide
    x = jax.random.normal(jax.random.PRNGKey(4), (B, H))
    y = cerebellum_apply(p, x)
    assert y.shape == (B,) and np.all(np.isfinite(y))
    # DCN is linear in MF − PC: zeroing the PC path leaves DCN(MF).
    p2 = dict(p)
    p2["PC"] = jax.tree.map(jnp.zeros_like, p["PC"])
    mf = jax.nn.relu(x @ p["MF"]["kernel"] + p["MF"]["bias"])
    want = (mf @ p["DCN"]["kernel"] + p["DCN"]["bias"])[:, 0]
    np.testing.assert_allclose(cerebellum_apply(p2, x), want, rtol=1e-5, atol=1e-6)
