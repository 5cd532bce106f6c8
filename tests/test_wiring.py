"""The update's wiring against the paper, each link recomputed by hand from the networks.

* the actor step φ → φ_π (eqs 11–13) uses the critics this update just trained, and its gradient
  is eq 12's, the path through the reparameterised action into Q included;
* the temperature loss (eq 22) and the ρ rule (eq 27) measure H(π) on φ, the policy after the
  cerebellar step (eqs 14–16), not on φ_π;
* ``td_abs``, DAER's score, is eq 30 on a hand-built batch;
* in a vmapped sweep, an agent's ``lr_actor`` reaches that agent's actor and no other's;
* the Adam reading of the cerebellar step (``cerebellum_step = "adam"``) carries its moments
  through the update and the non-finite guard.

The gradient an update applied is read back from its optimiser: after the first Adam step from
zeros, the first moment is (1 − β1)·g. The tests share test_agent's compiled update (same
shapes, so no retrace) and test_learner's sweep program (same config, so the persistent
compilation cache serves it).
"""

import dataclasses

import jax
import jax.flatten_util
import jax.numpy as jnp
import numpy as np
import optax
import pytest
from test_agent import ACT, CFG, HP, OBS, B, _batch, _leaves_equal, _state, _update
from test_learner import TINY

from bgcb_jax.agent import losses as L
from bgcb_jax.agent import networks as nw
from bgcb_jax.agent import update as ag
from bgcb_jax.agent.entropy import target_entropy
from bgcb_jax.agent.hparams import HParams
from bgcb_jax.agent.replay import Transition
from bgcb_jax.config import AgentConfig, ConfigError, EnvConfig, TrainConfig, validate
from bgcb_jax.training.learner import make_train

B1 = 0.9  # Adam's β1 (optax's default, the one optimizer() uses)


def _adam_state(opt_state) -> optax.ScaleByAdamState:
    found = [s for s in jax.tree.leaves(opt_state, is_leaf=lambda x: isinstance(
        x, optax.ScaleByAdamState)) if isinstance(s, optax.ScaleByAdamState)]
    assert len(found) == 1
    return found[0]


def _first_grad(opt_state):
    """The gradient of the first Adam step from zero moments: m = (1 − β1)·g."""
    adam = _adam_state(opt_state)
    assert int(adam.count) == 1
    return jax.tree.map(lambda m: m / (1.0 - B1), adam.mu)


def _flat(tree):
    return np.asarray(jax.flatten_util.ravel_pytree(tree)[0], np.float64)


def _rel(a, b) -> float:
    """‖a − b‖ / ‖b‖ over all leaves."""
    a, b = _flat(a), _flat(b)
    return float(np.linalg.norm(a - b) / np.linalg.norm(b))


def _policy_noise(key, batch):
    """ε of s as :func:`ag.update` draws it (its second key; the first is ε′ of s′)."""
    return L.draw_noise(jax.random.split(key)[1], batch.obs, ACT)


def _log_pi_u(actor, obs, u):
    """ln π(tanh u | s) by hand: Σ_j ln N(u_j; χ_j, σ_j) − ln(1 − tanh² u_j).

    ln(1 − tanh² u) = −2 ln cosh u = −2(|u| + ln(1 + e^(−2|u|)) − ln 2), which keeps float32
    precision where tanh saturates (1 − tanh² u itself loses it beyond |u| ≈ 5).
    """
    mean, log_std = nw.actor_apply(actor, obs)
    log_n = jax.scipy.stats.norm.logpdf(u, mean, jnp.exp(log_std))
    log_det = -2.0 * (jnp.abs(u) + jnp.log1p(jnp.exp(-2.0 * jnp.abs(u))) - jnp.log(2.0))
    return jnp.sum(log_n - log_det, axis=-1)


def _q_each(critic, obs, a):
    """[Q_θ1(s, a), Q_θ2(s, a)], each critic applied on its own (not through twin_q)."""
    module = nw.Critic(critic["VS1"]["kernel"].shape[-1], "VS1_ln" in critic)
    return [module.apply({"params": jax.tree.map(lambda x, i=i: x[i], critic)}, obs, a)
            for i in range(2)]


def _q_min(critic, obs, a):
    """min_i Q_θi(s, a) (eq 19)."""
    return jnp.minimum(*_q_each(critic, obs, a))


def _eq12_grad(actor, critic, obs, eps, alpha, q_path=True):
    """∇_φ J_π by eq 12: ∇_φ α ln π(a|s) at fixed a, plus (∇_a α ln π − ∇_a Q)·∇_φ f_φ(s, ε).

    Written in u = χ_φ(s) + σ_φ(s)⊙ε (a = tanh u is a bijection, so "fixed a" is "fixed u").
    ``q_path=False`` drops the −∇_a Q·∇_φ f term (what cutting Q's action path would give).
    """
    def u_of(p):
        mean, log_std = nw.actor_apply(p, obs)
        return mean + jnp.exp(log_std) * eps

    u, vjp = jax.vjp(u_of, actor)
    explicit = jax.grad(lambda p: alpha * jnp.mean(_log_pi_u(p, obs, u)))(actor)

    def through_action(u_):
        out = alpha * jnp.mean(_log_pi_u(actor, obs, u_))
        return out - jnp.mean(_q_min(critic, obs, jnp.tanh(u_))) if q_path else out

    (reparam,) = vjp(jax.grad(through_action)(u))
    return jax.tree.map(jnp.add, explicit, reparam)


# ----------------------------------------------------------------------------- actor (eqs 11–13)


def test_actor_step_uses_the_new_critics_and_eq12s_gradient():
    # A large critic step and a small α (so that Q, not the entropy term, dominates J_π): the
    # critics before and after the step then give clearly different actor gradients.
    s, batch, key = _state(), _batch(11), jax.random.PRNGKey(5)
    s = s.replace(log_alpha=jnp.float32(np.log(0.05)))
    hp = HP.replace(lr_critic=jnp.float32(0.1))
    new, m = _update(s, batch, key, hp)
    assert float(m["skipped"]) == 0.0
    eps, alpha = _policy_noise(key, batch), float(jnp.exp(s.log_alpha))
    applied = _first_grad(new.actor_opt)
    want = _eq12_grad(s.actor_params, new.critic_params, batch.obs, eps, alpha)
    stale = _eq12_grad(s.actor_params, s.critic_params, batch.obs, eps, alpha)
    cut = _eq12_grad(s.actor_params, new.critic_params, batch.obs, eps, alpha, q_path=False)
    # The check tells each wrong wiring apart from the right one by far more than rounding.
    assert _rel(stale, want) > 0.05 and _rel(cut, want) > 0.05
    assert _rel(applied, want) < 1e-5, (_rel(applied, want), _rel(applied, stale))
    # And φ_π is that gradient's Adam step (the actor's output layer is not touched later).
    pi, _ = ag._opt_step(s.actor_params, applied, s.actor_opt, hp.lr_actor)
    np.testing.assert_allclose(new.actor_params["SNr_GPi"]["kernel"], pi["SNr_GPi"]["kernel"],
                               rtol=1e-6, atol=1e-7)


# ----------------------------------------------------------------------------- H(π) on φ


def _entropy(actor, obs, eps) -> float:
    """H(π) = mean of −ln π(a|s) over the batch, a = tanh(χ + σ⊙ε)."""
    mean, log_std = nw.actor_apply(actor, obs)
    return float(-jnp.mean(_log_pi_u(actor, obs, mean + jnp.exp(log_std) * eps)))


def _rho_for(h) -> float:
    """ρ with H*(ρ) = h (eq 26 inverted)."""
    h_max, h_min = ACT * np.log(2.0), -float(ACT)
    return float((h_max - h) / (h_max - h_min))


def test_temperature_and_rho_measure_the_entropy_of_phi():
    s, batch, key = _state(), _batch(12), jax.random.PRNGKey(6)
    # A large cerebellar step, so that H(φ) and H(φ_π) differ by much more than ξ.
    hp = HP.replace(lambda_nu=jnp.float32(1.0))
    new, m = _update(s, batch, key, hp)
    assert float(m["skipped"]) == 0.0
    eps = _policy_noise(key, batch)
    phi = new.actor_params
    pi, _ = ag._opt_step(s.actor_params, _first_grad(new.actor_opt), s.actor_opt, hp.lr_actor)
    h_phi, h_pi = _entropy(phi, batch.obs, eps), _entropy(pi, batch.obs, eps)
    assert abs(h_phi - h_pi) > 10 * CFG.xi, (h_phi, h_pi)
    assert float(m["policy_entropy"]) == pytest.approx(h_phi, abs=1e-4)
    # Temperature (eq 22): the log α gradient is H(π) − H*(ρ), H(π) of φ.
    h_star = float(target_entropy(s.rho, ACT))
    assert float(m["target_entropy"]) == pytest.approx(h_star, abs=1e-6)
    g_alpha = float(_first_grad(new.alpha_opt))
    assert g_alpha == pytest.approx(h_phi - h_star, abs=1e-3), (g_alpha, h_pi - h_star)
    # ρ rule (eq 27): ρ grows where H*(ρ) is within ξ of H(φ), not where it is H(φ_π). The
    # actor, cerebellum and entropy of the update do not depend on ρ.
    for h, grows in ((h_phi, True), (h_pi, False)):
        rho = _rho_for(h)
        assert 0 < rho < 1
        st = s.replace(rho=jnp.float32(rho))
        out, m2 = _update(st, batch, key, hp)
        assert float(m2["policy_entropy"]) == pytest.approx(h_phi, abs=1e-4)
        if grows:
            assert float(out.rho) == pytest.approx(rho * CFG.iota, rel=1e-6)
            assert int(out.rho_counter) == 0
        else:
            assert float(out.rho) == float(st.rho) and int(out.rho_counter) == 1


# ----------------------------------------------------------------------------- |δ| (eq 30)


def test_td_abs_is_eq_30_on_a_hand_built_batch():
    s = _state(seed=3)
    k = jax.random.split(jax.random.PRNGKey(8), 4)
    # Target critics unlike the critics (another initialisation), α ≠ 1, mixed terminals.
    target = _state(seed=4).critic_params
    s = s.replace(target_critic_params=target, log_alpha=jnp.float32(np.log(0.3)))
    gamma, alpha = 0.9, 0.3
    hp = HP.replace(gamma=jnp.float32(gamma))
    batch = Transition(
        obs=jax.random.normal(k[0], (B, OBS)),
        action=jnp.tanh(jax.random.normal(k[1], (B, ACT))),
        reward=jnp.linspace(-2.0, 3.0, B),
        next_obs=jax.random.normal(k[2], (B, OBS)),
        terminal=jnp.arange(B) % 3 == 0,
    )
    key = k[3]
    got = np.asarray(jax.jit(ag.td_abs)(s, batch, key, hp))

    # By hand: a′ = tanh(χ + σ⊙ε′), ε′ drawn from the key as td_abs does.
    eps_next = jax.random.normal(key, (B, ACT))
    mean, log_std = nw.actor_apply(s.actor_params, batch.next_obs)
    u_next = mean + jnp.exp(log_std) * eps_next
    log_pi_next = _log_pi_u(s.actor_params, batch.next_obs, u_next)
    q_bar = _q_min(target, batch.next_obs, jnp.tanh(u_next))
    not_done = 1.0 - np.asarray(batch.terminal, np.float32)
    y = np.asarray(batch.reward) + gamma * not_done * np.asarray(q_bar - alpha * log_pi_next)
    q = _q_each(s.critic_params, batch.obs, batch.action)
    want = 0.5 * (np.abs(np.asarray(q[0]) - y) + np.abs(np.asarray(q[1]) - y))
    np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-5)
    # Terminal rows score against y = r alone.
    term, r = np.asarray(batch.terminal), np.asarray(batch.reward)
    assert term.any() and not term.all()
    np.testing.assert_allclose(
        got[term], 0.5 * sum(np.abs(np.asarray(qi)[term] - r[term]) for qi in q), rtol=1e-5)


# ----------------------------------------------------------------------------- sweep


def test_sweep_lr_actor_reaches_its_own_agent(env):
    # test_learner's config and program shapes: the persistent cache holds it after either test.
    assert TINY.env == EnvConfig()  # conftest's `env` fixture is TINY's arm
    train = jax.jit(jax.vmap(make_train(TINY, env)))
    key = jax.random.PRNGKey(0)
    keys = jnp.stack([key, key])
    hp = jax.tree.map(lambda x: jnp.stack([x, x]), HParams.from_config(TINY.agent))
    same, _ = train(keys, hp)
    swept, _ = train(keys, hp.replace(lr_actor=jnp.array([TINY.agent.lr_actor, 3e-3])))
    actor = lambda st, i: jax.tree.map(lambda x: x[i], st.agent.actor_params)  # noqa: E731
    # Same key, same hyperparameters: the same agent twice.
    assert _leaves_equal(actor(same, 0), actor(same, 1))
    # Same key, another lr_actor: agent 1's actor differs, agent 0 is untouched by it.
    assert _leaves_equal(actor(swept, 0), actor(same, 0))
    assert _rel(actor(swept, 1), actor(swept, 0)) > 1e-3
    assert int(swept.agent.num_updates[1]) == int(swept.agent.num_updates[0]) > 0


# ----------------------------------------------------------------------------- Adam reading


ADAM = dataclasses.replace(CFG, cerebellum_step="adam")


@jax.jit
def _update_adam(s, b, k, hp):
    return ag.update(s, b, k, hp, ADAM)


def test_config_rejects_an_unknown_cerebellum_step():
    cfg = TrainConfig(agent=dataclasses.replace(CFG, cerebellum_step="rmsprop"))
    with pytest.raises(ConfigError, match=r"agent.cerebellum_step: got 'rmsprop'; allowed: sgd"):
        validate(cfg)
    validate(TrainConfig(agent=ADAM))


def test_soft_log_std_bound_lets_the_entropy_pull_sigma_back():
    """With log σ pushed past its upper bound, the actor's objective (eq 11) has no gradient
    on the log σ head under the clip and one under the soft bound; the update takes the
    config's bound, and clip is the default."""
    s = _state()
    head = s.actor_params["SNr_GPi"]
    past = {**head, "bias": head["bias"].at[ACT:].set(8.0)}  # raw log σ = 8 > 2
    actor = {**s.actor_params, "SNr_GPi": past}
    obs = jnp.zeros((B, OBS))
    eps = jax.random.normal(jax.random.PRNGKey(1), (B, ACT))
    grads = {}
    for kind in ("clip", "soft"):
        g = jax.grad(lambda p, k=kind: L.actor_objective(p, s.critic_params, obs, eps, 1.0, k)[0])(
            actor)
        grads[kind] = np.asarray(g["SNr_GPi"]["bias"][ACT:])
    assert np.all(grads["clip"] == 0) and np.all(grads["soft"] != 0)
    assert AgentConfig().log_std_bound == "clip"
    with pytest.raises(ConfigError, match=r"agent.log_std_bound: got 'tanh'; allowed: clip"):
        validate(TrainConfig(agent=dataclasses.replace(CFG, log_std_bound="tanh")))


def test_config_rejects_an_unknown_daer_scoring():
    assert AgentConfig().daer_scoring == "update"
    with pytest.raises(ConfigError, match=r"agent.daer_scoring: got 'chunk'; allowed: update"):
        validate(TrainConfig(agent=dataclasses.replace(CFG, daer_scoring="chunk")))


def test_a_config_is_checked_once():
    """The command line's check and the start-up's are one: a config that passed is
    remembered; one that failed is checked again; a mutable field is checked, not kept."""
    from bgcb_jax import config as config_lib

    cfg = TrainConfig(agent=dataclasses.replace(CFG, lambda_nu=0.123))
    before = config_lib._remembered.cache_info()
    assert validate(cfg) is cfg and validate(cfg) is cfg
    after = config_lib._remembered.cache_info()
    assert (after.misses - before.misses, after.hits - before.hits) == (1, 1)
    bad = TrainConfig(agent=dataclasses.replace(CFG, lambda_nu=-1.0))
    for _ in range(2):
        with pytest.raises(ConfigError, match="agent.lambda_nu"):
            validate(bad)
    listed = dataclasses.replace(cfg, env=dataclasses.replace(cfg.env, center=[0.1, 0.2]))
    assert validate(listed) is listed
    with pytest.raises(ConfigError, match="env.center"):
        validate(dataclasses.replace(cfg, env=dataclasses.replace(cfg.env, center=[0.1])))


def test_adam_cerebellar_step_carries_its_moments():
    s, batch, key = _state(ADAM), _batch(13), jax.random.PRNGKey(7)
    psi_shapes = jax.tree.map(jnp.shape, nw.split_psi(s.actor_params)[0])
    assert jax.tree.map(jnp.shape, s.psi_opt.mu) == psi_shapes and int(s.psi_opt.count) == 0
    assert jax.tree.leaves(_state().psi_opt) == []  # the plain step keeps no state
    new, m = _update_adam(s, batch, key, HP)
    assert float(m["skipped"]) == 0.0 and int(new.psi_opt.count) == 1
    # φ − φ_π on ψ is −λ_ν·m̂/(√v̂ + ε) of the carried moments; the rest of φ is φ_π.
    pi, _ = ag._opt_step(s.actor_params, _first_grad(new.actor_opt), s.actor_opt, HP.lr_actor)
    g = jax.tree.map(lambda mu: mu / (1.0 - B1), new.psi_opt.mu)
    direction, _ = optax.scale_by_adam(eps_root=L.PSI_ADAM_EPS_ROOT).update(
        g, optax.scale_by_adam().init(g))
    want = jax.tree.map(lambda p, d: p - HP.lambda_nu * d, nw.split_psi(pi)[0], direction)
    got = nw.split_psi(new.actor_params)[0]
    for a, b in zip(jax.tree.leaves(got), jax.tree.leaves(want), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-7)
    # A step of Adam's size: ≈ λ_ν per coordinate where the gradient is not zero.
    step = _flat(got) - _flat(nw.split_psi(pi)[0])
    moved = np.abs(_flat(g)) > 0
    assert np.median(np.abs(step[moved])) == pytest.approx(float(HP.lambda_nu), rel=0.05)
    # The guard: a non-finite batch leaves the moments (and all else) as they were.
    bad = batch.replace(reward=batch.reward.at[0].set(jnp.nan))
    kept, m_bad = _update_adam(new, bad, key, HP)
    assert float(m_bad["skipped"]) == 1.0 and _leaves_equal(kept.psi_opt, new.psi_opt)
    again, _ = _update_adam(kept, _batch(14), key, HP)
    assert int(again.psi_opt.count) == 2 and not _leaves_equal(again.psi_opt, new.psi_opt)
    # ω learns through the Adam-normalised step.
    assert not _leaves_equal(new.cerebellum_params, s.cerebellum_params)


# ----------------------------------------------------------------------------- bounded step


BOUNDED = dataclasses.replace(CFG, cerebellum_max_step=0.1)


@jax.jit
def _update_bounded(s, b, k, hp):
    return ag.update(s, b, k, hp, BOUNDED)


def test_the_bound_shortens_a_long_cerebellar_step_to_its_norm_and_no_other():
    """With λ_ν large enough for a step far past the bound, the update moves ψ by the bound
    (beyond the actor's Adam step, which the step is taken from); under the bound the bounded
    program equals the free one bit for bit, and a sweep's 0 turns the bound off."""
    s, batch, key = _state(BOUNDED), _batch(21), jax.random.PRNGKey(3)
    long_hp = HP.replace(lambda_nu=jnp.float32(1e3), cerebellum_max_step=jnp.float32(0.1))
    _, m_free = _update(s, batch, key, long_hp)
    new, m = _update_bounded(s, batch, key, long_hp)
    assert float(m_free["cerebellar_step"]) > 10 * 0.1
    assert float(m["cerebellar_step"]) == pytest.approx(0.1, rel=1e-5)
    assert (float(m["cerebellar_step_bounded"]), float(m_free["cerebellar_step_bounded"])) == (1, 0)
    pi, _ = ag._opt_step(s.actor_params, _first_grad(new.actor_opt), s.actor_opt, HP.lr_actor)
    moved = _flat(nw.split_psi(new.actor_params)[0]) - _flat(nw.split_psi(pi)[0])
    assert float(np.linalg.norm(moved)) == pytest.approx(0.1, rel=1e-3)
    assert float(m_free["skipped"]) == 0.0 and float(m["skipped"]) == 0.0
    for hp in (HP.replace(cerebellum_max_step=jnp.float32(0.1)),  # a short step
               long_hp.replace(cerebellum_max_step=jnp.float32(0.0))):  # no bound
        a, ma = _update(s, batch, key, hp)
        b, mb = _update_bounded(s, batch, key, hp)
        assert _leaves_equal(a, b) and float(ma["cerebellar_step"]) == float(mb["cerebellar_step"])
        assert float(mb["cerebellar_step_bounded"]) == 0.0
