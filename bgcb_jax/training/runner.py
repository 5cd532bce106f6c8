"""Running a training job on disk: run directory, chunk loop, logging, checkpoints, resume.

The learner (``learner.py``) knows nothing of files; this module drives it chunk by chunk,
data-parallel over a mesh of every visible device (``sharding.py``; one device is a mesh of
one, the same program). With several processes (``jax.distributed``) every process runs the
same loop; only process 0 writes the logs and the run directory's config.
Between chunks it writes metrics (``metrics.jsonl``, TensorBoard under ``tb/``), shows progress
and saves checkpoints. SIGTERM and Ctrl-C finish the current chunk, save a checkpoint at the
current step, wait until it is on disk, and return normally.

The loop itself is :func:`chunk_loop`: any ``state -> (state, metrics)`` function, one agent's
chunk or ``jax.vmap`` of it over a batch of agents, with a per-chunk callback and a stop rule.
:func:`execute` drives it, and so do the experiment scripts (sweeps, time to accuracy,
benchmarks).

Faults (docs/reliability.md): a config whose start-up memory exceeds what the device has free
is refused before anything is allocated; a save that fails raises ``checkpoint.SaveError``
after a warning, ahead of it, when the disk has less room than the last checkpoint took; a
resume passes over checkpoint steps that do not restore, sets them aside and notes it in the
next line of ``metrics.jsonl``.
"""

from __future__ import annotations

import json
import shutil
import signal
import sys
import time
from collections.abc import Callable
from itertools import count
from pathlib import Path
from typing import Any

import jax
import numpy as np
from tqdm import tqdm

from bgcb_jax import config as config_lib
from bgcb_jax.config import ConfigError, TrainConfig
from bgcb_jax.env import make_env
from bgcb_jax.env.arm import check_arm
from bgcb_jax.training import checkpoint, sharding
from bgcb_jax.training.learner import init_state, make_chunk, make_eval, num_chunks

METRICS = "metrics.jsonl"
TIMING = "timing.jsonl"


class _StopFlag:
    """Set by SIGTERM / SIGINT; the loop checks it between chunks."""

    def __init__(self):
        self.stop = False
        self._old = {}

    def __enter__(self):
        for sig in (signal.SIGTERM, signal.SIGINT):
            try:
                self._old[sig] = signal.signal(sig, self._handle)
            except ValueError:  # not the main thread: leave signals alone
                pass
        return self

    def _handle(self, signum, frame):
        self.stop = True

    def __exit__(self, *exc):
        for sig, old in self._old.items():
            signal.signal(sig, old)


def fetch(c: int, state, metrics):
    """The default row of :func:`chunk_loop`: the chunk's metrics on the host (numpy)."""
    return jax.device_get(metrics)


def chunk_loop(chunk_fn: Callable, state, n_chunks: int | None, *, start: int = 0,
               to_row: Callable = fetch, on_chunk: Callable | None = None,
               should_stop: Callable | None = None,
               t0: float | None = None) -> tuple[Any, int, Any]:
    """Run ``state, metrics = chunk_fn(state)`` for chunks ``start .. n_chunks - 1`` (without
    end when ``n_chunks`` is None: then ``should_stop`` ends it); return (state, chunks done,
    last row or None when no chunk ran).

    After each chunk ``c`` (0-based; ``c + 1`` chunks are then done, counting from the start of
    the run, so a resumed run continues its count):

    - ``row = to_row(c, state, metrics)`` brings what the callbacks need to the host (default
      :func:`fetch`: the metrics, ``jax.device_get``), which also waits for the chunk;
    - ``on_chunk(c, state, row, elapsed)`` logs, saves, prints; ``elapsed`` is seconds since
      ``t0`` (``time.perf_counter()``; default: when the loop starts) taken after ``to_row``;
    - ``should_stop(c, state, row, elapsed)`` returning True ends the loop there (a time budget,
      an accuracy threshold, a signal); its ``elapsed`` is taken after ``on_chunk``, so the
      callback's own time counts against a budget.

    ``chunk_fn`` may be one agent's jitted chunk or ``jax.jit(jax.vmap(chunk))`` over stacked
    states: the loop only passes the state on and the metrics out, whatever their shapes.
    """
    t0 = time.perf_counter() if t0 is None else t0
    done, row = start, None
    for c in count(start) if n_chunks is None else range(start, n_chunks):
        state, m = chunk_fn(state)
        row = to_row(c, state, m)
        done = c + 1
        if on_chunk is not None:
            on_chunk(c, state, row, time.perf_counter() - t0)
        if should_stop is not None and should_stop(c, state, row, time.perf_counter() - t0):
            break
    return state, done, row


def read_jsonl(path: str | Path) -> list[dict]:
    """The rows of a log this module writes (``metrics.jsonl``, ``timing.jsonl``)."""
    return [json.loads(ln) for ln in Path(path).read_text().splitlines() if ln.strip()]


def _truncate_jsonl(path: Path, upto_chunk: int) -> None:
    """Drop log lines written after the checkpoint we resume from (keeps logs exact)."""
    if not path.exists():
        return
    keep = []
    for ln in path.read_text(errors="replace").splitlines():
        try:
            row = json.loads(ln)
        except ValueError:  # empty, or torn by a write that failed (a full disk)
            continue
        if row["chunk"] <= upto_chunk:
            keep.append(ln)
    path.write_text("".join(ln + "\n" for ln in keep))


SET_ASIDE = "checkpoints_set_aside"
"""Run-directory folder that receives checkpoint steps a resume passes over (unreadable ones,
or newer ones than ``--resume-step``), so the resumed run can write those steps again."""

MEMORY_FIELDS = "num_envs, agent.batch_size and agent.buffer_size"


def _free_memory(dev) -> tuple[int, str] | None:
    """(bytes, what they are) a run can still allocate on ``dev``: the allocator's limit less
    what is in use on an accelerator, the host's available memory on CPU; None if unknown."""
    stats = dev.memory_stats() if hasattr(dev, "memory_stats") else None
    if stats and "bytes_limit" in stats:
        return stats["bytes_limit"] - stats.get("bytes_in_use", 0), f"free on {dev}"
    if dev.platform == "cpu":
        import psutil  # a dependency of orbax: host memory on any OS

        return psutil.virtual_memory().available, "of host memory available"
    return None


def memory_estimate(abstract, shardings, cfg: TrainConfig) -> dict[str, int]:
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


UPDATE_FLOATS_PER_UNIT = 48
"""float32 temporaries of one update per minibatch sample and hidden unit: XLA's
``memory_analysis`` of the CPU chunk gave 43 at 64 units (docs/results.md §1, "Training
loop"); 48 leaves a margin."""

ENV_COPIES = 3
"""Environment states counted: the state, the stepped state and the step's working arrays.
On CPU the chunk updates the states in place (its temporaries barely grow with N); the
other two are a margin for accelerators, where it was not measured."""


def _check_memory(abstract, shardings, cfg: TrainConfig) -> int:
    """Bytes of the replay buffer (all devices); refuses to start (``ConfigError``, before
    anything is allocated) when :func:`memory_estimate` exceeds 90 % of what the device has
    free (on CPU, what the host has available for all of this process's devices together)."""
    nbytes = sum(x.size * x.dtype.itemsize for x in jax.tree.leaves(abstract.buffer))
    parts = memory_estimate(abstract, shardings, cfg)
    dev = jax.local_devices()[0]
    free = _free_memory(dev)
    if free is None:
        return nbytes
    avail, what = free
    share = 1
    if dev.platform == "cpu":  # host memory holds every local device's share
        share = sum(d.process_index == jax.process_index()
                    for d in shardings.buffer.obs.mesh.devices.flat)
    need = share * sum(parts.values())
    if need > 0.9 * avail:
        raise ConfigError(memory_advice(
            f"this config needs ≈ {_size(need)} at start-up"
            + (f" ({share} devices)" if share > 1 else " per device") + " ("
            + ", ".join(f"{k} {_size(v)}" for k, v in parts.items()) + "), more "
            f"than 90 % of the {_size(avail)} {what}", cfg))
    return nbytes


def _size(n: int) -> str:
    return f"{n / 2**30:.2f} GiB" if n >= 2**30 else f"{n / 2**20:.1f} MiB"


def memory_advice(problem: str, cfg: TrainConfig | None = None) -> str:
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
    why = f"XLA ran out of device memory ({checkpoint.first_line(e)})"
    print(f"error: {memory_advice(why, cfg)}", file=sys.stderr)


def _memory_guard(cfg: TrainConfig, devices=None) -> None:
    """:func:`_check_memory` from shapes alone (nothing allocated, nothing compiled), so a
    config that cannot fit is refused before its run directory is written."""
    env = make_env(cfg.env)
    abstract = jax.eval_shape(lambda: init_state(cfg, env, jax.random.PRNGKey(cfg.seed)))
    mesh = sharding.make_mesh(devices)
    _check_memory(abstract, sharding.state_shardings(abstract, mesh, cfg.num_envs), cfg)


def _set_aside(run_dir: Path, steps: list[int]) -> Path | None:
    """Move checkpoint steps out of ``checkpoints/`` into :data:`SET_ASIDE` (kept, never
    deleted); returns that folder, or None when there was nothing to move."""
    if not steps:
        return None
    dest = run_dir / SET_ASIDE
    dest.mkdir(exist_ok=True)
    for s in steps:
        target = dest / str(s)
        k = 1
        while target.exists():
            k += 1
            target = dest / f"{s}-{k}"
        shutil.move(str(run_dir / checkpoint.CKPT_DIR / str(s)), str(target))
    return dest


def _resume(run_dir: Path, abstract, shardings, resume_step: int | None, primary: bool):
    """(state, chunks done, fields for the next metrics line) of a resume: the step asked for,
    else the newest that restores. Steps passed over (unreadable, or newer than the one asked
    for) are set aside, in one line on stderr, and the logs cut back to the step resumed."""
    state, meta, skipped = checkpoint.restore_newest(run_dir, abstract, shardings, resume_step)
    done = int(meta["step"])
    newer = [s for s in checkpoint.all_steps(run_dir) if s > done]
    note: dict = {}
    if newer:
        note = {"resumed_from_step": done,
                "skipped_bad_steps": [e.step for e in skipped]}
    if primary:
        where = _set_aside(run_dir, newer)
        if skipped:
            which = ", ".join(str(e.step) for e in skipped)
            why = "; ".join(f"step {e.step}: {e.reason}" if len(skipped) > 1 else e.reason
                            for e in skipped)
            print(f"resume: checkpoint step{'s' if len(skipped) > 1 else ''} {which} of "
                  f"{run_dir} {'do' if len(skipped) > 1 else 'does'} not restore ({why}); "
                  f"resuming from step {done}, the newest that does; set aside in {where}",
                  file=sys.stderr)
        elif newer:
            print(f"resume: from step {done} as asked; the newer steps {newer} are set aside "
                  f"in {where}", file=sys.stderr)
        _truncate_jsonl(run_dir / METRICS, done)
        _truncate_jsonl(run_dir / TIMING, done)
    return state, done, note


class _Saver:
    """The run's checkpoint writer: warns once, before a save, when the disk has less room
    than the last checkpoint took; after a failed save closes orbax quietly."""

    def __init__(self, run_dir: Path, cfg: TrainConfig, primary: bool):
        self.mngr = checkpoint.manager(run_dir, max_to_keep=cfg.keep_checkpoints)
        self.cfg, self.primary = cfg, primary
        self.warned = self.failed = False

    def latest_step(self) -> int | None:
        return self.mngr.latest_step()

    def save(self, step: int, state) -> None:
        if self.primary and not self.warned:
            short = checkpoint.space_short(self.mngr)
            if short is not None:
                free, need, last = short
                tqdm.write(f"warning: {free / 2**20:.1f} MiB free on the disk of "
                           f"{self.mngr.directory}, the last checkpoint (step {last}) took "
                           f"{need / 2**20:.1f} MiB: the next save may fail", file=sys.stderr)
                self.warned = True
        try:
            checkpoint.save(self.mngr, step, state, self.cfg)
        except checkpoint.SaveError:
            self.failed = True
            raise

    def close(self) -> None:
        checkpoint.close(self.mngr, quiet=self.failed)


def _append(f, text: str) -> None:
    """Write and flush a log line; a failure (a full disk) names the file."""
    try:
        f.write(text)
        f.flush()
    except OSError as e:
        raise OSError(e.errno, e.strerror, f.name) from None


class Logger:
    """metrics.jsonl (deterministic numbers only), timing.jsonl, TensorBoard, terminal."""

    def __init__(self, run_dir: Path, tensorboard: bool = True, enabled: bool = True):
        self.enabled = enabled
        if not enabled:  # a process other than 0 of a multi-process run
            return
        self.metrics = open(run_dir / METRICS, "a")
        self.timing = open(run_dir / TIMING, "a")
        self.tb = None
        self.pending: dict = {}  # fields for the next metrics line only (e.g. a resume's note)
        if tensorboard:
            from tensorboardX import SummaryWriter

            self.tb = SummaryWriter(str(run_dir / "tb"))

    def log(self, row: dict, elapsed: float) -> None:
        if not self.enabled:
            return
        _append(self.metrics, json.dumps({**row, **self.pending}, sort_keys=True) + "\n")
        self.pending = {}
        _append(self.timing, json.dumps({"chunk": row["chunk"], "env_steps": row["env_steps"],
                                         "elapsed_s": round(elapsed, 3)}) + "\n")
        if self.tb is not None:
            for k, v in row.items():
                if isinstance(v, float | int) and k != "chunk":
                    self.tb.add_scalar(k, v, row["env_steps"])
            self.tb.add_scalar("wallclock_s", elapsed, row["env_steps"])
            self.tb.flush()

    def close(self) -> None:
        if not self.enabled:
            return
        for f in (self.metrics, self.timing):
            try:
                f.close()
            except OSError:  # every line was flushed; only a line whose write failed is lost
                pass
        if self.tb is not None:
            self.tb.close()


def prepare(cfg: TrainConfig | None, run_dir: str | Path, resume: bool,
            devices=None, resume_step: int | None = None) -> tuple[TrainConfig, Path]:
    """Validate and set up the run directory (before any compile or allocation). Counting the
    devices (``sharding.check_devices``; ``devices`` as in :func:`execute`) starts the JAX
    backend but compiles nothing. ``resume_step`` (with ``resume``) must be a complete step."""
    run_dir = Path(run_dir)
    if resume:
        cfg_path = run_dir / "config.json"
        if not cfg_path.is_file():
            raise ConfigError(f"resume: {str(run_dir)!r} has no config.json (not a run directory)")
        try:
            cfg = config_lib.load(cfg_path)
        except (TypeError, ValueError, KeyError) as e:
            raise ConfigError(
                f"resume: {str(cfg_path)!r} is not a config of this version: {e}") from e
        meta = checkpoint.read_meta(run_dir, resume_step)  # ConfigError if none reads
        checkpoint.check_compatible(meta, cfg, "resume")
    elif resume_step is not None:
        raise ConfigError(f"resume_step: got {resume_step}; allowed only with --resume")
    config_lib.validate(cfg)
    check_arm(cfg.env)  # model file, MJCF, joint and site names: before any compile
    # N and the minibatch split evenly over the devices
    sharding.check_devices(cfg, None if devices is None else len(devices))
    _memory_guard(cfg, devices)
    if not resume and jax.process_index() == 0:
        if (run_dir / "config.json").exists():
            raise ConfigError(f"run_dir: {str(run_dir)!r} already holds a run; "
                              f"use --resume {run_dir} or another directory")
        run_dir.mkdir(parents=True, exist_ok=True)
        config_lib.save(cfg, run_dir / "config.json")
    return cfg, run_dir


def run(cfg: TrainConfig | None, run_dir: str | Path, resume: bool = False, devices=None,
        resume_step: int | None = None, **kw) -> dict:
    """Prepare and execute: train to the end of the budget; return the last metrics row."""
    cfg, run_dir = prepare(cfg, run_dir, resume, devices, resume_step)
    return execute(cfg, run_dir, resume, devices=devices, resume_step=resume_step, **kw)


def execute(cfg: TrainConfig, run_dir: Path, resume: bool = False, progress: bool = True,
            tensorboard: bool = True, max_chunks: int | None = None,
            max_seconds: float | None = None, devices=None, resume_step: int | None = None,
            on_chunk: Callable | None = None, should_stop: Callable | None = None) -> dict:
    """The chunk loop (:func:`chunk_loop`) over a prepared run directory. ``max_chunks`` /
    ``max_seconds`` stop early (after a whole chunk, with a checkpoint); neither is part of
    the config. ``on_chunk(c, state, row, elapsed)`` and ``should_stop(c, state, row,
    elapsed)`` are called after this loop's own logging, saving and stop checks, with the row
    metrics.jsonl gets; a True from ``should_stop`` ends the run with a checkpoint, as
    ``max_seconds`` does. ``devices`` (default: every device) is the list the mesh spans, so a
    scaling benchmark can compare device counts in one process. A resume starts from
    ``resume_step``, else from the newest step that restores (:func:`_resume`)."""
    env = make_env(cfg.env)
    n_dev = sharding.check_devices(cfg, None if devices is None else len(devices))
    mesh = sharding.make_mesh(devices)
    rep = sharding.replicated(mesh)
    primary = jax.process_index() == 0
    abstract = jax.eval_shape(lambda: init_state(cfg, env, jax.random.PRNGKey(cfg.seed)))
    shardings = sharding.state_shardings(abstract, mesh, cfg.num_envs)
    nbytes = _check_memory(abstract, shardings, cfg)
    note: dict = {}
    if resume:
        state, done_chunks, note = _resume(run_dir, abstract, shardings, resume_step, primary)
    else:
        # Built in place, already laid out over the mesh (no host copy, no inputs to place).
        state = jax.jit(lambda: init_state(cfg, env, jax.random.PRNGKey(cfg.seed)),
                        out_shardings=shardings)()
        done_chunks = 0
    mngr = _Saver(run_dir, cfg, primary)  # after the resume, which may set steps aside
    total = num_chunks(cfg)
    steps_per_chunk = cfg.iters_per_chunk * cfg.env_steps_per_iter
    if primary:
        print(f"bgcb_jax: preset {cfg.preset}, N = {cfg.num_envs}, n_g = "
              f"{cfg.updates_per_iter}, {total} chunks of {steps_per_chunk:,} env steps, replay "
              f"{nbytes / 2**20:.1f} MiB on {n_dev} × {jax.devices()[0].device_kind} "
              f"({jax.process_count()} process(es)); run dir {run_dir}")
    chunk_fn = jax.jit(make_chunk(cfg, env, with_eval=False, mesh=mesh),
                       in_shardings=(shardings,), out_shardings=(shardings, rep),
                       donate_argnums=0)
    eval_fn = (jax.jit(make_eval(cfg, env), in_shardings=(rep,), out_shardings=rep)
               if cfg.eval_pairs else None)
    logger = Logger(run_dir, tensorboard, enabled=primary)
    logger.pending.update(note)
    bar = tqdm(total=total * steps_per_chunk, initial=done_chunks * steps_per_chunk,
               unit="step", unit_scale=True, disable=not progress or not primary,
               dynamic_ncols=True)
    t0 = time.perf_counter()

    def step(state):
        state, m = chunk_fn(state)
        if eval_fn is not None:
            m = {**m, **eval_fn(state.agent.policy)}
        return state, m

    def to_row(c, state, m) -> dict:
        m = {k: float(np.asarray(v)) for k, v in jax.device_get(m).items()}
        if m["train_episodes"] == 0:  # no episode ended: no training-episode stats
            for k in ("train_final_error_mm", "train_success_rate", "episode_return"):
                m.pop(k)
        return {"chunk": c + 1, "env_steps": (c + 1) * steps_per_chunk,
                "updates": int(jax.device_get(state.agent.num_updates)), **m}

    def log(c, state, row, elapsed) -> None:
        logger.log(row, elapsed)
        bar.update(steps_per_chunk)
        bar.set_postfix(err=f"{row.get('eval_error_mm', float('nan')):.1f}mm",
                        rho=f"{row['rho_state']:.3f}", alpha=f"{row['alpha_state']:.3g}")
        if (c + 1) % cfg.checkpoint_every == 0 or c + 1 == total or flag.stop:
            mngr.save(c + 1, state)
        if on_chunk is not None:
            on_chunk(c, state, row, elapsed)

    def stop(c, state, row, elapsed) -> bool:
        if max_seconds is not None and elapsed > max_seconds:
            bar.write(f"time budget of {max_seconds:.0f} s reached at chunk {c + 1}")
            return True
        if flag.stop:
            bar.write(f"stopped by signal; checkpoint at chunk {c + 1} is complete")
            return True
        return should_stop is not None and bool(should_stop(c, state, row, elapsed))

    end = total if max_chunks is None else min(total, done_chunks + max_chunks)
    try:
        with _StopFlag() as flag:
            state, last, row = chunk_loop(step, state, end, start=done_chunks, to_row=to_row,
                                          on_chunk=log, should_stop=stop, t0=t0)
        if last > done_chunks and mngr.latest_step() != last:
            mngr.save(last, state)
    finally:
        bar.close()
        logger.close()
        mngr.close()
    return row or {}
