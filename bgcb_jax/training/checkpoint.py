"""Orbax checkpoints of the whole train state, plus the policy alone for evaluation.

A run directory holds ``config.json``, ``metrics.jsonl``, TensorBoard events and
``checkpoints/<step>/`` with three items: ``state`` (every leaf of the TrainState), ``policy``
(the actor's parameters, so evaluation need not read the replay buffer) and ``meta`` (JSON:
step, env steps, package version, config). Orbax writes each step into a temporary folder and
renames it when complete, so a step is listed only once all of it is on disk; temporary
folders left by a killed save are removed when the manager opens the directory for writing.

Faults: a save that fails (disk full, any OSError or orbax error) raises :class:`SaveError`
(an ``OSError``) naming the step, the path and the OS error; orbax's own report of it (many
tracebacks from its writer threads) goes to a log file instead of the terminal. A restore
checks every leaf's shape and dtype against the structure asked for, before and after reading
the data; a step that fails raises :class:`UnreadableCheckpoint`, and :func:`restore_newest` /
:func:`load_policy` fall back to the newest step that restores.

A published policy is one file (:func:`export_policy`): the actor's parameters and the step's
meta item (step, env steps, version, config) in msgpack, written to a temporary file beside
it and renamed, so the file is complete or absent. :func:`load_policy` and
:func:`restore_policy` read such a file as they read a run directory's step.
"""

from __future__ import annotations

import gc
import json
import os
import re
import shutil
import sys
import tempfile
import threading
import time
import traceback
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


class SaveError(OSError):
    """A checkpoint step could not be written. ``details`` is the log file holding orbax's
    own report (None when it printed nothing)."""

    def __init__(self, step: int, path: str | Path, reason: str, details: str | None = None):
        super().__init__(reason)
        self.step, self.path, self.reason, self.details = int(step), str(path), reason, details

    def __str__(self) -> str:
        more = f" (orbax's report: {self.details})" if self.details else ""
        return f"saving checkpoint step {self.step} to {self.path} failed: {self.reason}{more}"


class UnreadableCheckpoint(Exception):
    """A checkpoint step that is listed as complete but does not restore (a truncated or
    missing file, leaves of other shapes or dtypes than asked for, a missing item)."""

    def __init__(self, step: int, reason: str):
        super().__init__(reason)
        self.step, self.reason = int(step), reason

    def __str__(self) -> str:
        return f"checkpoint step {self.step} does not restore: {self.reason}"


def os_error_text(e: BaseException) -> str:
    """The OS error behind ``e`` (``[Errno 28] No space left on device``), looked for along
    the exception chain and in tensorstore's ``os_error_code='N'``; else the first line of
    the innermost cause's message (tensorstore's own, e.g. ``OUT_OF_RANGE: ...``)."""
    seen, chain = set(), []
    x = e
    while x is not None and id(x) not in seen:
        seen.add(id(x))
        chain.append(x)
        x = x.__cause__ or x.__context__
    for x in chain:
        if isinstance(x, OSError) and x.errno:
            return f"[Errno {x.errno}] {os.strerror(x.errno)}"
        m = re.search(r"os_error_code='?(\d+)", str(x))
        if m:
            n = int(m.group(1))
            return f"[Errno {n}] {os.strerror(n)}"
    return first_line(chain[-1])


def first_line(e: BaseException, limit: int = 240) -> str:
    """The first line of an exception's message (its type when empty), at most ``limit``."""
    text = str(e).strip().splitlines()
    line = text[0] if text else type(e).__name__
    return line if len(line) <= limit else line[: limit - 1] + "…"


class _StderrToFile:
    """Send file descriptor 2 (Python's stderr and that of C++ code and of every thread:
    orbax's writer threads, tensorstore, absl, asyncio) to a temporary file while orbax works.

    On success whatever was caught is written to stderr after all (unless ``replay`` is off).
    On failure (an exception, or ``failed`` set inside the block) the garbage that orbax's
    abandoned event loops left is collected first, while its complaints still go to the file
    (otherwise ``Event loop is closed`` and ``exception was never retrieved`` reports print
    when the objects die, at the latest at interpreter exit), and the file is kept as
    ``details`` (when ``keep`` and not empty)."""

    def __init__(self, replay: bool = True, keep: bool = True):
        self.replay, self.keep, self.details, self.failed = replay, keep, None, False

    def __enter__(self):
        sys.stderr.flush()
        try:
            self._file = tempfile.NamedTemporaryFile(prefix="bgcb_jax-orbax-", suffix=".log",
                                                     delete=False)
        except OSError:  # no room for even an empty file: drop the report
            self._file = open(os.devnull, "w+b")
        self._saved = os.dup(2)
        os.dup2(self._file.fileno(), 2)
        return self

    def _settle(self, quiet_s: float = 1.0, limit_s: float = 30.0) -> None:
        """After a failure: join orbax's threads, then wait until nothing more reaches the file
        for ``quiet_s`` (tensorstore's writes still in flight fail one by one and report into
        event loops orbax has closed), collecting garbage meanwhile; at most ``limit_s``."""
        t0 = time.monotonic()
        for t in threading.enumerate():
            if t is not threading.current_thread() and type(t).__module__.startswith("orbax"):
                try:  # orbax's threads re-raise their failure from join()
                    t.join(timeout=max(0.0, limit_s - (time.monotonic() - t0)))
                except Exception:  # noqa: BLE001
                    pass
        last, since = -1, time.monotonic()
        while time.monotonic() - t0 < limit_s:
            gc.collect()
            sys.stderr.flush()
            size = os.fstat(self._file.fileno()).st_size
            now = time.monotonic()
            if size != last:
                last, since = size, now
            elif now - since >= quiet_s:
                break
            time.sleep(0.1)

    def note(self, text: str) -> None:
        """Add ``text`` to the file (whatever ``sys.stderr`` is: a test may capture it)."""
        self._file.write(text.encode(errors="replace"))
        self._file.flush()

    def __exit__(self, exc_type, exc, tb):
        failed = self.failed or exc_type is not None
        if failed:
            self._settle()
        sys.stderr.flush()
        os.dup2(self._saved, 2)
        os.close(self._saved)
        name = self._file.name
        self._file.seek(0)
        data = self._file.read()
        self._file.close()
        if name == os.devnull:
            return False
        if not failed and data and self.replay:
            os.write(2, data)  # a step that went well keeps whatever orbax said
        if failed and data and self.keep:
            self.details = name
        else:
            os.unlink(name)
        return False


def _guarded(fn, caught: _StderrToFile) -> tuple[object, str | None]:
    """(``fn()``, None), or (None, the OS error / first line) when it raised. Runs inside
    ``caught``; the exception (and its traceback, with the frames that still hold orbax's
    futures) is written to the file and dropped before ``caught`` exits, so what it holds is
    collected while stderr still goes to the file."""
    with caught:
        try:
            return fn(), None
        except Exception as e:  # noqa: BLE001  (orbax raises ValueError, OSError, ...)
            reason = os_error_text(e)
            caught.failed = True
            caught.note("".join(traceback.format_exception(e)))
    return None, reason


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
    return {"step": int(step), "iteration": it, "env_steps": it * cfg.env_steps_per_iter,
            "version": package_version(), "config": config_lib.to_dict(cfg), **(extra or {})}


def _write(mngr, step: int, args) -> None:
    """Save and wait; any failure becomes one :class:`SaveError`, and the partial temporary
    folder of the step is removed (it holds no complete data and takes room)."""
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

    caught = _StderrToFile()
    _, reason = _guarded(save, caught)
    if reason is None:
        return
    ckpt_dir = Path(mngr.directory)
    if jax.process_index() == 0:
        for tmp in ckpt_dir.glob(f"{int(step)}{ocp.path.step.TMP_DIR_SUFFIX}*"):
            shutil.rmtree(tmp, ignore_errors=True)
    raise SaveError(step, ckpt_dir / str(int(step)), reason, caught.details)


def close(mngr, quiet: bool = False) -> None:
    """Close a manager; ``quiet`` (after a failed save) keeps orbax's repeated report of the
    failure off the terminal and ignores it."""
    if not quiet:
        mngr.close()
        return
    caught = _StderrToFile(replay=False, keep=False)
    caught.failed = True  # collect what the failed save left while stderr goes to the file
    _guarded(mngr.close, caught)


def save(mngr, step: int, state, cfg: TrainConfig, extra: dict | None = None) -> None:
    """Write step ``step`` (blocking: when this returns the step is complete on disk).
    Raises :class:`SaveError` when it cannot be written."""
    _write(mngr, step, ocp.args.Composite(
        state=ocp.args.StandardSave(_to_items(state)),
        policy=ocp.args.StandardSave(state.agent.policy),
        meta=ocp.args.JsonSave(_meta(step, state.iteration, cfg, extra)),
    ))


def save_policy(mngr, step: int, actor_params, iteration, cfg: TrainConfig,
                extra: dict | None = None) -> None:
    """Write step ``step`` with the policy and meta items only: what evaluation reads
    (:func:`restore_policy`), without the replay buffer; such a step cannot be resumed.
    Raises :class:`SaveError` when it cannot be written."""
    _write(mngr, step, ocp.args.Composite(
        policy=ocp.args.StandardSave(actor_params),
        meta=ocp.args.JsonSave(_meta(step, iteration, cfg, extra)),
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


def disk_bytes(path: str | Path) -> int:
    """Bytes a folder takes on disk (allocated blocks where the OS reports them)."""
    total = 0
    for root, _, files in os.walk(path):
        for f in files:
            st = os.lstat(os.path.join(root, f))
            total += st.st_blocks * 512 if hasattr(st, "st_blocks") else st.st_size
    return total


def space_short(mngr) -> tuple[int, int, int] | None:
    """(free bytes, bytes of the newest complete step, that step) when the file system of the
    checkpoints has less room than that step takes, so the next save would likely fail;
    None when there is room or no step yet."""
    step = mngr.latest_step()
    if step is None:
        return None
    d = Path(mngr.directory)
    need = disk_bytes(d / str(step))
    free = shutil.disk_usage(d).free
    return (free, need, step) if free < need else None


def _check_leaves(got, want, what: str) -> None:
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


def _item_metadata(mngr, step: int, item: str):
    """The stored shapes and dtypes of one item of a step (no data read)."""
    md = ocp.StandardCheckpointHandler().metadata(Path(mngr.directory) / str(step) / item)
    return md.tree if hasattr(md, "tree") else md


def _read_step(step: int, read):
    """``read()`` with orbax's report off the terminal; any failure becomes one
    :class:`UnreadableCheckpoint` naming the step."""
    out, reason = _guarded(read, _StderrToFile(keep=False))
    if reason is not None:
        raise UnreadableCheckpoint(step, reason)
    return out


def _first_that_reads(run_dir, step: int | None, where: str, step_field: str, shown, read):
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
        return _read_step(s, lambda: mngr.restore(
            s, args=ocp.args.Composite(meta=ocp.args.JsonRestore()))["meta"])

    return _first_that_reads(run_dir, step, "resume", "resume_step", run_dir, read)[0]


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
        _check_leaves(_item_metadata(mngr, step, "state"), want, "state")
        out = mngr.restore(step, args=ocp.args.Composite(
            state=ocp.args.StandardRestore(want), meta=ocp.args.JsonRestore()))
        _check_leaves(out["state"], want, "state")
        return out

    out = _read_step(step, read)
    return _from_items(out["state"], abstract_state, shardings), out["meta"]


def restore_newest(run_dir: str | Path, abstract_state, shardings=None,
                   step: int | None = None):
    """(state, meta, skipped): :func:`restore_state` of ``step``, or else of the newest
    complete step that restores; ``skipped`` lists the :class:`UnreadableCheckpoint` of each
    newer step passed over. ``ConfigError`` when none restores, naming each step tried."""
    (state, meta), skipped = _first_that_reads(
        run_dir, step, "resume", "resume_step", run_dir,
        lambda s: restore_state(run_dir, abstract_state, s, shardings))
    return state, meta, skipped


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
    return _meta(step, iteration, cfg, extra)


def write_policy_file(path: str | Path, params, meta: dict) -> None:
    """One policy file: ``params`` (the actor's) and ``meta`` (:func:`policy_meta`), msgpack.
    Written to a temporary file in the same folder and renamed, so ``path`` is complete or
    absent."""
    from flax import serialization

    write_atomic(path, serialization.msgpack_serialize({
        "format": POLICY_FORMAT, "meta": json.dumps(meta, sort_keys=True),
        "params": jax.tree.map(np.asarray, jax.device_get(params))}))


def write_atomic(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file in the same folder, synced and
    renamed, so ``path`` is complete or absent."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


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
            _check_leaves(stored, abstract_fn(meta), "policy")
    except (ValueError, KeyError, TypeError, OSError) as e:
        raise ConfigError(f"checkpoint: {str(path)!r} is not a policy file that restores "
                          f"({first_line(e)})") from e
    dev = _one_device()
    return jax.tree.map(lambda x: jax.device_put(np.asarray(x), dev), stored), meta


def _policy_location(ckpt_path: str | Path) -> tuple[Path, int | None]:
    p = Path(ckpt_path)
    if (p / CKPT_DIR).is_dir():
        return p, None
    if p.parent.name == CKPT_DIR and p.name.isdigit():
        return p.parent.parent, int(p.name)
    raise ConfigError(f"checkpoint: {str(p)!r} is neither a run directory nor a "
                      f"'{CKPT_DIR}/<step>' folder")


def _restore_policy_step(run_dir: Path, step: int, abstract_fn):
    mngr = manager(run_dir, read_only=True)
    dev = _one_device()

    def read():
        stored = _item_metadata(mngr, step, "policy")
        if abstract_fn is None:  # shapes from the checkpoint itself
            want = stored
        else:
            meta = mngr.restore(step, args=ocp.args.Composite(meta=ocp.args.JsonRestore()))
            want = abstract_fn(meta["meta"])
            _check_leaves(stored, want, "policy")
        # Placed on one device whatever device count wrote it.
        target = jax.tree.map(lambda m: jax.ShapeDtypeStruct(m.shape, m.dtype, sharding=dev),
                              want)
        out = mngr.restore(step, args=ocp.args.Composite(
            policy=ocp.args.StandardRestore(target), meta=ocp.args.JsonRestore()))
        _check_leaves(out["policy"], target, "policy")
        return out["policy"], out["meta"]

    return _read_step(step, read)


def load_policy(ckpt_path: str | Path, abstract_fn=None):
    """(actor params, meta, skipped) from a checkpoint step folder ``.../checkpoints/<step>``,
    from a run directory: its newest step that restores (``skipped``: the
    :class:`UnreadableCheckpoint` of each newer step passed over), or from a policy file of
    :func:`export_policy` (nothing skipped). Reads only the policy and meta items.
    ``abstract_fn(meta)``, when given, is the actor-parameter structure the checkpoint's
    config implies (``jax.ShapeDtypeStruct`` leaves); the stored and restored leaves must
    match it. ``ConfigError`` when nothing restores."""
    if Path(ckpt_path).is_file():
        params, meta = _read_policy_file(Path(ckpt_path), abstract_fn)
        return params, meta, []
    run_dir, step = _policy_location(ckpt_path)
    (params, meta), skipped = _first_that_reads(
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
