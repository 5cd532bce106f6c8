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
"""

from __future__ import annotations

import json
import signal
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
    keep = [ln for ln in path.read_text().splitlines()
            if ln and json.loads(ln)["chunk"] <= upto_chunk]
    path.write_text("".join(ln + "\n" for ln in keep))


def _check_memory(abstract, shardings, cfg: TrainConfig) -> int:
    """Bytes of the replay buffer (all devices); refuses to start, before allocating, when a
    device's share cannot fit it."""
    nbytes = sum(x.size * x.dtype.itemsize for x in jax.tree.leaves(abstract.buffer))
    per_dev = sharding.per_device_bytes(abstract.buffer, shardings.buffer)
    dev = jax.local_devices()[0]
    stats = dev.memory_stats() if hasattr(dev, "memory_stats") else None
    if stats and "bytes_limit" in stats:
        free = stats["bytes_limit"] - stats.get("bytes_in_use", 0)
        if per_dev > 0.9 * free:
            raise ConfigError(
                f"agent.buffer_size: {cfg.agent.buffer_size} transitions need "
                f"{per_dev / 2**30:.2f} GiB per device, more than the {free / 2**30:.2f} GiB "
                f"free on {dev}"
            )
    return nbytes


class Logger:
    """metrics.jsonl (deterministic numbers only), timing.jsonl, TensorBoard, terminal."""

    def __init__(self, run_dir: Path, tensorboard: bool = True, enabled: bool = True):
        self.enabled = enabled
        if not enabled:  # a process other than 0 of a multi-process run
            return
        self.metrics = open(run_dir / METRICS, "a")
        self.timing = open(run_dir / TIMING, "a")
        self.tb = None
        if tensorboard:
            from tensorboardX import SummaryWriter

            self.tb = SummaryWriter(str(run_dir / "tb"))

    def log(self, row: dict, elapsed: float) -> None:
        if not self.enabled:
            return
        self.metrics.write(json.dumps(row, sort_keys=True) + "\n")
        self.metrics.flush()
        self.timing.write(json.dumps({"chunk": row["chunk"], "env_steps": row["env_steps"],
                                      "elapsed_s": round(elapsed, 3)}) + "\n")
        self.timing.flush()
        if self.tb is not None:
            for k, v in row.items():
                if isinstance(v, float | int) and k != "chunk":
                    self.tb.add_scalar(k, v, row["env_steps"])
            self.tb.add_scalar("wallclock_s", elapsed, row["env_steps"])
            self.tb.flush()

    def close(self) -> None:
        if not self.enabled:
            return
        self.metrics.close()
        self.timing.close()
        if self.tb is not None:
            self.tb.close()


def prepare(cfg: TrainConfig | None, run_dir: str | Path, resume: bool,
            devices=None) -> tuple[TrainConfig, Path]:
    """Validate and set up the run directory (before any compile or allocation). Counting the
    devices (``sharding.check_devices``; ``devices`` as in :func:`execute`) starts the JAX
    backend but compiles nothing."""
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
        if checkpoint.latest_step(run_dir) is None:
            raise ConfigError(f"resume: {str(run_dir)!r} holds no complete checkpoint")
        meta = checkpoint.read_meta(run_dir)
        checkpoint.check_compatible(meta, cfg, "resume")
    config_lib.validate(cfg)
    check_arm(cfg.env)  # model file, MJCF, joint and site names: before any compile
    # N and the minibatch split evenly over the devices
    sharding.check_devices(cfg, None if devices is None else len(devices))
    if not resume and jax.process_index() == 0:
        if (run_dir / "config.json").exists():
            raise ConfigError(f"run_dir: {str(run_dir)!r} already holds a run; "
                              f"use --resume {run_dir} or another directory")
        run_dir.mkdir(parents=True, exist_ok=True)
        config_lib.save(cfg, run_dir / "config.json")
    return cfg, run_dir


def run(cfg: TrainConfig | None, run_dir: str | Path, resume: bool = False, devices=None,
        **kw) -> dict:
    """Prepare and execute: train to the end of the budget; return the last metrics row."""
    cfg, run_dir = prepare(cfg, run_dir, resume, devices)
    return execute(cfg, run_dir, resume, devices=devices, **kw)


def execute(cfg: TrainConfig, run_dir: Path, resume: bool = False, progress: bool = True,
            tensorboard: bool = True, max_chunks: int | None = None,
            max_seconds: float | None = None, devices=None, on_chunk: Callable | None = None,
            should_stop: Callable | None = None) -> dict:
    """The chunk loop (:func:`chunk_loop`) over a prepared run directory. ``max_chunks`` /
    ``max_seconds`` stop early (after a whole chunk, with a checkpoint); neither is part of
    the config. ``on_chunk(c, state, row, elapsed)`` and ``should_stop(c, state, row,
    elapsed)`` are called after this loop's own logging, saving and stop checks, with the row
    metrics.jsonl gets; a True from ``should_stop`` ends the run with a checkpoint, as
    ``max_seconds`` does. ``devices`` (default: every device) is the list the mesh spans, so a
    scaling benchmark can compare device counts in one process."""
    env = make_env(cfg.env)
    n_dev = sharding.check_devices(cfg, None if devices is None else len(devices))
    mesh = sharding.make_mesh(devices)
    rep = sharding.replicated(mesh)
    primary = jax.process_index() == 0
    abstract = jax.eval_shape(lambda: init_state(cfg, env, jax.random.PRNGKey(cfg.seed)))
    shardings = sharding.state_shardings(abstract, mesh, cfg.num_envs)
    nbytes = _check_memory(abstract, shardings, cfg)
    mngr = checkpoint.manager(run_dir)
    if resume:
        state, meta = checkpoint.restore_state(run_dir, abstract, shardings=shardings)
        done_chunks = int(meta["step"])
        if primary:
            _truncate_jsonl(run_dir / METRICS, done_chunks)
            _truncate_jsonl(run_dir / TIMING, done_chunks)
    else:
        # Built in place, already laid out over the mesh (no host copy, no inputs to place).
        state = jax.jit(lambda: init_state(cfg, env, jax.random.PRNGKey(cfg.seed)),
                        out_shardings=shardings)()
        done_chunks = 0
    total = num_chunks(cfg)
    steps_per_chunk = cfg.iters_per_chunk * cfg.num_envs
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
            checkpoint.save(mngr, c + 1, state, cfg)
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
            checkpoint.save(mngr, last, state, cfg)
    finally:
        bar.close()
        logger.close()
        mngr.close()
    return row or {}
