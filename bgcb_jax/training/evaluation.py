"""Evaluation protocols (design.md §8): deterministic policy, fixed (start, target) pairs.

Only the actor runs, a = tanh(χ_φ(s)). The error is the wrist-to-target distance at the end of
the 500 ms episode. Pairs come from a fixed evaluation seed, independent of the training seed,
so every checkpoint of every run is scored on the same pairs.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple, get_args

import jax
import jax.numpy as jnp

from bgcb_jax.agent.losses import deterministic_action
from bgcb_jax.config import BurstWindow, NoiseReading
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
    policy_action: jnp.ndarray | None = None  # (T, P, A) the deterministic policy's action
    command: jnp.ndarray | None = None  # (T, P, A) what the arm received: noise added, clipped


def eval_pairs(env: Env, n: int, seed: int = EVAL_SEED) -> tuple[jnp.ndarray, jnp.ndarray]:
    """n (start, target) pairs uniform by area in the circle, from a fixed seed."""
    keys = jax.random.split(jax.random.PRNGKey(seed), 2 * n)
    c, r = env.cfg.center, env.cfg.radius
    pts = jax.vmap(lambda k: sample_in_circle(k, c, r))(keys)
    return pts[:n], pts[n:]


NOISE_READINGS: tuple[str, ...] = get_args(NoiseReading)
"""The readings of x (``config.NoiseReading``)."""
BURST_WINDOWS: tuple[str, ...] = get_args(BurstWindow)
"""The burst windows (``config.BurstWindow``)."""
FIXED_WINDOW = (10, 100)  # steps (1 ms each): the fixed window's first step and its end


def check_noise(reading: str, window: str = "random") -> None:
    """Refuse an unknown noise reading or window (ValueError naming the allowed values)."""
    _code(reading, NOISE_READINGS, "reading")
    _code(window, BURST_WINDOWS, "window")


def _code(value, names: tuple[str, ...], what: str):
    """A reading or window as its index in ``names``: a name is checked and turned into its
    index; an integer (possibly traced) is taken as the index already, so one compiled
    program can serve every reading and window."""
    if isinstance(value, str):
        if value not in names:
            raise ValueError(f"noise {what}: got {value!r}; allowed: {list(names)}")
        return names.index(value)
    return value


def burst_window(k_len, k_start, steps: int, min_len: int = 10, max_len: int = 100):
    """(start, length) of one noise burst: length uniform in [min_len, max_len] steps, start
    uniform over the episode's steps where the whole burst fits."""
    length = jax.random.randint(k_len, (), min_len, max_len + 1)
    start = jax.random.randint(k_start, (), 0, steps - length + 1)
    return start, length


def noise_schedule(key, steps: int, sigma: float, min_len: int = 10, max_len: int = 100,
                   window="random"):
    """(on, key): the steps of one burst of command noise (Fig. 11 protocol) and the key of
    its values. ``window`` (a name of :data:`BURST_WINDOWS` or its index): ``"random"``,
    10–100 steps at a random time (:func:`burst_window`); ``"fixed"``, steps
    FIXED_WINDOW[0] ≤ t < FIXED_WINDOW[1] of every episode. ``sigma`` does not move the
    window, so every level gets the same bursts."""
    k_len, k_start, k_eps = jax.random.split(key, 3)
    start, length = burst_window(k_len, k_start, steps, min_len, max_len)
    fixed = _code(window, BURST_WINDOWS, "window") == 1
    start = jnp.where(fixed, FIXED_WINDOW[0], start)
    length = jnp.where(fixed, FIXED_WINDOW[1] - FIXED_WINDOW[0], length)
    t = jnp.arange(steps)
    on = (t >= start) & (t < start + length)
    return on, k_eps


def noise_values(key, shape, x, reading="std"):
    """Command noise of the paper's level x under one reading (a name of
    :data:`NOISE_READINGS` or its index): ``std`` x·N(0, 1), ``variance`` √x·N(0, 1),
    ``uniform`` x·(2u − 1) with u ~ U[0, 1), all from the one ``key``. Each is exactly 0 at
    x = 0."""
    r = _code(reading, NOISE_READINGS, "reading")
    normal = jax.random.normal(key, shape) * jnp.where(r == 1, jnp.sqrt(x), x)
    uniform = (2.0 * jax.random.uniform(key, shape) - 1.0) * x
    return jnp.where(r == 2, uniform, normal)


def command_noise(key, steps: int, action_dim: int, x, reading="std", window="random"):
    """(on [T], noise [T, A]) of one episode: the burst's steps and the noise added to the
    command at each step (0 outside the burst)."""
    on, k_eps = noise_schedule(key, steps, x, window=window)
    eps = noise_values(k_eps, (steps, action_dim), x, reading)
    return on, jnp.where(on[:, None], eps, 0.0)


def noisy_command(action, noise):
    """The command the arm receives: the policy's action plus the noise, then clipped to the
    action space [−1, 1] (the noise is added before the clip)."""
    return jnp.clip(action + noise, -1.0, 1.0)


def evaluate(
    env: Env,
    actor_params,
    starts: jnp.ndarray,
    targets: jnp.ndarray,
    record_path: bool = False,
    noise_sigma: float = 0.0,
    noise_key: jnp.ndarray | None = None,
    record_states: bool = False,
    noise_reading="std",
    noise_window="random",
) -> EvalResult:
    """Run every pair for one episode with the deterministic policy (jit-able, vmapped).

    With ``noise_sigma`` = x > 0, one burst of command noise per pair is added to the command
    before it is clipped to [−1, 1] (robustness protocol, design.md §11): x read as
    ``noise_reading`` (:data:`NOISE_READINGS`), the burst placed by ``noise_window``
    (:data:`BURST_WINDOWS`); ``noise_key`` gives pair i the key ``split(noise_key, P)[i]``, so
    every x draws the same bursts and the same unit noise. ``noise_sigma`` may be traced, and
    so may the reading and the window given as their indices.
    ``record_states`` also returns each step's joint positions, activations and burst flag
    (what ``bgcb_jax.env.render`` draws), the policy's action and the command applied.
    """
    return evaluate_policy(env, lambda obs: deterministic_action(actor_params, obs), starts,
                           targets, record_path, noise_sigma, noise_key, record_states,
                           noise_reading, noise_window)


def evaluate_policy(
    env: Env,
    policy: Callable[[jnp.ndarray], jnp.ndarray],
    starts: jnp.ndarray,
    targets: jnp.ndarray,
    record_path: bool = False,
    noise_sigma: float = 0.0,
    noise_key: jnp.ndarray | None = None,
    record_states: bool = False,
    noise_reading="std",
    noise_window="random",
) -> EvalResult:
    """:func:`evaluate` for any deterministic policy, ``policy(obs) -> action`` on one
    observation (a baseline's, ``experiments/baselines/run.py``)."""
    noise_reading = _code(noise_reading, NOISE_READINGS, "reading")
    noise_window = _code(noise_window, BURST_WINDOWS, "window")
    steps = env.cfg.episode_steps
    n = starts.shape[0]
    if noise_key is None:
        noise_key = jax.random.PRNGKey(0)

    def begin(start, target, key):
        state = reset_to(env, start, target, jax.random.PRNGKey(0))
        on, noise = command_noise(key, steps, env.action_dim, noise_sigma, noise_reading,
                                  noise_window)
        return state, on, noise, wrist(env, state.data)

    def one_step(s, e):
        a_pi = policy(observe(env, s.data, s.target))
        a = noisy_command(a_pi, e)
        s2, tr = step(env, s, a)
        states = (s.data.qpos, s.data.act, a_pi, a) if record_states else ()
        return s2, tr.reward, (tr.final_distance, tr.wrist, states)

    def body(carry, e):  # every pair's step at once: the step traced batched, once
        s, ret = carry
        s2, reward, out = jax.vmap(one_step)(s, e)
        return (s2, ret + reward), out

    state, on, noise, x0 = jax.vmap(begin)(starts, targets, jax.random.split(noise_key, n))
    (_, ret), (dist, path, states) = jax.lax.scan(body, (state, jnp.zeros(n)),
                                                  jnp.swapaxes(noise, 0, 1))
    err = dist[-1]  # time-major from here: (T, P, ...)
    path = jnp.concatenate([x0[None], path]) if record_path else None
    if not record_states:
        return EvalResult(err, ret, path)
    states = (*states, (on & (jnp.asarray(noise_sigma) > 0)).T)  # a zero-σ burst is no burst
    qpos, act, a_pi, a, on = states
    return EvalResult(err, ret, path, qpos, act, on, a_pi, a)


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
