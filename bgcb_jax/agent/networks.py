"""The three networks of the integration model (paper §3.2, Fig. 3; design.md §3), a layer a
nucleus.

* :class:`Actor` π_φ (dorsal striatum): ``DS → GPe → STN`` is the feature extractor ν_ψ (ψ = the
  parameters of those three layers); the action-selection stage ``SNr_GPi`` reads the STN features
  (indirect pathway) together with the DS activity (direct pathway) and outputs the mean χ_φ(s)
  and log σ_φ(s) of the squashed Gaussian of eq 10.
* :class:`Critic` Q_θ (ventral striatum): ``VS1 → VS2 → VS_out`` on (s, a), as in SAC. The twin
  critics θ1, θ2 (eq 19) are one parameter pytree with a leading axis of 2, run by ``jax.vmap``.
* :class:`Cerebellum` μ_ω(x), x = ν_ψ(s): mossy fibres ``MF`` feed granule cells ``GC`` and,
  through them, Purkinje cells ``PC``; the deep nuclei ``DCN`` read MF − PC (direct excitatory
  mossy-fibre input, inhibitory Purkinje input) and output one number.

Design choices where the paper is silent:

* ``SNr_GPi`` is a single Dense layer of 2·|A| units split into (χ, log σ), so the whole output
  nucleus is one layer, as every other nucleus is.
* log σ is held in [LOG_STD_MIN, LOG_STD_MAX] = [−20, 2] (the SAC/Stable-Baselines3 range) by
  :func:`bound_log_std`: a hard clip (SAC's), or a smooth bound whose gradient never vanishes
  (``AgentConfig.log_std_bound``).
* Critic LayerNorm (``AgentConfig.critic_layernorm``, a departure from the paper) sits between
  each hidden Dense layer and its ReLU, named ``VS1_ln`` / ``VS2_ln``.

The ``*_apply`` helpers below rebuild the module from the parameter shapes (static under jit), so
the loss functions need only parameter pytrees, never a module or a config object.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp

Params = Mapping[str, Any]

LOG_STD_MIN = -20.0
LOG_STD_MAX = 2.0


def bound_log_std(raw, kind: str = "clip"):
    """The actor head's log σ in [LOG_STD_MIN, LOG_STD_MAX]: ``"clip"`` clips (no gradient past
    a bound); ``"soft"`` is max − softplus(max − x), then min + softplus(· − min): smooth, within
    0.05 of x from 3 units inside either bound (0.13 at 2), its gradient never zero."""
    if kind == "clip":
        return jnp.clip(raw, LOG_STD_MIN, LOG_STD_MAX)
    if kind == "soft":
        upper = LOG_STD_MAX - jax.nn.softplus(LOG_STD_MAX - raw)
        return LOG_STD_MIN + jax.nn.softplus(upper - LOG_STD_MIN)
    raise ValueError(f"log_std_bound: got {kind!r}; allowed: clip | soft")


def at_log_std_bound(log_std, tol: float = 1e-3):
    """Where log σ lies within ``tol`` of LOG_STD_MIN or LOG_STD_MAX (bool, same shape)."""
    return (log_std >= LOG_STD_MAX - tol) | (log_std <= LOG_STD_MIN + tol)


PSI_LAYERS: tuple[str, ...] = ("DS", "GPe", "STN")
"""Names of the actor's feature-extractor layers ν_ψ; their parameters are ψ (eqs 14–16)."""


class Actor(nn.Module):
    """Basal-ganglia actor π_φ(a|s): returns (χ_φ(s), log σ_φ(s)) of eq 10."""

    action_dim: int
    hidden: int = 256

    def setup(self):
        self.DS = nn.Dense(self.hidden)
        self.GPe = nn.Dense(self.hidden)
        self.STN = nn.Dense(self.hidden)
        self.SNr_GPi = nn.Dense(2 * self.action_dim)

    def _nuclei(self, s):
        ds = nn.relu(self.DS(s))
        stn = nn.relu(self.STN(nn.relu(self.GPe(ds))))
        return ds, stn

    def features(self, s):
        """x = ν_ψ(s), the STN output that the STN→pontine→GC pathway sends to the cerebellum."""
        return self._nuclei(s)[1]

    def __call__(self, s):
        """(χ_φ(s), the unbounded log σ head): :func:`actor_apply` bounds the second."""
        ds, stn = self._nuclei(s)
        out = self.SNr_GPi(jnp.concatenate([stn, ds], axis=-1))
        return tuple(jnp.split(out, 2, axis=-1))


class Critic(nn.Module):
    """One basal-ganglia critic Q_θi(s, a) (eqs 4–6): a scalar per sample."""

    hidden: int = 256
    layernorm: bool = False

    @nn.compact
    def __call__(self, s, a):
        h = jnp.concatenate([s, a], axis=-1)
        for name in ("VS1", "VS2"):
            h = nn.Dense(self.hidden, name=name)(h)
            if self.layernorm:
                h = nn.LayerNorm(name=f"{name}_ln")(h)
            h = nn.relu(h)
        return nn.Dense(1, name="VS_out")(h)[..., 0]


class Cerebellum(nn.Module):
    """Cerebellum μ_ω(x) (Fig. 3): DCN(MF − PC(GC(MF))), a scalar per sample."""

    hidden: int = 256

    @nn.compact
    def __call__(self, x):
        mf = nn.relu(nn.Dense(self.hidden, name="MF")(x))
        gc = nn.relu(nn.Dense(self.hidden, name="GC")(mf))
        pc = nn.relu(nn.Dense(self.hidden, name="PC")(gc))
        # Purkinje cells inhibit the deep nuclei; mossy fibres also reach them directly.
        return nn.Dense(1, name="DCN")(mf - pc)[..., 0]


# ----------------------------------------------------------------------------- init


def init_actor(key, obs_dim: int, act_dim: int, hidden: int) -> Params:
    """Actor parameters φ (the inner ``params`` collection)."""
    return Actor(act_dim, hidden).init(key, jnp.zeros((1, obs_dim)))["params"]


def init_twin_critic(key, obs_dim: int, act_dim: int, hidden: int,
                     layernorm: bool = False) -> Params:
    """Twin critic parameters (θ1, θ2) stacked on a leading axis of 2, from two independent
    keys."""
    module = Critic(hidden, layernorm)
    s, a = jnp.zeros((1, obs_dim)), jnp.zeros((1, act_dim))
    return jax.vmap(lambda k: module.init(k, s, a)["params"])(jax.random.split(key, 2))


def init_cerebellum(key, feature_dim: int, hidden: int) -> Params:
    """Cerebellum parameters ω."""
    return Cerebellum(hidden).init(key, jnp.zeros((1, feature_dim)))["params"]


# ----------------------------------------------------------------------------- apply


def action_dim(actor_params: Params) -> int:
    """|A|, read from the actor's output layer (it emits a mean and a log std per action)."""
    return actor_params["SNr_GPi"]["kernel"].shape[-1] // 2


def _actor_module(params: Params) -> Actor:
    return Actor(action_dim(params), params["DS"]["kernel"].shape[-1])


def actor_apply(params: Params, s, log_std_bound: str = "clip"):
    """(χ_φ(s), log σ_φ(s)), each [..., |A|]; log σ held by :func:`bound_log_std`."""
    mean, raw = _actor_module(params).apply({"params": params}, s)
    return mean, bound_log_std(raw, log_std_bound)


def actor_features(params: Params, s):
    """x = ν_ψ(s) [..., hidden]; depends on ψ only."""
    module = _actor_module(params)
    return module.apply({"params": params}, s, method=Actor.features)


def twin_q(params: Params, s, a):
    """Both critics in one fused call: [2, ...] (eq 19 takes the minimum over the first axis)."""
    module = Critic(params["VS1"]["kernel"].shape[-1], "VS1_ln" in params)
    return jax.vmap(lambda p: module.apply({"params": p}, s, a))(params)


def cerebellum_apply(params: Params, x):
    """μ_ω(x) [...]."""
    return Cerebellum(params["MF"]["kernel"].shape[-1]).apply({"params": params}, x)


# ----------------------------------------------------------------------------- ψ split (eq 14, 16)


def split_psi(actor_params: Params) -> tuple[dict, dict]:
    """(ψ, φ∖ψ): the feature-extractor parameters and their complement (eq 14)."""
    psi = {k: v for k, v in actor_params.items() if k in PSI_LAYERS}
    rest = {k: v for k, v in actor_params.items() if k not in PSI_LAYERS}
    return psi, rest


def merge_psi(psi: Params, rest: Params) -> dict:
    """φ = ψ ∪ φ∖ψ (eq 16)."""
    return {**rest, **psi}
