"""Failure-weighted training pairs (design.md §14): a per-agent memory of failed pairs.

The memory is a ring of the (start, target) pairs of the last ``env.failure_memory`` training
episodes that ended with the final error above ``env.threshold``. When an environment resets,
:func:`resample` replaces its fresh uniform pair, with probability ``failure_sampling`` (a
traced hyperparameter) and only once the memory holds a pair, by a pair drawn uniformly from
the memory. At 0 the environments keep exactly their uniform resets. Evaluation pairs never
come from here.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from bgcb_jax.env import Env, EnvState, reset_to


@struct.dataclass
class FailureMemory:
    """A ring of failed (start, target) pairs; the write position is ``count % capacity``."""

    start: jnp.ndarray  # [M, 2]
    target: jnp.ndarray  # [M, 2]
    count: jnp.ndarray  # int32 failed pairs ever recorded

    @property
    def capacity(self) -> int:
        return self.start.shape[0]

    @property
    def size(self) -> jnp.ndarray:
        """Pairs held: min(count, capacity)."""
        return jnp.minimum(self.count, self.capacity)


def init(capacity: int) -> FailureMemory:
    """An empty memory of ``capacity`` pairs."""
    z = jnp.zeros((capacity, 2), jnp.float32)
    return FailureMemory(start=z, target=z, count=jnp.zeros((), jnp.int32))


def record(mem: FailureMemory, start: jnp.ndarray, target: jnp.ndarray,
           failed: jnp.ndarray) -> FailureMemory:
    """Append the pairs ``start[i], target[i]`` ([N, 2] each) whose ``failed[i]`` is True, in
    order; of more than ``capacity`` at once only the last ``capacity`` are kept."""
    cap = mem.capacity
    failed = jnp.asarray(failed, bool)
    pos = jnp.cumsum(failed.astype(jnp.int32)) - 1
    n = jnp.sum(failed.astype(jnp.int32))
    keep = failed & (pos >= n - cap)  # no two rows written to the same slot
    rows = jnp.where(keep, (mem.count + pos) % cap, cap)
    return mem.replace(start=mem.start.at[rows].set(start, mode="drop"),
                       target=mem.target.at[rows].set(target, mode="drop"),
                       count=mem.count + n)


def resample(env: Env, env_state: EnvState, mem: FailureMemory, reset: jnp.ndarray, p,
             key: jnp.ndarray) -> EnvState:
    """The N environment states with each one that just reset (``reset[i]``) moved, with
    probability ``p`` and a non-empty memory, to a new episode from a pair drawn uniformly from
    ``mem`` (its PRNG key kept); every other environment is returned unchanged."""
    n = reset.shape[0]
    k_use, k_pick = jax.random.split(key)
    use = reset & (jax.random.uniform(k_use, (n,)) < p) & (mem.size > 0)
    idx = jax.random.randint(k_pick, (n,), 0, jnp.maximum(mem.size, 1))

    def one(use_i, start, target, s):
        moved = reset_to(env, start, target, s.key)
        return jax.tree.map(lambda a, b: jnp.where(use_i, a, b), moved, s)

    # Most iterations move no environment (always at p = 0): skip the N resets then. Under a
    # vmap over agents the cond becomes a select and both sides run, as before.
    return jax.lax.cond(jnp.any(use),
                        lambda: jax.vmap(one)(use, mem.start[idx], mem.target[idx], env_state),
                        lambda: env_state)
