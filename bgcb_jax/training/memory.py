"""What a run needs in memory, checked before anything is allocated, and what it says when
XLA runs out all the same (docs/reliability.md).

:func:`estimate` counts one device's bytes at start-up from the state's shapes and its layout
over the mesh; :func:`check` refuses a config (``ConfigError``) whose estimate exceeds 90 % of
what the device has free. Out of memory at compile or run time (:func:`is_out_of_memory`) is
reported in one line (:func:`report_out_of_memory`) naming the fields to lower.
"""

from __future__ import annotations

import sys

import jax
import numpy as np

from bgcb_jax.config import ConfigError, TrainConfig
from bgcb_jax.training import faults, sharding

MEMORY_FIELDS = "num_envs, agent.batch_size and agent.buffer_size"

UPDATE_FLOATS_PER_UNIT = 48
"""float32 temporaries of one update per minibatch sample and hidden unit: XLA's
``memory_analysis`` of the CPU chunk gave 43 at 64 units (docs/history.md §1, "Training
loop"); 48 leaves a margin."""

ENV_COPIES = 3
"""Environment states counted: the state, the stepped state and the step's working arrays.
On CPU the chunk updates the states in place (its temporaries barely grow with N); the
other two are a margin for accelerators, where it was not measured."""


def free_memory(dev) -> tuple[int, str] | None:
    """(bytes, what they are) a run can still allocate on ``dev``: the allocator's limit less
    what is in use on an accelerator, the host's available memory on CPU; None if unknown."""
    stats = dev.memory_stats() if hasattr(dev, "memory_stats") else None
    if stats and "bytes_limit" in stats:
        return stats["bytes_limit"] - stats.get("bytes_in_use", 0), f"free on {dev}"
    if dev.platform == "cpu":
        import psutil  # a dependency of orbax: host memory on any OS

        return psutil.virtual_memory().available, "of host memory available"
    return None


def estimate(abstract, shardings, cfg: TrainConfig) -> dict[str, int]:
    """Bytes one device needs at start-up, by part: the replay buffer, the N environment
    states (:data:`ENV_COPIES` of them), the rest of the state (parameters, optimiser states)
    and one minibatch update (:data:`UPDATE_FLOATS_PER_UNIT` float32 per hidden unit and sample,
    plus the sampled rows). An estimate: what XLA allocates beyond it is caught where it fails
    (:func:`is_out_of_memory`)."""
    n_dev = max(1, shardings.buffer.obs.mesh.size)
    buffer = sharding.per_device_bytes(abstract.buffer, shardings.buffer)
    envs = sharding.per_device_bytes(abstract.env_state, shardings.env_state)
    whole = sharding.per_device_bytes(abstract, shardings)
    row = sum(int(np.prod(x.shape[1:])) * np.dtype(x.dtype).itemsize
              for x in jax.tree.leaves(abstract.buffer) if x.ndim >= 1)
    samples = -(-cfg.agent.batch_size // n_dev)
    return {"replay buffer": buffer, "environment states": ENV_COPIES * envs,
            "parameters and optimiser": whole - buffer - envs,
            "minibatch update": samples * (row + UPDATE_FLOATS_PER_UNIT * cfg.agent.hidden * 4)}


def check(abstract, shardings, cfg: TrainConfig, agents: int = 1) -> int:
    """Bytes of the replay buffer (all devices, one agent); refuses to start (``ConfigError``,
    before anything is allocated) when :func:`estimate` (times ``agents``, for a batch of
    agents trained together on each device) exceeds 90 % of what the device has free (on
    CPU, what the host has available for all of this process's devices together)."""
    nbytes = sum(x.size * x.dtype.itemsize for x in jax.tree.leaves(abstract.buffer))
    parts = {k: agents * v for k, v in estimate(abstract, shardings, cfg).items()}
    dev = jax.local_devices()[0]
    free = free_memory(dev)
    if free is None:
        return nbytes
    avail, what = free
    share = 1
    if dev.platform == "cpu":  # host memory holds every local device's share
        share = sum(d.process_index == jax.process_index()
                    for d in shardings.buffer.obs.mesh.devices.flat)
    need = share * sum(parts.values())
    if need > 0.9 * avail:
        raise ConfigError(advice(
            f"this config needs ≈ {_size(need)} at start-up"
            + (f" for {agents} agents" if agents > 1 else "")
            + (f" ({share} devices)" if share > 1 else " per device") + " ("
            + ", ".join(f"{k} {_size(v)}" for k, v in parts.items()) + "), more "
            f"than 90 % of the {_size(avail)} {what}", cfg))
    return nbytes


def _size(n: int) -> str:
    return f"{n / 2**30:.2f} GiB" if n >= 2**30 else f"{n / 2**20:.1f} MiB"


def advice(problem: str, cfg: TrainConfig | None = None) -> str:
    """The message for a config that does not fit memory: the problem, then which fields to
    lower (with their values when ``cfg`` is given)."""
    if cfg is None:
        fields = MEMORY_FIELDS
    else:
        fields = (f"num_envs ({cfg.num_envs}), agent.batch_size ({cfg.agent.batch_size}) and "
                  f"agent.buffer_size ({cfg.agent.buffer_size})")
    return (f"memory: {problem}; lower {fields} (e.g. --agent.buffer-size, --num-envs, "
            "--agent.batch-size), or use a device with more memory")


def is_out_of_memory(e: BaseException) -> bool:
    """Whether ``e`` is XLA running out of device memory (at compile or run time)."""
    return isinstance(e, jax.errors.JaxRuntimeError) and "RESOURCE_EXHAUSTED" in str(e)


def report_out_of_memory(e: BaseException, cfg: TrainConfig | None) -> None:
    """XLA's RESOURCE_EXHAUSTED in one line on stderr (its first line, no traceback) with the
    fields to lower; the train and eval commands print this and exit 4."""
    why = f"XLA ran out of device memory ({faults.first_line(e)})"
    print(f"error: {advice(why, cfg)}", file=sys.stderr)
