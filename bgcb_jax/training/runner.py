"""Running a training job: the chunk loop and the train command's hooks on it.

The learner (``learner.py``) knows nothing of files; this module drives it chunk by chunk,
data-parallel over a mesh of every visible device (``sharding.py``; one device is a mesh of
one, the same program). With several processes (``jax.distributed``) every process runs the
same loop; only process 0 writes the logs and the run directory's config.

The loop itself is :func:`chunk_loop`: any ``state -> (state, metrics)`` function, one agent's
chunk or ``jax.vmap`` of it over a batch of agents, with a per-chunk callback and a stop rule.
:func:`execute` drives it for the train command, and so do the experiment scripts (sweeps,
time to accuracy, benchmarks). Each concern around the loop has its module:

- ``startup``: the start-up, run once before anything compiles (config, arm, devices, the
  state's shapes and layout, memory);
- ``memory``: the start-up memory estimate and its refusal, XLA's out-of-memory report;
- ``rundir``: the run directory (:func:`prepare`), its logs (``metrics.jsonl``,
  ``timing.jsonl``, TensorBoard) and :func:`read_jsonl`;
- ``saving``: the stop signals, the checkpoint writer and the resume.

Before the loop :func:`execute` compiles the learner chunk, with a line on the terminal when it
starts and one when it ends (the seconds and what the persistent compilation cache did); the
logged evaluation compiles on a thread of its own while the first chunk runs, with a line of
its own. Between chunks it writes metrics (``timing.jsonl``'s seconds count from before the
compile, and from the process's start), shows progress (a bar whose rate and ETA leave out the
compile and the warm-up chunks) and saves checkpoints. SIGTERM and Ctrl-C finish the current
chunk, save a checkpoint at the current step, wait until it is on disk, and return normally;
the stop message is the last line printed, after the bar is closed.

Faults (docs/reliability.md): a config whose start-up memory exceeds what the device has free
is refused before anything is allocated; a save that fails raises ``faults.SaveError`` after a
warning, ahead of it, when the disk has less room than the last checkpoint took; a resume
passes over checkpoint steps that do not restore, sets them aside and notes it in the next line
of ``metrics.jsonl``. A chunk in which the learner's non-finite guard dropped updates gets a
line on the terminal; one that updated at every iteration and dropped every update ends the run
with ``faults.Diverged``, that chunk logged but not saved (its agent is the chunk before's).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from itertools import count
from pathlib import Path
from typing import Any

import jax
import numpy as np
from tqdm import tqdm

from bgcb_jax import compile_cache
from bgcb_jax.config import TrainConfig
from bgcb_jax.training import faults, saving, selection, sharding
from bgcb_jax.training.learner import make_chunk, make_eval, num_chunks
from bgcb_jax.training.rundir import Logger, prepare, process_age_s
from bgcb_jax.training.startup import Startup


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


def run(cfg: TrainConfig | None, run_dir: str | Path, resume: bool = False, devices=None,
        resume_step: int | None = None, **kw) -> dict:
    """Prepare and execute: train to the end of the budget; return the last metrics row."""
    started, run_dir = prepare(cfg, run_dir, resume, devices, resume_step)
    return execute(started, run_dir, resume, resume_step=resume_step, **kw)


def execute(started: Startup, run_dir: Path, resume: bool = False, progress: bool = True,
            tensorboard: bool = True, max_chunks: int | None = None,
            max_seconds: float | None = None, resume_step: int | None = None,
            on_chunk: Callable | None = None, should_stop: Callable | None = None) -> dict:
    """The chunk loop (:func:`chunk_loop`) over a prepared run directory (:func:`prepare`,
    whose start-up ``started`` carries the config, the environment, the mesh and the state's
    layout: nothing is checked or shaped again here). ``max_chunks`` / ``max_seconds`` stop
    early (after a whole chunk, with a checkpoint); neither is part of the config.
    ``on_chunk(c, state, row, elapsed)`` and ``should_stop(c, state, row, elapsed)`` are
    called after this loop's own logging, saving and stop checks, with the row metrics.jsonl
    gets; a True from ``should_stop`` ends the run with a checkpoint, as ``max_seconds``
    does. A chunk whose every update was dropped as non-finite raises ``faults.Diverged``
    after it is logged, unsaved, and neither hook is called for it. A resume starts from
    ``resume_step``, else from the newest step that restores (``saving.resume``)."""
    cfg, env, mesh = started.cfg, started.env, started.mesh
    shardings, rep = started.shardings, started.replicated
    n_dev, nbytes = started.n_devices, started.replay_bytes
    primary = jax.process_index() == 0
    note: dict = {}
    if resume:
        state, done_chunks, note = saving.resume(run_dir, started.abstract, shardings,
                                                 resume_step, primary)
    else:
        state = started.init_state()
        done_chunks = 0
    mngr = saving.Saver(run_dir, cfg, primary)  # after the resume, which may set steps aside
    total = num_chunks(cfg)
    steps_per_chunk = cfg.iters_per_chunk * cfg.env_steps_per_iter
    if primary:
        print(f"bgcb_jax: preset {cfg.preset}, N = {cfg.num_envs}, n_g = "
              f"{cfg.updates_per_iter}, {total} chunks of {steps_per_chunk:,} env steps, replay "
              f"{nbytes / 2**20:.1f} MiB on {n_dev} × {jax.devices()[0].device_kind} "
              f"({jax.process_count()} process(es)); run dir {run_dir}")
    # The clock of timing.jsonl and max_seconds counts the compile, as time to accuracy and
    # the equal-wall-clock comparisons with the baselines count theirs; the bar's does not.
    t0, age = time.perf_counter(), process_age_s()
    end = total if max_chunks is None else min(total, done_chunks + max_chunks)
    chunk_fn, eval_fn = _compile(cfg, env, mesh, shardings, rep, state, primary,
                                 chunks_to_run=end > done_chunks)
    selector = (selection.Selector(cfg, env, run_dir, write=primary)
                if cfg.select_pairs else None)
    logger = Logger(run_dir, tensorboard, enabled=primary)
    logger.pending.update(note)

    def new_bar(chunks_done: int) -> tqdm:
        # Its clock starts when it is made: after the compile, and again after each chunk
        # with warm-up iterations (no updates: several times faster than training) and after
        # the process's first chunk, which compiles the evaluation, so its rate and ETA are
        # those of the chunks that train.
        return tqdm(total=total * steps_per_chunk, initial=chunks_done * steps_per_chunk,
                    unit="step", unit_scale=True, disable=not progress or not primary,
                    dynamic_ncols=True)

    bar = new_bar(done_chunks)
    stopped: list[str] = []  # the stop message, printed once the bar is closed
    counts = {k: int(v) for k, v in jax.device_get(
        {"updates": state.agent.num_updates, "dropped": state.agent.skipped_updates}).items()}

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

    # With several processes every one must save and stop at the same chunk (a save and a
    # chunk are collectives), but a signal or the clock reaches each at its own time: each
    # decision is or-ed over the processes (sharding.any_process) before it is acted on.
    def log(c, state, row, elapsed) -> None:
        nonlocal bar
        ran, dropped = _dropped(counts, row)
        if dropped and primary:
            tqdm.write(f"chunk {c + 1}: {dropped} of {ran} updates dropped as non-finite (a "
                       "loss, gradient or parameter; the learner's guard)")
        # Diverged: a chunk that updated at every iteration and dropped every update (a chunk
        # that is partly warm-up, with a few updates, does not count).
        seen = sharding.any_process(
            signal=flag.stop,
            diverged=ran == cfg.iters_per_chunk * cfg.updates_per_iter and dropped == ran)
        signalled, diverged = seen["signal"], seen["diverged"]
        kept = ((c + 1) % cfg.checkpoint_every == 0 or c + 1 == total or signalled
                ) and not diverged
        if kept and selector is not None:
            row.update(selector(c + 1, state))
        logger.log(row, elapsed, None if age is None else age + elapsed)
        if row["learning_fraction"] < 1 or (c == done_chunks and eval_fn is not None):
            bar.leave = False  # cleared, not left on a line of its own
            bar.close()
            bar = new_bar(c + 1)
        else:
            bar.update(steps_per_chunk)
        bar.set_postfix(err=f"{row.get('eval_error_mm', float('nan')):.1f}mm",
                        rho=f"{row['rho_state']:.3f}", alpha=f"{row['alpha_state']:.3g}")
        if diverged:
            raise faults.Diverged(c + 1, ran, mngr.latest_step())
        if kept:
            mngr.save(c + 1, state)
        if on_chunk is not None:
            on_chunk(c, state, row, elapsed)

    def stop(c, state, row, elapsed) -> bool:
        timed_out = max_seconds is not None and elapsed > max_seconds
        asked = (not timed_out and not flag.stop and should_stop is not None
                 and bool(should_stop(c, state, row, elapsed)))
        seen = sharding.any_process(time=timed_out, signal=flag.stop, asked=asked)
        if seen["time"]:
            stopped.append(f"time budget of {max_seconds:.0f} s reached; checkpoint at "
                           f"chunk {c + 1} is complete")
            return True
        if seen["signal"]:
            stopped.append(f"stopped by signal; checkpoint at chunk {c + 1} is complete")
            return True
        return seen["asked"]

    try:
        with saving.StopFlag() as flag:
            state, last, row = chunk_loop(step, state, end, start=done_chunks, to_row=to_row,
                                          on_chunk=log, should_stop=stop, t0=t0)
        if last > done_chunks and mngr.latest_step() != last:
            if selector is not None:  # stopped between kept steps: its line is written, unscored
                selector(last, state)
            mngr.save(last, state)
    finally:
        bar.close()
        logger.close()
        mngr.close()  # waits for the last save to be on disk
    if stopped:  # the last line, under the closed bar (every process says why it stopped)
        print(stopped[0], flush=True)
    return row or {}


def _dropped(counts: dict, row: dict) -> tuple[int, int]:
    """(updates run, updates dropped by the non-finite guard) in the chunk of ``row``, from its
    running totals against those of the chunk before, in ``counts`` (updated to ``row``'s)."""
    now = {"updates": int(row["updates"]), "dropped": int(row["skipped_updates"])}
    ran, dropped = now["updates"] - counts["updates"], now["dropped"] - counts["dropped"]
    counts.update(now)
    return ran, dropped


def _compile(cfg: TrainConfig, env, mesh, shardings, rep, state, primary: bool,
             chunks_to_run: bool = True):
    """The learner chunk, compiled ahead of the loop for ``state``'s shapes and layout
    (``jit(...).lower(...).compile()``), between two lines on the terminal: "compiling the
    training program…" and how long it took (tracing, which the persistent cache does not
    save, and XLA's part) with what the cache did (``compile_cache.Watch``); compiling here
    rather than in the first chunk is what lets the bar's rate leave it out. And the logged
    evaluation (None without ``eval_pairs``, or with ``chunks_to_run`` False: none will run),
    compiled on a thread beside the first chunk (:func:`_compiled_beside_the_first_chunk`)."""
    chunk = jax.jit(make_chunk(cfg, env, with_eval=False, mesh=mesh),
                    in_shardings=(shardings,), out_shardings=(shardings, rep),
                    donate_argnums=0)
    evaluate = (jax.jit(make_eval(cfg, env), in_shardings=(rep,), out_shardings=rep)
                if cfg.eval_pairs and chunks_to_run else None)
    if primary:
        print("compiling the training program with XLA (minutes, unless the compile cache "
              "has it)…", flush=True)
    with compile_cache.Watch() as watch:
        lowered = chunk.lower(state)
        traced = time.perf_counter() - watch.t0
        chunk = lowered.compile()
    if primary:
        print(f"compiled the training program in {watch.seconds:.1f} s (tracing {traced:.1f} "
              f"s, XLA {watch.seconds - traced:.1f} s); {watch.summary()}", flush=True)
    return chunk, (None if evaluate is None
                   else _compiled_beside_the_first_chunk(evaluate, state.agent.policy, primary))


def _compiled_beside_the_first_chunk(evaluate, policy, primary: bool) -> Callable:
    """``evaluate`` (a jitted function of the policy) traced and compiled on a thread of its own
    for ``policy``'s shapes, started now, before the loop dispatches the first chunk; its first
    call waits for that compile (and raises what it raised). On a GPU the call that runs a
    chunk was seen to hold the host until the chunk ends (docs/startup.md), so compiling at the
    first call, after that dispatch, would come after the chunk; on the thread the compile runs
    while the device runs the chunk. ``timing.jsonl``'s clock counts it either way. Its line on
    the terminal, written at the first call, says how long the compile took and what the
    compile cache did. The thread is not a daemon: a process that ends before the first call
    (an error, a signal) waits for the compile to finish, so that its exit is its own (a daemon
    thread inside XLA's compile at interpreter shutdown can abort the process) and no cache
    entry is left half written."""
    spec = jax.eval_shape(lambda p: p, policy)
    done: dict = {}

    def compile_():
        try:
            with compile_cache.Watch() as watch:
                lowered = evaluate.lower(spec)
                done["traced"] = time.perf_counter() - watch.t0
                done["program"] = lowered.compile()
            done["watch"] = watch
        except BaseException as e:  # re-raised in the caller's thread, at the first call
            done["error"] = e

    thread = threading.Thread(target=compile_, name="compile the evaluation")
    thread.start()

    def run(policy):
        if "shown" not in done:  # the first call
            thread.join()
            if "error" in done:
                raise done["error"]
            watch, traced = done["watch"], done["traced"]
            if primary:
                tqdm.write(f"compiled the evaluation in {watch.seconds:.1f} s (tracing "
                           f"{traced:.1f} s, XLA {watch.seconds - traced:.1f} s) beside the "
                           f"first chunk; {watch.summary()}")
            done["shown"] = True
        return done["program"](policy)

    return run
