"""Wall-clock until the mean final error on 100 held-out pairs falls below 10, 5 and 3 mm.

The clock starts before the first compile (compile time included). After every chunk the
deterministic policy is evaluated on ``--pairs`` pairs drawn from a seed disjoint from the
training and logging pairs (evaluation time is inside the clock). Prints a table with the
hardware named and writes JSON. ``--run-dir`` also saves the final train state as a run
directory that ``python -m bgcb_jax.eval RUN_DIR`` reads.

``--score-run RUN_DIR`` scores a run the trainer already made (``python -m bgcb_jax.train``,
on any machine): every checkpoint's policy on the same held-out pairs, at the wall-clock its
``timing.jsonl`` gives for that chunk (from the start of the chunk loop, the first compile
included). A threshold's time is then that of the first checkpoint below it, an upper bound
on the crossing (checkpoints are kept every ``checkpoint_every`` chunks, the last 3 only).

``--system sb3`` times Stable-Baselines3 SAC at the paper's settings instead (as in
``bench_train.py``: 2 × 256, lr 3e-4, batch 256, one update per step, automatic α with target
−9) on the Gymnasium version of the task, evaluated every ``--sb3-eval-every`` steps on the
same held-out pairs with MuJoCo C (needs the ``baselines`` extra).

    python experiments/time_to_accuracy.py --preset gpu --budget-s 600 --run-dir runs/gpu
    python experiments/time_to_accuracy.py --preset cpu --budget-s 1800 --out tta_cpu.json
    python experiments/time_to_accuracy.py --system sb3 --budget-s 1800 --out tta_sb3.json
    python experiments/time_to_accuracy.py --score-run runs/gpu --out tta_gpu.json
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path

import jax
import numpy as np
import tyro

from bgcb_jax import config as config_lib
from bgcb_jax.env import make_env
from bgcb_jax.training import checkpoint, runner
from bgcb_jax.training.evaluation import eval_pairs, evaluate
from bgcb_jax.training.learner import init_state, make_chunk

HELD_OUT_SEED = 777  # neither the training seed nor evaluation.EVAL_SEED
THRESHOLDS_MM = (10.0, 5.0, 3.0)


def hardware() -> str:
    d = jax.devices()[0]
    return f"{d.device_kind} ({d.platform}), host {platform.processor() or platform.machine()}"


class Clock:
    """Wall-clock since construction and the first time each threshold was beaten."""

    def __init__(self, budget_s: float):
        self.t0, self.budget_s = time.perf_counter(), budget_s
        self.reached: dict[str, float | None] = {f"{t:g}mm": None for t in THRESHOLDS_MM}
        self.curve: list[dict] = []

    def elapsed(self) -> float:
        return time.perf_counter() - self.t0

    def running(self) -> bool:
        return (self.elapsed() < self.budget_s
                and self.reached[f"{THRESHOLDS_MM[-1]:g}mm"] is None)

    def record(self, env_steps: int, err_mm: float, elapsed: float | None = None) -> None:
        """One evaluation; ``elapsed`` defaults to now on this clock."""
        elapsed = self.elapsed() if elapsed is None else elapsed
        self.curve.append({"elapsed_s": round(elapsed, 2), "env_steps": env_steps,
                           "error_mm": err_mm})
        print(f"{elapsed:8.1f} s  {env_steps:>13,} env steps  {err_mm:8.2f} mm", flush=True)
        for t in THRESHOLDS_MM:
            if self.reached[f"{t:g}mm"] is None and err_mm < t:
                self.reached[f"{t:g}mm"] = elapsed

    def result(self, system: str, pairs: int, hw: str | None = None) -> dict:
        return {"preset": system, "hardware": hw or hardware(), "budget_s": self.budget_s,
                "pairs": pairs, "reached_s": self.reached, "curve": self.curve,
                "best_mm": min(c["error_mm"] for c in self.curve) if self.curve else None}


def run(cfg: config_lib.TrainConfig, budget_s: float, pairs: int,
        run_dir: str | None = None) -> dict:
    clock = Clock(budget_s)
    env = make_env(cfg.env)
    starts, targets = eval_pairs(env, pairs, seed=HELD_OUT_SEED)
    chunk = jax.jit(make_chunk(cfg, env, with_eval=False), donate_argnums=0)
    score = jax.jit(lambda p: evaluate(env, p, starts, targets).final_error)
    state = jax.jit(lambda k: init_state(cfg, env, k))(jax.random.PRNGKey(cfg.seed))
    chunks = 0
    while chunks == 0 or clock.running():  # at least one chunk, whatever the budget
        state, _ = chunk(state)
        chunks += 1
        err_mm = float(np.mean(np.asarray(score(state.agent.policy)))) * 1e3
        clock.record(int(state.iteration) * cfg.num_envs, err_mm)
    if run_dir is not None:
        Path(run_dir).mkdir(parents=True, exist_ok=True)
        config_lib.save(cfg, Path(run_dir) / "config.json")
        mngr = checkpoint.manager(run_dir)
        checkpoint.save(mngr, chunks, state, cfg, {"elapsed_s": clock.elapsed()})
        mngr.close()
    return clock.result(cfg.preset, pairs)


def score_run(run_dir: str, pairs: int) -> dict:
    """Every checkpoint of a finished run directory on the held-out pairs (module docstring)."""
    run_dir = Path(run_dir)
    steps = checkpoint.all_steps(run_dir)
    if not steps:
        raise SystemExit(f"--score-run: {str(run_dir)!r} holds no checkpoint")
    timing = {r["chunk"]: r for r in runner.read_jsonl(run_dir / runner.TIMING)}
    cfg = config_lib.load(run_dir / "config.json")
    env = make_env(cfg.env)
    starts, targets = eval_pairs(env, pairs, seed=HELD_OUT_SEED)
    score = jax.jit(lambda p: evaluate(env, p, starts, targets).final_error)
    clock = Clock(budget_s=float("inf"))
    for step in steps:
        params, _ = checkpoint.restore_policy(run_dir / checkpoint.CKPT_DIR / str(step))
        err_mm = float(np.mean(np.asarray(score(params)))) * 1e3
        clock.record(timing[step]["env_steps"], err_mm, elapsed=timing[step]["elapsed_s"])
    clock.budget_s = timing[max(timing)]["elapsed_s"]
    return clock.result(f"{cfg.preset} (run {run_dir.name}, checkpoints {steps})", pairs,
                        hw="as the run's (see its log)")


def run_sb3(budget_s: float, pairs: int, eval_every: int, seed: int = 0) -> dict:
    """SB3 SAC (paper settings) on the Gymnasium task, scored like :func:`run`."""
    import gymnasium
    import torch
    from stable_baselines3 import SAC

    import bgcb_jax.env.gym  # noqa: F401  (registers bgcb_jax/ArmReach-v0)

    clock = Clock(budget_s)
    torch.set_num_threads(1)
    env = make_env(config_lib.EnvConfig())
    starts, targets = (np.asarray(a) for a in eval_pairs(env, pairs, seed=HELD_OUT_SEED))
    train_env = gymnasium.make("bgcb_jax/ArmReach-v0")
    eval_env = gymnasium.make("bgcb_jax/ArmReach-v0")
    model = SAC("MlpPolicy", train_env, learning_rate=3e-4, buffer_size=1_000_000,
                learning_starts=10_000, batch_size=256, tau=0.005, gamma=0.99, train_freq=1,
                gradient_steps=1, ent_coef="auto", target_entropy=-9.0,
                policy_kwargs={"net_arch": [256, 256]}, device="cpu", seed=seed, verbose=0)

    def score() -> float:
        errs = []
        for start, target in zip(starts, targets, strict=True):
            obs, _ = eval_env.reset(options={"start": start, "target": target})
            done = False
            while not done:
                action, _ = model.predict(obs, deterministic=True)
                obs, _, term, trunc, info = eval_env.step(action)
                done = term or trunc
            errs.append(info["distance"])
        return float(np.mean(errs)) * 1e3

    steps = 0
    while steps == 0 or clock.running():
        model.learn(total_timesteps=eval_every, reset_num_timesteps=False, progress_bar=False)
        steps += eval_every
        clock.record(steps, score())
    hw = f"torch {torch.__version__} on 1 CPU thread, host {platform.processor() or 'cpu'}"
    return clock.result("SB3 SAC (paper settings)", pairs, hw)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    pre = argparse.ArgumentParser(add_help=False)
    pre.add_argument("--preset", default="cpu")
    pre.add_argument("--budget-s", type=float, default=600.0)
    pre.add_argument("--pairs", type=int, default=100)
    pre.add_argument("--out", default=None)
    pre.add_argument("--run-dir", default=None)
    pre.add_argument("--system", default="bgcb", choices=("bgcb", "sb3"))
    pre.add_argument("--sb3-eval-every", type=int, default=10_000)
    pre.add_argument("--score-run", default=None)
    known, rest = pre.parse_known_args(argv)
    taken = checkpoint.all_steps(known.run_dir) if known.run_dir is not None else []
    if taken:
        # Checked before training: the final save would otherwise fail after the whole budget.
        print(f"--run-dir: {known.run_dir!r} already holds checkpoints {taken}; allowed: a new "
              "or empty directory", file=sys.stderr)
        return 2
    if known.score_run:
        res = score_run(known.score_run, known.pairs)
    elif known.system == "sb3":
        res = run_sb3(known.budget_s, known.pairs, known.sb3_eval_every)
    else:
        cfg = tyro.cli(config_lib.TrainConfig, default=config_lib.preset(known.preset),
                       args=rest)
        cfg = config_lib.validate(cfg)
        res = run(cfg, known.budget_s, known.pairs, known.run_dir)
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
