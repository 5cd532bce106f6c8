"""Float hyperparameters as a pytree, so ``jax.vmap`` can sweep them per agent.

The fields of :class:`HParams` are the config fields marked with :func:`bgcb_jax.config.hparam`:
first :class:`~bgcb_jax.config.AgentConfig`'s, then :class:`~bgcb_jax.config.EnvConfig`'s, each
in declaration order. The class declares them so that a reader and an editor can find them; the
import checks that they are the marked fields, so marking a field (or removing one) and
declaring it here go together.
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
from flax import struct

from bgcb_jax.config import (
    HPARAM_AGENT_FIELDS,
    HPARAM_ENV_FIELDS,
    HPARAM_FIELDS,
    AgentConfig,
    EnvConfig,
)

AGENT_FIELDS = HPARAM_AGENT_FIELDS
"""The :class:`AgentConfig` fields that HParams carries."""
ENV_FIELDS = HPARAM_ENV_FIELDS
"""The :class:`EnvConfig` fields that HParams carries."""
FIELDS = HPARAM_FIELDS
"""Every HParams field, in pytree order."""


@struct.dataclass
class HParams:
    """Per-agent hyperparameters read at run time (scalars; a leading axis under
    ``jax.vmap``), each the config field of its name (a bool as 1.0 or 0.0)."""

    lr_critic: jnp.ndarray
    """``agent.lr_critic``, λ_Q."""
    lr_actor: jnp.ndarray
    """``agent.lr_actor``, λ_π."""
    lambda_nu: jnp.ndarray
    """``agent.lambda_nu``, λ_ν of the cerebellar step."""
    cerebellum_max_step: jnp.ndarray
    """``agent.cerebellum_max_step``, the bound on one cerebellar step's norm (0: none)."""
    lr_cerebellum: jnp.ndarray
    """``agent.lr_cerebellum``, λ_μ."""
    lr_alpha: jnp.ndarray
    """``agent.lr_alpha``, λ_α."""
    gamma: jnp.ndarray
    """``agent.gamma``, γ."""
    tau: jnp.ndarray
    """``agent.tau``, τ of the Polyak targets."""
    rho_init: jnp.ndarray
    """``agent.rho_init``, ρ at the start."""
    use_daer: jnp.ndarray
    """``agent.use_daer``: 1 samples by DAER, 0 uniformly (where the config has DAER on)."""
    actor_ema: jnp.ndarray
    """``agent.actor_ema``."""
    bonus: jnp.ndarray
    """``env.bonus``, b."""
    graded_bonus: jnp.ndarray
    """``env.graded_bonus``."""

    @classmethod
    def from_config(cls, cfg: AgentConfig, env: EnvConfig | None = None) -> HParams:
        """The config's values; the task's (``bonus``, ``graded_bonus``) from ``env``,
        else from :class:`EnvConfig`'s defaults."""
        env = EnvConfig() if env is None else env
        values = ({n: getattr(cfg, n) for n in AGENT_FIELDS}
                  | {n: getattr(env, n) for n in ENV_FIELDS})
        return cls(**{n: jnp.asarray(v, jnp.float32) for n, v in values.items()})


_DECLARED = tuple(f.name for f in dataclasses.fields(HParams))
if _DECLARED != FIELDS:
    raise TypeError(f"HParams declares {list(_DECLARED)}; the fields marked with "
                    f"config.hparam are {list(FIELDS)}: declare the same, in the same order")
