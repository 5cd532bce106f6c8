"""Physics throughput of the arm: batched MJX ``step_batch`` against MuJoCo C on every core.

For each batch size N both backends step the same model (``assets/arm9.xml`` through
:class:`bgcb_jax.config.EnvConfig`) for the same number of total steps, N environments ×
``--steps`` steps, from starts in the task circle with uniform random muscle commands:

- MJX: the task's own ``step_batch`` (physics + observation + reward + auto-reset) under
  ``jax.lax.scan`` in one jitted call; actions are drawn inside the scan. The first call
  compiles and is not timed; each timed call ends with ``block_until_ready``.
- MuJoCo C: ``mujoco.rollout.rollout`` with one ``MjData`` per thread (all cores), open-loop
  controls, in chunks of at most ``--c-chunk`` environments (the rollout returns every state,
  so one chunk bounds its memory). It pays for writing states out, MJX for observations and
  rewards: both do a little more than bare physics.

Each configuration is timed ``--reps`` times, the two backends' repetitions interleaved so
both see the same machine load; the table gives the best and the median, and the header the
load average (other processes on a small machine move these numbers a lot).

    python -m experiments.bench.bench_env                      # CPU sizes (GPU sizes on a GPU)
    python -m experiments.bench.bench_env --sizes 1 64 --steps 200 --out results.json
"""

from __future__ import annotations

import json
import os
import statistics
import time
from dataclasses import asdict, dataclass, field

import jax

from bgcb_jax.config import EnvConfig
from bgcb_jax.env import make_env, reset_batch, step_batch
from experiments.common import cli, hardware, parse, prepare_c

CPU_SIZES = (1, 64, 256, 1024)
GPU_SIZES = (1024, 4096, 16384, 65536)


@dataclass(frozen=True)
class BenchEnvArgs:
    """Options of ``python -m experiments.bench.bench_env``."""

    sizes: tuple[int, ...] | None = None
    """Batch sizes N (default: the CPU sizes, or the GPU sizes on a GPU)."""
    steps: int = 500
    """Steps per environment."""
    reps: int = 5
    """Timed repetitions per configuration."""
    threads: int = field(default_factory=lambda: os.cpu_count() or 1)
    """MuJoCo C rollout threads (default: all cores)."""
    c_chunk: int = 1024
    """Environments per MuJoCo C rollout call."""
    out: str | None = None
    """Write rows and hardware to this JSON file."""


def _time(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def prepare_mjx(env, n: int, steps: int, seed: int = 0):
    """Compile (timed, returned) and return a runner for one MJX rollout of n × steps."""
    @jax.jit
    def roll(state, key):
        def body(carry, _):
            s, k = carry
            k, ka = jax.random.split(k)
            a = jax.random.uniform(ka, (n, env.action_dim), minval=-1.0, maxval=1.0)
            s, tr = step_batch(env, s, a)
            return (s, k), tr.reward.sum()

        (s, _), r = jax.lax.scan(body, (state, key), None, length=steps)
        return s, r.sum()

    key = jax.random.PRNGKey(seed)
    state = reset_batch(env, key, n)
    t0 = time.perf_counter()
    jax.block_until_ready(roll(state, key))
    compile_s = time.perf_counter() - t0

    def run():
        jax.block_until_ready(roll(state, key))

    return run, compile_s


def table(rows: list[dict], hw: dict) -> str:
    lines = [
        f"Hardware: {hw['cpu']}, {hw['cores']} cores; JAX {hw['jax']} on "
        f"{hw['jax_platform']} ({hw['jax_device']}); MuJoCo {hw['mujoco']}; {hw['date']}; "
        f"1-min load average {hw['loadavg_start']} at start, {hw.get('loadavg_end')} at end",
        "",
        "| backend | N | steps/s (best) | steps/s (median) | ratio vs MuJoCo C | compile s |",
        "| --- | ---: | ---: | ---: | ---: | ---: |",
    ]
    for r in rows:
        comp = f"{r['compile_s']:.1f}" if r.get("compile_s") is not None else ""
        lines.append(
            f"| {r['backend']} | {r['n']} | {r['best']:,.0f} | {r['median']:,.0f} | "
            f"{r['ratio']:.2f} | {comp} |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> list[dict]:
    args = parse(BenchEnvArgs, argv, "python -m experiments.bench.bench_env", __doc__)
    hw = hardware()
    if args.sizes is None:
        sizes = list(GPU_SIZES) if hw["jax_platform"] == "gpu" else list(CPU_SIZES)
    else:
        sizes = args.sizes
    env = make_env(EnvConfig())
    rows = []
    for n in sizes:
        total = n * args.steps
        run_c = prepare_c(env, n, args.steps, args.threads, args.c_chunk)
        run_x, compile_s = prepare_mjx(env, n, args.steps)
        # Interleave the repetitions so both backends see the same machine load.
        t_c, t_x = [], []
        for _ in range(args.reps):
            t_c.append(_time(run_c))
            t_x.append(_time(run_x))
        c_best = total / min(t_c)
        for name, times, comp in ((f"MuJoCo C rollout ({args.threads} threads)", t_c, None),
                                  (f"MJX step_batch ({hw['jax_platform']})", t_x, compile_s)):
            best = total / min(times)
            row = {"backend": name, "n": n, "steps": args.steps, "total_steps": total,
                   "best": best, "median": total / statistics.median(times),
                   "ratio": best / c_best, "compile_s": comp, "times": times}
            rows.append(row)
            print(f"{name:32s} N={n:6d}  {best:12,.0f} steps/s", flush=True)
    hw["loadavg_end"] = round(os.getloadavg()[0], 2)
    print()
    print(table(rows, hw))
    if args.out:
        with open(args.out, "w") as f:
            json.dump({"hardware": hw, "args": asdict(args), "rows": rows}, f, indent=2)
    return rows


if __name__ == "__main__":
    cli(main)
