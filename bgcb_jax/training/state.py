"""The one train state: everything that changes during training, in one frozen pytree."""

from __future__ import annotations

import jax.numpy as jnp
from flax import struct

from bgcb_jax.agent.hparams import HParams
from bgcb_jax.agent.nstep import NStepQueue
from bgcb_jax.agent.replay import ReplayBuffer
from bgcb_jax.agent.update import AgentState
from bgcb_jax.env import EnvState


@struct.dataclass
class TrainState:
    """Actor, critics, targets, cerebellum, optimiser states, log α, ρ and counters live in
    ``agent``; the replay ring buffer, the N environment states, the PRNG key, the per-agent
    float hyperparameters and the step counters sit beside it. Update with ``.replace``."""

    agent: AgentState
    buffer: ReplayBuffer
    env_state: EnvState
    key: jnp.ndarray
    hparams: HParams
    iteration: jnp.ndarray  # int32 learner iterations done (each steps all N environments)
    inserted: jnp.ndarray  # int32 valid transitions ever inserted (≥ buffer.size)
    diverged_resets: jnp.ndarray  # int32 environments reset because physics went non-finite
    episodes: jnp.ndarray  # int32 episodes finished
    nstep: NStepQueue | None = None  # open n-step windows (agent.n_step > 1), else None
