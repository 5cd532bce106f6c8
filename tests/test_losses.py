"""Losses of eqs 4–23: policy density, critic target, actor objective, cerebellar step, ΔJ."""

import contextlib

import jax
import jax.flatten_util
import jax.numpy as jnp
import numpy as np
import optax
import pytest
from tiny import random_batch

from bgcb_jax.agent import losses as L
from bgcb_jax.agent import networks as nw

OBS, ACT, H, B = 11, 9, 16, 8


@pytest.fixture(scope="module")
def params():
    k = jax.random.split(jax.random.PRNGKey(0), 3)
    actor = jax.jit(nw.init_actor, static_argnums=(1, 2, 3))(k[0], OBS, ACT, H)
    critic = jax.jit(nw.init_twin_critic, static_argnums=(1, 2, 3))(k[1], OBS, ACT, H)
    cb = jax.jit(nw.init_cerebellum, static_argnums=(1, 2))(k[2], H, H)
    return actor, critic, cb


def _batch(terminal=False, seed=1):
    return random_batch(B, OBS, ACT, seed, terminal)


def _eps(seed=2, n=B):
    return jax.random.normal(jax.random.PRNGKey(seed), (n, ACT))


def test_squashed_gaussian_density_integrates_to_one():
    mean, log_std = jnp.array([[0.3]]), jnp.array([[-0.4]])
    a = jnp.linspace(-1 + 1e-6, 1 - 1e-6, 200_001)
    u = jnp.arctanh(a)
    eps = (u - mean[0, 0]) / jnp.exp(log_std[0, 0])
    act, logp = L.squashed_gaussian(mean, log_std, eps[:, None])
    np.testing.assert_allclose(act[:, 0], a, atol=1e-5)
    total = float(jnp.trapezoid(jnp.exp(logp), a))
    assert total == pytest.approx(1.0, abs=2e-3)


def test_squashed_gaussian_matches_naive_formula_and_is_finite():
    k1, k2, k3 = jax.random.split(jax.random.PRNGKey(0), 3)
    mean = jax.random.normal(k1, (B, ACT))
    log_std = 0.3 * jax.random.normal(k2, (B, ACT))
    eps = jax.random.normal(k3, (B, ACT))
    a, logp = L.squashed_gaussian(mean, log_std, eps)
    u = mean + jnp.exp(log_std) * eps
    naive = jax.scipy.stats.norm.logpdf(u, mean, jnp.exp(log_std)) - jnp.log(1 - jnp.tanh(u) ** 2)
    np.testing.assert_allclose(logp, naive.sum(-1), rtol=1e-4, atol=1e-4)
    assert a.shape == (B, ACT) and logp.shape == (B,)
    # Saturated tanh: still finite.
    _, logp_sat = L.squashed_gaussian(jnp.full((1, ACT), 30.0), jnp.zeros((1, ACT)), eps[:1])
    assert np.all(np.isfinite(logp_sat))


def test_sampling_helpers(params):
    actor, _, _ = params
    obs = _batch().obs
    a1, lp1 = L.sample_action_key(actor, obs, jax.random.PRNGKey(5))
    a2, lp2 = L.sample_action(actor, obs, L.draw_noise(jax.random.PRNGKey(5), obs, ACT))
    np.testing.assert_array_equal(a1, a2)
    np.testing.assert_array_equal(lp1, lp2)
    assert a1.shape == (B, ACT) and np.all(np.abs(a1) <= 1)
    det = L.deterministic_action(actor, obs)
    np.testing.assert_allclose(det, jnp.tanh(nw.actor_apply(actor, obs)[0]))
    # Zero noise gives the deterministic action.
    a0, _ = L.sample_action(actor, obs, jnp.zeros((B, ACT)))
    np.testing.assert_allclose(a0, det, rtol=1e-6)


def _offset_target(critic, which, offset):
    """Target critics equal to ``critic`` but critic ``which`` raised by ``offset``."""
    bias = critic["VS_out"]["bias"].at[which].add(offset)
    return {**critic, "VS_out": {**critic["VS_out"], "bias": bias}}


@pytest.mark.parametrize("which", [0, 1])
def test_td_target_uses_min_and_bootstraps_through_truncation(params, which):
    actor, critic, _ = params
    target = _offset_target(critic, which, 100.0)
    alpha, gamma = 0.3, 0.9
    batch = _batch(terminal=False)
    eps = _eps()
    y = L.td_target(actor, target, batch, eps, alpha, gamma)
    a_next, logp_next = L.sample_action(actor, batch.next_obs, eps)
    q = nw.twin_q(critic, batch.next_obs, a_next)  # the unshifted values
    low = q[1 - which]  # the critic that was not raised is the minimum
    assert np.all(nw.twin_q(target, batch.next_obs, a_next)[which] > low + 50)
    want = batch.reward + gamma * (low - alpha * logp_next)
    np.testing.assert_allclose(y, want, rtol=1e-5, atol=1e-5)
    # A true terminal gives y = r.
    y_term = L.td_target(actor, target, _batch(terminal=True), eps, alpha, gamma)
    np.testing.assert_array_equal(y_term, batch.reward)


def test_critic_loss_and_td_abs(params):
    actor, critic, _ = params
    target = _offset_target(critic, 0, 1.0)
    batch, eps = _batch(), _eps()
    loss, (td, q) = L.critic_loss(critic, target, actor, batch, eps, 0.2, 0.99)
    y = L.td_target(actor, target, batch, eps, 0.2, 0.99)
    q_want = nw.twin_q(critic, batch.obs, batch.action)
    np.testing.assert_allclose(q, q_want)
    np.testing.assert_allclose(loss, np.mean(0.5 * (q_want - y) ** 2), rtol=1e-5)
    np.testing.assert_allclose(td, 0.5 * np.abs(q_want - y).sum(0), rtol=1e-5)
    assert td.shape == (B,)
    # y is a constant: the gradient is ∇Q·(Q − y) only, never through the target.
    g_target = jax.grad(lambda t: L.critic_loss(critic, t, actor, batch, eps, 0.2, 0.99)[0])(target)
    assert all(float(jnp.abs(x).max()) == 0 for x in jax.tree.leaves(g_target))


def test_actor_objective(params):
    actor, critic, _ = params
    obs, eps = _batch().obs, _eps()
    j, ent = L.actor_objective(actor, critic, obs, eps, 0.5)
    a, logp = L.sample_action(actor, obs, eps)
    qmin = nw.twin_q(critic, obs, a).min(0)
    np.testing.assert_allclose(j, np.mean(0.5 * logp - qmin), rtol=1e-5)
    np.testing.assert_allclose(ent, -np.mean(logp), rtol=1e-5)
    g = jax.grad(lambda p: L.actor_objective(p, critic, obs, eps, 0.5)[0])(actor)
    assert all(np.all(np.isfinite(x)) for x in jax.tree.leaves(g))
    assert float(jnp.abs(g["SNr_GPi"]["kernel"]).max()) > 0


def test_cerebellar_step_changes_psi_only(params):
    actor, _, cb = params
    obs = _batch().obs
    phi, step_state, stats = jax.jit(L.cerebellar_step)(actor, cb, obs, 0.1)
    assert jax.tree.leaves(step_state) == []  # the plain step keeps no state
    assert jax.tree.structure(phi) == jax.tree.structure(actor)
    np.testing.assert_array_equal(phi["SNr_GPi"]["kernel"], actor["SNr_GPi"]["kernel"])
    np.testing.assert_array_equal(phi["SNr_GPi"]["bias"], actor["SNr_GPi"]["bias"])
    for name in nw.PSI_LAYERS:
        assert not np.array_equal(phi[name]["kernel"], actor[name]["kernel"]), name
    # It is a descent step on mean μ_ω(ν_ψ(s)).
    mu = lambda p: float(jnp.mean(nw.cerebellum_apply(cb, nw.actor_features(p, obs))))  # noqa: E731
    phi_small, _, _ = L.cerebellar_step(actor, cb, obs, 1e-3)
    assert mu(phi_small) < mu(actor)
    psi_diff = jax.tree.map(lambda a, b: a - b, nw.split_psi(actor)[0], nw.split_psi(phi)[0])
    np.testing.assert_allclose(float(stats["cerebellar_step"]), float(optax.tree.norm(psi_diff)),
                               rtol=1e-5)
    assert float(stats["cerebellar_step_bounded"]) == 0.0  # no bound


def test_a_bounded_cerebellar_step_keeps_its_direction_at_the_bound(params):
    actor, _, cb = params
    obs = _batch().obs
    step = jax.jit(L.cerebellar_step, static_argnames="kind")
    free, _, free_stats = step(actor, cb, obs, 0.1)
    free_norm = free_stats["cerebellar_step"]
    # a traced bound of 0 is no bound; one above the step's norm changes nothing
    for bound in (0.0, 2 * float(free_norm)):
        phi, _, stats = step(actor, cb, obs, 0.1, max_step=jnp.float32(bound))
        np.testing.assert_array_equal(stats["cerebellar_step"], free_norm)
        assert float(stats["cerebellar_step_bounded"]) == 0.0
        for a, b in zip(jax.tree.leaves(phi), jax.tree.leaves(free), strict=True):
            np.testing.assert_array_equal(a, b)
    bound = 0.25 * float(free_norm)
    phi, _, stats = step(actor, cb, obs, 0.1, max_step=jnp.float32(bound))
    np.testing.assert_allclose(float(stats["cerebellar_step"]), bound, rtol=1e-5)
    assert float(stats["cerebellar_step_bounded"]) == 1.0
    psi0 = nw.split_psi(actor)[0]
    for name in nw.PSI_LAYERS:  # the same direction, a quarter of the length
        np.testing.assert_allclose(phi[name]["kernel"] - psi0[name]["kernel"],
                                   0.25 * (free[name]["kernel"] - psi0[name]["kernel"]),
                                   rtol=1e-3, atol=2e-6)  # float32 differences of ψ


@contextlib.contextmanager
def _x64():
    """float64 for one test: ``jax.enable_x64`` where it exists (jax ≥ 0.8), else the flag."""
    if hasattr(jax, "enable_x64"):
        with jax.enable_x64(True):
            yield
        return
    old = jax.config.read("jax_enable_x64")
    jax.config.update("jax_enable_x64", True)
    try:
        yield
    finally:
        jax.config.update("jax_enable_x64", old)


@pytest.mark.parametrize("kind,bounded", [("sgd", False), ("adam", False), ("sgd", True)])
def test_cerebellum_gradient_matches_finite_differences(kind, bounded):
    with _x64():
        f64 = lambda t: jax.tree.map(lambda x: jnp.asarray(x, jnp.float64), t)  # noqa: E731
        k = jax.random.split(jax.random.PRNGKey(7), 6)
        h = 8
        actor = f64(jax.jit(nw.init_actor, static_argnums=(1, 2, 3))(k[0], 4, 2, h))
        critic = f64(jax.jit(nw.init_twin_critic, static_argnums=(1, 2, 3))(k[1], 4, 2, h))
        cb = f64(jax.jit(nw.init_cerebellum, static_argnums=(1, 2))(k[2], h, h))
        obs = jax.random.normal(k[3], (5, 4), jnp.float64)
        eps = jax.random.normal(k[4], (5, 2), jnp.float64)
        # Adam moves every coordinate by ≈ λ_ν, so a smaller λ_ν; its moments are warm (one
        # earlier step on other states), the case of every update after the first.
        lam, alpha = (0.5 if kind == "sgd" else 0.05), 0.2
        warm = None
        if kind == "adam":
            obs0 = jax.random.normal(k[5], (5, 4), jnp.float64)
            warm = L.cerebellar_step(actor, cb, obs0, lam, kind)[1]

        # bounded: a bound below the step's norm, so ∇_ω goes through the scaling too
        max_step = None
        if bounded:
            free = L.cerebellar_step(actor, cb, obs, lam, kind, warm)[2]
            max_step = 0.5 * float(free["cerebellar_step"])

        def dj(w):
            return L.cerebellum_objective(w, actor, critic, obs, eps, alpha, lam, kind, warm,
                                          "clip", max_step)[0]

        flat, unravel = jax.flatten_util.ravel_pytree(cb)
        # Central differences along 3 random directions and the 3 largest-gradient coordinates.
        g0 = jax.flatten_util.ravel_pytree(jax.jit(jax.grad(dj))(cb))[0]
        rng = np.random.default_rng(0)
        dirs = [rng.normal(size=flat.shape) for _ in range(3)]
        dirs += [np.eye(flat.shape[0])[i] for i in np.argsort(-np.abs(g0))[:3]]
        dirs = jnp.asarray(np.stack([d / np.linalg.norm(d) for d in dirs]))
        step = 1e-6

        @jax.jit
        def fd(d):
            return (dj(unravel(flat + step * d)) - dj(unravel(flat - step * d))) / (2 * step)

        assert g0.dtype == jnp.float64 and float(jnp.abs(g0).max()) > 1e-6
        for d in dirs:
            np.testing.assert_allclose(float(fd(d)), float(g0 @ d), rtol=1e-4, atol=1e-9)


def test_adam_cerebellar_step_is_differentiable_at_dead_units(params):
    # A DS unit dead on every input has exactly zero ψ gradients, and from zero moments v = 0
    # there: ∇_ω must stay finite (√ at 0 has an infinite slope; ε_root keeps it finite).
    actor, critic, cb = params
    ds = actor["DS"]
    dead = {**actor, "DS": {**ds, "bias": ds["bias"].at[0].set(-1e3)}}
    obs, eps = _batch().obs, _eps()

    (_, (phi, moments, _)), g = jax.jit(jax.value_and_grad(
        lambda w: L.cerebellum_objective(w, dead, critic, obs, eps, 0.2, 1e-3, "adam"),
        has_aux=True))(cb)
    assert float(jnp.abs(moments.nu["DS"]["kernel"][:, 0]).max()) == 0.0  # the dead unit
    assert all(np.all(np.isfinite(x)) for x in jax.tree.leaves(g))
    assert float(jnp.abs(jax.flatten_util.ravel_pytree(g)[0]).max()) > 0
    assert int(moments.count) == 1 and np.all(np.isfinite(phi["DS"]["kernel"]))


def test_cerebellum_objective_value(params):
    actor, critic, cb = params
    obs, eps = _batch().obs, _eps()
    dj, (phi, _, _) = L.cerebellum_objective(cb, actor, critic, obs, eps, 0.2, 0.05)
    j_phi, _ = L.actor_objective(phi, critic, obs, eps, 0.2)
    j_pi, _ = L.actor_objective(actor, critic, obs, eps, 0.2)
    np.testing.assert_allclose(dj, np.tanh(j_phi - j_pi), rtol=1e-5, atol=1e-7)
    assert -1 < float(dj) < 1


def test_temperature_loss_gradient_sign():
    logp = jnp.array([-1.0, -3.0])  # H(π) = 2
    g = jax.grad(L.temperature_loss)(jnp.float32(0.3), logp, -5.0)
    assert float(g) == pytest.approx(2.0 - (-5.0))  # H − H* > 0: α should fall
    v = L.temperature_loss(jnp.float32(0.3), logp, -5.0)
    assert float(v) == pytest.approx(-0.3 * np.mean(logp + -5.0))
    assert float(jax.grad(L.temperature_loss)(jnp.float32(0.0), logp, 4.0)) < 0


def test_a_bound_keeps_eq_18_finite_where_the_step_is_zero(params):
    """λ_ν = 0 (a sweep's "no cerebellum" agent) makes the step exactly zero; under a bound,
    traced or 0, the cerebellum's gradient through it (eq 18) stays finite."""
    actor, critic, cb = params
    obs, eps = _batch().obs, _eps()
    for bound in (0.1, 0.0):
        def dj(w, bound=bound):
            return L.cerebellum_objective(w, actor, critic, obs, eps, 0.2, 0.0, "sgd", None,
                                          "clip", jnp.float32(bound))[0]
        g = jax.jit(jax.grad(dj))(cb)
        assert all(np.all(np.isfinite(x)) for x in jax.tree.leaves(g)), bound
