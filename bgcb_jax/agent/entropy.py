"""Dopamine-modulated target entropy (paper §3.3, eqs 24–27; design.md §5).

H*_max = |A| ln 2 (the uniform policy on [−1, 1]^|A|, eqs 24–25), H*_min = −|A|, and the target
is affine in the dopamine proportion ρ: H*(ρ) = H*_max − ρ(H*_max − H*_min) (eq 26).
``agent.entropy_max = "squashed"`` reads H*_max instead as the largest entropy the squashed
Gaussian policy a = tanh(χ + σε) can have, |A|·:data:`SQUASHED_MAX_PER_DIM` (at χ = 0,
σ ≈ 0.874): the uniform policy's |A| ln 2 is its supremum, never reached. ρ grows by
ρ ← min(ρ·ι, 1) (eq 27) whenever the policy entropy is within ξ of the target, and at the latest
on the κ-th update since ρ last changed.
"""

from __future__ import annotations

import math

import jax.numpy as jnp

SQUASHED_MAX_PER_DIM = 0.6836356
"""max over σ of the entropy of tanh(u), u ~ N(0, σ²), in nats (σ ≈ 0.8744; by Gauss–Hermite
quadrature, tests/test_entropy.py)."""

ENTROPY_MAX = {"uniform": math.log(2.0), "squashed": SQUASHED_MAX_PER_DIM}
"""H*_max per action dimension for each reading of ``agent.entropy_max``."""


def target_entropy(rho, action_dim: int, entropy_max: str = "uniform"):
    """H*(ρ) (eq 26): H*_max at ρ = 0 (|A| ln 2, or the squashed policy's largest entropy
    with ``entropy_max = "squashed"``), −|A| at ρ = 1."""
    h_max = action_dim * ENTROPY_MAX[entropy_max]
    h_min = -float(action_dim)
    return h_max - jnp.asarray(rho, jnp.float32) * (h_max - h_min)


def update_rho(rho, updates_since_change, policy_entropy, action_dim: int, iota, xi, kappa,
               entropy_max: str = "uniform"):
    """One step of the ρ rule (eq 27) → (new ρ, new counter), both jit-able scalars.

    ``updates_since_change`` counts the updates since ρ last changed. This update is the
    (counter + 1)-th, so ρ is forced to grow on the κ-th update without |H*(ρ) − H(π)| ≤ ξ; on a
    change the counter restarts at 0. H*(ρ) is the target before this step (the one the
    temperature loss of the same update used). Once ρ = 1 the rule still "fires" but ρ stays 1.
    """
    rho = jnp.asarray(rho, jnp.float32)
    count = jnp.asarray(updates_since_change, jnp.int32) + 1
    close = jnp.abs(target_entropy(rho, action_dim, entropy_max) - policy_entropy) <= xi
    change = close | (count >= kappa)
    new_rho = jnp.where(change, jnp.minimum(rho * iota, 1.0), rho)
    return new_rho.astype(jnp.float32), jnp.where(change, 0, count).astype(jnp.int32)
