"""``python -m bgcb_jax.train``: train the BG–CB model on the arm.

    python -m bgcb_jax.train                          # `cpu` preset, run dir runs/cpu-<time>
    python -m bgcb_jax.train --preset gpu --num-envs 8192 --agent.batch-size 2048
    python -m bgcb_jax.train --resume runs/cpu-20261214-101500
    python -m bgcb_jax.train --resume runs/cpu-20261214-101500 --resume-step 40
    python -m bgcb_jax.train --preset gpu --max-seconds 600   # stop (with a checkpoint) at 10 min
    python -m bgcb_jax.train --preset gpu --deterministic     # bit-reproducible GPU ops

``--preset`` (paper | cpu | gpu) picks the defaults; every TrainConfig field can then be
overridden (``--help`` lists them with their docstrings). ``--resume`` takes no overrides: a
run's config is fixed when it starts. It continues from the newest checkpoint step that
restores (``--resume-step N``: from step N; newer steps are set aside, not deleted).
``--deterministic`` sets ``XLA_FLAGS=--xla_gpu_deterministic_ops=true`` (appended to any
``XLA_FLAGS`` given) before JAX starts; the run directory records it (``launch.json``) and a
resume uses it again.

Exit codes (docs/reliability.md): 0 done or stopped by a signal (with a checkpoint); 2 bad
input, found before anything compiles (a config that does not fit memory, a checkpoint that
does not restore); 3 a write failed (a checkpoint save, disk full): the newest complete
checkpoint and the resume command are printed; 4 out of device memory at compile or run time.

Training is data-parallel over every visible device. A multi-process launch (Slurm ``srun``,
``mpirun``, or ``JAX_COORDINATOR_ADDRESS`` + ``JAX_NUM_PROCESSES`` + ``JAX_PROCESS_ID``) calls
``jax.distributed.initialize()`` first
(``bgcb_jax.training.sharding.maybe_initialize_distributed``).

Compiled programs are kept in JAX's persistent compilation cache (``~/.cache/bgcb_jax/jax``),
so a ``--resume`` starts without compiling again: ``--compile-cache DIR`` moves it,
``--no-compile-cache`` or ``BGCB_COMPILE_CACHE=off`` turns it off (``bgcb_jax.compile_cache``).
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
import time
from pathlib import Path
from typing import NamedTuple

import tyro

from bgcb_jax import compile_cache
from bgcb_jax import config as config_lib
from bgcb_jax.config import ConfigError, TrainConfig

LAUNCH = "launch.json"
"""Run-directory record of the launch settings that are not part of the config (they change
how the numbers are computed, not what): ``{"deterministic": bool}``."""


class Launch(NamedTuple):
    cfg: TrainConfig | None  # None when resuming (the run's config.json holds it)
    run_dir: Path
    resume: bool
    max_seconds: float | None  # wall-clock budget
    resume_step: int | None
    deterministic: bool


def parse(argv: list[str]) -> Launch:
    pre = argparse.ArgumentParser(add_help=False)
    pre.add_argument("--preset", default="cpu")
    pre.add_argument("--run-dir", default=None)
    pre.add_argument("--resume", default=None)
    pre.add_argument("--resume-step", type=int, default=None)
    pre.add_argument("--max-seconds", type=float, default=None)
    pre.add_argument("--deterministic", action="store_true")
    known, rest = pre.parse_known_args(argv)
    if known.max_seconds is not None and known.max_seconds <= 0:
        raise ConfigError(f"max_seconds: got {known.max_seconds}; allowed: a number > 0")
    if known.resume_step is not None and known.resume is None:
        raise ConfigError(f"resume_step: got {known.resume_step}; allowed only with --resume")
    if known.resume is not None:
        if rest:
            raise ConfigError(f"resume: overrides {rest} are not allowed; a run's config is "
                              "fixed when it starts (start a new run instead)")
        return Launch(None, Path(known.resume), True, known.max_seconds, known.resume_step,
                      known.deterministic)
    base = config_lib.preset(known.preset)
    cfg = tyro.cli(TrainConfig, default=base, args=rest, prog="python -m bgcb_jax.train",
                   description=__doc__)
    cfg = config_lib.validate(cfg)
    run_dir = known.run_dir or f"runs/{cfg.preset}-{time.strftime('%Y%m%d-%H%M%S')}"
    return Launch(cfg, Path(run_dir), False, known.max_seconds, None, known.deterministic)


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
              f"with: python -m bgcb_jax.train --resume {shlex.quote(str(run_dir))}",
              file=sys.stderr)
    else:
        print(f"{run_dir} holds no complete checkpoint yet; once there is room, start again "
              f"(with another --run-dir, or after removing {run_dir})", file=sys.stderr)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    launch = None
    cfg = None
    try:
        argv = compile_cache.setup(argv)  # --compile-cache DIR / --no-compile-cache
        launch = parse(argv)
        from bgcb_jax.training import sharding  # heavy imports only once the arguments parse

        deterministic = launch.deterministic or (launch.resume
                                                 and _recorded_deterministic(launch.run_dir))
        if deterministic:  # XLA reads XLA_FLAGS when JAX starts its backend: before that
            flags = sharding.enable_deterministic_ops()
            print(f"deterministic GPU ops on (XLA_FLAGS={flags})", file=sys.stderr)
        sharding.maybe_initialize_distributed()  # before anything touches a JAX backend
        import jax

        from bgcb_jax.training import runner

        started, run_dir = runner.prepare(launch.cfg, launch.run_dir, launch.resume,
                                          resume_step=launch.resume_step)
        cfg = started.cfg
        if jax.process_index() == 0 and (not launch.resume or deterministic):
            (run_dir / LAUNCH).write_text(json.dumps({"deterministic": bool(deterministic)}))
        runner.execute(started, run_dir, launch.resume, max_seconds=launch.max_seconds,
                       resume_step=launch.resume_step)
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except OSError as e:  # a checkpoint save (checkpoint.SaveError) or another write failed
        _report_io_error(e, None if launch is None else launch.run_dir)
        return 3
    except Exception as e:
        from bgcb_jax.training import runner

        if not runner.is_out_of_memory(e):
            raise
        runner.report_out_of_memory(e, cfg)
        return 4
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
