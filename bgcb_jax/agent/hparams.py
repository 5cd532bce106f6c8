"""Float hyperparameters as a pytree, so ``jax.vmap`` can sweep them per agent."""

from __future__ import annotations

import jax.numpy as jnp
from flax import struct

from bgcb_jax.config import AgentConfig, EnvConfig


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
    rho_init: jnp.ndarray
    """Initial dopamine proportion; 1 gives the fixed target entropy H* = −|A| from the start."""
    bonus: jnp.ndarray
    """Reward per step inside the threshold (the environment's −ζ)."""
    reward_scale: jnp.ndarray
    """Factor on the reward before it is stored."""

    @classmethod
    def from_config(cls, cfg: AgentConfig, env: EnvConfig | None = None) -> HParams:
        """The config's values; the task's (``bonus``, ``reward_scale``) from ``env``, else
        from :class:`EnvConfig`'s defaults."""
        env = EnvConfig() if env is None else env
        f = lambda v: jnp.asarray(v, jnp.float32)  # noqa: E731
        return cls(
            lr_critic=f(cfg.lr_critic),
            lr_actor=f(cfg.lr_actor),
            lambda_nu=f(cfg.lambda_nu),
            lr_cerebellum=f(cfg.lr_cerebellum),
            lr_alpha=f(cfg.lr_alpha),
            gamma=f(cfg.gamma),
            tau=f(cfg.tau),
            rho_init=f(cfg.rho_init),
            bonus=f(env.bonus),
            reward_scale=f(env.reward_scale),
        )
