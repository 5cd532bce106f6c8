"""Training-loop throughput: environment steps/s and gradient updates/s of the learner chunk.

For each number of environments N, the jitted learner chunk ``make_chunk(cfg, env,
with_eval=False)`` (``--iters-per-chunk`` iterations under ``jax.lax.scan``; each iteration
steps all N environments, inserts N transitions and runs n_g updates) is timed on a state from
``init_state`` with ``learning_starts = 0`` and a replay buffer pre-filled with ``4·batch``
random transitions, so every timed iteration updates. The first call compiles and is not
timed ("compile s" is compile plus that first call); the ``--reps`` timed calls then run
through :func:`bgcb_jax.training.runner.chunk_loop`, each chunk ending with
``block_until_ready`` on state and metrics, and a call's time is the difference of the loop's
``elapsed`` between chunks: besides the chunk it holds only the loop's own host work (one
``device_get`` of the chunk's scalar metrics and a list append), microseconds against the
tens of milliseconds or more of a chunk. The best of ``--reps`` calls is reported, with the
median. The agent is the ``paper`` preset's (3 × 256 networks, batch 256, n_g = 1, DAER,
cerebellum) unless the train command's options say otherwise (``--updates-per-iter``,
``--agent.batch-size``, ``--agent.hidden``, ``--agent.no-use-daer``,
``--agent.no-use-cerebellum``, ...); ``--sizes`` sets ``num_envs``. The update count is read
back from the state (``agent.num_updates``) and checked to be ``iters × n_g`` per call.

In the same run, for reference:

- MuJoCo C physics alone on all cores: ``mujoco.rollout`` as in ``bench_env`` (1024
  environments × 500 steps, open-loop random controls), no learning at all;
- when ``stable_baselines3`` is importable, SB3 SAC at the paper's settings
  (:func:`experiments.common.sb3_sac`: 2 × 256, lr 3e-4, batch 256, γ 0.99, τ 0.005, 1 update
  per step, automatic α with target −9, buffer 10⁶) on the Gymnasium version of the task
  (``bgcb_jax/ArmReach-v0``, MuJoCo C, one environment): ``--sb3-starts`` random steps, then
  ``--sb3-steps`` learning steps, timed apart; torch on ``--sb3-threads`` threads (default 1).

    python -m experiments.bench.bench_train                  # CPU sizes, or GPU sizes on a GPU
    python -m experiments.bench.bench_train --sizes 1 16 --iters-per-chunk 20 --out bench_train.json
"""

from __future__ import annotations

import dataclasses
import json
import os
import statistics
import time
from dataclasses import dataclass, field

import jax
import jax.numpy as jnp
import numpy as np

from bgcb_jax import config as config_lib
from bgcb_jax.agent import replay
from bgcb_jax.config import ConfigError
from bgcb_jax.env import make_env
from bgcb_jax.training import startup
from bgcb_jax.training.learner import init_state, make_chunk
from bgcb_jax.training.runner import chunk_loop
from experiments.bench.hlo_kernels import kernel_counts, loop_launches
from experiments.common import (
    cell,
    cli,
    hardware,
    parse,
    prepare_c,
    sb3_sac,
    train_default,
    train_presets,
)

CPU_SIZES = (1, 16, 256)
GPU_SIZES = (256, 4096, 16384, 65536)


def bench_defaults(cfg: config_lib.TrainConfig) -> config_lib.TrainConfig:
    """The preset with every iteration updating (``learning_starts = 0``) and the timed chunk
    of 200 iterations on a GPU, 30 elsewhere."""
    return dataclasses.replace(cfg, learning_starts=0,
                               iters_per_chunk=200 if jax.default_backend() == "gpu" else 30)


BenchTrain = train_presets(bench_defaults)
"""The presets through :func:`bench_defaults`: ``python -m experiments.bench.bench_train gpu``."""


@dataclass(frozen=True)
class BenchTrainArgs:
    """Options of ``python -m experiments.bench.bench_train``."""

    train: BenchTrain = train_default("paper", bench_defaults)
    """The learner timed (the train command's options; default the ``paper`` preset with
    ``learning_starts = 0`` and 30 iterations per chunk, 200 on a GPU)."""
    sizes: tuple[int, ...] | None = None
    """Numbers of environments N (default: 1 16 256 on CPU, 256 4096 16384 65536 on GPU)."""
    reps: int = 3
    """Timed chunk calls per size."""
    c: bool = True
    """The MuJoCo C row (``--no-c`` skips it)."""
    threads: int = field(default_factory=lambda: os.cpu_count() or 1)
    """MuJoCo C rollout threads (default: all cores)."""
    sb3: bool = True
    """The SB3 row (``--no-sb3`` skips it)."""
    sb3_steps: int = 2000
    """SB3 learning steps timed."""
    sb3_starts: int = 1000
    """SB3 random steps first."""
    sb3_threads: int = 1
    """Torch threads for SB3 (default 1: its 2 × 256 networks at batch 256 gain little from
    more, and on a shared small machine 2 threads ran 7× slower than 1)."""
    out: str | None = None
    """Write rows and hardware to this JSON file."""


def learner_config(base: config_lib.TrainConfig, n: int) -> config_lib.TrainConfig:
    """``base`` with N = n environments and a budget of at least one chunk."""
    cfg = dataclasses.replace(base, num_envs=n, total_env_steps=max(
        n * base.iters_per_chunk, base.total_env_steps))
    return config_lib.validate(cfg)


def prefill(state, rows: int, obs_dim: int, act_dim: int, seed: int = 1):
    """The state with ``rows`` random transitions in its replay buffer (finite, plausible
    scales), so the first timed iteration already has a full minibatch and DAER candidates.
    With a per-row discount column (n-step transitions) each row gets γⁿ, a full window of
    the state's n steps at its γ."""
    k = jax.random.split(jax.random.PRNGKey(seed), 4)
    discount = None
    if state.buffer.discount is not None:
        discount = jnp.full((rows,), state.hparams.gamma**state.nstep.n, jnp.float32)
    tr = replay.Transition(
        obs=jax.random.normal(k[0], (rows, obs_dim)),
        action=jax.random.uniform(k[1], (rows, act_dim), minval=-1.0, maxval=1.0),
        reward=-2.0 + jax.random.normal(k[2], (rows,)),
        next_obs=jax.random.normal(k[3], (rows, obs_dim)),
        terminal=jnp.zeros((rows,), bool),
        discount=discount,
    )
    buf = replay.insert(state.buffer, tr, jnp.ones((rows,), bool))
    return state.replace(buffer=buf, inserted=state.inserted + rows)


def bench_learner(started: startup.Startup, reps: int, seed: int = 0) -> dict:
    """One N's row: ``started`` is the start-up of its :func:`learner_config`, on one device."""
    cfg, env, n = started.cfg, started.env, started.cfg.num_envs
    iters, n_g, a = cfg.iters_per_chunk, cfg.updates_per_iter, cfg.agent
    state = jax.jit(lambda k: init_state(cfg, env, k))(jax.random.PRNGKey(seed))
    state = jax.jit(lambda s: prefill(s, 4 * cfg.agent.batch_size, env.obs_dim,
                                      env.action_dim))(state)
    t0 = time.perf_counter()
    chunk = jax.jit(make_chunk(cfg, env, with_eval=False), donate_argnums=0).lower(
        state).compile()
    kernels = kernel_counts(chunk.as_text())
    state, m = chunk(state)
    jax.block_until_ready(state)
    compile_s = time.perf_counter() - t0
    u0 = int(state.agent.num_updates)
    ends = [0.0]

    def ready(c, state, m):
        return jax.device_get(jax.block_until_ready((state, m))[1])

    state, _, m = chunk_loop(chunk, state, reps, to_row=ready,
                             on_chunk=lambda c, state, m, elapsed: ends.append(elapsed))
    times = list(np.diff(ends))
    updates = (int(state.agent.num_updates) - u0) / reps
    expect = iters * n_g
    if updates != expect:
        print(f"  warning: {updates:g} updates per call, expected {expect}", flush=True)
    steps = cfg.env_steps_per_iter * iters
    best, med = min(times), statistics.median(times)
    off = [name for name, on in (("DAER", a.use_daer), ("cerebellum", a.use_cerebellum))
           if not on]
    what = f", no {' / '.join(off)}" if off else ""
    return {
        "system": f"bgcb_jax learner chunk ({jax.devices()[0].platform}{what})", "n": n,
        "n_g": n_g, "batch": a.batch_size, "hidden": a.hidden, "iters": iters,
        "steps_per_s": steps / best, "steps_per_s_median": steps / med,
        "updates_per_s": updates / best, "updates_per_s_median": updates / med,
        "ms_per_iter": 1e3 * best / iters, "compile_s": compile_s, "times": times,
        "launches_per_iter": loop_launches(kernels, iters),
        "launches_per_update": loop_launches(kernels, n_g) if n_g > 1 else None,
        "launches_total": kernels["total"],
        "skipped_updates": int(state.agent.skipped_updates),
        "finite": bool(np.isfinite(float(m["critic_loss"]))),
    }


def bench_mujoco_c(threads: int, n: int = 1024, steps: int = 500, reps: int = 3) -> dict:
    env = make_env(config_lib.EnvConfig())
    run = prepare_c(env, n, steps, threads, n)
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        run()
        times.append(time.perf_counter() - t0)
    total = n * steps
    return {"system": f"MuJoCo C rollout, physics only ({threads} threads)", "n": n,
            "n_g": None, "batch": None, "hidden": None, "iters": steps,
            "steps_per_s": total / min(times),
            "steps_per_s_median": total / statistics.median(times),
            "updates_per_s": None, "updates_per_s_median": None, "ms_per_iter": None,
            "compile_s": None, "times": times}


def bench_sb3(steps: int, starts: int, threads: int, seed: int = 0) -> dict | str:
    """SB3 SAC at the paper's settings; a string saying why when it cannot run."""
    try:
        import stable_baselines3
        import torch
        from stable_baselines3.common.callbacks import BaseCallback

        model = sb3_sac(learning_starts=starts, seed=seed, threads=threads)
    except ImportError as e:
        return f"SB3 row skipped: {e.name or e} is not installed (pip install torch " \
               f"stable-baselines3; on CPU torch==2.13.0)"

    class Clock(BaseCallback):
        def __init__(self):
            super().__init__()
            self.t_start = None

        def _on_step(self) -> bool:
            if self.num_timesteps == starts:
                self.t_start = time.perf_counter()
            return True

    clock = Clock()
    t0 = time.perf_counter()
    model.learn(total_timesteps=starts + steps, callback=clock, progress_bar=False)
    t1 = time.perf_counter()
    learn_s = t1 - clock.t_start
    updates = model._n_updates
    return {"system": f"SB3 {stable_baselines3.__version__} SAC (torch {torch.__version__}, "
                      f"{torch.get_num_threads()} threads, MuJoCo C env)",
            "n": 1, "n_g": 1, "batch": 256, "hidden": 256, "iters": steps,
            "steps_per_s": steps / learn_s, "steps_per_s_median": None,
            "updates_per_s": updates / learn_s, "updates_per_s_median": None,
            "ms_per_iter": 1e3 * learn_s / steps, "compile_s": None, "times": [learn_s],
            "random_phase_steps_per_s": starts / (clock.t_start - t0), "updates": updates}


def _fmt(v, spec=",.0f") -> str:
    return cell(v, spec, "")


def table(rows: list[dict], hw: dict, note: str | None) -> str:
    sb3 = next((r for r in rows if r["system"].startswith("SB3")), None)
    cref = next((r for r in rows if r["system"].startswith("MuJoCo C")), None)
    lines = [
        f"Hardware: {hw['cpu']}, {hw['cores']} cores; JAX {hw['jax']} on {hw['jax_platform']} "
        f"({hw['jax_device']}); MuJoCo {hw['mujoco']}; Python {hw['python']}; {hw['date']}; "
        f"1-min load average {hw['loadavg_start']} at start, {hw.get('loadavg_end')} at end",
        "",
        "| system | N | n_g | batch | env steps/s | updates/s | ms / iteration "
        "| steps/s ÷ SB3 | updates/s ÷ SB3 | steps/s ÷ MuJoCo C | compile s |",
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for r in rows:
        rs = r["steps_per_s"] / sb3["steps_per_s"] if sb3 else None
        ru = (r["updates_per_s"] / sb3["updates_per_s"]
              if sb3 and r["updates_per_s"] is not None else None)
        rc = r["steps_per_s"] / cref["steps_per_s"] if cref else None
        lines.append(
            f"| {r['system']} | {r['n']} | {_fmt(r['n_g'], 'd')} | {_fmt(r['batch'], 'd')} | "
            f"{r['steps_per_s']:,.0f} | {_fmt(r['updates_per_s'])} | "
            f"{_fmt(r['ms_per_iter'], '.2f')} | {_fmt(rs, '.2f')} | {_fmt(ru, '.2f')} | "
            f"{_fmt(rc, '.3f')} | {_fmt(r['compile_s'], '.1f')} |")
    if note:
        lines += ["", note]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> list[dict]:
    args = parse(BenchTrainArgs, argv, "python -m experiments.bench.bench_train", __doc__)
    if args.reps < 1:
        raise ConfigError(f"reps: got {args.reps}; allowed: an integer ≥ 1")
    hw = hardware()
    gpu = hw["jax_platform"] == "gpu"
    sizes = args.sizes or (GPU_SIZES if gpu else CPU_SIZES)
    rows: list[dict] = []
    note = None
    # every size started up (checked, shaped, memory counted) before the first compile
    starts = [startup.start(learner_config(args.train, n), jax.devices()[:1]) for n in sizes]
    for started in starts:
        r = bench_learner(started, args.reps)
        n = started.cfg.num_envs
        rows.append(r)
        print(f"{r['system']:36s} N={n:6d}  {r['steps_per_s']:12,.0f} steps/s "
              f"{r['updates_per_s']:10,.1f} updates/s  (compile {r['compile_s']:.1f} s)",
              flush=True)
    if args.c:
        c = bench_mujoco_c(args.threads)
        rows.append(c)
        print(f"{c['system']:36s} N={c['n']:6d}  {c['steps_per_s']:12,.0f} steps/s", flush=True)
    if not args.sb3:
        note = "SB3 row skipped (--no-sb3)."
    else:
        s = bench_sb3(args.sb3_steps, args.sb3_starts, args.sb3_threads)
        if isinstance(s, str):
            note = s
            print(s, flush=True)
        else:
            rows.append(s)
            print(f"{s['system']}: {s['steps_per_s']:,.1f} steps/s, "
                  f"{s['updates_per_s']:,.1f} updates/s", flush=True)
    hw["loadavg_end"] = round(os.getloadavg()[0], 2)
    print()
    print(table(rows, hw, note))
    if args.out:
        with open(args.out, "w") as f:
            json.dump({"hardware": hw, "args": dataclasses.asdict(args), "rows": rows,
                       "note": note}, f, indent=2)
    return rows


if __name__ == "__main__":
    cli(main)
