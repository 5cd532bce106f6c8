"""Running observation normalisation (``agent.obs_norm``, design.md §12).

Exact running statistics of every observation the environments produce (the s_t each valid
step acts on): the count, the mean and the sum of squared deviations M2, merged batch by batch
with Chan et al.'s parallel form of Welford's update, so the mean and the variance M2/count
are those of all observations seen (numpy's ``mean`` and ``var``, ddof = 0), whatever the
batch sizes. No decay, no clipping.

The networks read ŝ = (s − mean)/√(var + :data:`VAR_EPS`) (the identity before the first
observation). The replay keeps raw observations and is normalised when a minibatch is used, so
every row is seen through the current statistics. The policy that evaluation and checkpoints
use carries the mean and scale beside the actor's parameters (:func:`attach`), and the actor
applies them to raw observations: the function the training acts with.
"""

from __future__ import annotations

import jax.numpy as jnp
from flax import struct

from bgcb_jax.agent.networks import OBS_NORM, normalize_input

VAR_EPS = 1e-8
"""Added to the variance under the square root, so a constant coordinate divides by 1e-4,
not 0."""


@struct.dataclass
class ObsStats:
    """Running statistics of the observations: [obs_dim] arrays and an int32 count."""

    count: jnp.ndarray
    mean: jnp.ndarray
    m2: jnp.ndarray


def init(obs_dim: int) -> ObsStats:
    """No observation seen."""
    return ObsStats(count=jnp.zeros((), jnp.int32), mean=jnp.zeros((obs_dim,), jnp.float32),
                    m2=jnp.zeros((obs_dim,), jnp.float32))


def update(stats: ObsStats, obs, valid) -> ObsStats:
    """The statistics with the rows of ``obs`` [B, obs_dim] whose ``valid`` [B] is True."""
    w = jnp.asarray(valid, bool).astype(jnp.float32)[:, None]
    nb = jnp.sum(w)
    b_mean = jnp.sum(w * obs, axis=0) / jnp.maximum(nb, 1.0)
    b_m2 = jnp.sum(w * (obs - b_mean) ** 2, axis=0)
    na = stats.count.astype(jnp.float32)
    tot = jnp.maximum(na + nb, 1.0)
    delta = b_mean - stats.mean
    return ObsStats(count=stats.count + nb.astype(jnp.int32),
                    mean=stats.mean + delta * (nb / tot),
                    m2=stats.m2 + b_m2 + delta**2 * (na * nb / tot))


def variance(stats: ObsStats) -> jnp.ndarray:
    """M2/count (1 before any observation)."""
    return jnp.where(stats.count > 0, stats.m2 / jnp.maximum(stats.count, 1), 1.0)


def _scale(stats: ObsStats) -> jnp.ndarray:
    return jnp.sqrt(variance(stats) + VAR_EPS)


def normalize(stats: ObsStats | None, obs) -> jnp.ndarray:
    """ŝ = (s − mean)/√(var + ε) for ``obs`` [..., obs_dim]; ``obs`` itself when ``stats`` is
    None (normalisation off)."""
    if stats is None:
        return obs
    return normalize_input(obs, stats.mean, _scale(stats))


def normalize_batch(stats: ObsStats | None, batch):
    """A replay minibatch with ``obs`` and ``next_obs`` normalised (unchanged when off)."""
    if stats is None:
        return batch
    return batch.replace(obs=normalize(stats, batch.obs), next_obs=normalize(stats, batch.next_obs))


def attach(actor_params, stats: ObsStats | None):
    """The policy on raw observations: ``actor_params`` with the normaliser's mean and scale
    √(var + ε) under the key :data:`~bgcb_jax.agent.networks.OBS_NORM`, which
    ``networks.actor_apply`` applies to s first (the same arithmetic as :func:`normalize`);
    ``actor_params`` itself when ``stats`` is None. Leading (vmapped agent) axes stay."""
    if stats is None:
        return actor_params
    return {**actor_params, OBS_NORM: {"mean": stats.mean, "scale": _scale(stats)}}
