"""The policy alone: one file to publish, and the policy read back from a checkpoint or file.

A published policy is one file (:func:`export_policy`): the actor's parameters and the step's
meta item (step, env steps, version, config) in msgpack, written to a temporary file beside
it and renamed, so the file is complete or absent. :func:`load_policy` and
:func:`restore_policy` read such a file as they read a run directory's step (the policy and
meta items of :mod:`checkpoint`), falling back to the newest step that restores.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import jax
import numpy as np
import orbax.checkpoint as ocp

from bgcb_jax.config import ConfigError, TrainConfig
from bgcb_jax.training import checkpoint, diskio, faults

POLICY_FORMAT = "bgcb_jax.policy/1"


def export_policy(ckpt_path: str | Path, path: str | Path) -> dict:
    """Write the policy of a checkpoint (a run directory's newest step that restores, a
    ``checkpoints/<step>`` folder or a policy file) to one file ``path``: the actor's
    parameters and the meta item, msgpack (:func:`write_policy_file`). Returns the meta
    written."""
    params, meta, _ = load_policy(ckpt_path)
    write_policy_file(path, params, meta)
    return meta


def policy_meta(step: int, iteration, cfg: TrainConfig, extra: dict | None = None) -> dict:
    """The meta item a checkpoint of ``step`` carries (what :func:`load_policy` returns)."""
    return checkpoint.meta_item(step, iteration, cfg, extra)


def write_policy_file(path: str | Path, params, meta: dict) -> None:
    """One policy file: ``params`` (the actor's) and ``meta`` (:func:`policy_meta`), msgpack.
    Written to a temporary file in the same folder and renamed, so ``path`` is complete or
    absent."""
    from flax import serialization

    diskio.write_atomic(path, serialization.msgpack_serialize({
        "format": POLICY_FORMAT, "meta": json.dumps(meta, sort_keys=True),
        "params": jax.tree.map(np.asarray, jax.device_get(params))}))


def _read_policy_file(path: Path, abstract_fn):
    """(params, meta) of a policy file; :class:`ConfigError` when it is not one or its leaves
    do not match ``abstract_fn(meta)``."""
    from flax import serialization

    try:
        data = serialization.msgpack_restore(path.read_bytes())
        if not isinstance(data, dict) or data.get("format") != POLICY_FORMAT:
            raise ValueError(f"not a {POLICY_FORMAT} file")
        meta, stored = json.loads(data["meta"]), data["params"]
        if abstract_fn is not None:
            checkpoint.check_leaves(stored, abstract_fn(meta), "policy")
    except (ValueError, KeyError, TypeError, OSError) as e:
        raise ConfigError(f"checkpoint: {str(path)!r} is not a policy file that restores "
                          f"({faults.first_line(e)})") from e
    dev = checkpoint.one_device()
    return jax.tree.map(lambda x: jax.device_put(np.asarray(x), dev), stored), meta


def _policy_location(ckpt_path: str | Path) -> tuple[Path, int | None]:
    p = Path(ckpt_path)
    if (p / checkpoint.CKPT_DIR).is_dir():
        return p, None
    if p.parent.name == checkpoint.CKPT_DIR and p.name.isdigit():
        return p.parent.parent, int(p.name)
    raise ConfigError(f"checkpoint: {str(p)!r} is neither a run directory nor a "
                      f"'{checkpoint.CKPT_DIR}/<step>' folder")


def _restore_policy_step(run_dir: Path, step: int, abstract_fn):
    mngr = checkpoint.manager(run_dir, read_only=True)
    dev = checkpoint.one_device()

    def read():
        stored = checkpoint.item_metadata(mngr, step, "policy")
        if abstract_fn is None:  # shapes from the checkpoint itself
            want = stored
        else:
            meta = mngr.restore(step, args=ocp.args.Composite(meta=ocp.args.JsonRestore()))
            want = abstract_fn(meta["meta"])
            checkpoint.check_leaves(stored, want, "policy")
        # Placed on one device whatever device count wrote it.
        target = jax.tree.map(lambda m: jax.ShapeDtypeStruct(m.shape, m.dtype, sharding=dev),
                              want)
        out = mngr.restore(step, args=ocp.args.Composite(
            policy=ocp.args.StandardRestore(target), meta=ocp.args.JsonRestore()))
        checkpoint.check_leaves(out["policy"], target, "policy")
        return out["policy"], out["meta"]

    return checkpoint.read_step(step, read)


def load_policy(ckpt_path: str | Path, abstract_fn=None):
    """(actor params, meta, skipped) from a checkpoint step folder ``.../checkpoints/<step>``,
    from a run directory: its newest step that restores (``skipped``: the
    :class:`checkpoint.UnreadableCheckpoint` of each newer step passed over), or from a policy
    file of :func:`export_policy` (nothing skipped). Reads only the policy and meta items.
    ``abstract_fn(meta)``, when given, is the actor-parameter structure the checkpoint's
    config implies (``jax.ShapeDtypeStruct`` leaves); the stored and restored leaves must
    match it. ``ConfigError`` when nothing restores."""
    if Path(ckpt_path).is_file():
        params, meta = _read_policy_file(Path(ckpt_path), abstract_fn)
        return params, meta, []
    run_dir, step = _policy_location(ckpt_path)
    (params, meta), skipped = checkpoint.first_that_reads(
        run_dir, step, "checkpoint", "checkpoint", ckpt_path,
        lambda s: _restore_policy_step(run_dir, s, abstract_fn))
    return params, meta, skipped


def restore_policy(ckpt_path: str | Path):
    """(actor params, meta): :func:`load_policy`, saying on stderr which steps it passed
    over."""
    params, meta, skipped = load_policy(ckpt_path)
    for e in skipped:
        print(f"warning: {ckpt_path}: {e}; using step {meta['step']}", file=sys.stderr)
    return params, meta
