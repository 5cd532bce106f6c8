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

    python experiments/bench_env.py                      # CPU sizes (and GPU sizes on a GPU)
    python experiments/bench_env.py --sizes 1 64 --steps 200 --out results.json
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time
from datetime import date

import jax
import mujoco
import mujoco.rollout
import numpy as np

from bgcb_jax.config import EnvConfig
from bgcb_jax.env import make_env, reset_batch, step_batch

CPU_SIZES = (1, 64, 256, 1024)
GPU_SIZES = (1024, 4096, 16384, 65536)


def cpu_name() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def hardware() -> dict:
    dev = jax.devices()[0]
    return {
        "cpu": cpu_name(),
        "cores": os.cpu_count(),
        "jax_platform": dev.platform,
        "jax_device": dev.device_kind,
        "jax": jax.__version__,
        "mujoco": mujoco.__version__,
        "python": platform.python_version(),
        "date": date.today().isoformat(),
        "loadavg_start": round(os.getloadavg()[0], 2),
    }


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


def prepare_c(env, n: int, steps: int, nthread: int, chunk: int, seed: int = 0):
    """Return a runner for n × steps MuJoCo C steps (rollout in chunks), warmed up once."""
    m = env.arm.mj_model
    rng = np.random.default_rng(seed)
    b = min(n, chunk)
    # Initial states: the reset's own starts (IK of points in the circle), zero velocity.
    state = reset_batch(env, jax.random.PRNGKey(seed), b)
    qpos = np.asarray(state.data.qpos, np.float64)
    d = mujoco.MjData(m)
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    x0 = np.empty((b, mujoco.mj_stateSize(m, spec)))
    for i in range(b):
        mujoco.mj_resetData(m, d)
        d.qpos[:] = qpos[i]
        mujoco.mj_getState(m, d, x0[i], spec)
    ctrl = rng.uniform(0.0, 1.0, (b, steps, m.nu))
    datas = [mujoco.MjData(m) for _ in range(nthread)]
    out = np.empty((b, steps, x0.shape[1]))
    sens = np.empty((b, steps, m.nsensordata))
    n_chunks, rest = divmod(n, b)
    assert rest == 0, f"N = {n} must be a multiple of the chunk {b}"

    def run():
        for _ in range(n_chunks):
            mujoco.rollout.rollout(m, datas, x0, ctrl, state=out, sensordata=sens,
                                   persistent_pool=True)

    run()  # warm-up: thread pool, page-in
    assert np.all(np.isfinite(out[:, -1])), "MuJoCo C rollout diverged"
    return run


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


def main(argv=None) -> list[dict]:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--sizes", type=int, nargs="+", default=None,
                   help="batch sizes N (default: CPU sizes, plus GPU sizes on a GPU)")
    p.add_argument("--steps", type=int, default=500, help="steps per environment")
    p.add_argument("--reps", type=int, default=5, help="timed repetitions per config")
    p.add_argument("--threads", type=int, default=os.cpu_count(),
                   help="MuJoCo C rollout threads (default: all cores)")
    p.add_argument("--c-chunk", type=int, default=1024,
                   help="environments per MuJoCo C rollout call")
    p.add_argument("--out", default=None, help="write rows and hardware to this JSON file")
    args = p.parse_args(argv)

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
            json.dump({"hardware": hw, "args": vars(args), "rows": rows}, f, indent=2)
    return rows


if __name__ == "__main__":
    main()
