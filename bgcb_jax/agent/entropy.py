"""Dopamine-modulated target entropy (paper §3.3, eqs 24–27; design.md §5).

H*_max = |A| ln 2 (the uniform policy on [−1, 1]^|A|, eqs 24–25), H*_min = −|A|, and the target
is affine in the dopamine proportion ρ: H*(ρ) = H*_max − ρ(H*_max − H*_min) (eq 26). ρ grows by
ρ ← min(ρ·ι, 1) (eq 27) whenever the policy entropy is within ξ of the target, and at the latest
on the κ-th update since ρ last changed.
"""

from __future__ import annotations

import jax.numpy as jnp


def target_entropy(rho, action_dim: int):
    """H*(ρ) (eq 26): |A| ln 2 at ρ = 0, −|A| at ρ = 1."""
    h_max = action_dim * jnp.log(2.0)
    h_min = -float(action_dim)
    return h_max - jnp.asarray(rho, jnp.float32) * (h_max - h_min)


def update_rho(rho, updates_since_change, policy_entropy, action_dim: int, iota, xi, kappa):
    """One step of the ρ rule (eq 27) → (new ρ, new counter), both jit-able scalars.

    ``updates_since_change`` counts the updates since ρ last changed. This update is the
    (counter + 1)-th, so ρ is forced to grow on the κ-th update without |H*(ρ) − H(π)| ≤ ξ; on a
    change the counter restarts at 0. H*(ρ) is the target before this step (the one the
    temperature loss of the same update used). Once ρ = 1 the rule still "fires" but ρ stays 1.
    """
    rho = jnp.asarray(rho, jnp.float32)
    count = jnp.asarray(updates_since_change, jnp.int32) + 1
    close = jnp.abs(target_entropy(rho, action_dim) - policy_entropy) <= xi
    change = close | (count >= kappa)
    new_rho = jnp.where(change, jnp.minimum(rho * iota, 1.0), rho)
    return new_rho.astype(jnp.float32), jnp.where(change, 0, count).astype(jnp.int32)
