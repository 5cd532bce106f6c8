r"""Sweeps: many agents (seeds × float hyperparameters) trained as one vmapped, jitted program.

Every agent runs the chosen preset (with any overrides) through
``jax.jit(jax.vmap(chunk))`` over a batch of train states: the seeds give the keys (seed s uses
``PRNGKey(s)``, as ``python -m bgcb_jax.train --seed s`` does) and the variants a batched
:class:`bgcb_jax.agent.hparams.HParams`, each field the config's unless the variant sets it. Any
HParams field can vary: learning rates, λ_ν, γ, τ, ``rho_init`` (1 = the fixed target entropy
H* = −|A| from the start), ``bonus`` and ``graded_bonus`` (the task's reward). Agents are
ordered variant-major (all seeds of the first variant, then the next).

Variants come from ``--grid FIELD=v1,v2,...`` (the product of all grids; default: the λ_ν
example grid) or from ``--variant NAME:FIELD=v,FIELD=v`` (listed one by one; ``NAME`` alone is
the config); both repeat. Every other option of ``python -m bgcb_jax.train`` sets the config
all agents share (the preset as the first argument, ``--num-envs``, ``--agent.hidden``,
``--env.obs-scaling``, ...; ``--help`` lists them), except ``--seed``: the agents' seeds are
``--seeds``. The chunks run through :func:`bgcb_jax.training.runner.chunk_loop`: after every
chunk the per-agent metrics are appended and OUT.json rewritten, so a run stopped by
``--max-seconds`` (checked between chunks) or by a crash keeps what it measured. With
``--select-pairs K`` (the train command's checkpoint selection) and ``--final-pairs``, each
agent's best kept checkpoint on the K validation pairs is evaluated at the end too, as row
``selected`` beside the last. With ``--actor-too`` the held-out chunks score each agent's actor
itself beside its average (``held_out_actor_chunkN``).

The table gives, per agent, the last chunk's deterministic evaluation on the fixed pairs
(``eval_error_mm`` mean and median, ``eval_success_rate``), ρ, α and H(π), and for the whole
program the compile time, the run time and the throughput: environment steps and updates per
second over all agents and per agent.

    python -m experiments.studies.sweep gpu --total-env-steps 20_000_000
    python -m experiments.studies.sweep gpu --seeds 0 1 --max-seconds 400 \
        --variant base --variant "bonus10:bonus=10" --variant "fixedH:rho_init=1"
    python -m experiments.studies.sweep --num-envs 4 --agent.hidden 32 --agent.batch-size 64 \
        --agent.buffer-size 20000 --total-env-steps 4000 --iters-per-chunk 250 \
        --learning-starts 500 --eval-pairs 8
"""

from __future__ import annotations

import csv
import dataclasses
import itertools
import json
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated

import numpy as np
import tyro

from bgcb_jax import config as config_lib
from bgcb_jax.config import (
    HPARAM_ENV_FIELDS,
    HPARAM_FIELDS,
    BurstWindow,
    ConfigError,
    NoiseReading,
)
from experiments.common import Train, cli, hardware, parse

# JAX and the trainer are imported where they are used, so that a bad command is refused before
# JAX starts (a second, not the several that its import takes).
ENV_FIELDS, HP_FIELDS = HPARAM_ENV_FIELDS, HPARAM_FIELDS

SUMMARY_KEYS = ("eval_error_mm", "eval_median_mm", "eval_success_rate", "train_final_error_mm",
                "episode_return", "policy_entropy", "target_entropy", "rho_state",
                "alpha_state", "skipped_updates", "diverged_resets")
CURVE_KEYS = ("eval_error_mm", "eval_median_mm", "eval_success_rate", "critic_loss",
              "alpha_state", "rho_state", "policy_entropy", "target_entropy", "episode_return",
              "train_final_error_mm", "log_std_at_bound", "saturated_actions", "q_mean",
              "cerebellar_step", "cerebellar_step_bounded")


Repeated = Annotated[tuple[str, ...], tyro.conf.UseAppendAction]


@dataclass(frozen=True)
class SweepArgs:
    """Options of ``python -m experiments.studies.sweep``."""

    train: Train = field(default_factory=lambda: config_lib.preset("cpu"))
    """The config every agent trains with, before its variant (the train command's options)."""
    grid: Repeated = ()
    """An axis ``FIELD=v1,v2,...`` of the variant grid (repeat for a product); default
    ``lambda_nu=0,3e-4,3e-3`` when no --variant is given."""
    variant: Repeated = ()
    """One variant ``NAME:FIELD=v,...`` (repeat for more); NAME alone is the config as it is."""
    seeds: tuple[int, ...] = (0, 1)
    """Seed values; every variant runs every seed (seed s: ``PRNGKey(s)``)."""
    max_seconds: float | None = None
    """Stop after the chunk that ends past this many seconds of running."""
    out: str = "sweep_results"
    """Write OUT.json (rows with curves, program info, config) and OUT.csv."""
    final_pairs: int = 0
    """Evaluate every agent on the eval command's N-pair protocol after each of the last
    --final-chunks chunks and after the last chunk run (0: not)."""
    final_chunks: int = 5
    """How many of the last chunks --final-pairs evaluates after."""
    final_noise: Annotated[tuple[float, ...],
                           tyro.conf.arg(help_behavior_hint="(default: none)")] = ()
    """And the final policies under the eval command's noise bursts of these σ, on
    --noise-pairs pairs."""
    noise_pairs: int = 200
    """Pairs of the --final-noise evaluations."""
    noise_reading: NoiseReading = "std"
    """How --final-noise reads σ, as the eval command's --noise-reading (design.md §11)."""
    noise_window: BurstWindow = "random"
    """Where the --final-noise burst lies, as the eval command's --noise-window."""
    actor_too: bool = False
    """With --final-pairs, also score each agent's actor itself (φ, not its average) at every
    held-out chunk, as protocol "pairs, the actor itself". The average (``actor_ema``) changes
    only what is evaluated, so a variant with it on answers the average on and off from one
    training."""
    pair_detail: bool = False
    """With --final-pairs, also write OUT.pairs.npz: for every held-out chunk and agent, each
    pair's final error, time of arrival within the threshold and wrist speed at the end
    (what ``python -m experiments.studies.failure_modes --flips OUT`` reads)."""
    save_policies: str | None = None
    """At the end, write each agent's policy as SAVE_POLICIES/agentNNN, a run directory that
    ``python -m bgcb_jax.eval`` evaluates."""


def _assignment(piece: str, what: str) -> tuple[str, list[float]]:
    """``"field=v1,v2"`` → (field, [v1, v2]), the field checked against HParams."""
    name, sep, values = piece.partition("=")
    if not sep or name not in HP_FIELDS:
        raise ConfigError(f"{what}: got {piece!r}; allowed: FIELD=VALUE[,VALUE...] with "
                          f"FIELD one of {list(HP_FIELDS)}")
    try:
        return name, [float(v) for v in values.split(",") if v]
    except ValueError:
        raise ConfigError(f"{what}: got {piece!r}; allowed: numbers as values") from None


def build_variants(grids: tuple[str, ...], variants: tuple[str, ...]) -> list[dict]:
    """[{'name', 'set': {field: value}}]: the listed variants, then the product of the grids
    (the λ_ν example grid when neither is given)."""
    out = []
    for v in variants:
        name, _, rest = v.partition(":")
        sets = dict(_assignment(p, "variant") for p in rest.split(",") if p)
        out.append({"name": name, "set": {k: vals[0] for k, vals in sets.items()}})
    if grids or not out:
        axes = dict(_assignment(g, "grid") for g in grids or ["lambda_nu=0,3e-4,3e-3"])
        for combo in itertools.product(*axes.values()):
            sets = dict(zip(axes, combo, strict=True))
            out.append({"name": " ".join(f"{k}={v:g}" for k, v in sets.items()), "set": sets})
    return out


def _default(name: str):
    """The default of HParams field ``name`` in its config class."""
    cls = config_lib.EnvConfig if name in ENV_FIELDS else config_lib.AgentConfig
    return {f.name: f.default for f in dataclasses.fields(cls)}[name]


def variant_config(cfg: config_lib.TrainConfig, sets: dict) -> config_lib.TrainConfig:
    """The config one agent of a variant trains with: its HParams fields set in the config
    (``bonus`` and ``graded_bonus`` in the task's, the rest in the agent's)."""
    sets = {k: bool(v) if isinstance(_default(k), bool) else v for k, v in sets.items()}
    env = {k: v for k, v in sets.items() if k in ENV_FIELDS}
    agent = {k: v for k, v in sets.items() if k not in ENV_FIELDS}
    return dataclasses.replace(cfg, env=dataclasses.replace(cfg.env, **env),
                               agent=dataclasses.replace(cfg.agent, **agent))


def batched_hparams(cfg: config_lib.TrainConfig, variants: list[dict],
                    n_seeds: int):
    """HParams with a leading agent axis, variant-major: each variant's
    :func:`variant_config` as ``HParams.from_config`` reads it, so the values an agent trains
    with are those its saved config.json records."""
    import jax
    import jax.numpy as jnp

    from bgcb_jax.agent.hparams import HParams

    per_variant = [HParams.from_config(vc.agent, vc.env)
                   for vc in (variant_config(cfg, v["set"]) for v in variants)]
    return jax.tree.map(lambda *xs: jnp.repeat(jnp.stack(xs), n_seeds), *per_variant)


def save_policies(save_dir: str, state, cfg, variants, seeds, n_seeds, chunks_done) -> list:
    """Each agent's final policy as a run directory ``SAVE_DIR/agentNNN`` (config.json and a
    policy-only checkpoint at step ``chunks_done``) that ``python -m bgcb_jax.eval`` reads."""
    import jax

    from bgcb_jax.training import checkpoint

    params, iters = jax.device_get((state.agent.policy, state.iteration))
    out = []
    for i, seed in enumerate(seeds):
        v = variants[i // n_seeds]
        acfg = dataclasses.replace(variant_config(cfg, v["set"]), seed=seed)
        run_dir = Path(save_dir) / f"agent{i:03d}"
        run_dir.mkdir(parents=True, exist_ok=True)
        config_lib.save(acfg, run_dir / "config.json")
        mngr = checkpoint.manager(run_dir)
        checkpoint.save_policy(mngr, chunks_done, jax.tree.map(lambda x, i=i: x[i], params),
                               iters[i], acfg,
                               extra={"sweep_agent": i, "variant": v["name"], "seed": seed})
        mngr.close()
        out.append(str(run_dir))
    return out


def markdown(rows: list[dict], info: dict) -> str:
    hw = info["hardware"]
    lines = [
        f"Device: {hw['jax_device']} ({hw['jax_platform']}), host {hw['cpu']}, {hw['cores']} "
        f"cores; JAX {hw['jax']}; {hw['date']}; load average {hw['loadavg_start']} at start",
        f"Config: preset {info['preset']}, N = {info['num_envs']} envs/agent, n_g = "
        f"{info['updates_per_iter']}, hidden {info['hidden']}, batch {info['batch_size']}, "
        f"{info['chunks_done']} of {info['chunks']} chunks × {info['iters_per_chunk']} "
        f"iterations = {info['env_steps_per_agent']:,} env steps/agent, {info['agents']} agents",
        f"Program: compile {info['compile_s']:.1f} s, run {info['run_s']:.1f} s; "
        f"{info['env_steps_total']:,} env steps → {info['steps_per_s_total']:,.0f} env steps/s "
        f"total, {info['steps_per_s_per_agent']:,.0f} per agent; "
        f"{info['updates_per_s_total']:,.0f} updates/s total, "
        f"{info['updates_per_s_per_agent']:,.0f} per agent",
        "",
        "| agent | variant | seed | eval error mm (mean) | median | success ≤ 3 mm "
        "| best mean mm (chunk) | ρ | α | H(π) | H* | skipped |",
        "| ---: | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for r in rows:
        lines.append(
            f"| {r['agent']} | {r['variant']} | {r['seed']} | {r['eval_error_mm']:.1f} | "
            f"{r['eval_median_mm']:.1f} | {100 * r['eval_success_rate']:.0f} % | "
            f"{r['best_eval_error_mm']:.1f} ({r['best_chunk']}) | {r['rho_state']:.4f} | "
            f"{r['alpha_state']:.3g} | {r['policy_entropy']:.2f} | {r['target_entropy']:.2f} | "
            f"{r['skipped_updates']:.0f} |")
    lines += ["", "| variant | seeds | eval error mm (mean ± sd over seeds) | median mm "
              "| success ≤ 3 mm |", "| --- | ---: | ---: | ---: | ---: |"]
    for name in dict.fromkeys(r["variant"] for r in rows):
        sel = [r for r in rows if r["variant"] == name]
        err = [r["eval_error_mm"] for r in sel]
        lines.append(f"| {name} | {len(sel)} | {np.mean(err):.1f} ± {np.std(err):.1f} | "
                     f"{np.mean([r['eval_median_mm'] for r in sel]):.1f} | "
                     f"{100 * np.mean([r['eval_success_rate'] for r in sel]):.0f} % |")
    return "\n".join(lines)


def summarise(metrics: dict, cfg, variants, seeds, n_seeds, hw, compile_s, run_s) -> tuple:
    """Rows per agent and program info from stacked metrics {key: [agents, chunks]}."""
    from bgcb_jax.training.learner import num_chunks

    n, done = len(seeds), metrics["eval_error_mm"].shape[1]
    per_agent = done * cfg.iters_per_chunk * cfg.env_steps_per_iter
    # Updates actually made: every iteration after learning starts runs n_g updates.
    updates = float(np.sum(metrics["learning_fraction"].mean(axis=1) * done
                           * cfg.iters_per_chunk * cfg.updates_per_iter))
    info = {
        "hardware": hw, "preset": cfg.preset, "agents": n, "num_envs": cfg.num_envs,
        "updates_per_iter": cfg.updates_per_iter, "hidden": cfg.agent.hidden,
        "batch_size": cfg.agent.batch_size, "chunks": num_chunks(cfg), "chunks_done": done,
        "iters_per_chunk": cfg.iters_per_chunk, "env_steps_per_agent": per_agent,
        "env_steps_total": per_agent * n, "compile_s": compile_s, "run_s": run_s,
        "steps_per_s_total": per_agent * n / run_s, "steps_per_s_per_agent": per_agent / run_s,
        "updates_total": updates, "updates_per_s_total": updates / run_s,
        "updates_per_s_per_agent": updates / n / run_s, "variants": variants,
        "config": config_lib.to_dict(cfg),
    }
    rows = []
    for i in range(n):
        curve = metrics["eval_error_mm"][i]
        row = {"agent": i, "variant": variants[i // n_seeds]["name"], "seed": seeds[i],
               "env_steps": per_agent, "wall_s": run_s, "device": hw["jax_device"],
               "best_eval_error_mm": float(np.min(curve)), "best_chunk": int(np.argmin(curve))}
        row.update({k: float(metrics[k][i, -1]) for k in SUMMARY_KEYS if k in metrics})
        row["curves"] = {k: [float(x) for x in metrics[k][i]] for k in CURVE_KEYS
                         if k in metrics}
        rows.append(row)
    return rows, info


def best_tracker(cfg: config_lib.TrainConfig, env, n_pairs: int):
    """``update(best, policies, chunk) -> (best, scores)``: every agent's scores on the
    ``n_pairs`` validation pairs of :mod:`bgcb_jax.training.selection`, and its best policy so
    far, ranked by :func:`selection.better` (share within the threshold, then the mean error),
    with its scores and chunk; ``best`` is None at the first call. One vmapped
    program."""
    import jax
    import jax.numpy as jnp

    from bgcb_jax.training import selection
    from bgcb_jax.training.learner import make_eval

    score = jax.jit(jax.vmap(make_eval(cfg, env, selection.validation_pairs(env, n_pairs))))

    def update(best, policies, chunk: int) -> dict:
        m = score(policies)
        new = {"policy": jax.tree.map(jnp.copy, policies),
               "select_success_rate": m["eval_success_rate"],
               "select_error_mm": m["eval_error_mm"],
               "chunk": jnp.full(m["eval_error_mm"].shape, chunk, jnp.int32)}
        if best is None:
            return new, m
        win = selection.better(new, best)

        def pick(a, b):
            return jnp.where(win.reshape(win.shape + (1,) * (a.ndim - 1)), a, b)

        return jax.tree.map(pick, new, best), m

    return update


def held_out_eval(env, n_pairs: int, sigma: float = 0.0, reading: str = "std",
                  window: str = "random", detail: bool = False):
    """``errors(policies) -> [agents, n_pairs]`` final errors (m) of every agent's policy on the
    eval command's ``n_pairs`` protocol (``sigma`` > 0: its noise bursts, key 2, σ read as
    ``reading``, the burst placed by ``window``), one vmapped program. With ``detail``:
    ``(errors, arrival_ms, final_speed)``, the first millisecond each pair's wrist is within
    the threshold (−1: never) and its speed (m/s) over the last millisecond."""
    import jax
    import jax.numpy as jnp

    from bgcb_jax.training.evaluation import eval_pairs, evaluate

    starts, targets = eval_pairs(env, n_pairs)
    key = jax.random.PRNGKey(2)

    def one(params):
        res = evaluate(env, params, starts, targets, record_path=detail, noise_sigma=sigma,
                       noise_key=key, noise_reading=reading, noise_window=window)
        if not detail:
            return res.final_error
        dist = jnp.linalg.norm(res.wrist_path - targets[None], axis=-1)  # [T + 1, P]
        inside = dist <= env.cfg.threshold
        arrival = jnp.where(inside.any(0), jnp.argmax(inside, axis=0), -1)
        speed = jnp.linalg.norm(res.wrist_path[-1] - res.wrist_path[-2], axis=-1) * 1e3
        return res.final_error, arrival.astype(jnp.int32), speed

    return jax.jit(jax.vmap(one))


def add_held_out(rows: list[dict], name: str, errors, threshold: float) -> None:
    """Each row gets ``rows[i][name]`` = the eval command's summary of its errors, plus p99."""
    from bgcb_jax.training.evaluation import summary

    for i, e in enumerate(np.asarray(errors)):
        rows[i][name] = {**summary(e, threshold), "p99_mm": float(np.percentile(e * 1e3, 99))}


TIDY_FIELDS = ("agent", "variant", "seed", "config_diff", "chunk", "env_steps", "protocol",
               "pairs", "mean_mm", "std_mm", "median_mm", "p99_mm", "success_rate",
               "wall_s", "device", "cpu", "date", "command")


def tidy_rows(rows: list[dict], info: dict) -> list[dict]:
    """One row per agent × held-out evaluation (each chunk's N-pair protocol, each noise
    level): what a study's table is read from."""
    hw, shared = info["hardware"], config_lib.diff_from_preset(info["config"])
    per_chunk = info["env_steps_per_agent"] // max(info["chunks_done"], 1)
    ends = info.get("chunk_end_s") or [info["run_s"]] * info["chunks_done"]
    out = []
    for r in rows:
        sets = next(v["set"] for v in info["variants"] if v["name"] == r["variant"])
        diff = json.dumps(shared | sets, sort_keys=True)
        for key, res in r.items():
            if key.startswith("held_out_chunk"):
                chunk, protocol = int(key.removeprefix("held_out_chunk")), "pairs"
            elif key.startswith("held_out_actor_chunk"):
                chunk = int(key.removeprefix("held_out_actor_chunk"))
                protocol = "pairs, the actor itself"
            elif key == "selected":
                chunk, protocol = res["chunk"], "pairs, selected checkpoint"
            elif key.startswith("noise_"):
                chunk = info["chunks_done"]
                protocol = f"burst sigma {key.removeprefix('noise_')}"
            else:
                continue
            out.append({"agent": r["agent"], "variant": r["variant"], "seed": r["seed"],
                        "config_diff": diff, "chunk": chunk, "env_steps": chunk * per_chunk,
                        "protocol": protocol, "pairs": res["pairs"],
                        **{k: res[k] for k in ("mean_mm", "std_mm", "median_mm", "p99_mm",
                                               "success_rate")},
                        "wall_s": round(ends[chunk - 1], 1), "device": hw["jax_device"],
                        "cpu": hw["cpu"], "date": hw["date"],
                        "command": info.get("command", "")})
    return out


def write(out: str, rows: list[dict], info: dict) -> None:
    with open(out + ".json", "w") as f:
        json.dump({"info": info, "rows": rows}, f, indent=2)
    flat = [{k: v for k, v in r.items() if k != "curves"} for r in rows]
    with open(out + ".csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(flat[0]))
        w.writeheader()
        w.writerows(flat)
    tidy = tidy_rows(rows, info)
    if tidy:
        with open(out + ".tidy.csv", "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=TIDY_FIELDS)
            w.writeheader()
            w.writerows(tidy)


def main(argv: list[str] | None = None) -> tuple[list[dict], dict]:
    args = parse(SweepArgs, argv, "python -m experiments.studies.sweep", __doc__)
    cfg = args.train
    if cfg.eval_pairs < 1:
        raise ConfigError(f"eval_pairs: got {cfg.eval_pairs}; allowed: ≥ 1 (the table is the "
                          "evaluation error)")
    if cfg.select_pairs and args.final_pairs < 1:
        raise ConfigError(f"select_pairs: got {cfg.select_pairs} with final_pairs "
                          f"{args.final_pairs}; allowed: 0, or --final-pairs ≥ 1 (the selected "
                          "checkpoint is reported on the --final-pairs protocol)")
    if args.actor_too and args.final_pairs < 1:
        raise ConfigError(f"actor_too: set with final_pairs {args.final_pairs}; allowed: with "
                          "--final-pairs ≥ 1 (the actor is scored on the held-out pairs)")
    if cfg.seed != config_lib.preset(cfg.preset).seed:
        raise ConfigError(f"seed: got {cfg.seed}; allowed: the preset's, a sweep's agents take "
                          "their seeds from --seeds")
    variants = build_variants(args.grid, args.variant)
    for v in variants:  # a bad value is refused here, before any compile
        config_lib.validate(variant_config(cfg, v["set"]))
        for name in config_lib.HPARAM_COMPILED_WHERE_ON:
            on, config_value = v["set"].get(name, 0), getattr(cfg.agent, name)
            if on and not config_value:
                raise ConfigError(f"variant {v['name']}: {name}={on:g} with the config's "
                                  f"{config_value:g}, which compiles none of it; allowed: with "
                                  f"agent.{name} on in the config (--agent."
                                  f"{name.replace('_', '-')}), where a variant may then set 0")
    if args.save_policies and any(Path(args.save_policies).glob("agent*/*")):
        raise ConfigError(f"save_policies: {args.save_policies!r} already holds saved "
                          "policies; allowed: a new or empty directory")
    import jax
    import jax.numpy as jnp

    from bgcb_jax.training import selection, startup
    from bgcb_jax.training.learner import init_state, make_chunk, num_chunks
    from bgcb_jax.training.runner import chunk_loop

    hw = hardware()
    n_seeds = len(args.seeds)
    seeds = [s for _ in variants for s in args.seeds]
    keys = jnp.stack([jax.random.PRNGKey(s) for s in seeds])
    hps = batched_hparams(cfg, variants, n_seeds)

    # the start-up of train.py, once: arm, memory of every agent on the one device they share
    env = startup.start(cfg, jax.devices()[:1], agents=len(seeds)).env
    init = jax.jit(jax.vmap(lambda k, h: init_state(cfg, env, k, h)))
    chunk = jax.jit(jax.vmap(make_chunk(cfg, env)), donate_argnums=0)
    print(f"sweep: {len(seeds)} agents ({[v['name'] for v in variants]} × seeds "
          f"{list(args.seeds)}), preset {cfg.preset}, N = {cfg.num_envs}, {num_chunks(cfg)} "
          f"chunks of {cfg.iters_per_chunk} iterations, on {hw['jax_device']}; compiling…",
          flush=True)
    t0 = time.perf_counter()
    state = init(keys, hps)
    compiled = chunk.lower(state).compile()
    compile_s = time.perf_counter() - t0
    detail = args.pair_detail and args.final_pairs > 0
    held_out = (held_out_eval(env, args.final_pairs, detail=detail) if args.final_pairs
                else None)
    pair_detail: dict[str, np.ndarray] = {}
    total = num_chunks(cfg)
    per_chunk: list[dict] = []
    held: dict[int, np.ndarray] = {}
    held_actor: dict[int, np.ndarray] = {}  # --actor-too: the actor itself, by chunk
    result: dict = {}
    track = best_tracker(cfg, env, cfg.select_pairs) if cfg.select_pairs else None
    validation: list[tuple[int, dict]] = []  # (chunk, every agent's validation scores)

    ends: list[float] = []
    args_used = sys.argv[1:] if argv is None else argv
    command = "python -m experiments.studies.sweep " + " ".join(args_used)

    def record(c, state, m, run_s) -> None:
        per_chunk.append(m)
        ends.append(run_s)
        # Stop after this chunk? Decided on its own run time, so that the last chunk run gets
        # the held-out protocol.
        result["stop"] = (c + 1 == total or
                          (args.max_seconds is not None and run_s >= args.max_seconds))
        if held_out is not None and (c + 1 > total - args.final_chunks or result["stop"]):
            errors = held_out(state.agent.policy)
            if detail:
                errors, arrival, speed = errors
                pair_detail.update({f"error_chunk{c + 1}": np.asarray(errors),
                                    f"arrival_ms_chunk{c + 1}": np.asarray(arrival),
                                    f"speed_chunk{c + 1}": np.asarray(speed)})
                np.savez_compressed(args.out + ".pairs.npz", seeds=np.asarray(seeds),
                                    **pair_detail)
            held[c + 1] = np.asarray(errors)
            if args.actor_too:
                raw = held_out(state.agent.actor_params)
                held_actor[c + 1] = np.asarray(raw[0] if detail else raw)
        if track is not None and ((c + 1) % cfg.checkpoint_every == 0 or result["stop"]):
            result["best"], m_sel = track(result.get("best"), state.agent.policy, c + 1)
            validation.append((c + 1, jax.device_get(m_sel)))
        metrics = {k: np.stack([pc[k] for pc in per_chunk], axis=1) for k in per_chunk[0]}
        rows, info = summarise(metrics, cfg, variants, seeds, n_seeds, hw, compile_s, run_s)
        info["chunk_end_s"] = list(ends)  # run seconds at each chunk's end: curves over time
        info["command"] = command
        for chunk_no, errors in held.items():
            add_held_out(rows, f"held_out_chunk{chunk_no}", errors, cfg.env.threshold)
        for chunk_no, errors in held_actor.items():
            add_held_out(rows, f"held_out_actor_chunk{chunk_no}", errors, cfg.env.threshold)
        result["rows"], result["info"] = rows, info
        write(args.out, rows, info)
        print(f"chunk {c + 1}: {run_s:7.1f} s  eval mm per agent "
              f"{np.round(metrics['eval_error_mm'][:, -1], 1).tolist()}", flush=True)

    state, done, _ = chunk_loop(compiled, state, total, on_chunk=record,
                                should_stop=lambda c, state, m, elapsed: result["stop"])
    rows, info = result["rows"], result["info"]
    for sigma in args.final_noise:
        errors = held_out_eval(env, args.noise_pairs, sigma, args.noise_reading,
                               args.noise_window)(state.agent.policy)
        add_held_out(rows, f"noise_{sigma:g}", errors, cfg.env.threshold)
    if args.final_noise:
        info["noise_protocol"] = {"reading": args.noise_reading, "window": args.noise_window,
                                  "pairs": args.noise_pairs, "noise_key": 2}
    if track is not None and held_out is not None:
        best = jax.device_get(result["best"])
        errors = held_out(best["policy"])
        add_held_out(rows, "selected", errors[0] if detail else errors, cfg.env.threshold)
        for r, chunk_no, ok, err in zip(rows, best["chunk"], best["select_success_rate"],
                                        best["select_error_mm"], strict=True):
            r["selected"].update(chunk=int(chunk_no), select_success_rate=float(ok),
                                 select_error_mm=float(err))
            r["validation"] = [
                {"chunk": c, "select_success_rate": float(m["eval_success_rate"][r["agent"]]),
                 "select_error_mm": float(m["eval_error_mm"][r["agent"]])}
                for c, m in validation]
        info["selection"] = {"pairs": cfg.select_pairs, "seed": selection.VALIDATION_SEED,
                             "every_chunks": cfg.checkpoint_every}
    if held or args.final_noise:
        write(args.out, rows, info)
        for r in rows:
            last = [r[k] for k in r if k.startswith("held_out_chunk")]
            sel = (f"; selected chunk {r['selected']['chunk']}: {r['selected']['mean_mm']:.2f} "
                   f"mm, {r['selected']['success_rate']:.3f}" if "selected" in r else "")
            print(f"agent {r['agent']} {r['variant']} s{r['seed']}: held-out mean mm per chunk "
                  f"{[round(h['mean_mm'], 2) for h in last]}, success "
                  f"{[round(h['success_rate'], 3) for h in last]}; noise "
                  f"{[(k, round(r[k]['mean_mm'], 2)) for k in r if k.startswith('noise_')]}"
                  f"{sel}")
    print()
    print(markdown(rows, info))
    print(f"\nwrote {args.out}.json and {args.out}.csv")
    if args.save_policies:
        dirs = save_policies(args.save_policies, state, cfg, variants, seeds, n_seeds, done)
        print(f"wrote {len(dirs)} policies: {dirs[0]} … {dirs[-1]}")
    return rows, info


if __name__ == "__main__":
    cli(main)
