"""Data parallelism over every visible device with JAX's own SPMD machinery.

One mesh axis, ``"data"``, spans all devices (of all hosts, once
:func:`maybe_initialize_distributed` has run). The train state is laid out by
:func:`state_shardings`:

* every leaf of ``env_state`` (leading axis N = ``num_envs``): split over ``"data"``, so each
  device steps N / D environments;
* every replay array of ``buffer`` (leading axis = capacity): split over ``"data"`` when the
  capacity divides by D (the replay memory scales with the devices), replicated otherwise;
* everything else (parameters, optimiser states, log α, ρ, counters, key, hyperparameters):
  replicated.

Inside the learner each minibatch is constrained to be split on its leading (sample) axis
(:func:`constrain_batch`), so the per-sample work of an update runs on B / D samples per
device and XLA's SPMD partitioner all-reduces the batch means behind losses and gradients of
the replicated parameters: the gradient is the average over the whole global batch, every
device applies the same update, and the parameters stay replicated. On one device the mesh
has one entry and the same program runs unchanged.
"""

from __future__ import annotations

import os
from collections.abc import Mapping

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from bgcb_jax.config import ConfigError, TrainConfig

DATA = "data"


def make_mesh(devices=None) -> Mesh:
    """A 1-D mesh, axis ``"data"``, over ``devices`` (default: every device of every process).

    Axis type Auto: shardings are propagated by XLA's partitioner from the jit in/out
    shardings and the constraints the learner places, not tracked in the types."""
    devices = jax.devices() if devices is None else list(devices)
    return jax.make_mesh((len(devices),), (DATA,), axis_types=(jax.sharding.AxisType.Auto,),
                         devices=devices)


def replicated(mesh: Mesh) -> NamedSharding:
    return NamedSharding(mesh, PartitionSpec())


def split(mesh: Mesh) -> NamedSharding:
    """Leading axis split over ``"data"``, the rest whole."""
    return NamedSharding(mesh, PartitionSpec(DATA))


def _leading(x, n: int, mesh: Mesh) -> NamedSharding:
    """Split on the leading axis if it has length ``n`` and ``n`` divides by the devices."""
    ok = len(x.shape) >= 1 and x.shape[0] == n and n % mesh.size == 0
    return split(mesh) if ok else replicated(mesh)


def state_shardings(state, mesh: Mesh, num_envs: int):
    """A TrainState-shaped pytree of NamedSharding for ``state`` (arrays, abstract
    ``jax.ShapeDtypeStruct`` or tracers: only shapes are read)."""
    rep = replicated(mesh)
    capacity = state.buffer.obs.shape[0]
    out = jax.tree.map(lambda _: rep, state)
    return out.replace(
        env_state=jax.tree.map(lambda x: _leading(x, num_envs, mesh), state.env_state),
        buffer=jax.tree.map(lambda x: _leading(x, capacity, mesh), state.buffer),
    )


def constrain(tree, shardings):
    """``jax.lax.with_sharding_constraint`` (``shardings`` a pytree prefix of ``tree``)."""
    return jax.lax.with_sharding_constraint(tree, shardings)


def constrain_batch(tree, mesh: Mesh | None):
    """Constrain every leaf of a minibatch (leading axis = samples) to be split over the
    devices; a no-op without a mesh or when the batch does not divide by the devices."""
    if mesh is None:
        return tree
    leaves = jax.tree.leaves(tree)
    n = leaves[0].shape[0] if leaves else 0
    return constrain(tree, jax.tree.map(lambda x: _leading(x, n, mesh), tree))


def check_devices(cfg: TrainConfig, n_devices: int | None = None) -> int:
    """Refuse a config the data-parallel layout cannot split over ``n_devices`` (default: all
    devices): N environments and the minibatch must divide evenly. Returns the count."""
    n = jax.device_count() if n_devices is None else n_devices
    if n > 1:
        for field, v in (("num_envs", cfg.num_envs), ("agent.batch_size", cfg.agent.batch_size)):
            if v % n:
                raise ConfigError(f"{field}: got {v}; allowed: a multiple of the {n} devices "
                                  f"the training is split over")
    return n


# --------------------------------------------------------------------- multi-host start-up


def _count(environ: Mapping[str, str], name: str) -> int:
    try:
        return int(environ.get(name, "1"))
    except ValueError:
        return 1


def distributed_requested(environ: Mapping[str, str] | None = None) -> str | None:
    """Which standard multi-process launch ``environ`` describes, or None:

    * ``"env"``: ``JAX_COORDINATOR_ADDRESS`` (or ``COORDINATOR_ADDRESS``) with
      ``JAX_NUM_PROCESSES`` and ``JAX_PROCESS_ID`` (or ``NUM_PROCESSES``, ``PROCESS_ID``);
    * ``"slurm"``: a Slurm job step of more than one task (``srun``), as JAX auto-detects it;
    * ``"ompi"``: an Open MPI launch (``mpirun``) of more than one process, idem.

    A Slurm or MPI job of a single process is not distributed: initialising it would make
    JAX show that process one device only (its local rank's).
    """
    env = os.environ if environ is None else environ
    addr = env.get("JAX_COORDINATOR_ADDRESS") or env.get("COORDINATOR_ADDRESS")
    nproc = env.get("JAX_NUM_PROCESSES") or env.get("NUM_PROCESSES")
    pid = env.get("JAX_PROCESS_ID") or env.get("PROCESS_ID")
    if addr and nproc is not None and pid is not None:
        return "env"
    slurm = ("SLURM_JOB_ID", "SLURM_STEP_NODELIST", "SLURM_NTASKS", "SLURM_PROCID",
             "SLURM_LOCALID")
    if all(k in env for k in slurm) and _count(env, "SLURM_NTASKS") > 1:
        return "slurm"
    if "OMPI_MCA_orte_hnp_uri" in env and _count(env, "OMPI_COMM_WORLD_SIZE") > 1:
        return "ompi"
    return None


def maybe_initialize_distributed(environ: Mapping[str, str] | None = None) -> bool:
    """Call ``jax.distributed.initialize()`` when the environment describes a multi-process
    launch (:func:`distributed_requested`); a no-op otherwise or when already initialised.
    Must run before anything touches a JAX backend. Returns whether it initialised."""
    env = os.environ if environ is None else environ
    how = distributed_requested(env)
    if how is None or jax.distributed.is_initialized():
        return False
    if how == "env":
        jax.distributed.initialize(
            coordinator_address=env.get("JAX_COORDINATOR_ADDRESS") or env["COORDINATOR_ADDRESS"],
            num_processes=int(env.get("JAX_NUM_PROCESSES") or env["NUM_PROCESSES"]),
            process_id=int(env.get("JAX_PROCESS_ID") or env["PROCESS_ID"]),
        )
    else:
        jax.distributed.initialize(cluster_detection_method=how)
    return True


def any_process(**flags: bool) -> dict[str, bool]:
    """Each flag or-ed over every process of the run (as given on this one), by name: for a
    decision every process must take at the same point (stop, save) from what only some of
    them may see (a signal, a clock)."""
    if jax.process_count() == 1:
        return {k: bool(v) for k, v in flags.items()}
    from jax.experimental import multihost_utils

    seen = multihost_utils.process_allgather(np.array(list(flags.values()), dtype=np.int32))
    return {k: bool(v) for k, v in zip(flags, np.any(seen, axis=0), strict=True)}


def barrier(name: str) -> None:
    """Wait until every process of the run reaches the barrier ``name``; a no-op with one."""
    if jax.process_count() > 1:
        from jax.experimental import multihost_utils

        multihost_utils.sync_global_devices(name)


DETERMINISTIC_FLAG = "--xla_gpu_deterministic_ops=true"
"""XLA flag that makes GPU reductions and scatters bit-reproducible (at a cost in speed;
ignored on CPU, which is deterministic already)."""


def with_deterministic_ops(xla_flags: str | None) -> str:
    """An ``XLA_FLAGS`` value: ``xla_flags`` with :data:`DETERMINISTIC_FLAG` appended (any
    earlier setting of that flag dropped, every other flag kept in order)."""
    keep = [f for f in (xla_flags or "").split()
            if not f.startswith(DETERMINISTIC_FLAG.split("=")[0])]
    return " ".join([*keep, DETERMINISTIC_FLAG])


def enable_deterministic_ops(environ: dict | None = None) -> str:
    """Switch on deterministic GPU ops in ``XLA_FLAGS``; returns the new value. XLA reads the
    variable once, when JAX starts its backend, so this must run before that (it refuses
    after, rather than do nothing)."""
    from jax._src import xla_bridge

    env = os.environ if environ is None else environ
    if environ is None and getattr(xla_bridge, "backends_are_initialized", lambda: False)():
        raise RuntimeError("deterministic ops must be set before JAX starts its backend")
    env["XLA_FLAGS"] = with_deterministic_ops(env.get("XLA_FLAGS"))
    return env["XLA_FLAGS"]


def per_device_bytes(abstract_tree, shardings) -> int:
    """Bytes one device holds of ``abstract_tree`` laid out by ``shardings`` (same structure)."""
    total = 0
    for x, s in zip(jax.tree.leaves(abstract_tree), jax.tree.leaves(shardings), strict=True):
        total += int(np.prod(s.shard_shape(x.shape))) * np.dtype(x.dtype).itemsize
    return total
