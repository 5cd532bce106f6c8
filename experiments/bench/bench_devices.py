"""Scaling over devices: one config trained on 1 device and on several, in one process.

For each device count k in ``--devices`` (default: 1 and every visible device) the trainer
(``runner.run``, the code path of ``python -m bgcb_jax.train``) runs on a mesh of the first k
devices with the same config, seed and global batch, ``--chunks`` chunks, each into its own
run directory. Throughput is read from the run's ``timing.jsonl`` over the chunks after the
first (the first holds the compile): env steps/s, updates/s and the scaling efficiency
``rate_k / (k · rate_1)``. The learning curves (``eval_error_mm`` of every chunk, the same
evaluation pairs) are compared at equal env steps, against the seed-to-seed spread of a second
1-device run with seed + 1 (``--no-spread`` skips it). A run that diverges (the trainer's
``faults.Diverged``: a chunk with every update dropped, logged but not saved) is kept with the
chunks it logged, the diverged one included, and named in the table (its throughput empty
where it diverged in chunk 1); the others still run.

Every option of ``python -m bgcb_jax.train`` sets the config (the preset as the first argument,
``--num-envs``, ``--iters-per-chunk``, ``--seed``, ...) but its budget: ``--chunks`` sets
``total_env_steps`` and ``checkpoint_every``.

    python -m experiments.bench.bench_devices gpu --chunks 30 --out bench_devices
    XLA_FLAGS=--xla_force_host_platform_device_count=2 JAX_PLATFORMS=cpu \\
        python -m experiments.bench.bench_devices cpu --num-envs 16 --chunks 3 \\
        --iters-per-chunk 100 --learning-starts 64
"""

from __future__ import annotations

import dataclasses
import json
import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import jax

from bgcb_jax import config as config_lib
from bgcb_jax.config import ConfigError
from bgcb_jax.training import faults, rundir, runner
from experiments.common import Train, cell, cli, hardware, parse


@dataclass(frozen=True)
class BenchDevicesArgs:
    """Options of ``python -m experiments.bench.bench_devices``."""

    train: Train = field(default_factory=lambda: config_lib.preset("gpu"))
    """The config every run trains (the train command's options; the budget is --chunks)."""
    devices: tuple[int, ...] | None = None
    """Device counts to compare (default: 1 and all)."""
    chunks: int = 20
    """Chunks per run."""
    spread: bool = True
    """Also run 1 device with seed + 1, for the seed-to-seed spread (``--no-spread`` skips)."""
    work_dir: str | None = None
    """Run directories (default: a temporary directory, removed at the end)."""
    out: str | None = None
    """Write OUT.json and OUT.txt."""


def read_run(run_dir: Path) -> dict:
    """Curve and throughput of a finished run directory (chunks after the first; None where
    it logged one chunk only, a run that diverged in its first)."""
    metrics = rundir.read_jsonl(run_dir / rundir.METRICS)
    timing = rundir.read_jsonl(run_dir / rundir.TIMING)
    timed = len(timing) >= 2
    dt = timing[-1]["elapsed_s"] - timing[0]["elapsed_s"] if timed else None
    steps = timing[-1]["env_steps"] - timing[0]["env_steps"]
    updates = metrics[-1]["updates"] - metrics[0]["updates"]
    return {
        "env_steps": [m["env_steps"] for m in metrics],
        "eval_error_mm": [m.get("eval_error_mm") for m in metrics],
        "first_chunk_s": timing[0]["elapsed_s"],
        "timed_s": dt,
        "env_steps_per_s": steps / dt if timed else None,
        "updates_per_s": updates / dt if timed else None,
        "updates": metrics[-1]["updates"],
    }


def _cell(value, fmt: str) -> str:
    return cell(value, fmt, "n/a")


def curve_gap(a: list, b: list) -> float:
    """Largest |a − b| over the chunks both logged (mm): as far as the shorter curve, a run
    that diverged."""
    pairs = [(x, y) for x, y in zip(a, b, strict=False) if x is not None and y is not None]
    return max(abs(x - y) for x, y in pairs) if pairs else float("nan")


def main(argv: list[str] | None = None) -> dict:
    a = parse(BenchDevicesArgs, argv, "python -m experiments.bench.bench_devices", __doc__)
    cfg = a.train
    cfg = dataclasses.replace(cfg, total_env_steps=a.chunks * cfg.iters_per_chunk
                              * cfg.env_steps_per_iter,
                              checkpoint_every=a.chunks)
    config_lib.validate(cfg)
    if a.chunks < 2:
        raise ConfigError(f"chunks: got {a.chunks}; allowed: 2 or more (throughput is read "
                          "over the chunks after the first, which holds the compile)")
    n_all = jax.device_count()
    counts = a.devices or sorted({1, n_all})
    bad = [k for k in counts if not 1 <= k <= n_all]
    if bad:
        raise ConfigError(f"devices: got {bad}; allowed: 1..{n_all} (the visible devices)")

    work = Path(a.work_dir or tempfile.mkdtemp(prefix="bench_devices_"))
    runs = [(k, cfg.seed) for k in counts] + ([(1, cfg.seed + 1)] if a.spread else [])
    res = []
    for k, seed in runs:
        d = work / f"dev{k}_seed{seed}"
        shutil.rmtree(d, ignore_errors=True)
        diverged = None
        try:
            runner.run(dataclasses.replace(cfg, seed=seed), d, devices=jax.devices()[:k],
                       progress=False, tensorboard=False)
        except faults.Diverged as e:
            diverged = e.chunk
            print(f"{k} device(s), seed {seed}: {e}", flush=True)
        res.append({"devices": k, "seed": seed, "diverged_chunk": diverged, **read_run(d)})
        print(f"{k} device(s), seed {seed}: {_cell(res[-1]['updates_per_s'], ',.0f')} "
              "updates/s", flush=True)

    base = res[0]
    for r in res:
        rates = (r["updates_per_s"], base["updates_per_s"])
        r["speedup"] = rates[0] / rates[1] if None not in rates else None
        r["efficiency"] = None if r["speedup"] is None else r["speedup"] / r["devices"]
        r["curve_gap_mm_vs_1dev"] = curve_gap(r["eval_error_mm"], base["eval_error_mm"])
    hw = hardware()
    lines = [f"hardware: {n_all} × {hw['jax_device']} ({hw['jax_platform']}), host {hw['cpu']}, "
             f"{hw['cores']} cores; JAX {hw['jax']}; preset {cfg.preset}: N = {cfg.num_envs}, "
             f"n_g = {cfg.updates_per_iter}, batch {cfg.agent.batch_size} (global), "
             f"{a.chunks} chunks of {cfg.iters_per_chunk} iterations",
             "",
             "| devices | seed | first chunk s (compile) | env steps/s | updates/s | speed-up | "
             "efficiency | max curve gap vs 1 device, seed 0 (mm) | final eval mm |",
             "| ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for r in res:
        final = _cell(r["eval_error_mm"][-1], ".1f") + (
            f" (diverged in chunk {r['diverged_chunk']})" if r["diverged_chunk"] else "")
        lines.append(f"| {r['devices']} | {r['seed']} | {r['first_chunk_s']:.1f} | "
                     f"{_cell(r['env_steps_per_s'], ',.0f')} | "
                     f"{_cell(r['updates_per_s'], ',.0f')} | {_cell(r['speedup'], '.2f')} | "
                     f"{_cell(r['efficiency'], '.0%')} | "
                     f"{r['curve_gap_mm_vs_1dev']:.2f} | "
                     f"{final} |")
    text = "\n".join(lines)
    print(text)
    out = {"hardware": hw, "config": config_lib.to_dict(cfg), "runs": res,
           "spread_gap_mm": res[-1]["curve_gap_mm_vs_1dev"] if a.spread else None}
    if a.out:
        Path(a.out).with_suffix(".json").write_text(json.dumps(out, indent=1))
        Path(a.out).with_suffix(".txt").write_text(text + "\n")
    if a.work_dir is None:
        shutil.rmtree(work, ignore_errors=True)
    return out


if __name__ == "__main__":
    cli(main)
