"""The BG–CB agent: its state pytree and one update (paper §3.2–3.3, eqs 4–27; design.md §4–§5).

One :func:`update`, in the order of design.md §4:

1. critics θ1, θ2 on J_Q (eqs 4–6), Adam;
2. actor φ → φ_π on J_π (eqs 11–13), Adam, against the critics just updated;
3. cerebellar step φ_π → φ: ψ ← ψ − λ_ν·d(∇_ψ μ_ω(ν_ψ(s))) (eqs 14–16), d the gradient
   itself (``cfg.cerebellum_step = "sgd"``) or its Adam normalisation (``"adam"``, own moments);
4. cerebellum ω on ΔJ_π (eqs 17–18), Adam, the gradient through step 3;
5. temperature log α (eqs 22–23), Adam, target H*(ρ) (eq 26) or a fixed H*;
6. the ρ rule (eq 27);
7. Polyak target critics θ̄ ← τθ + (1 − τ)θ̄.

Steps 3–4 run only if ``cfg.use_cerebellum``; steps 5's H*(ρ) and 6 only if
``cfg.adaptive_entropy`` (Python switches, so each ablation compiles its own program).

Choices where the paper is silent:

* Steps 1, 2 and 4 share one noise draw ε for s (eq 17 needs the same ε in both J_π terms); the
  target action a′ uses its own ε′.
* H(π) for the temperature loss and the ρ rule is measured after steps 2–4, on the policy φ that
  will act next, with the same ε (one extra actor forward pass).
* Learning rates, λ_ν, γ and τ come from :class:`~bgcb_jax.agent.hparams.HParams` at run time (so
  ``jax.vmap`` can sweep them). Each of the four optimisers is the optax chain of
  :func:`optimizer`: Adam (β = 0.9, 0.999, ε = 1e-8) and the learning rate, injected as a
  traced value at every step (so it needs no optimiser state).
* ``hp.actor_ema`` > 0 keeps a Polyak copy of the acting actor φ, ``r·copy + (1 − r)·φ`` after
  each update, which evaluation and the published policy use (:attr:`AgentState.policy`); at 0
  the copy equals φ exactly.
* ``cfg.cerebellum_step = "adam"``: the cerebellar step's Adam moments (:attr:`AgentState.psi_opt`)
  advance once per update; ∇_ω (eq 18) flows through this update's moments, the earlier ones
  are constants.
* n-step rows (``batch.discount``) bootstrap with their own γ^m (design.md §12).
* Non-finite guard: if any loss, gradient or resulting parameter of an update is not finite, the
  whole update is dropped (every parameter, optimiser state, log α, ρ and its counter, targets)
  and ``skipped_updates`` grows by one. ``num_updates`` counts every call, skipped ones included.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import optax
from flax import struct

from bgcb_jax.agent import losses as L
from bgcb_jax.agent import networks as nw
from bgcb_jax.agent.entropy import target_entropy, update_rho
from bgcb_jax.agent.hparams import HParams
from bgcb_jax.config import AgentConfig


def optimizer(lr) -> optax.GradientTransformation:
    """Adam, then the step −lr·update; ``lr`` may be traced."""
    return optax.chain(optax.scale_by_adam(), optax.scale_by_learning_rate(lr))


def _opt_step(params, grads, opt_state, lr):
    """One optax step of :func:`optimizer`: (new params, new optimiser state)."""
    updates, opt_state = optimizer(lr).update(grads, opt_state, params)
    return optax.apply_updates(params, updates), opt_state


METRIC_NAMES = (
    "critic_loss",
    "actor_loss",
    "alpha_loss",
    "cerebellum_loss",
    "alpha",
    "policy_entropy",
    "target_entropy",
    "rho",
    "q_mean",
    "skipped",
    "log_std_at_bound",
    "saturated_actions",
    *L.STEP_METRICS,
)
"""Per-update metrics. ``log_std_at_bound``: the share of the minibatch's log σ entries at a
bound of :func:`networks.actor_apply` (where a hard clip passes no gradient);
``saturated_actions``: the share of sampled action entries with |a| > :data:`SATURATED`
(tanh's gradient there is below 0.002), both under the policy φ that acts next;
``cerebellar_step``: the global norm ‖λ_ν·d‖ of the cerebellar step on ψ (eq 15), after the
bound ``cerebellum_max_step`` where there is one, and ``cerebellar_step_bounded``: 1 where that
bound shortened the step (a chunk's mean: the share of its updates), both 0 with the
cerebellum ablated."""

SATURATED = 0.999
"""|a| above which an action entry counts as saturated."""


@struct.dataclass
class AgentState:
    """Everything of the learner that changes during training (design.md §7)."""

    actor_params: Any
    """φ: DS, GPe, STN (= ψ) and SNr_GPi."""
    actor_ema_params: Any
    """Polyak copy of φ for evaluation (equal to φ when ``actor_ema`` = 0)."""
    critic_params: Any
    """(θ1, θ2) stacked on a leading axis of 2."""
    target_critic_params: Any
    """(θ̄1, θ̄2), same layout."""
    cerebellum_params: Any
    """ω: MF, GC, PC, DCN (kept, unchanged, when the cerebellum is ablated)."""
    actor_opt: Any
    critic_opt: Any
    cerebellum_opt: Any
    psi_opt: Any
    """State of the cerebellar step's direction on ψ (eq 15): Adam moments of ∇_ψ μ_ω with
    ``cerebellum_step = "adam"``, empty (no leaves) with ``"sgd"``."""
    alpha_opt: Any
    log_alpha: jnp.ndarray
    rho: jnp.ndarray
    """Dopamine proportion ρ (float32)."""
    rho_counter: jnp.ndarray
    """Updates since ρ last changed (int32)."""
    num_updates: jnp.ndarray
    """Calls to :func:`update` (int32), skipped ones included."""
    skipped_updates: jnp.ndarray
    """Updates dropped by the non-finite guard (int32)."""

    @property
    def policy(self):
        """The actor parameters that evaluation and published policies use."""
        return self.actor_ema_params


def init_agent(key, cfg: AgentConfig, obs_dim: int, act_dim: int) -> AgentState:
    """Fresh parameters (flax default initialisers), Adam states, log α and ρ from ``cfg``."""
    k_actor, k_critic, k_cb = jax.random.split(key, 3)
    actor = nw.init_actor(k_actor, obs_dim, act_dim, cfg.hidden)
    critic = nw.init_twin_critic(k_critic, obs_dim, act_dim, cfg.hidden, cfg.critic_layernorm)
    cb = nw.init_cerebellum(k_cb, cfg.hidden, cfg.hidden)
    log_alpha = jnp.asarray(cfg.init_log_alpha, jnp.float32)
    i32 = lambda v: jnp.asarray(v, jnp.int32)  # noqa: E731
    opt = optimizer(0.0)  # the learning rate holds no state
    return AgentState(
        actor_params=actor,
        actor_ema_params=jax.tree.map(jnp.copy, actor),
        critic_params=critic,
        # A copy, not an alias, so a caller may donate the state's buffers.
        target_critic_params=jax.tree.map(jnp.copy, critic),
        cerebellum_params=cb,
        actor_opt=opt.init(actor),
        critic_opt=opt.init(critic),
        cerebellum_opt=opt.init(cb),
        psi_opt=L.psi_step_transform(cfg.cerebellum_step).init(nw.split_psi(actor)[0]),
        alpha_opt=optimizer(0.0).init(log_alpha),
        log_alpha=log_alpha,
        rho=jnp.asarray(cfg.rho_init, jnp.float32),
        rho_counter=i32(0),
        num_updates=i32(0),
        skipped_updates=i32(0),
    )


def discount(batch, hp: HParams):
    """The TD target's discount: each row's γ^m for n-step transitions, else γ."""
    return hp.gamma if batch.discount is None else batch.discount


def _all_finite(*trees) -> jnp.ndarray:
    """Whether every element of every leaf is finite, in one pass over their concatenation."""
    leaves = [jnp.ravel(x).astype(jnp.float32) for t in trees for x in jax.tree.leaves(t)]
    return jnp.all(jnp.isfinite(jnp.concatenate(leaves)))


def update(
    state: AgentState, batch, key, hp: HParams, cfg: AgentConfig
) -> tuple[AgentState, dict[str, jnp.ndarray]]:
    """One gradient update of every learner (design.md §4) on a minibatch; ``cfg`` is static.

    Returns the new state and scalar metrics named in :data:`METRIC_NAMES` (``skipped`` is 1.0
    when the non-finite guard dropped this update, and the loss metrics then show why).
    """
    act_dim = nw.action_dim(state.actor_params)
    k_next, k_pi = jax.random.split(key)
    eps_next = L.draw_noise(k_next, batch.next_obs, act_dim)
    eps = L.draw_noise(k_pi, batch.obs, act_dim)
    alpha = jnp.exp(state.log_alpha)

    # 1. critics (eqs 4–6)
    (c_loss, (_, q)), g_c = jax.value_and_grad(L.critic_loss, has_aux=True)(
        state.critic_params,
        state.target_critic_params,
        state.actor_params,
        batch,
        eps_next,
        alpha,
        discount(batch, hp),
        cfg.log_std_bound,
    )
    critic, critic_opt = _opt_step(state.critic_params, g_c, state.critic_opt, hp.lr_critic)

    # 2. actor, first update → φ_π (eqs 11–13)
    (a_loss, _), g_a = jax.value_and_grad(L.actor_objective, has_aux=True)(
        state.actor_params, critic, batch.obs, eps, alpha, cfg.log_std_bound
    )
    actor_pi, actor_opt = _opt_step(state.actor_params, g_a, state.actor_opt, hp.lr_actor)

    # 3–4. cerebellar correction φ_π → φ (eqs 14–16) and cerebellum learning (eqs 17–18)
    if cfg.use_cerebellum:
        max_step = hp.cerebellum_max_step if cfg.cerebellum_max_step > 0 else None
        (cb_loss, (actor, psi_opt, step_stats)), g_w = jax.value_and_grad(
            L.cerebellum_objective, has_aux=True
        )(state.cerebellum_params, actor_pi, critic, batch.obs, eps, alpha, hp.lambda_nu,
          cfg.cerebellum_step, state.psi_opt, cfg.log_std_bound, max_step)
        cb, cb_opt = _opt_step(state.cerebellum_params, g_w, state.cerebellum_opt,
                               hp.lr_cerebellum)
    else:
        cb_loss, actor, g_w, psi_opt = jnp.zeros(()), actor_pi, None, state.psi_opt
        step_stats = {k: jnp.zeros(()) for k in L.STEP_METRICS}
        cb, cb_opt = state.cerebellum_params, state.cerebellum_opt

    # 5. temperature (eqs 22–23) against H*(ρ) (eq 26) or the fixed target
    mean_pi, log_std = nw.actor_apply(actor, batch.obs, cfg.log_std_bound)
    a_pi, logp = L.squashed_gaussian(mean_pi, log_std, eps)
    entropy = -jnp.mean(logp)
    if cfg.adaptive_entropy:
        h_target = target_entropy(state.rho, act_dim, cfg.entropy_max)
    else:
        h_target = jnp.asarray(cfg.target_entropy, jnp.float32)
    al_loss, g_al = jax.value_and_grad(L.temperature_loss)(state.log_alpha, logp, h_target)
    log_alpha, alpha_opt = _opt_step(state.log_alpha, g_al, state.alpha_opt, hp.lr_alpha)

    # 6. dopamine proportion (eq 27)
    if cfg.adaptive_entropy:
        rho, rho_counter = update_rho(
            state.rho, state.rho_counter, entropy, act_dim, cfg.iota, cfg.xi, cfg.kappa,
            cfg.entropy_max)
    else:
        rho, rho_counter = state.rho, state.rho_counter

    # 7. Polyak target critics
    target = optax.incremental_update(critic, state.target_critic_params, hp.tau)

    finite = _all_finite(
        c_loss, a_loss, cb_loss, al_loss, g_c, g_a, g_w, g_al, critic, actor, cb, psi_opt,
        log_alpha
    )
    # the copy's rate r on the old copy: r·copy + (1 − r)·φ
    actor_ema = optax.incremental_update(state.actor_ema_params, actor, hp.actor_ema)
    proposed = state.replace(
        actor_params=actor,
        actor_ema_params=actor_ema,
        critic_params=critic,
        target_critic_params=target,
        cerebellum_params=cb,
        actor_opt=actor_opt,
        critic_opt=critic_opt,
        cerebellum_opt=cb_opt,
        psi_opt=psi_opt,
        alpha_opt=alpha_opt,
        log_alpha=log_alpha,
        rho=rho,
        rho_counter=rho_counter,
    )
    new = jax.tree.map(lambda n, o: jnp.where(finite, n, o), proposed, state)
    new = new.replace(
        num_updates=state.num_updates + 1,
        skipped_updates=state.skipped_updates + (~finite).astype(jnp.int32),
    )
    metrics = {
        "critic_loss": c_loss,
        "actor_loss": a_loss,
        "alpha_loss": al_loss,
        "cerebellum_loss": cb_loss,
        "alpha": jnp.exp(new.log_alpha),
        "policy_entropy": entropy,
        "target_entropy": h_target,
        "rho": new.rho,
        "q_mean": jnp.mean(q),
        "skipped": (~finite).astype(jnp.float32),
        "log_std_at_bound": jnp.mean(nw.at_log_std_bound(log_std).astype(jnp.float32)),
        "saturated_actions": jnp.mean((jnp.abs(a_pi) > SATURATED).astype(jnp.float32)),
        **step_stats,
    }
    return new, metrics


def td_abs(state: AgentState, batch, key, hp: HParams,
           log_std_bound: str = "clip") -> jnp.ndarray:
    """Per-sample |δ| (eq 30) under the current critics, targets, actor and α; DAER's td_fn
    (``log_std_bound``: ``AgentConfig.log_std_bound``)."""
    eps_next = L.draw_noise(key, batch.next_obs, nw.action_dim(state.actor_params))
    _, (td, _) = L.critic_loss(
        state.critic_params,
        state.target_critic_params,
        state.actor_params,
        batch,
        eps_next,
        jnp.exp(state.log_alpha),
        discount(batch, hp),
        log_std_bound,
    )
    return td


def policy_action(actor_params, obs, key, deterministic: bool,
                  log_std_bound: str = "clip") -> jnp.ndarray:
    """Action in [−1, 1]^|A|: tanh(χ_φ(s)) if ``deterministic`` (evaluation), else a sample."""
    if deterministic:
        return L.deterministic_action(actor_params, obs)
    return L.sample_action_key(actor_params, obs, key, log_std_bound)[0]
