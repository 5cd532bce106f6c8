"""An example sweep: λ_ν × seeds trained as one vmapped, jitted program.

Every agent runs the whole training budget of the chosen preset (with any overrides) inside
``jax.jit(jax.vmap(make_train(cfg)))(keys, hparams)``: the seeds give the keys (seed s uses
``PRNGKey(s)``, as ``python -m bgcb_jax.train --seed s`` does) and the λ_ν values a batched
:class:`bgcb_jax.hparams.HParams` whose other fields are the config's. Agents are ordered
λ_ν-major (all seeds of the first λ_ν, then the next).

The table gives, per agent, the last chunk's deterministic evaluation on the fixed pairs
(``eval_error_mm`` mean and median, ``eval_success_rate``), ρ, α and H(π), and for the whole
program the compile time, the run time and the throughput: environment steps per second over
all agents and per agent. Only the metrics leave the program (the final train states, replay
buffers included, are dropped), so memory is that of the running states.

    python experiments/sweep.py --preset gpu --total-env-steps 20_000_000
    python experiments/sweep.py --num-envs 4 --hidden 32 --batch-size 64 --buffer-size 20000 \\
        --total-env-steps 4000 --iters-per-chunk 250 --learning-starts 500 --eval-pairs 8
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import time

import jax
import jax.numpy as jnp
import numpy as np

from bgcb_jax import config as config_lib
from bgcb_jax.hparams import HParams
from bgcb_jax.learner import make_train, num_chunks

try:  # run as a script (experiments/ on sys.path) or as a module
    from bench_env import hardware
except ImportError:  # pragma: no cover
    from experiments.bench_env import hardware

TRAIN_FIELDS = ("num_envs", "updates_per_iter", "learning_starts", "total_env_steps",
                "iters_per_chunk", "eval_pairs")
AGENT_FIELDS = ("hidden", "batch_size", "buffer_size", "recent_size")
SUMMARY_KEYS = ("eval_error_mm", "eval_median_mm", "eval_success_rate", "train_final_error_mm",
                "episode_return", "policy_entropy", "target_entropy", "rho_state",
                "alpha_state", "skipped_updates", "diverged_resets")


def build_config(args) -> config_lib.TrainConfig:
    cfg = config_lib.preset(args.preset)
    t = {f: getattr(args, f) for f in TRAIN_FIELDS if getattr(args, f) is not None}
    a = {f: getattr(args, f) for f in AGENT_FIELDS if getattr(args, f) is not None}
    if "recent_size" not in a and "buffer_size" in a:
        a["recent_size"] = min(cfg.agent.recent_size, a["buffer_size"])
    cfg = dataclasses.replace(cfg, agent=dataclasses.replace(cfg.agent, **a), **t)
    if args.obs_scaling:
        cfg = dataclasses.replace(cfg, env=dataclasses.replace(cfg.env, obs_scaling=True))
    return config_lib.validate(cfg)


def batched_hparams(cfg: config_lib.TrainConfig, lambdas: list[float],
                    n_seeds: int) -> HParams:
    """HParams with a leading agent axis: λ_ν-major, the other fields from the config."""
    n = len(lambdas) * n_seeds
    hp = HParams.from_config(cfg.agent)
    lam = jnp.repeat(jnp.asarray(lambdas, jnp.float32), n_seeds)
    return jax.tree.map(lambda x: jnp.broadcast_to(x, (n,)), hp).replace(lambda_nu=lam)


def markdown(rows: list[dict], info: dict) -> str:
    hw = info["hardware"]
    lines = [
        f"Device: {hw['jax_device']} ({hw['jax_platform']}), host {hw['cpu']}, {hw['cores']} "
        f"cores; JAX {hw['jax']}; {hw['date']}; load average {hw['loadavg_start']} at start",
        f"Config: preset {info['preset']}, N = {info['num_envs']} envs/agent, n_g = "
        f"{info['updates_per_iter']}, hidden {info['hidden']}, batch {info['batch_size']}, "
        f"{info['chunks']} chunks × {info['iters_per_chunk']} iterations = "
        f"{info['env_steps_per_agent']:,} env steps/agent, {info['agents']} agents",
        f"Program: compile {info['compile_s']:.1f} s, run {info['run_s']:.1f} s; "
        f"{info['env_steps_total']:,} env steps → {info['steps_per_s_total']:,.0f} env steps/s "
        f"total, {info['steps_per_s_per_agent']:,.0f} per agent; "
        f"{info['updates_per_s_total']:,.0f} updates/s total",
        "",
        "| agent | λ_ν | seed | eval error mm (mean) | median | success ≤ 3 mm | train error mm "
        "| ρ | α | H(π) | H* | skipped |",
        "| ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for r in rows:
        lines.append(
            f"| {r['agent']} | {r['lambda_nu']:g} | {r['seed']} | {r['eval_error_mm']:.1f} | "
            f"{r['eval_median_mm']:.1f} | {100 * r['eval_success_rate']:.0f} % | "
            f"{r['train_final_error_mm']:.1f} | {r['rho_state']:.4f} | {r['alpha_state']:.3g} | "
            f"{r['policy_entropy']:.2f} | {r['target_entropy']:.2f} | "
            f"{r['skipped_updates']:.0f} |")
    # Mean over seeds per λ_ν.
    lines += ["", "| λ_ν | seeds | eval error mm (mean over seeds) | success ≤ 3 mm |",
              "| ---: | ---: | ---: | ---: |"]
    for lam in dict.fromkeys(r["lambda_nu"] for r in rows):
        sel = [r for r in rows if r["lambda_nu"] == lam]
        err = np.mean([r["eval_error_mm"] for r in sel])
        sd = np.std([r["eval_error_mm"] for r in sel])
        suc = np.mean([r["eval_success_rate"] for r in sel])
        lines.append(f"| {lam:g} | {len(sel)} | {err:.1f} ± {sd:.1f} | {100 * suc:.0f} % |")
    return "\n".join(lines)


def main(argv=None) -> tuple[list[dict], dict]:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--preset", default="cpu", choices=sorted(config_lib.PRESETS))
    p.add_argument("--lambda-nu", type=float, nargs="+", default=[0.0, 3e-4, 3e-3],
                   help="λ_ν values of the cerebellar correction (eq 16)")
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1], help="seed values")
    for f in TRAIN_FIELDS + AGENT_FIELDS:
        p.add_argument("--" + f.replace("_", "-"), type=int, default=None,
                       help=f"override {'agent.' if f in AGENT_FIELDS else ''}{f}")
    p.add_argument("--obs-scaling", action="store_true", help="env.obs_scaling = True")
    p.add_argument("--out", default="sweep_results",
                   help="write OUT.json (rows, program info, config) and OUT.csv (rows)")
    args = p.parse_args(argv)

    cfg = build_config(args)
    if cfg.eval_pairs < 1:
        raise SystemExit("sweep: --eval-pairs must be ≥ 1 (the table is the evaluation error)")
    hw = hardware()
    n_seeds, n = len(args.seeds), len(args.lambda_nu) * len(args.seeds)
    seeds = [s for _ in args.lambda_nu for s in args.seeds]
    keys = jnp.stack([jax.random.PRNGKey(s) for s in seeds])
    hps = batched_hparams(cfg, args.lambda_nu, n_seeds)

    train = make_train(cfg)
    program = jax.jit(jax.vmap(lambda k, h: train(k, h)[1]))  # metrics only leave the program
    print(f"sweep: {n} agents (λ_ν {args.lambda_nu} × seeds {args.seeds}), preset "
          f"{cfg.preset}, N = {cfg.num_envs}, {num_chunks(cfg)} chunks of "
          f"{cfg.iters_per_chunk} iterations, on {hw['jax_device']}; compiling…", flush=True)
    t0 = time.perf_counter()
    compiled = program.lower(keys, hps).compile()
    compile_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    metrics = jax.block_until_ready(compiled(keys, hps))
    run_s = time.perf_counter() - t0
    metrics = {k: np.asarray(v) for k, v in jax.device_get(metrics).items()}  # [agents, chunks]

    chunks = num_chunks(cfg)
    per_agent = chunks * cfg.iters_per_chunk * cfg.num_envs
    iters = chunks * cfg.iters_per_chunk
    # Updates actually made: every iteration after learning starts runs n_g updates.
    learn_frac = metrics["learning_fraction"].mean(axis=1) if "learning_fraction" in metrics \
        else np.ones(n)
    updates = float(np.sum(learn_frac * iters * cfg.updates_per_iter))
    info = {
        "hardware": hw, "preset": cfg.preset, "agents": n, "num_envs": cfg.num_envs,
        "updates_per_iter": cfg.updates_per_iter, "hidden": cfg.agent.hidden,
        "batch_size": cfg.agent.batch_size, "chunks": chunks,
        "iters_per_chunk": cfg.iters_per_chunk, "env_steps_per_agent": per_agent,
        "env_steps_total": per_agent * n, "compile_s": compile_s, "run_s": run_s,
        "steps_per_s_total": per_agent * n / run_s, "steps_per_s_per_agent": per_agent / run_s,
        "updates_total": updates, "updates_per_s_total": updates / run_s,
        "config": config_lib.to_dict(cfg),
    }
    rows = []
    for i in range(n):
        row = {"agent": i, "lambda_nu": float(args.lambda_nu[i // n_seeds]), "seed": seeds[i],
               "env_steps": per_agent, "wall_s": run_s, "device": hw["jax_device"]}
        for k in SUMMARY_KEYS:
            row[k] = float(metrics[k][i, -1]) if k in metrics else float("nan")
        row["eval_error_mm_curve"] = [float(v) for v in metrics["eval_error_mm"][i]]
        rows.append(row)

    print()
    print(markdown(rows, info))
    with open(args.out + ".json", "w") as f:
        json.dump({"info": info, "rows": rows}, f, indent=2)
    flat = [{k: v for k, v in r.items() if k != "eval_error_mm_curve"} for r in rows]
    with open(args.out + ".csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(flat[0]))
        w.writeheader()
        w.writerows(flat)
    print(f"\nwrote {args.out}.json and {args.out}.csv")
    return rows, info


if __name__ == "__main__":
    main()
