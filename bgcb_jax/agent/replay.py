"""Replay buffer D and dopaminergic experience replay, DAER (paper §3.4, eqs 28–31; design.md §6).

D is a ring buffer in insertion order across all environments. The k-th newest transition
(k = 0 the newest) lives at row ``(ptr − 1 − k) mod capacity``; until the buffer first wraps the
filled rows are ``[0, size)``.

DAER draws a minibatch of m transitions from two sets:

* B_r (eq 28): the newest n_Br = min(⌊n_D·ρ⌋, n_r, |D|) transitions (at least 1);
* B_o (eq 29–30): of the newest min(2m, |D|) transitions, the m with the largest |δ| (eq 30);
* eq 31: n_o = ⌈m·ρ/Γ⌉ uniformly (with replacement) from B_o and m − n_o = ⌊m(1 − ρ/Γ)⌋
  uniformly from B_r.

Every shape is static under jit: fixed-size index arrays are drawn for both sets and each of
the m positions picks one by ``arange(m) < n_o``. The first n_o rows of a DAER batch are the
B_o draws.
"""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp
from flax import struct


@struct.dataclass
class Transition:
    """(s, a, r, s′, terminal); arrays with any leading batch axes."""

    obs: jnp.ndarray
    action: jnp.ndarray
    reward: jnp.ndarray
    next_obs: jnp.ndarray
    terminal: jnp.ndarray
    """True only for a true terminal state; a time-limit truncation is stored as False."""
    discount: jnp.ndarray | None = None
    """The TD target's discount of ``next_obs``, per transition: γ^m of an m-step transition
    (``agent.n_step`` > 1, design.md §12, ``reward`` then the discounted sum of its m
    rewards); None for one-step transitions, whose discount is γ."""


@struct.dataclass
class ReplayBuffer:
    """Ring buffer: arrays with a leading capacity axis; ``ptr`` is the next row to write."""

    obs: jnp.ndarray
    action: jnp.ndarray
    reward: jnp.ndarray
    next_obs: jnp.ndarray
    terminal: jnp.ndarray
    ptr: jnp.ndarray
    size: jnp.ndarray
    discount: jnp.ndarray | None = None
    """Per-row discount γ^m (n-step transitions, design.md §12); None for one-step rows."""

    @property
    def capacity(self) -> int:
        return self.obs.shape[0]


def init(capacity: int, obs_dim: int, act_dim: int, discount: bool = False) -> ReplayBuffer:
    """An empty buffer of ``capacity`` rows (float32 data, bool terminal); ``discount``: with
    a per-row discount column (n-step transitions)."""
    f = lambda *shape: jnp.zeros((capacity, *shape), jnp.float32)  # noqa: E731
    return ReplayBuffer(
        obs=f(obs_dim),
        action=f(act_dim),
        reward=f(),
        next_obs=f(obs_dim),
        terminal=jnp.zeros((capacity,), bool),
        ptr=jnp.zeros((), jnp.int32),
        size=jnp.zeros((), jnp.int32),
        discount=f() if discount else None,
    )


def _rows(buf: ReplayBuffer) -> Transition:
    return Transition(buf.obs, buf.action, buf.reward, buf.next_obs, buf.terminal,
                      buf.discount)


def gather(buf: ReplayBuffer, idx) -> Transition:
    """The transitions at physical rows ``idx``."""
    return jax.tree.map(lambda x: x[idx], _rows(buf))


def insert(buf: ReplayBuffer, tr: Transition, valid) -> ReplayBuffer:
    """Append N transitions (leading axis N) in order, skipping rows whose ``valid`` is False.

    Invalid rows (a physics state that is not finite, design.md §2) are never written: valid rows
    are compacted in their original order (cumsum positions) and scattered with
    ``mode='drop'`` at an out-of-range row for the invalid ones; ``ptr`` advances by the number
    written. N must not exceed the capacity.
    """
    n = tr.obs.shape[0]
    cap = buf.capacity
    if n > cap:
        raise ValueError(f"insert: {n} transitions exceed the buffer capacity {cap}")
    valid = jnp.asarray(valid, bool)
    pos = jnp.cumsum(valid.astype(jnp.int32)) - 1
    rows = jnp.where(valid, (buf.ptr + pos) % cap, cap)
    n_valid = valid.sum().astype(jnp.int32)

    def put(dst, src):
        return dst.at[rows].set(src.astype(dst.dtype), mode="drop")

    new = jax.tree.map(put, _rows(buf), tr)
    return buf.replace(
        obs=new.obs,
        action=new.action,
        reward=new.reward,
        next_obs=new.next_obs,
        terminal=new.terminal,
        discount=new.discount,
        ptr=((buf.ptr + n_valid) % cap).astype(jnp.int32),
        size=jnp.minimum(buf.size + n_valid, cap).astype(jnp.int32),
    )


def newest_rows(buf: ReplayBuffer, k) -> jnp.ndarray:
    """Physical row of the k-th newest transition (k = 0 the newest)."""
    return (buf.ptr - 1 - k) % buf.capacity


def sample_uniform(buf: ReplayBuffer, key, m: int) -> Transition:
    """m transitions uniformly (with replacement) over the filled part of D (no-DAER ablation)."""
    idx = jax.random.randint(key, (m,), 0, jnp.maximum(buf.size, 1))
    return gather(buf, idx)


# ----------------------------------------------------------------------------- DAER


def recent_count(buf: ReplayBuffer, rho, recent_cap: int) -> jnp.ndarray:
    """|B_r| = min(⌊n_D·ρ⌋, n_r, |D|), at least 1 (eq 28); B_r is the newest |B_r| rows."""
    n = jnp.floor(buf.capacity * jnp.asarray(rho, jnp.float32)).astype(jnp.int32)
    n = jnp.minimum(jnp.minimum(n, recent_cap), buf.size)
    return jnp.maximum(n, 1).astype(jnp.int32)


def daer_counts(m: int, rho, sampling_ratio) -> tuple[jnp.ndarray, jnp.ndarray]:
    """(n_r, n_o) = (⌊m(1 − ρ/Γ)⌋, ⌈m·ρ/Γ⌉) of eq 31; n_o is clipped to [0, m], n_r = m − n_o."""
    n_o = jnp.ceil(m * jnp.asarray(rho, jnp.float32) / sampling_ratio).astype(jnp.int32)
    n_o = jnp.clip(n_o, 0, m)
    return (m - n_o).astype(jnp.int32), n_o


def optimal_rows(
    buf: ReplayBuffer, m: int, td_fn: Callable[[Transition], jnp.ndarray]
) -> tuple[jnp.ndarray, jnp.ndarray]:
    """B_o (eqs 29–30): (rows [m] sorted by descending |δ|, its size min(m, min(2m, |D|))).

    The newest 2m rows are scored by ``td_fn`` (a batch → per-sample |δ|); rows beyond the
    filled part score −inf, so the first ``size`` entries of the result are valid.
    """
    k = jnp.arange(2 * m)
    cand = newest_rows(buf, k)
    td = td_fn(gather(buf, cand))
    td = jnp.where(k < buf.size, td, -jnp.inf)
    _, top = jax.lax.top_k(td, m)
    n_bo = jnp.minimum(m, jnp.minimum(2 * m, buf.size))
    return cand[top], jnp.maximum(n_bo, 1).astype(jnp.int32)


def daer_indices(
    buf: ReplayBuffer,
    key,
    m: int,
    rho,
    recent_cap: int,
    sampling_ratio: float,
    td_fn: Callable[[Transition], jnp.ndarray],
) -> tuple[jnp.ndarray, jnp.ndarray]:
    """(rows [m], from_optimal [m] bool) of a DAER minibatch (eq 31)."""
    return draw_daer(buf, key, m, rho, recent_cap, sampling_ratio, optimal_rows(buf, m, td_fn))


def draw_daer(
    buf: ReplayBuffer,
    key,
    m: int,
    rho,
    recent_cap: int,
    sampling_ratio: float,
    optimal: tuple[jnp.ndarray, jnp.ndarray],
) -> tuple[jnp.ndarray, jnp.ndarray]:
    """:func:`daer_indices` given B_o already scored, ``optimal`` = :func:`optimal_rows`'s
    (rows, size): the draws from B_r and B_o (eq 31) and nothing else, so one scoring can serve
    several minibatches (``AgentConfig.daer_scoring = "iteration"``)."""
    k_r, k_o = jax.random.split(key)
    n_br = recent_count(buf, rho, recent_cap)
    recent = newest_rows(buf, jax.random.randint(k_r, (m,), 0, n_br))
    bo_rows, n_bo = optimal
    opt = bo_rows[jax.random.randint(k_o, (m,), 0, n_bo)]
    _, n_o = daer_counts(m, rho, sampling_ratio)
    from_opt = jnp.arange(m) < n_o
    return jnp.where(from_opt, opt, recent), from_opt
