"""A run directory: its config, its logs, and setting it up before anything compiles.

A run directory holds ``config.json`` (the config, fixed when the run starts),
``metrics.jsonl`` (deterministic numbers only, one line per chunk), ``timing.jsonl``
(wall-clock seconds per chunk: ``elapsed_s`` from the chunk loop's start, before the compile,
and ``process_s`` from the process's start, its imports and start-up included, where the
system records when a process started), TensorBoard's ``tb/`` and the checkpoints (``saving``,
``checkpoint``). :func:`prepare` checks a new run's config or reads a resumed run's, runs the
start-up (``startup.start``) once, and only then writes ``config.json``; :class:`Logger`
appends the lines, :func:`read_jsonl` reads them back.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import jax

from bgcb_jax import config as config_lib
from bgcb_jax.config import ConfigError, TrainConfig
from bgcb_jax.training import checkpoint
from bgcb_jax.training.startup import Startup, start

METRICS = "metrics.jsonl"
TIMING = "timing.jsonl"
CONFIG = "config.json"


def process_age_s() -> float | None:
    """Seconds since this process started, from the kernel's record of its start (Linux:
    ``/proc/self/stat``'s start time against CLOCK_BOOTTIME, to a clock tick, 10 ms); None
    where the system has no such record."""
    try:
        fields = Path("/proc/self/stat").read_text().rsplit(")", 1)[1].split()
        started = int(fields[19]) / os.sysconf("SC_CLK_TCK")  # field 22, counted from 3
        return time.clock_gettime(time.CLOCK_BOOTTIME) - started
    except (OSError, ValueError, IndexError, AttributeError):
        return None


def read_jsonl(path: str | Path) -> list[dict]:
    """The rows of a log a run writes (``metrics.jsonl``, ``timing.jsonl``)."""
    return [json.loads(ln) for ln in Path(path).read_text().splitlines() if ln.strip()]


def truncate_jsonl(path: Path, upto_chunk: int) -> None:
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
        self.pending: dict = {}  # fields for the next metrics line only (e.g. a resume's note)
        if not enabled:  # a process other than 0 of a multi-process run: writes nothing
            return
        self.metrics = open(run_dir / METRICS, "a")
        self.timing = open(run_dir / TIMING, "a")
        self.tb = None
        if tensorboard:
            from tensorboardX import SummaryWriter

            self.tb = SummaryWriter(str(run_dir / "tb"))

    def log(self, row: dict, elapsed: float, process_s: float | None = None) -> None:
        """Append a chunk's lines: ``row`` to metrics.jsonl, ``elapsed`` (and ``process_s``
        where given) to timing.jsonl, both to TensorBoard."""
        if not self.enabled:
            return
        _append(self.metrics, json.dumps({**row, **self.pending}, sort_keys=True) + "\n")
        self.pending = {}
        times = {"elapsed_s": round(elapsed, 3)}
        if process_s is not None:
            times["process_s"] = round(process_s, 3)
        _append(self.timing, json.dumps({"chunk": row["chunk"], "env_steps": row["env_steps"],
                                         **times}) + "\n")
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
            devices=None, resume_step: int | None = None) -> tuple[Startup, Path]:
    """(start-up, run directory) of a run, set up before any compile or allocation: a resume
    reads the run's ``config.json`` and checks that its checkpoint (``resume_step``, a
    complete step, else the newest) matches it; then :func:`startup.start` (``devices`` as
    there) checks and shapes everything once; a new run's directory is created and its
    ``config.json`` written only after that, so a refused config leaves no directory."""
    run_dir = Path(run_dir)
    if resume:
        cfg_path = run_dir / CONFIG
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
    started = start(cfg, devices)
    if not resume and jax.process_index() == 0:
        if (run_dir / CONFIG).exists():
            raise ConfigError(f"run_dir: {str(run_dir)!r} already holds a run; "
                              f"use --resume {run_dir} or another directory")
        run_dir.mkdir(parents=True, exist_ok=True)
        config_lib.save(started.cfg, run_dir / CONFIG)
    return started, run_dir
