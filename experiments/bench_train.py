"""Training-loop throughput: environment steps/s and gradient updates/s of the learner chunk.

For each number of environments N, the jitted learner chunk ``make_chunk(cfg, env,
with_eval=False)`` (``--iters`` iterations under ``jax.lax.scan``; each iteration steps all N
environments, inserts N transitions and runs n_g updates) is timed on a state from
``init_state`` with ``learning_starts = 0`` and a replay buffer pre-filled with ``4·batch``
random transitions, so every timed iteration updates. The first call compiles and is not
timed ("compile s" is compile plus that first call); each timed call ends with
``block_until_ready``; the best of ``--reps`` calls is reported, with the median. The agent is
the ``paper`` preset's (3 × 256 networks, batch 256, n_g = 1, DAER, cerebellum) unless
``--n-g`` / ``--batch`` / ``--hidden`` / ``--no-daer`` / ``--no-cerebellum`` say otherwise.
The update count is read back from the state (``agent.num_updates``) and checked to be
``iters × n_g`` per call.

In the same run, for reference:

- MuJoCo C physics alone on all cores: ``mujoco.rollout`` as in ``bench_env.py`` (1024
  environments × 500 steps, open-loop random controls), no learning at all;
- when ``stable_baselines3`` is importable, SB3 SAC at the paper's settings (2 × 256, lr 3e-4,
  batch 256, γ 0.99, τ 0.005, 1 update per step, automatic α with target −9, buffer 10⁶) on the
  Gymnasium version of the task (``bgcb_jax/ArmReach-v0``, MuJoCo C, one environment):
  ``--sb3-starts`` random steps, then ``--sb3-steps`` learning steps, timed apart; torch on
  ``--sb3-threads`` threads (default 1).

    python experiments/bench_train.py                  # CPU sizes, or GPU sizes on a GPU
    python experiments/bench_train.py --sizes 1 16 --iters 20 --out bench_train.json

``--deterministic-pair`` instead times one preset's learner chunk (``--preset``, default
``gpu``: its N, n_g, network, batch, buffer and ``iters_per_chunk``; ``--sizes`` / ``--n-g`` /
``--batch`` / ``--hidden`` / ``--buffer-size`` / ``--iters`` override) twice, each in its own
subprocess since XLA reads ``XLA_FLAGS`` once when JAX starts: without and with
``--xla_gpu_deterministic_ops=true`` (what ``python -m bgcb_jax.train --deterministic`` sets).
It reports both and the slowdown. On a CPU the flag changes nothing (a check of the harness):

    python experiments/bench_train.py --deterministic-pair --out det_pair.json   # on a GPU
    python experiments/bench_train.py --deterministic-pair --sizes 2 --iters 5 --batch 8 \
        --hidden 16 --buffer-size 256 --reps 2                                   # tiny, CPU
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

import jax
import jax.numpy as jnp
import numpy as np

from bgcb_jax import config as config_lib
from bgcb_jax.agent import replay
from bgcb_jax.env import make_env
from bgcb_jax.training.learner import init_state, make_chunk
from bgcb_jax.training.sharding import DETERMINISTIC_FLAG, with_deterministic_ops

try:  # run as a script (experiments/ on sys.path) or as a module
    from bench_env import hardware, prepare_c
except ImportError:  # pragma: no cover
    from experiments.bench_env import hardware, prepare_c

CPU_SIZES = (1, 16, 256)
GPU_SIZES = (256, 4096, 16384, 65536)


def learner_config(n: int, iters: int, n_g: int, batch: int, hidden: int,
                   buffer_size: int, daer: bool = True,
                   cerebellum: bool = True) -> config_lib.TrainConfig:
    cfg = config_lib.preset("paper")
    agent = dataclasses.replace(cfg.agent, batch_size=batch, hidden=hidden,
                                buffer_size=buffer_size,
                                recent_size=min(cfg.agent.recent_size, buffer_size),
                                use_daer=daer, use_cerebellum=cerebellum)
    cfg = dataclasses.replace(cfg, agent=agent, num_envs=n, updates_per_iter=n_g,
                              learning_starts=0, iters_per_chunk=iters,
                              total_env_steps=max(n * iters, cfg.total_env_steps))
    return config_lib.validate(cfg)


def prefill(state, rows: int, obs_dim: int, act_dim: int, seed: int = 1):
    """The state with ``rows`` random transitions in its replay buffer (finite, plausible
    scales), so the first timed iteration already has a full minibatch and DAER candidates."""
    k = jax.random.split(jax.random.PRNGKey(seed), 4)
    tr = replay.Transition(
        obs=jax.random.normal(k[0], (rows, obs_dim)),
        action=jax.random.uniform(k[1], (rows, act_dim), minval=-1.0, maxval=1.0),
        reward=-2.0 + jax.random.normal(k[2], (rows,)),
        next_obs=jax.random.normal(k[3], (rows, obs_dim)),
        terminal=jnp.zeros((rows,), bool),
    )
    buf = replay.insert(state.buffer, tr, jnp.ones((rows,), bool))
    return state.replace(buffer=buf, inserted=state.inserted + rows)


def time_chunk(cfg: config_lib.TrainConfig, reps: int, seed: int = 0) -> dict:
    """Compile time and ``reps`` timed calls of the learner chunk of ``cfg`` (learning from the
    first iteration on a pre-filled buffer); the updates per call, read back from the state."""
    env = make_env(cfg.env)
    state = jax.jit(lambda k: init_state(cfg, env, k))(jax.random.PRNGKey(seed))
    state = jax.jit(lambda s: prefill(s, 4 * cfg.agent.batch_size, env.obs_dim,
                                      env.action_dim))(state)
    chunk = jax.jit(make_chunk(cfg, env, with_eval=False), donate_argnums=0)
    t0 = time.perf_counter()
    state, m = chunk(state)
    jax.block_until_ready(state)
    compile_s = time.perf_counter() - t0
    u0 = int(state.agent.num_updates)
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        state, m = chunk(state)
        jax.block_until_ready((state, m))
        times.append(time.perf_counter() - t0)
    return {"times": times, "compile_s": compile_s,
            "updates": (int(state.agent.num_updates) - u0) / reps,
            "skipped_updates": int(state.agent.skipped_updates),
            "finite": bool(np.isfinite(float(m["critic_loss"])))}


def bench_learner(n: int, args, seed: int = 0) -> dict:
    cfg = learner_config(n, args.iters, args.n_g, args.batch, args.hidden, args.buffer_size,
                         not args.no_daer, not args.no_cerebellum)
    t = time_chunk(cfg, args.reps, seed)
    times, updates = t["times"], t["updates"]
    expect = args.iters * args.n_g
    if updates != expect:
        print(f"  warning: {updates:g} updates per call, expected {expect}", flush=True)
    steps = n * args.iters
    best, med = min(times), statistics.median(times)
    off = [name for name, flag in (("DAER", args.no_daer), ("cerebellum", args.no_cerebellum))
           if flag]
    what = f", no {' / '.join(off)}" if off else ""
    return {
        "system": f"bgcb_jax learner chunk ({jax.devices()[0].platform}{what})", "n": n,
        "n_g": args.n_g, "batch": args.batch, "hidden": args.hidden, "iters": args.iters,
        "steps_per_s": steps / best, "steps_per_s_median": steps / med,
        "updates_per_s": updates / best, "updates_per_s_median": updates / med,
        "ms_per_iter": 1e3 * best / args.iters, "compile_s": t["compile_s"], "times": times,
        "skipped_updates": t["skipped_updates"], "finite": t["finite"],
    }


def preset_chunk_config(args) -> config_lib.TrainConfig:
    """``--preset``'s config with the given overrides, learning from the first iteration."""
    cfg = config_lib.preset(args.preset)
    a = cfg.agent
    buffer_size = args.buffer_size or a.buffer_size
    agent = dataclasses.replace(a, batch_size=args.batch or a.batch_size,
                                hidden=args.hidden or a.hidden, buffer_size=buffer_size,
                                recent_size=min(a.recent_size, buffer_size))
    n = args.sizes[0] if args.sizes else cfg.num_envs
    iters = args.iters or cfg.iters_per_chunk
    cfg = dataclasses.replace(cfg, agent=agent, num_envs=n, learning_starts=0,
                              updates_per_iter=args.n_g or cfg.updates_per_iter,
                              iters_per_chunk=iters,
                              total_env_steps=max(n * iters, cfg.total_env_steps))
    return config_lib.validate(cfg)


def bench_preset_chunk(args) -> dict:
    """One row: ``--preset``'s learner chunk timed under this process's XLA_FLAGS."""
    cfg = preset_chunk_config(args)
    t = time_chunk(cfg, args.reps)
    best, med = min(t["times"]), statistics.median(t["times"])
    steps = cfg.num_envs * cfg.iters_per_chunk
    flags = os.environ.get("XLA_FLAGS", "")
    return {"system": f"bgcb_jax {args.preset}-preset learner chunk "
                      f"({jax.devices()[0].platform})",
            "deterministic_ops": DETERMINISTIC_FLAG in flags.split(), "xla_flags": flags,
            "n": cfg.num_envs, "n_g": cfg.updates_per_iter, "batch": cfg.agent.batch_size,
            "hidden": cfg.agent.hidden, "buffer_size": cfg.agent.buffer_size,
            "iters": cfg.iters_per_chunk, "chunk_s": best, "chunk_s_median": med,
            "steps_per_s": steps / best, "steps_per_s_median": steps / med,
            "updates_per_s": t["updates"] / best, "ms_per_iter": 1e3 * best / cfg.iters_per_chunk,
            **t}


def deterministic_pair(args, argv: list[str]) -> list[dict]:
    """The preset chunk timed in two fresh processes: XLA_FLAGS without, then with the
    deterministic-ops flag (every other flag given is kept in both)."""
    base = " ".join(f for f in os.environ.get("XLA_FLAGS", "").split()
                    if not f.startswith(DETERMINISTIC_FLAG.split("=")[0]))
    inner = [a for a in argv if a not in ("--deterministic-pair",)]
    if "--out" in inner:  # the parent writes the combined file
        i = inner.index("--out")
        del inner[i:i + 2]
    rows = []
    for flags in (base, with_deterministic_ops(base)):
        with tempfile.TemporaryDirectory() as d:
            out = os.path.join(d, "row.json")
            env = {**os.environ, "XLA_FLAGS": flags}
            subprocess.run([sys.executable, os.path.abspath(__file__), "--preset-chunk", *inner,
                            "--out", out], env=env, check=True)
            with open(out) as f:
                rows.append(json.load(f))
    plain, det = rows
    if plain["updates"] != det["updates"]:
        print(f"  warning: {plain['updates']} vs {det['updates']} updates per call", flush=True)
    for r in rows:
        print(f"{r['system']:42s} deterministic ops {'on ' if r['deterministic_ops'] else 'off'}"
              f"  N={r['n']} batch {r['batch']} hidden {r['hidden']} × {r['iters']} iters: "
              f"{r['chunk_s']:.3f} s / chunk (median {r['chunk_s_median']:.3f}), "
              f"{r['steps_per_s']:,.0f} env steps/s, compile {r['compile_s']:.1f} s", flush=True)
    print(f"deterministic / default time per chunk: {det['chunk_s'] / plain['chunk_s']:.3f} "
          f"(best of {args.reps}), {det['chunk_s_median'] / plain['chunk_s_median']:.3f} "
          f"(medians)", flush=True)
    return rows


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
        import gymnasium
        import stable_baselines3
        import torch
        from stable_baselines3 import SAC
        from stable_baselines3.common.callbacks import BaseCallback

        import bgcb_jax.env.gym  # noqa: F401  (registers bgcb_jax/ArmReach-v0)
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

    torch.set_num_threads(threads)
    env = gymnasium.make("bgcb_jax/ArmReach-v0")
    model = SAC("MlpPolicy", env, learning_rate=3e-4, buffer_size=1_000_000,
                learning_starts=starts, batch_size=256, tau=0.005, gamma=0.99, train_freq=1,
                gradient_steps=1, ent_coef="auto", target_entropy=-9.0,
                policy_kwargs={"net_arch": [256, 256]}, device="cpu", seed=seed, verbose=0)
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
    return "" if v is None else format(v, spec)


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


def main(argv=None) -> list[dict]:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--sizes", type=int, nargs="+", default=None,
                   help="numbers of environments N (default: 1 16 256 on CPU, "
                        "256 4096 16384 65536 on GPU)")
    p.add_argument("--iters", type=int, default=None,
                   help="learner iterations per timed chunk (default 30 CPU, 200 GPU)")
    p.add_argument("--reps", type=int, default=3, help="timed chunk calls per size")
    p.add_argument("--n-g", type=int, default=None, help="updates per iteration (default 1)")
    p.add_argument("--batch", type=int, default=None, help="minibatch size (default 256)")
    p.add_argument("--hidden", type=int, default=None, help="units per layer (default 256)")
    p.add_argument("--buffer-size", type=int, default=None,
                   help="replay capacity (default 1,000,000)")
    p.add_argument("--no-daer", action="store_true", help="uniform replay (ablation)")
    p.add_argument("--no-cerebellum", action="store_true", help="no cerebellum (ablation)")
    p.add_argument("--no-c", action="store_true", help="skip the MuJoCo C row")
    p.add_argument("--threads", type=int, default=os.cpu_count(),
                   help="MuJoCo C rollout threads (default: all cores)")
    p.add_argument("--no-sb3", action="store_true", help="skip the SB3 row")
    p.add_argument("--sb3-steps", type=int, default=2000, help="SB3 learning steps timed")
    p.add_argument("--sb3-starts", type=int, default=1000, help="SB3 random steps first")
    p.add_argument("--sb3-threads", type=int, default=1,
                   help="torch threads for SB3 (default 1: its 2 × 256 networks at batch 256 "
                        "gain little from more, and on a shared small machine 2 threads ran "
                        "7× slower than 1)")
    p.add_argument("--out", default=None, help="write rows and hardware to this JSON file")
    p.add_argument("--deterministic-pair", action="store_true",
                   help="time --preset's learner chunk without and with deterministic XLA GPU "
                        "ops, each in a subprocess (the other rows are not run)")
    p.add_argument("--preset", default="gpu", help="preset of --deterministic-pair")
    p.add_argument("--preset-chunk", action="store_true", help=argparse.SUPPRESS)
    argv = sys.argv[1:] if argv is None else list(argv)
    args = p.parse_args(argv)

    if args.preset_chunk:  # one side of --deterministic-pair, in its own process
        row = bench_preset_chunk(args)
        with open(args.out, "w") as f:
            json.dump(row, f)
        return [row]
    if args.deterministic_pair:
        rows = deterministic_pair(args, argv)
        if args.out:
            with open(args.out, "w") as f:
                json.dump({"hardware": hardware(), "args": vars(args), "rows": rows}, f,
                          indent=2)
        return rows
    for name, default in (("n_g", 1), ("batch", 256), ("hidden", 256),
                          ("buffer_size", 1_000_000)):
        if getattr(args, name) is None:
            setattr(args, name, default)

    hw = hardware()
    gpu = hw["jax_platform"] == "gpu"
    sizes = args.sizes or list(GPU_SIZES if gpu else CPU_SIZES)
    if args.iters is None:
        args.iters = 200 if gpu else 30
    rows: list[dict] = []
    note = None
    for n in sizes:
        r = bench_learner(n, args)
        rows.append(r)
        print(f"{r['system']:36s} N={n:6d}  {r['steps_per_s']:12,.0f} steps/s "
              f"{r['updates_per_s']:10,.1f} updates/s  (compile {r['compile_s']:.1f} s)",
              flush=True)
    if not args.no_c:
        c = bench_mujoco_c(args.threads)
        rows.append(c)
        print(f"{c['system']:36s} N={c['n']:6d}  {c['steps_per_s']:12,.0f} steps/s", flush=True)
    if args.no_sb3:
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
            json.dump({"hardware": hw, "args": vars(args), "rows": rows, "note": note}, f,
                      indent=2)
    return rows


if __name__ == "__main__":
    main()
