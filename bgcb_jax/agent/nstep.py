"""n-step transitions, built when they are written to the replay (design.md §12).

Each environment keeps a queue of its last n − 1 steps whose n-step window is still open. A
new step of environment i adds its reward to every open window of i, r_{t+k} weighted by γ^k,
and opens its own. A window closes when it spans n steps, or earlier when the episode ends:

* at the time limit (a truncation, ``terminal`` False) every open window closes with the
  steps it has, m ≤ n, and bootstraps from the pre-reset s_{t+m}, as the one-step target does
  at the limit (design.md §2);
* at a true terminal state (``terminal`` True; the arm has none) the same, and the TD target
  drops the bootstrap;
* when a step is not valid (the physics diverged, the step is never stored) the open windows
  close at the last valid step, with its s′ as their bootstrap state.

A closed window is the transition (s_t, a_t, Σ_{k<m} γ^k r_{t+k}, s_{t+m}, terminal, γ^m);
``losses.td_target`` takes its discount γ^m. No window spans an episode boundary.

Shapes are static: every call emits up to n transitions per environment, [N·n] rows with a
validity mask, in environment order and oldest window first within an environment (what
``replay.insert`` compacts in that order). With n = 1 it emits each valid step's own
transition, reward r and discount γ.
"""

from __future__ import annotations

import jax.numpy as jnp
from flax import struct

from bgcb_jax.agent.replay import Transition


@struct.dataclass
class NStepQueue:
    """The open windows of N environments; slot j (0 … n − 2) opened j + 1 steps ago."""

    obs: jnp.ndarray  # [N, n − 1, obs_dim] s_t of each window
    action: jnp.ndarray  # [N, n − 1, act_dim] a_t
    ret: jnp.ndarray  # [N, n − 1] Σ γ^k r_{t+k} so far
    discount: jnp.ndarray  # [N, n − 1] γ^(steps so far)
    open: jnp.ndarray  # [N, n − 1] bool: the slot holds an open window
    next_obs: jnp.ndarray  # [N, obs_dim] s′ of the environment's last valid step
    terminal: jnp.ndarray  # [N] bool: its terminal flag

    @property
    def n(self) -> int:
        """Steps per transition: the queue holds n − 1 open windows (static, from the shape)."""
        return self.open.shape[1] + 1


def init(n: int, num_envs: int, obs_dim: int, act_dim: int) -> NStepQueue:
    """No open window; ``n`` ≥ 1 steps per transition."""
    if n < 1:
        raise ValueError(f"n-step queue: n = {n}, allowed: n ≥ 1")
    z = lambda *shape: jnp.zeros((num_envs, *shape), jnp.float32)  # noqa: E731
    return NStepQueue(obs=z(n - 1, obs_dim), action=z(n - 1, act_dim), ret=z(n - 1),
                      discount=jnp.ones((num_envs, n - 1), jnp.float32),
                      open=jnp.zeros((num_envs, n - 1), bool), next_obs=z(obs_dim),
                      terminal=jnp.zeros((num_envs,), bool))


def push(q: NStepQueue, tr: Transition, valid, done, gamma) -> tuple[NStepQueue, Transition,
                                                                     jnp.ndarray]:
    """One step of every environment (``tr`` one-step transitions, leading axis N; ``valid``,
    ``done`` [N] bool as the task returns them) → (queue, transitions [N·n] with
    ``discount``, which of them to store [N·n])."""
    n_env, n = q.open.shape[0], q.n
    valid, done = jnp.asarray(valid, bool), jnp.asarray(done, bool)
    r = tr.reward.astype(jnp.float32)
    # slot 0: the window this step opens; slot j ≥ 1: the queue's slot j − 1
    obs = jnp.concatenate([tr.obs[:, None], q.obs], axis=1)
    action = jnp.concatenate([tr.action[:, None], q.action], axis=1)
    ret_old = jnp.concatenate([jnp.zeros((n_env, 1)), q.ret], axis=1)
    disc_old = jnp.concatenate([jnp.ones((n_env, 1)), q.discount], axis=1)
    open_old = jnp.concatenate([jnp.zeros((n_env, 1), bool), q.open], axis=1)
    open_new = open_old.at[:, 0].set(True)
    ret_new = ret_old + disc_old * r[:, None]
    disc_new = disc_old * gamma
    v = valid[:, None]
    # a valid step closes the n-step window, or every window at an episode end; an invalid
    # one closes the windows that were open, at the last valid step
    full = (jnp.arange(n) == n - 1)[None]
    close = jnp.where(v, open_new & (full | done[:, None]), open_old)
    ret = jnp.where(v, ret_new, ret_old)
    disc = jnp.where(v, disc_new, disc_old)
    next_obs = jnp.where(v, tr.next_obs, q.next_obs)
    terminal = jnp.where(valid, tr.terminal, q.terminal)
    keep = v & open_new & ~close
    new_q = NStepQueue(
        obs=obs[:, : n - 1], action=action[:, : n - 1],
        ret=jnp.where(keep, ret, 0.0)[:, : n - 1],
        discount=jnp.where(keep, disc, 1.0)[:, : n - 1],
        open=keep[:, : n - 1], next_obs=next_obs, terminal=terminal)

    def rows(x):  # [N, n, ...] → [N·n, ...], oldest window first within an environment
        return x[:, ::-1].reshape((n_env * n, *x.shape[2:]))

    def each(x):  # [N, ...] → the same for every window of the environment
        return rows(jnp.broadcast_to(x[:, None], (n_env, n, *x.shape[1:])))

    out = Transition(obs=rows(obs), action=rows(action), reward=rows(ret),
                     next_obs=each(next_obs), terminal=each(terminal), discount=rows(disc))
    return new_q, out, rows(close)
