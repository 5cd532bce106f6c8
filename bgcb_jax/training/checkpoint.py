"""Orbax checkpoints of the whole train state, plus the policy alone for evaluation.

A run directory holds ``config.json``, ``metrics.jsonl``, TensorBoard events and
``checkpoints/<step>/`` with three items: ``state`` (every leaf of the TrainState), ``policy``
(the actor's parameters, so evaluation need not read the replay buffer) and ``meta`` (JSON:
step, env steps, package version, config). Orbax writes each step into a temporary folder and
renames it when complete, so a step is listed only once all of it is on disk; temporary
folders left by a killed save are removed when the manager opens the directory for writing.
"""

from __future__ import annotations

import json
from importlib import metadata
from pathlib import Path

import absl.logging
import jax
import numpy as np
import orbax.checkpoint as ocp

from bgcb_jax import config as config_lib
from bgcb_jax.config import ConfigError, TrainConfig

CKPT_DIR = "checkpoints"

# Orbax warns on every read-only open (which evaluation and resume checks do by design).
absl.logging.set_verbosity(absl.logging.ERROR)


def package_version() -> str:
    try:
        return metadata.version("bgcb_jax")
    except metadata.PackageNotFoundError:
        return "0+unknown"


def manager(run_dir: str | Path, read_only: bool = False, max_to_keep: int = 3):
    path = (Path(run_dir) / CKPT_DIR).resolve()
    opts = ocp.CheckpointManagerOptions(
        max_to_keep=max_to_keep,
        create=not read_only,
        read_only=read_only,
        cleanup_tmp_directories=not read_only,
        enable_async_checkpointing=False,
    )
    return ocp.CheckpointManager(path, options=opts, item_names=("state", "policy", "meta"))


def _to_items(tree) -> dict:
    """Leaves keyed by position. Orbax refuses zero-size arrays (MJX keeps some, e.g. an
    empty actuator history), so those are left out and rebuilt from the abstract state."""
    leaves = jax.tree.leaves(tree)
    return {f"leaf{i:05d}": x for i, x in enumerate(leaves) if x.size > 0}


def _zeros(a, sharding):
    # Built shard by shard, so it also works where the sharding spans other processes.
    return jax.make_array_from_callback(a.shape, sharding,
                                        lambda idx: np.zeros(a.shape, a.dtype)[idx])


def _one_device():
    """Where a leaf goes when no layout is asked for: this process's first device. Always
    given explicitly: orbax's default, the layout that wrote the checkpoint, fails when the
    checkpoint came from another device count."""
    return jax.sharding.SingleDeviceSharding(jax.local_devices()[0])


def _sharding_leaves(abstract, shardings) -> list:
    n = len(jax.tree.leaves(abstract))
    if shardings is None:
        return [_one_device()] * n
    out = jax.tree.leaves(shardings)
    if len(out) != n:
        raise ValueError(f"shardings: {len(out)} leaves for a state of {n}")
    return out


def _from_items(items: dict, abstract, shardings=None):
    leaves, treedef = jax.tree.flatten(abstract)
    out = [items[f"leaf{i:05d}"] if a.size > 0 else _zeros(a, s)
           for i, (a, s) in enumerate(zip(leaves, _sharding_leaves(abstract, shardings),
                                          strict=True))]
    return jax.tree.unflatten(treedef, out)


def _abstract_items(abstract, shardings=None) -> dict:
    leaves = jax.tree.leaves(abstract)
    return {f"leaf{i:05d}": jax.ShapeDtypeStruct(a.shape, a.dtype, sharding=s)
            for i, (a, s) in enumerate(zip(leaves, _sharding_leaves(abstract, shardings),
                                           strict=True)) if a.size > 0}


def _meta(step: int, iteration, cfg: TrainConfig, extra: dict | None) -> dict:
    it = int(jax.device_get(iteration))
    return {"step": int(step), "iteration": it, "env_steps": it * cfg.num_envs,
            "version": package_version(), "config": config_lib.to_dict(cfg), **(extra or {})}


def save(mngr, step: int, state, cfg: TrainConfig, extra: dict | None = None) -> None:
    """Write step ``step`` (blocking: when this returns the step is complete on disk)."""
    mngr.save(
        step,
        args=ocp.args.Composite(
            state=ocp.args.StandardSave(_to_items(state)),
            policy=ocp.args.StandardSave(state.agent.policy),
            meta=ocp.args.JsonSave(_meta(step, state.iteration, cfg, extra)),
        ),
        force=True,
    )
    mngr.wait_until_finished()


def save_policy(mngr, step: int, actor_params, iteration, cfg: TrainConfig,
                extra: dict | None = None) -> None:
    """Write step ``step`` with the policy and meta items only: what evaluation reads
    (:func:`restore_policy`), without the replay buffer; such a step cannot be resumed."""
    mngr.save(
        step,
        args=ocp.args.Composite(
            policy=ocp.args.StandardSave(actor_params),
            meta=ocp.args.JsonSave(_meta(step, iteration, cfg, extra)),
        ),
        force=True,
    )
    mngr.wait_until_finished()


def latest_step(run_dir: str | Path) -> int | None:
    path = Path(run_dir) / CKPT_DIR
    if not path.is_dir():
        return None
    return manager(run_dir, read_only=True).latest_step()


def all_steps(run_dir: str | Path) -> list[int]:
    """The complete checkpoint steps of a run directory, oldest first."""
    path = Path(run_dir) / CKPT_DIR
    if not path.is_dir():
        return []
    return sorted(manager(run_dir, read_only=True).all_steps())


def _open_step(run_dir: str | Path, step: int | None, where: str, shown: str | Path):
    """(read-only manager, step): the step given, else the newest complete one."""
    mngr = manager(run_dir, read_only=True)
    step = mngr.latest_step() if step is None else step
    if step is None:
        raise ConfigError(f"{where}: {str(shown)!r} holds no complete checkpoint")
    return mngr, step


def read_meta(run_dir: str | Path, step: int | None = None) -> dict:
    mngr, step = _open_step(run_dir, step, "resume", run_dir)
    return mngr.restore(step, args=ocp.args.Composite(meta=ocp.args.JsonRestore()))["meta"]


def check_compatible(meta: dict, cfg: TrainConfig, where: str) -> None:
    """Refuse a checkpoint written by another package version or an incompatible config."""
    if meta.get("version") != package_version():
        raise ConfigError(
            f"{where}: checkpoint written by bgcb_jax {meta.get('version')!r}, this is "
            f"{package_version()!r}; allowed: the same version"
        )
    if meta.get("config") != json.loads(json.dumps(config_lib.to_dict(cfg))):
        raise ConfigError(f"{where}: checkpoint's config differs from {where}'s config.json")


def restore_state(run_dir: str | Path, abstract_state, step: int | None = None,
                  shardings=None):
    """Every leaf of the train state, restored bit for bit into the structure given.

    ``shardings`` (a pytree of ``jax.sharding.Sharding`` like ``abstract_state``, e.g. from
    ``sharding.state_shardings``) restores each leaf straight into that layout, whatever
    layout or device count wrote the checkpoint; without it, everything on this process's
    first device."""
    mngr, step = _open_step(run_dir, step, "resume", run_dir)
    out = mngr.restore(
        step,
        args=ocp.args.Composite(
            state=ocp.args.StandardRestore(_abstract_items(abstract_state, shardings)),
            meta=ocp.args.JsonRestore(),
        ),
    )
    return _from_items(out["state"], abstract_state, shardings), out["meta"]


def restore_policy(ckpt_path: str | Path):
    """(actor params, meta) from a checkpoint step folder ``.../checkpoints/<step>``, or from a
    run directory (its newest step). Reads only the policy and meta items."""
    p = Path(ckpt_path)
    if (p / CKPT_DIR).is_dir():
        run_dir, step = p, None
    elif p.parent.name == CKPT_DIR and p.name.isdigit():
        run_dir, step = p.parent.parent, int(p.name)
    else:
        raise ConfigError(f"checkpoint: {str(p)!r} is neither a run directory nor a "
                          f"'{CKPT_DIR}/<step>' folder")
    mngr, step = _open_step(run_dir, step, "checkpoint", p)
    # Shapes from the checkpoint, placed on one device whatever device count wrote it.
    md = ocp.StandardCheckpointHandler().metadata(Path(mngr.directory) / str(step) / "policy")
    md = md.tree if hasattr(md, "tree") else md
    dev = _one_device()
    target = jax.tree.map(lambda m: jax.ShapeDtypeStruct(m.shape, m.dtype, sharding=dev), md)
    out = mngr.restore(
        step,
        args=ocp.args.Composite(policy=ocp.args.StandardRestore(target),
                                meta=ocp.args.JsonRestore()),
    )
    return out["policy"], out["meta"]
