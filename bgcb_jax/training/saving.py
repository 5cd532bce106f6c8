"""Saving a run and taking it up again: the stop signals, the checkpoint writer, the resume.

SIGTERM and Ctrl-C set a flag (:class:`StopFlag`) the chunk loop reads between chunks, so the
run ends after a whole chunk with a checkpoint. :class:`Saver` writes the checkpoints and warns
ahead of a save when the disk has less room than the last one took. :func:`resume` restores the
step asked for, else the newest that restores; steps it passes over are set aside in
:data:`SET_ASIDE`, never deleted, and the logs are cut back to the step resumed
(docs/reliability.md).
"""

from __future__ import annotations

import shutil
import signal
import sys
from pathlib import Path

from tqdm import tqdm

from bgcb_jax.config import TrainConfig
from bgcb_jax.training import checkpoint, diskio, faults, sharding
from bgcb_jax.training.rundir import METRICS, TIMING, truncate_jsonl

SET_ASIDE = "checkpoints_set_aside"
"""Run-directory folder that receives checkpoint steps a resume passes over (unreadable ones,
or newer ones than ``--resume-step``), so the resumed run can write those steps again."""


class StopFlag:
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


def set_aside(run_dir: Path, steps: list[int]) -> Path | None:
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


def resume(run_dir: Path, abstract, shardings, resume_step: int | None, primary: bool):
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
    # Only process 0 moves steps and cuts logs; the other processes must have listed the
    # steps before it moves them, and must not open the checkpoint writer (which lists them
    # again) until it is done.
    sharding.barrier("bgcb_jax resume: steps listed")
    if primary:
        where = set_aside(run_dir, newer)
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
        truncate_jsonl(run_dir / METRICS, done)
        truncate_jsonl(run_dir / TIMING, done)
    sharding.barrier("bgcb_jax resume: steps set aside")
    return state, done, note


class Saver:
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
            short = diskio.space_short(self.mngr)
            if short is not None:
                free, need, last = short
                tqdm.write(f"warning: {free / 2**20:.1f} MiB free on the disk of "
                           f"{self.mngr.directory}, the last checkpoint (step {last}) took "
                           f"{need / 2**20:.1f} MiB: the next save may fail", file=sys.stderr)
                self.warned = True
        try:
            checkpoint.save(self.mngr, step, state, self.cfg)
        except faults.SaveError:
            self.failed = True
            raise

    def close(self) -> None:
        checkpoint.close(self.mngr, quiet=self.failed)
