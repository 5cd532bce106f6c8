"""Evaluation protocols (design.md §8): deterministic policy, fixed (start, target) pairs.

Only the actor runs, a = tanh(χ_φ(s)). The error is the wrist-to-target distance at the end of
the 500 ms episode. Pairs come from a fixed evaluation seed, independent of the training seed,
so every checkpoint of every run is scored on the same pairs. With ``env.action_repeat`` = k
(read, like every task field, from the run's config) the policy acts every k ms and its command,
noise burst included, is held in between, as in training.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp

from bgcb_jax.agent.losses import deterministic_action
from bgcb_jax.env import Env, reset_to, sample_in_circle, step
from bgcb_jax.env.task import observe, wrist

EVAL_SEED = 20240501


class EvalResult(NamedTuple):
    final_error: jnp.ndarray  # (P,) metres
    ep_return: jnp.ndarray  # (P,)
    wrist_path: jnp.ndarray | None  # (T + 1, P, 2) when recorded
    # With ``record_states``, the state each step starts from (t = 0 … T − 1 ms; the state after
    # the last step is the one the episode is scored on, but ``step`` has already reset it):
    qpos: jnp.ndarray | None = None  # (T, P, nq) joint positions
    act: jnp.ndarray | None = None  # (T, P, na) muscle activations
    noise_on: jnp.ndarray | None = None  # (T, P) bool: the command-noise burst is on


def eval_pairs(env: Env, n: int, seed: int = EVAL_SEED) -> tuple[jnp.ndarray, jnp.ndarray]:
    """n (start, target) pairs uniform by area in the circle, from a fixed seed."""
    keys = jax.random.split(jax.random.PRNGKey(seed), 2 * n)
    c, r = env.cfg.center, env.cfg.radius
    pts = jax.vmap(lambda k: sample_in_circle(k, c, r))(keys)
    return pts[:n], pts[n:]


def burst_window(k_len, k_start, steps: int, min_len: int = 10, max_len: int = 100):
    """(start, length) of one noise burst: length uniform in [min_len, max_len] steps, start
    uniform over the episode's steps where the whole burst fits."""
    length = jax.random.randint(k_len, (), min_len, max_len + 1)
    start = jax.random.randint(k_start, (), 0, steps - length + 1)
    return start, length


def noise_schedule(key, steps: int, sigma: float, min_len: int = 10, max_len: int = 100):
    """One burst of N(0, σ²) command noise of 10–100 ms at a random time (Fig. 11 protocol)."""
    k_len, k_start, k_eps = jax.random.split(key, 3)
    start, length = burst_window(k_len, k_start, steps, min_len, max_len)
    t = jnp.arange(steps)
    on = (t >= start) & (t < start + length)
    return on, k_eps


def evaluate(
    env: Env,
    actor_params,
    starts: jnp.ndarray,
    targets: jnp.ndarray,
    record_path: bool = False,
    noise_sigma: float = 0.0,
    noise_key: jnp.ndarray | None = None,
    record_states: bool = False,
) -> EvalResult:
    """Run every pair for one episode with the deterministic policy (jit-able, vmapped).

    With ``noise_sigma > 0`` a burst of Gaussian noise is added to the command before it is
    clipped to [−1, 1] (robustness protocol). ``record_states`` also returns each step's joint
    positions, activations and burst flag (what ``bgcb_jax.env.render`` draws).
    """
    steps = env.cfg.episode_steps
    k = env.cfg.action_repeat
    n = starts.shape[0]
    if noise_key is None:
        noise_key = jax.random.PRNGKey(0)
    # Stepped 1 ms at a time so every millisecond is recorded; with k > 1 the command is chosen
    # at t = 0, k, 2k, … and held, which is what one k-step environment step does (tested).
    env_ms = env if k == 1 else dataclasses.replace(
        env, cfg=dataclasses.replace(env.cfg, action_repeat=1))

    def one(start, target, key):
        state = reset_to(env, start, target, jax.random.PRNGKey(0))
        on, k_eps = noise_schedule(key, steps, noise_sigma)
        eps = jax.random.normal(k_eps, (steps, env.action_dim)) * noise_sigma
        x0 = wrist(env, state.data)

        def command(s, burst, e):
            a = deterministic_action(actor_params, observe(env, s.data, s.target))
            return jnp.clip(a + jnp.where(burst, e, 0.0), -1.0, 1.0)

        def body(carry, inp):
            s, ret = carry
            burst, e = inp
            a = command(s, burst, e)
            s2, tr = step(env, s, a)
            states = (s.data.qpos, s.data.act) if record_states else ()
            return (s2, ret + tr.reward), (tr.final_distance, tr.wrist, states)

        def body_held(carry, inp):
            s, ret, held = carry
            burst, e, t = inp
            a = jnp.where(t % k == 0, command(s, burst, e), held)
            s2, tr = step(env_ms, s, a)
            states = (s.data.qpos, s.data.act) if record_states else ()
            return (s2, ret + tr.reward, a), (tr.final_distance, tr.wrist, states)

        if k == 1:
            (_, ret), (dist, path, states) = jax.lax.scan(body, (state, jnp.zeros(())),
                                                          (on, eps))
        else:  # the burst flag of a millisecond: whether its held command carries noise
            on = on[(jnp.arange(steps) // k) * k]
            init = (state, jnp.zeros(()), jnp.zeros(env.action_dim))
            (_, ret, _), (dist, path, states) = jax.lax.scan(
                body_held, init, (on, eps, jnp.arange(steps)))
        if record_states:  # a zero-σ burst is no burst
            states = (*states, on & (jnp.asarray(noise_sigma) > 0))
        return dist[-1], ret, jnp.concatenate([x0[None], path]), states

    keys = jax.random.split(noise_key, n)
    err, ret, path, states = jax.vmap(one)(starts, targets, keys)
    path = jnp.swapaxes(path, 0, 1) if record_path else None
    if not record_states:
        return EvalResult(err, ret, path)
    qpos, act, on = states
    return EvalResult(err, ret, path, jnp.swapaxes(qpos, 0, 1), jnp.swapaxes(act, 0, 1), on.T)


def summary(final_error, threshold: float) -> dict:
    """Mean ± std and median error in mm, success rate (≤ threshold)."""
    e = jnp.asarray(final_error) * 1e3
    return {
        "mean_mm": float(jnp.mean(e)),
        "std_mm": float(jnp.std(e)),
        "median_mm": float(jnp.median(e)),
        "success_rate": float(jnp.mean(e <= threshold * 1e3)),
        "pairs": int(e.shape[0]),
    }
