"""Wall-clock until the mean final error on 100 held-out pairs falls below 10, 5 and 3 mm.

The clock starts before the first compile (compile time included). After every chunk the
deterministic policy is evaluated on ``--pairs`` pairs drawn from a seed disjoint from the
training and logging pairs. Prints a table with the hardware named and writes JSON.

    python experiments/time_to_accuracy.py --preset gpu --budget-s 600
    python experiments/time_to_accuracy.py --preset cpu --budget-s 1800 --out tta_cpu.json
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time

import jax
import numpy as np
import tyro

from bgcb_jax import config as config_lib
from bgcb_jax.env import make_env
from bgcb_jax.evaluation import eval_pairs, evaluate
from bgcb_jax.learner import init_state, make_chunk

HELD_OUT_SEED = 777  # neither the training seed nor evaluation.EVAL_SEED
THRESHOLDS_MM = (10.0, 5.0, 3.0)


def hardware() -> str:
    d = jax.devices()[0]
    return f"{d.device_kind} ({d.platform}), host {platform.processor() or platform.machine()}"


def run(cfg: config_lib.TrainConfig, budget_s: float, pairs: int) -> dict:
    t0 = time.perf_counter()
    env = make_env(cfg.env)
    starts, targets = eval_pairs(env, pairs, seed=HELD_OUT_SEED)
    chunk = jax.jit(make_chunk(cfg, env, with_eval=False), donate_argnums=0)
    score = jax.jit(lambda p: evaluate(env, p, starts, targets).final_error)
    state = jax.jit(lambda k: init_state(cfg, env, k))(jax.random.PRNGKey(cfg.seed))
    reached: dict[str, float | None] = {f"{t:g}mm": None for t in THRESHOLDS_MM}
    curve = []
    while time.perf_counter() - t0 < budget_s:
        state, _ = chunk(state)
        err_mm = float(np.mean(np.asarray(score(state.agent.actor_params)))) * 1e3
        elapsed = time.perf_counter() - t0
        steps = int(state.iteration) * cfg.num_envs
        curve.append({"elapsed_s": round(elapsed, 2), "env_steps": steps, "error_mm": err_mm})
        print(f"{elapsed:8.1f} s  {steps:>13,} env steps  {err_mm:8.2f} mm", flush=True)
        for t in THRESHOLDS_MM:
            if reached[f"{t:g}mm"] is None and err_mm < t:
                reached[f"{t:g}mm"] = elapsed
        if reached[f"{THRESHOLDS_MM[-1]:g}mm"] is not None:
            break
    return {"preset": cfg.preset, "hardware": hardware(), "budget_s": budget_s,
            "pairs": pairs, "reached_s": reached, "curve": curve,
            "best_mm": min(c["error_mm"] for c in curve) if curve else None}


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    pre = argparse.ArgumentParser(add_help=False)
    pre.add_argument("--preset", default="cpu")
    pre.add_argument("--budget-s", type=float, default=600.0)
    pre.add_argument("--pairs", type=int, default=100)
    pre.add_argument("--out", default=None)
    known, rest = pre.parse_known_args(argv)
    cfg = tyro.cli(config_lib.TrainConfig, default=config_lib.preset(known.preset), args=rest)
    cfg = config_lib.validate(cfg)
    res = run(cfg, known.budget_s, known.pairs)
    print("\n| preset | hardware | budget s | best mm | "
          + " | ".join(f"< {t:g} mm at s" for t in THRESHOLDS_MM) + " |")
    print("| --- | --- | ---: | ---: |" + " ---: |" * len(THRESHOLDS_MM))
    cells = " | ".join("not reached" if v is None else f"{v:.0f}"
                       for v in res["reached_s"].values())
    best = "n/a" if res["best_mm"] is None else f"{res['best_mm']:.1f}"
    print(f"| {res['preset']} | {res['hardware']} | {res['budget_s']:.0f} | {best} | {cells} |")
    if known.out:
        with open(known.out, "w") as f:
            json.dump(res, f, indent=2)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
