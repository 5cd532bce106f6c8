"""Loss functions of one update (paper eqs 4–23; design.md §4), pure functions of parameter pytrees.

Each function takes the noise ε explicitly, so one draw can be shared between objectives (eq 17
requires J_π(φ) and J_π(φ_π) under the same ε). α enters the critic and actor objectives as a
constant (it is learned only by the temperature loss). A batch is any object with ``obs``,
``action``, ``reward``, ``next_obs``, ``terminal`` (see :class:`bgcb_jax.agent.replay.Transition`).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import optax

from bgcb_jax.agent import networks as nw
from bgcb_jax.config import CEREBELLUM_STEPS, ConfigError

_LOG_2PI = jnp.log(2.0 * jnp.pi)


# ----------------------------------------------------------------------------- policy (eq 10)


def squashed_gaussian(mean, log_std, eps):
    """a = tanh(χ + σ⊙ε) and ln π(a|s) (eq 10), with the change-of-variables term of the tanh.

    ln π(a|s) = Σ_j [ln N(u_j; χ_j, σ_j) − ln(1 − tanh²u_j)], u = χ + σ⊙ε; the last term is
    written as 2(ln 2 − u − softplus(−2u)), which stays finite where tanh saturates.
    """
    u = mean + jnp.exp(log_std) * eps
    log_normal = -0.5 * eps**2 - log_std - 0.5 * _LOG_2PI
    log_det = 2.0 * (jnp.log(2.0) - u - jax.nn.softplus(-2.0 * u))
    return jnp.tanh(u), jnp.sum(log_normal - log_det, axis=-1)


def sample_action(actor_params, obs, eps, log_std_bound: str = "clip"):
    """(a, ln π(a|s)) for explicit noise ε ~ N(0, 1) of the action's shape: a = f_φ(s, ε) (eq 9);
    log σ held by ``networks.bound_log_std(·, log_std_bound)``."""
    mean, log_std = nw.actor_apply(actor_params, obs, log_std_bound)
    return squashed_gaussian(mean, log_std, eps)


def draw_noise(key, obs, action_dim: int):
    """ε ~ N(0, 1) for a batch of observations [..., obs_dim] → [..., action_dim]."""
    return jax.random.normal(key, (*obs.shape[:-1], action_dim), obs.dtype)


def sample_action_key(actor_params, obs, key, log_std_bound: str = "clip"):
    """(a, ln π(a|s)) with ε drawn from ``key``."""
    eps = draw_noise(key, obs, nw.action_dim(actor_params))
    return sample_action(actor_params, obs, eps, log_std_bound)


def deterministic_action(actor_params, obs):
    """The evaluation action tanh(χ_φ(s)) (design.md §4)."""
    return jnp.tanh(nw.actor_apply(actor_params, obs)[0])


# ----------------------------------------------------------------------------- critics (eqs 4–6)


def td_target(actor_params, target_critic_params, batch, eps_next, alpha, discount,
              log_std_bound: str = "clip"):
    """ŷ = r + γ(1 − terminal)(min_i Q_θ̄i(s′, a′) − α ln π(a′|s′)), a′ = f_φ(s′, ε′) (eqs 4, 20).

    Under stop_gradient. ``discount`` is γ (a scalar) for one-step transitions; for n-step
    transitions (design.md §12) it is each row's γ^m, with ``batch.reward`` the discounted sum
    of the m rewards and s′ the state m steps on. ``terminal`` is False at a time-limit
    truncation, so ŷ bootstraps through it (design.md §2). ``log_std_bound`` is
    :func:`sample_action`'s.
    """
    a_next, logp_next = sample_action(actor_params, batch.next_obs, eps_next, log_std_bound)
    q_next = jnp.min(nw.twin_q(target_critic_params, batch.next_obs, a_next), axis=0)
    not_done = 1.0 - batch.terminal.astype(q_next.dtype)
    y = batch.reward + discount * not_done * (q_next - alpha * logp_next)
    return jax.lax.stop_gradient(y)


def critic_loss(critic_params, target_critic_params, actor_params, batch, eps_next, alpha,
                discount, log_std_bound: str = "clip"):
    """J_Q(θ1, θ2) (eqs 4–5) → (loss, (|δ| [B], Q [2, B])).

    loss = mean over the batch and both critics of ½(Q_θi(s, a) − ŷ)²; its gradient is eq 5.
    |δ| = ½ Σ_i |Q_θi(s, a) − ŷ| per sample (eq 30). ``discount`` and ``log_std_bound`` are
    :func:`td_target`'s.
    """
    y = td_target(actor_params, target_critic_params, batch, eps_next, alpha, discount,
                  log_std_bound)
    q = nw.twin_q(critic_params, batch.obs, batch.action)
    delta = q - y[None]
    return jnp.mean(0.5 * delta**2), (jnp.mean(jnp.abs(delta), axis=0), q)


# ----------------------------------------------------------------------------- actor (eq 11)


def actor_objective(actor_params, critic_params, obs, eps, alpha, log_std_bound: str = "clip"):
    """J_π(φ) = E[α ln π(f_φ(s, ε)|s) − min_i Q_θi(s, f_φ(s, ε))] (eqs 11, 19) → (J, H(π)).

    H(π) = the batch mean of −ln π(a|s) for the same actions (design.md §5); ``log_std_bound``
    is :func:`sample_action`'s.
    """
    a, logp = sample_action(actor_params, obs, eps, log_std_bound)
    q = jnp.min(nw.twin_q(critic_params, obs, a), axis=0)
    return jnp.mean(alpha * logp - q), -jnp.mean(logp)


# ----------------------------------------------------------------------------- cerebellum


PSI_ADAM_EPS_ROOT = 1e-16
"""ε_root of the Adam reading of the cerebellar step: Adam's denominator is √(v̂ + ε_root) + ε."""


def psi_step_transform(kind: str) -> optax.GradientTransformation:
    """The direction d(g) of the cerebellar step ψ ← ψ − λ_ν·d (eq 15), g = ∇_ψ μ_ω(ν_ψ(s)).

    ``"sgd"``: d = g (``optax.identity``, no state; eq 15 as written). ``"adam"``:
    ``optax.scale_by_adam`` (β = 0.9, 0.999, ε = 1e-8), d = m̂/(√(v̂ + ε_root) + ε) with its own
    moments of g; plain jnp, so differentiable in g. ε_root = :data:`PSI_ADAM_EPS_ROOT` keeps
    the derivative of the square root finite where a coordinate of g and of v is exactly 0 (a
    ReLU unit dead on the whole batch), which eq 18 differentiates through (∞·0 would be NaN);
    next to ε it changes no step measurably.
    """
    if kind == "sgd":
        return optax.identity()
    if kind == "adam":
        return optax.scale_by_adam(eps_root=PSI_ADAM_EPS_ROOT)
    allowed = " | ".join(CEREBELLUM_STEPS)
    raise ConfigError(f"agent.cerebellum_step: got {kind!r}; allowed: {allowed}")


STEP_METRICS = ("cerebellar_step", "cerebellar_step_bounded")
"""The names of :func:`cerebellar_step`'s metrics, in the update's metrics (``agent.update``)."""


def clip_step(step, max_step):
    """(the step λ_ν·d scaled down to global norm ``max_step`` where it is longer
    (``optax.clip_by_global_norm``), 1.0 where it was shortened else 0.0); ``max_step`` may be
    traced, and 0 returns the step as it is. Both branches keep finite derivatives, a step of
    zero included, for eq 18 differentiates through the step: optax ≥ 0.2.9 masks the unused
    branch before its square root and division (``pyproject.toml``'s floor)."""
    on = max_step > 0
    clipped, _ = optax.clip_by_global_norm(jnp.where(on, max_step, 1.0)).update(
        step, optax.EmptyState())
    longer = on & (optax.tree.norm(step, squared=True) > jnp.square(max_step))
    return (jax.tree.map(lambda c, t: jnp.where(on, c, t), clipped, step),
            longer.astype(jnp.float32))


def cerebellar_step(actor_params, cb_params, s, lambda_nu, kind: str = "sgd", step_state=None,
                    max_step=None):
    """φ from φ_π (eqs 14–16): ψ ← ψ − λ_ν·d(∇_ψ mean_s μ_ω(ν_ψ(s))) → (φ, new step state,
    the step's metrics: ``cerebellar_step``, its global norm ‖ψ_new − ψ‖, and
    ``cerebellar_step_bounded``, 1.0 where the bound shortened it, else 0.0).

    d is :func:`psi_step_transform` (``kind``) and ``step_state`` its state (None: a fresh
    one); φ∖ψ is passed through as is. ``max_step``: the bound of :func:`clip_step` (a
    departure), or None for eq 15 as written, with no operations for a bound. φ is a
    differentiable function of ω (eq 18 differentiates it): g depends on ω, and under
    ``"adam"`` so do the moments built from it.
    """
    psi, rest = nw.split_psi(actor_params)

    def cerebellar_output(psi_):
        x = nw.actor_features(nw.merge_psi(psi_, rest), s)
        return jnp.mean(nw.cerebellum_apply(cb_params, x))

    grads = jax.grad(cerebellar_output)(psi)
    tx = psi_step_transform(kind)
    direction, step_state = tx.update(grads, tx.init(psi) if step_state is None else step_state)
    step = jax.tree.map(lambda d: lambda_nu * d, direction)
    bounded = jnp.zeros((), jnp.float32)
    if max_step is not None:
        step, bounded = clip_step(step, max_step)
    new_psi = jax.tree.map(lambda p, d: p - d, psi, step)
    stats = dict(zip(STEP_METRICS, (optax.tree.norm(step), bounded), strict=True))
    return nw.merge_psi(new_psi, rest), step_state, stats


def cerebellum_objective(cb_params, actor_params_pi, critic_params, obs, eps, alpha, lambda_nu,
                         kind: str = "sgd", step_state=None, log_std_bound: str = "clip",
                         max_step=None):
    """ΔJ_π = tanh(J_π(φ) − J_π(φ_π)) (eq 17), φ = cerebellar_step(φ_π, ω) → (ΔJ, (φ, step
    state, step metrics)).

    Same ε and critics in both terms. ∇_ω ΔJ (eq 18) flows through the cerebellar step (second
    order); J_π(φ_π) does not depend on ω and is the baseline. ``kind``, ``step_state`` and
    ``max_step`` are those of :func:`cerebellar_step`, ``log_std_bound``
    :func:`actor_objective`'s; the new step state and the step's metrics are returned with φ.
    """
    phi, step_state, stats = cerebellar_step(actor_params_pi, cb_params, obs, lambda_nu, kind,
                                             step_state, max_step)
    j_phi, _ = actor_objective(phi, critic_params, obs, eps, alpha, log_std_bound)
    j_pi, _ = actor_objective(actor_params_pi, critic_params, obs, eps, alpha, log_std_bound)
    return jnp.tanh(j_phi - jax.lax.stop_gradient(j_pi)), (phi, step_state, stats)


# ----------------------------------------------------------------------------- temperature


def temperature_loss(log_alpha, log_prob, target_entropy):
    """J(α) of eq 22 on log α: mean[−log α · (ln π(a|s) + H*)], ln π detached.

    Its gradient, H(π) − H*, has the sign of eq 22's gradient wrt α (α > 0), so α falls when
    the policy entropy exceeds the target and rises when it is below (eq 23). Learning log α
    keeps α positive (as in SAC's reference implementations).
    """
    return -jnp.mean(log_alpha * (jax.lax.stop_gradient(log_prob) + target_entropy))
