"""Startup of ``python -m bgcb_jax.train --resume``: cold compilation cache against warm.

Makes one small run of the ``cpu`` preset's programs (its network, N, n_g and batch; a short
budget of two chunks, a smaller replay buffer so saving and restoring it stay quick) and stops
it after its first chunk. Then each timed start copies that run and resumes it for the last
chunk, as a new process, and the whole process is timed (interpreter and JAX start, restore,
compile or cache read, one chunk, evaluation and checkpoint):

- "first" starts: each with an empty compilation cache (``--compile-cache`` to a fresh dir);
- "second" starts: each with the cache the first starts filled.

    python -m experiments.bench.bench_startup                      # 3 starts of each
    python -m experiments.bench.bench_startup --starts 5 --out startup_cpu.json

Prints a table and writes JSON (min and median of each, every start, hardware, load).
"""

from __future__ import annotations

import dataclasses
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from experiments import common

REPO = Path(__file__).resolve().parents[2]
RUN_ARGS = ["cpu", "--iters-per-chunk", "50", "--total-env-steps", "1600",
            "--learning-starts", "200", "--checkpoint-every", "1",
            "--agent.buffer-size", "50000", "--agent.recent-size", "10000"]


def _cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _train(args: list[str], cache: Path | None) -> float:
    flag = ["--no-compile-cache"] if cache is None else ["--compile-cache", str(cache)]
    env = {**os.environ, "TQDM_DISABLE": "1", "PYTHONPATH": str(REPO)}
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "bgcb_jax.train", *args, *flag], env=env,
                       capture_output=True, text=True, timeout=1800)
    dt = time.perf_counter() - t0
    if r.returncode != 0:
        raise SystemExit(f"train {args} failed:\n{r.stderr[-3000:]}")
    return dt


@dataclasses.dataclass(frozen=True)
class Args:
    starts: int = 3
    """Timed starts of each kind."""
    out: str | None = None
    """JSON file to write (default: print only)."""


def main(argv=None) -> dict:
    args = common.parse(Args, argv, "python -m experiments.bench.bench_startup",
                        __doc__.split("\n")[0])

    with tempfile.TemporaryDirectory(prefix="bench_startup_") as tmp:
        tmp = Path(tmp)
        base = tmp / "base"
        # One chunk of two, then stop (a budget of 1 ms is over after the first chunk).
        _train([*RUN_ARGS, "--run-dir", str(base), "--max-seconds", "0.001"], None)
        assert (base / "checkpoints").is_dir()

        def start(i: int, cache: Path) -> float:
            run = tmp / f"run{i}"
            shutil.rmtree(run, ignore_errors=True)
            shutil.copytree(base, run)
            return _train(["--resume", str(run)], cache)

        first, second = [], []
        for i in range(args.starts):
            cold = tmp / f"cold{i}"
            first.append(start(i, cold))
            print(f"first start {i + 1}: {first[-1]:.1f} s", flush=True)
        warm = tmp / f"cold{args.starts - 1}"  # the last cold start filled this one
        entries = sorted(x.name for x in warm.iterdir())
        for i in range(args.starts):
            second.append(start(i, warm))
            print(f"second start {i + 1}: {second[-1]:.1f} s", flush=True)

    import jax

    res = {
        "what": "wall-clock seconds of `python -m bgcb_jax.train --resume RUN` (a new process: "
                "JAX start, restore, compile or cache read, one 50-iteration chunk of the cpu "
                "preset, evaluation, checkpoint); first = empty compilation cache, second = "
                "the cache a first start filled",
        "run_args": RUN_ARGS,
        "first_s": {"min": min(first), "median": statistics.median(first), "all": first},
        "second_s": {"min": min(second), "median": statistics.median(second), "all": second},
        "cache_entries": entries,
        "hardware": {"cpu": _cpu_name(), "cores": os.cpu_count(),
                     "device": jax.devices()[0].device_kind},
        "load_average_1min_at_end": os.getloadavg()[0],
        "jax": jax.__version__,
        "date": time.strftime("%Y-%m-%d"),
    }
    f, s = res["first_s"], res["second_s"]
    print(f"\n{'':8s} {'min s':>8s} {'median s':>9s}")
    print(f"{'first':8s} {f['min']:8.1f} {f['median']:9.1f}")
    print(f"{'second':8s} {s['min']:8.1f} {s['median']:9.1f}")
    print(f"saved per start (median): {f['median'] - s['median']:.1f} s; cache entries: "
          f"{', '.join(e.split('-')[0] for e in entries)}")
    return common.report(res, args.out)


if __name__ == "__main__":
    common.cli(main)
