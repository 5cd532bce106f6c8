"""``python -m bgcb_jax.train``: train the BG–CB model on the arm.

    python -m bgcb_jax.train                          # `cpu` preset, run dir runs/cpu-<time>
    python -m bgcb_jax.train --preset gpu --num-envs 8192 --agent.batch-size 2048
    python -m bgcb_jax.train --resume runs/cpu-20261214-101500
    python -m bgcb_jax.train --preset gpu --max-seconds 600   # stop (with a checkpoint) at 10 min

``--preset`` (paper | cpu | gpu) picks the defaults; every TrainConfig field can then be
overridden (``--help`` lists them with their docstrings). ``--resume`` takes no overrides: a
run's config is fixed when it starts. Bad input exits with code 2 before anything compiles.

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
import sys
import time
from pathlib import Path

import tyro

from bgcb_jax import compile_cache
from bgcb_jax import config as config_lib
from bgcb_jax.config import ConfigError, TrainConfig


def parse(argv: list[str]) -> tuple[TrainConfig | None, Path, bool, float | None]:
    """(config or None when resuming, run dir, resume?, wall-clock budget in s or None)."""
    pre = argparse.ArgumentParser(add_help=False)
    pre.add_argument("--preset", default="cpu")
    pre.add_argument("--run-dir", default=None)
    pre.add_argument("--resume", default=None)
    pre.add_argument("--max-seconds", type=float, default=None)
    known, rest = pre.parse_known_args(argv)
    if known.max_seconds is not None and known.max_seconds <= 0:
        raise ConfigError(f"max_seconds: got {known.max_seconds}; allowed: a number > 0")
    if known.resume is not None:
        if rest:
            raise ConfigError(f"resume: overrides {rest} are not allowed; a run's config is "
                              "fixed when it starts (start a new run instead)")
        return None, Path(known.resume), True, known.max_seconds
    base = config_lib.preset(known.preset)
    cfg = tyro.cli(TrainConfig, default=base, args=rest, prog="python -m bgcb_jax.train",
                   description=__doc__)
    cfg = config_lib.validate(cfg)
    run_dir = known.run_dir or f"runs/{cfg.preset}-{time.strftime('%Y%m%d-%H%M%S')}"
    return cfg, Path(run_dir), False, known.max_seconds


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    try:
        argv = compile_cache.setup(argv)  # --compile-cache DIR / --no-compile-cache
        cfg, run_dir, resume, max_seconds = parse(argv)
        from bgcb_jax.training import sharding  # heavy imports only once the arguments parse

        sharding.maybe_initialize_distributed()  # before anything touches a JAX backend
        from bgcb_jax.training import runner

        cfg, run_dir = runner.prepare(cfg, run_dir, resume)
        runner.execute(cfg, run_dir, resume, max_seconds=max_seconds)
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
