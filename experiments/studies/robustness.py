"""The paper's noise-robustness protocol (Fig. 11) for one or more policies, every reading.

Each RUN is a run directory of ``python -m bgcb_jax.train`` (its newest checkpoint that
restores), a policy file (``policy_file.export_policy``), a policy directory of ``python -m
experiments.studies.sweep --save-policies DIR``
(``DIR/agentNNN``) or a step folder ``RUN/checkpoints/STEP``. Every policy is scored on the
eval command's ``--pairs`` pairs (the fixed evaluation seed) at every level x of ``--sigmas``,
under every reading of the paper's N(0, x) in ``--readings`` and every burst placement in
``--windows`` (``docs/design.md`` §11): one burst of command noise a pair, added to the
deterministic policy's action before the clip to [−1, 1]. For one noise seed the pairs, the
bursts and the unit noise are the same at every x (x only scales it); x = 0 is the eval
command's noise-free evaluation, bit for bit. Each ``--noise-seeds`` value is one draw of
bursts and noise (2 is the eval command's ``--noise``).

The JSON holds, per policy, reading, window and noise seed, each x's summary (mean ± std,
median, success rate) and each pair's burst (start, length in ms), and over all policies of a
protocol the mean ± std of the policies' mean errors. ``--plot`` draws Fig. 11: the first
``--plot-pairs`` wrist paths of the first policy under the first reading, window and noise
seed, one panel per x, the part of each path under the burst in red. Two programs are
compiled per task and number of pairs: the noise-free one and one for every level, reading
and window.

    python -m experiments.studies.robustness \\
        experiments/results/policies/cpu_onestep_seed0_2026-12-14.msgpack \\
        experiments/results/policies/gpu_tta_seed1_2026-12-15.msgpack \\
        --pairs 20 --out robustness.json --plot docs/robustness_trajectories.png
"""

from __future__ import annotations

import json
import re
import time
from dataclasses import dataclass
from pathlib import Path

import jax
import numpy as np
import tyro

from bgcb_jax import config as config_lib
from bgcb_jax.config import ConfigError
from bgcb_jax.training.evaluation import (
    BURST_WINDOWS,
    EVAL_SEED,
    NOISE_READINGS,
    BurstWindow,
    NoiseReading,
    eval_pairs,
    evaluate,
    summary,
)
from experiments.common import at_least_one, cli, hardware, parse

PAPER_SIGMAS = (0.0, 0.5, 0.75, 1.0, 1.5, 2.0)
# Fig. 11 and its text (section 4.4): mean ± std final error in mm at each level, its own pairs.
PAPER_MEAN_MM = (2.372, 2.271, 3.148, 2.368, 4.706, 5.547)
PAPER_STD_MM = (0.123, 0.014, 0.818, 0.144, 2.295, 2.347)

@dataclass(frozen=True)
class RobustnessArgs:
    """Options of ``python -m experiments.studies.robustness``."""

    runs: tyro.conf.Positional[tuple[str, ...]]
    """Run directories, ``--save-policies`` agent directories or checkpoint step folders."""
    sigmas: tuple[float, ...] = PAPER_SIGMAS
    """Noise levels x (the paper's N(0, x)); 0 is the noise-free evaluation."""
    readings: tuple[NoiseReading, ...] = ("std", "variance")
    """How x is read: std N(0, x²), variance N(0, x), uniform U(−x, x)."""
    windows: tuple[BurstWindow, ...] = ("random",)
    """Where the burst lies: random (10–100 ms at a random time) or fixed (10 to 100 ms)."""
    pairs: int = 20
    """Evaluation pairs (those of ``python -m bgcb_jax.eval --pairs N``)."""
    noise_seeds: tuple[int, ...] = (2,)
    """One draw of bursts and noise each (2: the eval command's)."""
    out: str = "robustness.json"
    """Where the JSON goes."""
    plot: str | None = None
    """Draw the Fig. 11 trajectories here (png, pdf, svg)."""
    plot_pairs: int = 5
    """How many pairs the trajectory plot draws."""


def check(args: RobustnessArgs) -> None:
    """Refuse bad options before anything loads or compiles."""
    at_least_one("runs", args.runs)
    for name in ("sigmas", "readings", "windows", "noise_seeds"):
        at_least_one(name, getattr(args, name))
    if any(not x >= 0 for x in args.sigmas):
        raise ConfigError(f"sigmas: got {list(args.sigmas)}; allowed: levels ≥ 0")
    if args.pairs < 1:
        raise ConfigError(f"pairs: got {args.pairs}; allowed: ≥ 1")
    if not 1 <= args.plot_pairs <= args.pairs:
        raise ConfigError(f"plot_pairs: got {args.plot_pairs}; allowed: 1 … --pairs "
                          f"({args.pairs})")
    for r in args.runs:
        if not Path(r).exists():
            raise ConfigError(f"runs: {r!r} does not exist")


_PROGRAMS: dict = {}


def program(env):
    """``run(params, starts, targets, x, key, reading, window) -> EvalResult`` (wrist paths
    and states recorded), jitted with x and the reading's and window's indices in
    ``NOISE_READINGS`` and ``BURST_WINDOWS`` traced: one compile serves every level, reading
    and window of a task and a number of pairs."""
    if ("noise", env.cfg) not in _PROGRAMS:
        _PROGRAMS["noise", env.cfg] = jax.jit(lambda p, s, t, x, key, reading, window: evaluate(
            env, p, s, t, record_path=True, noise_sigma=x, noise_key=key, record_states=True,
            noise_reading=reading, noise_window=window))
    return _PROGRAMS["noise", env.cfg]


def clean_program(env):
    """``run(params, starts, targets) -> EvalResult``: the noise-free evaluation (as the eval
    command's pairs protocols), which level 0 uses. The noisy program at a traced x = 0
    differs from it in the last float bits (a separately compiled program), so level 0 runs
    this one."""
    if ("clean", env.cfg) not in _PROGRAMS:
        _PROGRAMS["clean", env.cfg] = jax.jit(lambda p, s, t: evaluate(
            env, p, s, t, record_path=True, record_states=True))
    return _PROGRAMS["clean", env.cfg]


def bursts(noise_on: np.ndarray) -> list[list[int]]:
    """[start, length] in steps (ms) of each pair's burst from its (T, P) flags."""
    on = np.asarray(noise_on).T
    return [[int(np.argmax(row)), int(row.sum())] if row.any() else [0, 0] for row in on]


def sweep_levels(env, params, starts, targets, sigmas, key, reading: str = "std",
                 window: str = "random"):
    """Every level x on the same pairs and key under one reading and window: ({x: summary
    with the pairs' bursts}, {x: EvalResult}); x = 0 is the noise-free evaluation."""
    run, clean = program(env), clean_program(env)
    r, w = np.int32(NOISE_READINGS.index(reading)), np.int32(BURST_WINDOWS.index(window))
    out, raw = {}, {}
    for x in sigmas:
        res = jax.device_get(clean(params, starts, targets) if x == 0 else
                             run(params, starts, targets, np.float32(x), key, r, w))
        out[f"{x:g}"] = {**summary(res.final_error, env.cfg.threshold),
                         "bursts": bursts(res.noise_on)}
        raw[f"{x:g}"] = res
    return out, raw


def load(run: str):
    """(params, meta, env) of a policy as the eval command restores it."""
    from bgcb_jax.env import make_env
    from bgcb_jax.eval import abstract_policy
    from bgcb_jax.training import policy_file

    params, meta, skipped = policy_file.load_policy(run, abstract_policy)
    for e in skipped:
        print(f"warning: {run}: {e}; using step {meta['step']}")
    return params, meta, make_env(config_lib.from_dict(meta["config"]).env)


def across(policies: list[dict], sigmas) -> list[dict]:
    """Per protocol (reading, window, noise seed) and level: mean ± std over the policies of
    their mean errors, and the policies' count."""
    rows = []
    protocols = dict.fromkeys((p["reading"], p["window"], p["noise_seed"])
                              for pol in policies for p in pol["protocols"])
    for reading, window, seed in protocols:
        for x in sigmas:
            means = [p["levels"][f"{x:g}"]["mean_mm"] for pol in policies
                     for p in pol["protocols"]
                     if (p["reading"], p["window"], p["noise_seed"]) == (reading, window, seed)]
            rows.append({"reading": reading, "window": window, "noise_seed": seed,
                         "sigma": x, "policies": len(means),
                         "mean_mm": float(np.mean(means)), "std_mm": float(np.std(means))})
    return rows


def dumps(result: dict) -> str:
    """Indented JSON with each ``bursts`` list on one line."""
    flat: list[str] = []

    def mark(v):
        if isinstance(v, list):
            return [mark(x) for x in v]
        if not isinstance(v, dict):
            return v
        out = {}
        for k, x in v.items():
            if k == "bursts":
                flat.append(json.dumps(x))
                out[k] = f"@{len(flat) - 1}@"
            else:
                out[k] = mark(x)
        return out

    text = json.dumps(mark(result), indent=2)
    return re.sub(r'"@(\d+)@"', lambda m: flat[int(m.group(1))], text)


def plot_trajectories(raw: dict, starts, targets, env, out: str, k: int, title: str) -> None:
    """Fig. 11: one panel per level, the first ``k`` wrist paths, the burst part in red."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(raw)
    cols = min(3, n)
    rows = -(-n // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.6 * cols, 3.6 * rows), squeeze=False)
    c, r = env.cfg.center, env.cfg.radius
    cmap = plt.get_cmap("tab10")
    for ax, (x, res) in zip(axes.flat, raw.items(), strict=False):
        ax.add_patch(plt.Circle(c, r, fill=False, ls="--", color="0.6"))
        for i in range(k):
            w = np.asarray(res.wrist_path[:, i])
            on = np.asarray(res.noise_on[:, i])
            col = cmap(i % 10)
            ax.plot(w[:, 0], w[:, 1], color=col, lw=1.1)
            if on.any():  # the wrist positions reached while the burst is on
                idx = np.flatnonzero(on)
                seg = w[idx[0]:idx[-1] + 2]
                ax.plot(seg[:, 0], seg[:, 1], color="red", lw=2.2, alpha=0.8)
            ax.plot(*np.asarray(starts[i]), "o", color=col, ms=4)
            ax.plot(*np.asarray(targets[i]), "*", color=col, ms=9)
        e = np.asarray(res.final_error[:k]) * 1e3
        ax.set_title(f"x = {x}: {e.mean():.2f} ± {e.std():.2f} mm", fontsize=9)
        ax.set_aspect("equal")
        ax.set_xlim(c[0] - 1.25 * r, c[0] + 1.25 * r)
        ax.set_ylim(c[1] - 1.25 * r, c[1] + 1.25 * r)
        ax.tick_params(labelsize=7)
    for ax in list(axes.flat)[n:]:
        ax.axis("off")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> dict:
    args = parse(RobustnessArgs, argv, "python -m experiments.studies.robustness", __doc__)
    check(args)
    t0 = time.perf_counter()
    result = {"hardware": hardware(), "pairs": args.pairs, "eval_seed": EVAL_SEED,
              "sigmas": list(args.sigmas),
              "paper": {"sigmas": list(PAPER_SIGMAS), "mean_mm": list(PAPER_MEAN_MM),
                        "std_mm": list(PAPER_STD_MM)},
              "policies": []}
    plotted = None
    for run in args.runs:
        params, meta, env = load(run)
        starts, targets = eval_pairs(env, args.pairs)
        pol = {"run": str(run), "step": meta["step"], "env_steps": meta["env_steps"],
               "preset": meta["config"].get("preset"), "protocols": []}
        for reading in args.readings:
            for window in args.windows:
                for seed in args.noise_seeds:
                    levels, raw = sweep_levels(env, params, starts, targets, args.sigmas,
                                               jax.random.PRNGKey(seed), reading, window)
                    pol["protocols"].append({"reading": reading, "window": window,
                                             "noise_seed": seed, "levels": levels})
                    if plotted is None:
                        plotted = (raw, starts, targets, env, run, reading, window, seed)
                    print(f"{run} ({reading}, {window}, noise seed {seed}): " + ", ".join(
                        f"x={x} {v['mean_mm']:.2f} ± {v['std_mm']:.2f} mm"
                        for x, v in levels.items()), flush=True)
        result["policies"].append(pol)
    result["across_policies"] = across(result["policies"], args.sigmas)
    result["wall_s"] = round(time.perf_counter() - t0, 1)
    Path(args.out).write_text(dumps(result))
    print(f"wrote {args.out}")
    if args.plot:
        raw, starts, targets, env, run, reading, window, seed = plotted
        plot_trajectories(raw, starts, targets, env, args.plot, args.plot_pairs,
                          f"{Path(run).name}: wrist paths under one burst of command noise "
                          f"({reading} reading, {window} window); red: during the burst")
        print(f"wrote {args.plot}")
    return result


if __name__ == "__main__":
    cli(main)
