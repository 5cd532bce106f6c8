"""``python -m bgcb_jax.train``: train the BG–CB model on the arm.

    python -m bgcb_jax.train                          # `cpu` preset, run dir runs/cpu-<time>
    python -m bgcb_jax.train gpu --num-envs 8192 --agent.batch-size 2048
    python -m bgcb_jax.train --resume runs/cpu-20261214-101500
    python -m bgcb_jax.train --resume runs/cpu-20261214-101500 --resume-step 40
    python -m bgcb_jax.train gpu --max-seconds 600    # stop (with a checkpoint) at 10 min
    python -m bgcb_jax.train gpu --deterministic      # bit-reproducible GPU ops

The first argument, the preset (paper | cpu | gpu; default cpu), picks the defaults; every
TrainConfig field can then be overridden (``--help`` lists them with their docstrings;
``python -m bgcb_jax.train gpu --help`` shows the gpu preset's values). The options are
:class:`TrainArgs`, parsed by tyro (``bgcb_jax.cli``). ``--resume`` takes no preset and no
overrides: a run's config is fixed when it starts. It continues from the newest checkpoint
step that restores (``--resume-step N``: from step N; newer steps are set aside, not deleted).
``--deterministic`` sets ``XLA_FLAGS=--xla_gpu_deterministic_ops=true`` (appended to any
``XLA_FLAGS`` given) before JAX starts; the run directory records it (``launch.json``) and a
resume uses it again.

Exit codes (docs/reliability.md): 0 done or stopped by a signal (with a checkpoint); 2 bad
input, found before anything compiles (a config that does not fit memory, a checkpoint that
does not restore); 3 a write failed (a checkpoint save, disk full): the newest complete
checkpoint and the resume command are printed; 4 out of device memory at compile or run time;
5 the learner diverged (every update of a chunk dropped as non-finite): the newest checkpoint,
from before, is printed.

Training is data-parallel over every visible device. A multi-process launch (Slurm ``srun``,
``mpirun``, or ``JAX_COORDINATOR_ADDRESS`` + ``JAX_NUM_PROCESSES`` + ``JAX_PROCESS_ID``) calls
``jax.distributed.initialize()`` first
(``bgcb_jax.training.sharding.maybe_initialize_distributed``).

Compiled programs are kept in JAX's persistent compilation cache (``~/.cache/bgcb_jax/jax``),
so a ``--resume`` starts without compiling again: ``--compile-cache DIR`` moves it,
``--no-compile-cache`` or ``BGCB_COMPILE_CACHE=off`` turns it off (``bgcb_jax.compile_cache``).
"""

from __future__ import annotations

import dataclasses
import json
import shlex
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import tyro

from bgcb_jax import cli
from bgcb_jax.compile_cache import CacheOptions
from bgcb_jax.config import ConfigError, TrainConfig
from bgcb_jax.training.faults import Diverged

PROG = "python -m bgcb_jax.train"

LAUNCH = "launch.json"
"""Run-directory record of the launch settings that are not part of the config (they change
how the numbers are computed, not what): ``{"deterministic": bool}``."""


@dataclass(frozen=True)
class TrainArgs:
    """The train command's options: the config (a preset and its overrides) and the launch."""

    train: cli.Presets = cli.default("cpu")
    """The training config: a preset, then any field overridden."""
    run_dir: str | None = None
    """Run directory of a new run (default runs/<preset>-<date>-<time>); it must not hold a
    run already."""
    resume: str | None = None
    """Continue the run in this directory from its newest checkpoint step that restores;
    takes no preset and no overrides (the run's config.json holds its config)."""
    resume_step: int | None = None
    """With --resume: continue from this checkpoint step; newer steps are set aside."""
    max_seconds: float | None = None
    """Wall-clock budget: stop after the chunk that passes it, with a checkpoint."""
    deterministic: bool = False
    """Bit-reproducible GPU ops (XLA_FLAGS=--xla_gpu_deterministic_ops=true); recorded in
    the run directory and used again on resume."""
    cache: Annotated[CacheOptions, tyro.conf.arg(name="")] = CacheOptions()
    """The persistent compilation cache."""


@dataclass(frozen=True)
class Launch:
    """What :func:`parse` makes of the options."""

    cfg: TrainConfig | None
    """The config; None when resuming (the run's config.json holds it)."""
    run_dir: Path
    resume: bool
    max_seconds: float | None
    """Wall-clock budget."""
    resume_step: int | None
    deterministic: bool
    cache: CacheOptions


def _changed(cfg: TrainConfig, base: TrainConfig) -> list[str]:
    """The dotted names of the fields in which ``cfg`` differs from ``base``."""
    out = []
    for f in dataclasses.fields(cfg):
        a, b = getattr(cfg, f.name), getattr(base, f.name)
        if dataclasses.is_dataclass(a):
            out += [f"{f.name}.{n}" for n in _changed(a, b)]
        elif a != b:
            out.append(f.name)
    return out


def parse(argv: list[str]) -> Launch:
    """The launch from ``argv``; ``ConfigError`` for bad input (tyro exits 2 on its own for
    an unknown option or a value of the wrong type)."""
    a = cli.parse(TrainArgs, argv, PROG, __doc__)
    if a.max_seconds is not None and a.max_seconds <= 0:
        raise ConfigError(f"max_seconds: got {a.max_seconds}; allowed: a number > 0")
    if a.resume_step is not None and a.resume is None:
        raise ConfigError(f"resume_step: got {a.resume_step}; allowed only with --resume")
    if a.resume is not None:
        if a.run_dir is not None:
            raise ConfigError(f"run_dir: got {a.run_dir!r} with --resume; allowed: one of "
                              "the two (a resumed run stays in its own directory)")
        changed = _changed(a.train, cli.default("cpu"))
        if changed:
            what = (f"the preset {a.train.preset!r}" if "preset" in changed
                    else f"overrides of {changed}")
            raise ConfigError(f"resume: {what} not allowed; a run's config is fixed when it "
                              "starts (start a new run instead)")
        return Launch(None, Path(a.resume), True, a.max_seconds, a.resume_step,
                      a.deterministic, a.cache)
    cfg = a.train
    run_dir = a.run_dir or f"runs/{cfg.preset}-{time.strftime('%Y%m%d-%H%M%S')}"
    return Launch(cfg, Path(run_dir), False, a.max_seconds, None, a.deterministic, a.cache)


def _recorded_deterministic(run_dir: Path) -> bool:
    try:
        return bool(json.loads((run_dir / LAUNCH).read_text()).get("deterministic", False))
    except (OSError, ValueError, AttributeError):
        return False


def _report_io_error(e: OSError, run_dir: Path | None) -> None:
    """Two lines: what failed (step, path, OS error), then the newest complete checkpoint and
    the command that resumes from it."""
    print(f"error: {e}", file=sys.stderr)
    if run_dir is None:
        return
    from bgcb_jax.training import checkpoint

    try:
        steps = checkpoint.all_steps(run_dir)
    except Exception:  # noqa: BLE001  (the disk may be failing as a whole)
        steps = []
    if steps:
        print(f"the newest complete checkpoint is step {steps[-1]} "
              f"({run_dir / checkpoint.CKPT_DIR / str(steps[-1])}); once there is room, resume "
              f"with: {PROG} --resume {shlex.quote(str(run_dir))}",
              file=sys.stderr)
    else:
        print(f"{run_dir} holds no complete checkpoint yet; once there is room, start again "
              f"(with another --run-dir, or after removing {run_dir})", file=sys.stderr)


BOUND_HINT = "a tighter cerebellar bound (--agent.cerebellum-max-step, docs/reliability.md)"
"""The divergence hint's third remedy: the bound on the cerebellar step's length."""


def _report_divergence(e: Diverged, run_dir: Path) -> None:
    """Two lines: what happened, then the newest checkpoint (from before the divergence) and
    what to change."""
    from bgcb_jax.training import checkpoint

    print(f"error: {e}", file=sys.stderr)
    if e.newest is None:
        print(f"{run_dir} holds no checkpoint; metrics.jsonl logs the chunk. Start again with "
              f"another seed, smaller learning rates or {BOUND_HINT} (with another --run-dir, "
              f"or after removing {run_dir})", file=sys.stderr)
        return
    step = run_dir / checkpoint.CKPT_DIR / str(e.newest)
    print(f"the newest checkpoint is step {e.newest} ({step}), from before it; metrics.jsonl "
          "logs the chunk. A resume repeats the same run: start again with another seed, "
          f"smaller learning rates or {BOUND_HINT}", file=sys.stderr)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    launch = None
    cfg = None
    try:
        launch = parse(argv)
        launch.cache.configure()  # before anything compiles
        from bgcb_jax.training import sharding  # heavy imports only once the arguments parse

        deterministic = launch.deterministic or (launch.resume
                                                 and _recorded_deterministic(launch.run_dir))
        if deterministic:  # XLA reads XLA_FLAGS when JAX starts its backend: before that
            flags = sharding.enable_deterministic_ops()
            print(f"deterministic GPU ops on (XLA_FLAGS={flags})", file=sys.stderr)
        sharding.maybe_initialize_distributed()  # before anything touches a JAX backend
        import jax

        from bgcb_jax.training import rundir, runner

        started, run_dir = rundir.prepare(launch.cfg, launch.run_dir, launch.resume,
                                          resume_step=launch.resume_step)
        cfg = started.cfg
        if jax.process_index() == 0 and (not launch.resume or deterministic):
            (run_dir / LAUNCH).write_text(json.dumps({"deterministic": bool(deterministic)}))
        runner.execute(started, run_dir, launch.resume, max_seconds=launch.max_seconds,
                       resume_step=launch.resume_step)
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except OSError as e:  # a checkpoint save (faults.SaveError) or another write failed
        _report_io_error(e, None if launch is None else launch.run_dir)
        return 3
    except Diverged as e:
        _report_divergence(e, launch.run_dir)
        return 5
    except Exception as e:
        from bgcb_jax.training import memory

        if not memory.is_out_of_memory(e):
            raise
        memory.report_out_of_memory(e, cfg)
        return 4
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
