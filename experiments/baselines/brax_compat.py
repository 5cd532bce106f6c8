"""The one JAX shim Brax needs here, kept apart so that nothing else patches JAX.

Brax 0.14.2 copies its train state to the devices with ``jax.device_put_replicated``, which
JAX 0.10 removed. :func:`install` puts flax's replacement in its place where it is missing;
``tests/test_brax_env.py`` checks that Brax's PPO trains through it.
"""

from __future__ import annotations

import jax


def install() -> None:
    """Brax 0.14.2 copies its train state to the devices with ``jax.device_put_replicated``,
    which JAX 0.10 removed; where it is missing, give JAX flax's replacement
    (``flax.jax_utils.replicate``: the same arguments, the same stacked, per-device result)."""
    try:
        jax.device_put_replicated  # noqa: B018
    except AttributeError:
        from flax import jax_utils

        jax.device_put_replicated = jax_utils.replicate
