"""Orbax checkpoints of the whole train state, plus the policy alone for evaluation.

A run directory holds ``config.json``, ``metrics.jsonl``, TensorBoard events and
``checkpoints/<step>/`` with three items: ``state`` (every leaf of the TrainState), ``policy``
(the actor's parameters, so evaluation need not read the replay buffer) and ``meta`` (JSON:
step, env steps, package version, config). Orbax writes each step into a temporary folder and
renames it when complete, so a step is listed only once all of it is on disk; temporary
folders left by a killed save are removed when the manager opens the directory for writing.

Faults: a save that fails (disk full, any OSError or orbax error) raises
:class:`faults.SaveError` (an ``OSError``) naming the step, the path and the OS error;
orbax's own report of it (many tracebacks from its writer threads) goes to a log file instead
of the terminal. A restore checks every leaf's shape and dtype against the structure asked
for, before and after reading the data; a step that fails raises
:class:`UnreadableCheckpoint`, and :func:`restore_newest` / :func:`policy_file.load_policy`
fall back to the newest step that restores.

The policy item is read, and published as one file, by :mod:`policy_file`.
"""

from __future__ import annotations

import json
import shutil
from importlib import metadata
from pathlib import Path

import absl.logging
import jax
import numpy as np
import orbax.checkpoint as ocp

from bgcb_jax import config as config_lib
from bgcb_jax.config import ConfigError, TrainConfig
from bgcb_jax.training import faults

CKPT_DIR = "checkpoints"

# Orbax warns on every read-only open (which evaluation and resume checks do by design).
absl.logging.set_verbosity(absl.logging.ERROR)


class UnreadableCheckpoint(Exception):
    """A checkpoint step that is listed as complete but does not restore (a truncated or
    missing file, leaves of other shapes or dtypes than asked for, a missing item)."""

    def __init__(self, step: int, reason: str):
        super().__init__(reason)
        self.step, self.reason = int(step), reason

    def __str__(self) -> str:
        return f"checkpoint step {self.step} does not restore: {self.reason}"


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


def one_device():
    """Where a leaf goes when no layout is asked for: this process's first device. Always
    given explicitly: orbax's default, the layout that wrote the checkpoint, fails when the
    checkpoint came from another device count."""
    return jax.sharding.SingleDeviceSharding(jax.local_devices()[0])


def _sharding_leaves(abstract, shardings) -> list:
    n = len(jax.tree.leaves(abstract))
    if shardings is None:
        return [one_device()] * n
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


def meta_item(step: int, iteration, cfg: TrainConfig, extra: dict | None) -> dict:
    it = int(jax.device_get(iteration))
    return {"step": int(step), "iteration": it, "env_steps": it * cfg.env_steps_per_iter,
            "version": package_version(), "config": config_lib.to_dict(cfg), **(extra or {})}


def _write(mngr, step: int, args) -> None:
    """Save and wait; any failure becomes one :class:`faults.SaveError`, and the partial
    temporary folder of the step is removed (it holds no complete data and takes room)."""
    def save():
        try:
            mngr.save(step, args=args, force=True)
            mngr.wait_until_finished()
        except Exception:
            try:  # let orbax's other writer threads end while stderr goes to the file
                mngr.wait_until_finished()
            except Exception:  # noqa: BLE001  (the same failure, reported again)
                pass
            raise

    caught = faults.StderrToFile()
    _, reason = faults.guarded(save, caught)
    if reason is None:
        return
    ckpt_dir = Path(mngr.directory)
    if jax.process_index() == 0:
        for tmp in ckpt_dir.glob(f"{int(step)}{ocp.path.step.TMP_DIR_SUFFIX}*"):
            shutil.rmtree(tmp, ignore_errors=True)
    raise faults.SaveError(step, ckpt_dir / str(int(step)), reason, caught.details)


def close(mngr, quiet: bool = False) -> None:
    """Close a manager; ``quiet`` (after a failed save) keeps orbax's repeated report of the
    failure off the terminal and ignores it."""
    if not quiet:
        mngr.close()
        return
    caught = faults.StderrToFile(replay=False, keep=False)
    caught.failed = True  # collect what the failed save left while stderr goes to the file
    faults.guarded(mngr.close, caught)


def save(mngr, step: int, state, cfg: TrainConfig, extra: dict | None = None) -> None:
    """Write step ``step`` (blocking: when this returns the step is complete on disk).
    Raises :class:`faults.SaveError` when it cannot be written."""
    _write(mngr, step, ocp.args.Composite(
        state=ocp.args.StandardSave(_to_items(state)),
        policy=ocp.args.StandardSave(state.agent.policy),
        meta=ocp.args.JsonSave(meta_item(step, state.iteration, cfg, extra)),
    ))


def save_policy(mngr, step: int, actor_params, iteration, cfg: TrainConfig,
                extra: dict | None = None) -> None:
    """Write step ``step`` with the policy and meta items only: what evaluation reads
    (:func:`policy_file.restore_policy`), without the replay buffer; such a step cannot be
    resumed. Raises :class:`faults.SaveError` when it cannot be written."""
    _write(mngr, step, ocp.args.Composite(
        policy=ocp.args.StandardSave(actor_params),
        meta=ocp.args.JsonSave(meta_item(step, iteration, cfg, extra)),
    ))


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


def check_leaves(got, want, what: str) -> None:
    """Raise ValueError unless ``got`` has the tree structure, shapes and dtypes of ``want``
    (leaves: arrays, ``jax.ShapeDtypeStruct`` or orbax's array metadata)."""
    gl, gdef = jax.tree.flatten(got)
    wl, wdef = jax.tree_util.tree_flatten_with_path(want)
    if gdef != jax.tree.structure(want):
        raise ValueError(f"{what}: {len(gl)} leaves stored, {len(wl)} expected (another "
                         f"structure)")
    for (path, w), g in zip(wl, gl, strict=True):
        if tuple(g.shape) != tuple(w.shape) or np.dtype(g.dtype) != np.dtype(w.dtype):
            raise ValueError(f"{what} leaf {jax.tree_util.keystr(path)}: {np.dtype(g.dtype)}"
                             f"{list(g.shape)}, expected {np.dtype(w.dtype)}{list(w.shape)}")


def item_metadata(mngr, step: int, item: str):
    """The stored shapes and dtypes of one item of a step (no data read)."""
    md = ocp.StandardCheckpointHandler().metadata(Path(mngr.directory) / str(step) / item)
    return md.tree if hasattr(md, "tree") else md


def read_step(step: int, read):
    """``read()`` with orbax's report off the terminal; any failure becomes one
    :class:`UnreadableCheckpoint` naming the step."""
    out, reason = faults.guarded(read, faults.StderrToFile(keep=False))
    if reason is not None:
        raise UnreadableCheckpoint(step, reason)
    return out


def first_that_reads(run_dir, step: int | None, where: str, step_field: str, shown, read):
    """(``read(s)``, the :class:`UnreadableCheckpoint` of each step skipped) for ``step``, or
    else for the newest complete step that reads. Refused (``ConfigError``): no complete
    step, a ``step`` that is not one, or no step that reads."""
    steps = all_steps(run_dir)
    if not steps:
        raise ConfigError(f"{where}: {str(shown)!r} holds no complete checkpoint")
    if step is not None and step not in steps:
        raise ConfigError(f"{step_field}: got {step}; allowed: a complete checkpoint step of "
                          f"{str(shown)!r}: {steps}")
    tried = []
    for s in [step] if step is not None else steps[::-1]:
        try:
            return read(s), tried
        except UnreadableCheckpoint as e:
            tried.append(e)
    listed = "; ".join(f"step {e.step} ({e.reason})" for e in tried)
    raise ConfigError(f"{where}: no checkpoint of {str(shown)!r} restores; tried {listed}"
                      + (f"; complete steps: {steps}" if step is not None else ""))


def _open_step(run_dir: str | Path, step: int | None, where: str, shown: str | Path):
    """(read-only manager, step): the step given, else the newest complete one."""
    mngr = manager(run_dir, read_only=True)
    step = mngr.latest_step() if step is None else step
    if step is None:
        raise ConfigError(f"{where}: {str(shown)!r} holds no complete checkpoint")
    return mngr, step


def read_meta(run_dir: str | Path, step: int | None = None) -> dict:
    """The meta item of ``step``, or else of the newest complete step whose meta reads."""
    def read(s):
        mngr = manager(run_dir, read_only=True)
        return read_step(s, lambda: mngr.restore(
            s, args=ocp.args.Composite(meta=ocp.args.JsonRestore()))["meta"])

    return first_that_reads(run_dir, step, "resume", "resume_step", run_dir, read)[0]


def check_compatible(meta: dict, cfg: TrainConfig, where: str) -> None:
    """Refuse a checkpoint written by another package version or an incompatible config."""
    if meta.get("version") != package_version():
        raise ConfigError(
            f"{where}: checkpoint written by bgcb_jax {meta.get('version')!r}, this is "
            f"{package_version()!r}; allowed: the same version"
        )
    if _normalised(meta.get("config")) != _as_recorded(cfg):
        raise ConfigError(f"{where}: checkpoint's config differs from {where}'s config.json")


def _as_recorded(cfg: config_lib.TrainConfig):
    """The config as a checkpoint's meta records it, read back from JSON."""
    return json.loads(json.dumps(config_lib.to_dict(cfg)))


def _normalised(saved):
    """A checkpoint's recorded config with the fields added to the package since it was
    written at their defaults (each new field's default is the behaviour before it), as JSON
    reads it back; as recorded when it is not a config this package reads."""
    try:
        return _as_recorded(config_lib.from_dict(saved))
    except (TypeError, AttributeError, ValueError):
        return saved


def restore_state(run_dir: str | Path, abstract_state, step: int | None = None,
                  shardings=None):
    """Every leaf of the train state, restored bit for bit into the structure given (default:
    the newest complete step); raises :class:`UnreadableCheckpoint` when that step does not
    restore or its leaves have other shapes or dtypes than ``abstract_state``'s.

    ``shardings`` (a pytree of ``jax.sharding.Sharding`` like ``abstract_state``, e.g. from
    ``sharding.state_shardings``) restores each leaf straight into that layout, whatever
    layout or device count wrote the checkpoint; without it, everything on this process's
    first device."""
    mngr, step = _open_step(run_dir, step, "resume", run_dir)
    want = _abstract_items(abstract_state, shardings)

    def read():
        check_leaves(item_metadata(mngr, step, "state"), want, "state")
        out = mngr.restore(step, args=ocp.args.Composite(
            state=ocp.args.StandardRestore(want), meta=ocp.args.JsonRestore()))
        check_leaves(out["state"], want, "state")
        return out

    out = read_step(step, read)
    return _from_items(out["state"], abstract_state, shardings), out["meta"]


def restore_newest(run_dir: str | Path, abstract_state, shardings=None,
                   step: int | None = None):
    """(state, meta, skipped): :func:`restore_state` of ``step``, or else of the newest
    complete step that restores; ``skipped`` lists the :class:`UnreadableCheckpoint` of each
    newer step passed over. ``ConfigError`` when none restores, naming each step tried."""
    (state, meta), skipped = first_that_reads(
        run_dir, step, "resume", "resume_step", run_dir,
        lambda s: restore_state(run_dir, abstract_state, s, shardings))
    return state, meta, skipped
