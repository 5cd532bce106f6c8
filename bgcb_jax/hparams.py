"""Float hyperparameters as a pytree, so ``jax.vmap`` can sweep them per agent."""

from __future__ import annotations

import jax.numpy as jnp
from flax import struct

from bgcb_jax.config import AgentConfig


@struct.dataclass
class HParams:
    """Per-agent float hyperparameters (scalars; a leading axis under ``jax.vmap``)."""

    lr_critic: jnp.ndarray
    lr_actor: jnp.ndarray
    lambda_nu: jnp.ndarray
    lr_cerebellum: jnp.ndarray
    lr_alpha: jnp.ndarray
    gamma: jnp.ndarray
    tau: jnp.ndarray

    @classmethod
    def from_config(cls, cfg: AgentConfig) -> HParams:
        f = lambda v: jnp.asarray(v, jnp.float32)  # noqa: E731
        return cls(
            lr_critic=f(cfg.lr_critic),
            lr_actor=f(cfg.lr_actor),
            lambda_nu=f(cfg.lambda_nu),
            lr_cerebellum=f(cfg.lr_cerebellum),
            lr_alpha=f(cfg.lr_alpha),
            gamma=f(cfg.gamma),
            tau=f(cfg.tau),
        )
