"""Float hyperparameters as a pytree, so ``jax.vmap`` can sweep them per agent.

The fields of :class:`HParams` are the config fields marked with :func:`bgcb_jax.config.hparam`:
first :class:`~bgcb_jax.config.AgentConfig`'s, then :class:`~bgcb_jax.config.EnvConfig`'s
(``bonus``, ``reward_scale``), each in declaration order. Marking a config field is all it takes
to make it sweepable; nothing else lists them.
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
from flax import struct

from bgcb_jax.config import AgentConfig, EnvConfig


def _marked(cls) -> tuple[str, ...]:
    return tuple(f.name for f in dataclasses.fields(cls) if f.metadata.get("hparam"))


AGENT_FIELDS = _marked(AgentConfig)
"""The :class:`AgentConfig` fields that HParams carries."""
ENV_FIELDS = _marked(EnvConfig)
"""The :class:`EnvConfig` fields that HParams carries."""
FIELDS = AGENT_FIELDS + ENV_FIELDS
"""Every HParams field, in pytree order."""


def _from_config(cls, cfg: AgentConfig, env: EnvConfig | None = None) -> HParams:
    """The config's values; the task's (``bonus``, ``reward_scale``) from ``env``, else from
    :class:`EnvConfig`'s defaults."""
    env = EnvConfig() if env is None else env
    values = {n: getattr(cfg, n) for n in AGENT_FIELDS} | {n: getattr(env, n) for n in ENV_FIELDS}
    return cls(**{n: jnp.asarray(v, jnp.float32) for n, v in values.items()})


HParams = struct.dataclass(type("HParams", (), {
    "__doc__": "Per-agent float hyperparameters (scalars; a leading axis under ``jax.vmap``), "
               "one per config field marked with :func:`bgcb_jax.config.hparam`.",
    "__module__": __name__,
    "__annotations__": {n: jnp.ndarray for n in FIELDS},
    "from_config": classmethod(_from_config),
}))
