"""Where a start of ``python -m bgcb_jax.train`` spends its seconds, event by event.

Runs the train command in this process, with the same arguments, and writes one line to
stderr at each step of its start and of its first chunks, with the seconds since this
process began: JAX imported, its backend up, the package imported, the start-up checks
(``startup.start``), the initial state built (waited for), the learner chunk compiled, and
for the first ``--calls`` calls each: the chunk's call returning (on a GPU it returns only when
the chunk is done), the evaluation's, the metrics read back (``jax.device_get``), the chunk
logged and a checkpoint saved. The train command's own output is unchanged.

    python -m experiments.bench.trace_start wide --seed 0 --run-dir /tmp/t --no-compile-cache \
        --total-env-steps 2048000
    python -m experiments.bench.trace_start cpu --run-dir /tmp/t --total-env-steps 16000 \
        --iters-per-chunk 500 --learning-starts 1000

Every argument is the train command's (``python -m bgcb_jax.train --help``); ``TRACE_CALLS``
in the environment sets how many calls of each kind are shown (default 3).
"""

from __future__ import annotations

import os
import sys
import time

T0 = time.perf_counter()


def say(what: str) -> None:
    """One line on stderr, above the train command's progress bar (``tqdm.write``)."""
    from tqdm import tqdm

    tqdm.write(f"[{time.perf_counter() - T0:8.2f} s] {what}", file=sys.stderr)


def timed(name: str, fn, calls: int, block: bool = False):
    """``fn`` with a line when each of its first ``calls`` calls begins and returns (after
    its result is ready, with ``block``)."""
    import jax

    n = 0

    def inner(*args, **kwargs):
        nonlocal n
        n += 1
        if n <= calls:
            say(f"{name} #{n}")
        out = fn(*args, **kwargs)
        if block:
            out = jax.block_until_ready(out)
        if n <= calls:
            say(f"{name} #{n} returned")
        return out

    return inner


def install(calls: int) -> None:
    """Wrap the runner's steps (module attributes the train command looks up when it runs)."""
    import jax

    from bgcb_jax.training import rundir, runner, saving, startup

    rundir.start = timed("start-up checks", rundir.start, 1)
    startup.Startup.init_state = timed("initial state (waited for)",
                                       startup.Startup.init_state, 1, block=True)
    compile_ = runner._compile

    def compiled(*args, **kwargs):
        say("compile the chunk")
        chunk_fn, eval_fn = compile_(*args, **kwargs)
        say("chunk compiled (the evaluation's thread started)")
        return (timed("chunk call", chunk_fn, calls),
                None if eval_fn is None else timed("evaluation call", eval_fn, calls))

    runner._compile = compiled
    jax.device_get = timed("device_get", jax.device_get, calls)
    rundir.Logger.log = timed("log a chunk", rundir.Logger.log, calls)
    saving.Saver.save = timed("save a checkpoint", saving.Saver.save, calls)


def main(argv: list[str] | None = None) -> int:
    say("python up")
    import jax

    say("jax imported")
    jax.devices()
    say("backend up")
    from bgcb_jax import train

    say("bgcb_jax imported")
    install(int(os.environ.get("TRACE_CALLS", "3")))
    code = train.main(sys.argv[1:] if argv is None else argv)
    say("done")
    return code


if __name__ == "__main__":
    sys.exit(main())
