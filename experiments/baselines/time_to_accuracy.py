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

``--system sb3`` times Stable-Baselines3 SAC instead (:func:`experiments.common.sb3_sac`), at
the paper's settings by default (as in ``bench_train``: 2 × 256, lr 3e-4, batch 256, one update
per step, automatic α with target −9) or, with ``--sb3-preset cpu``, with the ``cpu`` preset's
departures that SB3 can take (:func:`experiments.common.sb3_settings`: observation scaling,
bonus 10, lr 1e-3, 2 × 64, 16 environments with 2 updates per batched step, 3-step returns;
not the critics' LayerNorm), on the Gymnasium version of the task and its EnvConfig, evaluated
every ``--sb3-eval-every`` steps on the same held-out pairs with MuJoCo C, all pairs stepped
together (:func:`score_sb3`); each curve point also records the evaluations' seconds so far
(``eval_s``), which are inside the clock, and the diverged episodes so far, each scored as an
infinite error (needs the ``baselines`` extra).

Both systems run through :func:`bgcb_jax.training.runner.chunk_loop`, the stop rule being the
budget or the last threshold. Every option of ``python -m bgcb_jax.train`` sets the config (the
preset as the first argument, ``--num-envs``, ``--agent.lr-actor``, ...); ``--total-env-steps``
does not bound the run, the budget does.

    python -m experiments.baselines.time_to_accuracy gpu --budget-s 600 --run-dir runs/gpu
    python -m experiments.baselines.time_to_accuracy cpu --budget-s 1800 --out tta_cpu.json
    python -m experiments.baselines.time_to_accuracy --system sb3 --budget-s 1800 --out tta_sb3.json
    python -m experiments.baselines.time_to_accuracy --system sb3 --sb3-preset cpu --budget-s 2400 \
        --sb3-eval-every 100000 --out tta_sb3_cpu_settings.json
    python -m experiments.baselines.time_to_accuracy --score-run runs/gpu --out tta_gpu.json
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import jax
import numpy as np

from bgcb_jax import config as config_lib
from bgcb_jax.config import ConfigError
from bgcb_jax.env import make_env
from bgcb_jax.training import checkpoint, rundir, runner, startup
from bgcb_jax.training.evaluation import eval_pairs, evaluate
from bgcb_jax.training.learner import init_state, make_chunk
from experiments.common import (
    HELD_OUT_SEED,
    THRESHOLDS_MM,
    Train,
    cli,
    cpu_name,
    hardware,
    parse,
    report,
    sb3_sac,
    sb3_settings,
)


@dataclass(frozen=True)
class TimeToAccuracyArgs:
    """Options of ``python -m experiments.baselines.time_to_accuracy``."""

    train: Train = field(default_factory=lambda: config_lib.preset("cpu"))
    """The config trained (``--system bgcb``; the train command's options)."""
    budget_s: float = 600.0
    """Wall-clock budget in seconds, compile included; at least one chunk runs."""
    pairs: int = 100
    """Held-out (start, target) pairs each evaluation scores."""
    out: str | None = None
    """Write the result (thresholds' times, curve, hardware) as JSON here."""
    run_dir: str | None = None
    """Save the final train state as a run directory here (a new or empty one)."""
    system: Literal["bgcb", "sb3"] = "bgcb"
    """What is timed: this trainer, or SB3 SAC."""
    sb3_preset: Literal["paper", "cpu", "gpu"] = "paper"
    """With ``--system sb3``: the preset whose settings SB3 SAC takes (``paper``: the paper's
    Tables 2–4; ``cpu``/``gpu``: that preset's departures SB3 can express, see
    :func:`experiments.common.sb3_settings`). ``--seed`` seeds SB3 too."""
    sb3_eval_every: int = 10_000
    """With ``--system sb3``: environment steps between evaluations."""
    score_run: str | None = None
    """Score the checkpoints of this finished run directory instead of training."""


def describe_hardware() -> str:
    hw = hardware()
    return f"{hw['jax_device']} ({hw['jax_platform']}), host {hw['cpu']}"


class Clock:
    """Wall-clock since construction and the first time each threshold was beaten."""

    def __init__(self, budget_s: float):
        self.t0, self.budget_s = time.perf_counter(), budget_s
        self.reached: dict[str, float | None] = {f"{t:g}mm": None for t in THRESHOLDS_MM}
        self.curve: list[dict] = []

    def elapsed(self) -> float:
        return time.perf_counter() - self.t0

    def stop(self, c, state, row, elapsed: float) -> bool:
        """The stop rule of :func:`runner.chunk_loop`: budget spent or last threshold beaten."""
        return (elapsed >= self.budget_s
                or self.reached[f"{THRESHOLDS_MM[-1]:g}mm"] is not None)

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
        return {"preset": system, "hardware": hw or describe_hardware(),
                "budget_s": self.budget_s, "pairs": pairs, "reached_s": self.reached,
                "curve": self.curve,
                "best_mm": min(c["error_mm"] for c in self.curve) if self.curve else None}


def run(cfg: config_lib.TrainConfig, budget_s: float, pairs: int,
        run_dir: str | None = None) -> dict:
    env = startup.start(cfg, jax.devices()[:1]).env  # checks, before the clock starts
    clock = Clock(budget_s)
    starts, targets = eval_pairs(env, pairs, seed=HELD_OUT_SEED)
    chunk = jax.jit(make_chunk(cfg, env, with_eval=False), donate_argnums=0)
    score = jax.jit(lambda p: evaluate(env, p, starts, targets).final_error)
    state = jax.jit(lambda k: init_state(cfg, env, k))(jax.random.PRNGKey(cfg.seed))

    def step(state):
        state, _ = chunk(state)
        return state, score(state.agent.policy)

    def row(c, state, err):
        return int(state.iteration) * cfg.env_steps_per_iter, float(np.mean(np.asarray(err))) * 1e3

    state, chunks, _ = runner.chunk_loop(
        step, state, None, to_row=row, t0=clock.t0, should_stop=clock.stop,
        on_chunk=lambda c, state, r, elapsed: clock.record(*r, elapsed=elapsed))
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
        raise ConfigError(f"score_run: {str(run_dir)!r} holds no checkpoint")
    timing = {r["chunk"]: r for r in rundir.read_jsonl(run_dir / rundir.TIMING)}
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


def score_sb3(model, envs: list, starts: np.ndarray, targets: np.ndarray
              ) -> tuple[np.ndarray, int]:
    """An SB3 model's deterministic policy from each (start, target) pair, one Gymnasium env
    per pair, all stepped together with one batched ``predict`` per step (the same episodes
    as one pair after another). Returns the final distances (m), infinite for a diverged
    episode (the env's report: a failure), and how many diverged."""
    obs = np.stack([e.reset(options={"start": s, "target": g})[0]
                    for e, s, g in zip(envs, starts, targets, strict=True)])
    final, done = [None] * len(envs), np.zeros(len(envs), bool)
    while not done.all():
        actions, _ = model.predict(obs, deterministic=True)
        for i in np.flatnonzero(~done):
            obs[i], _, term, trunc, info = envs[i].step(actions[i])
            if term or trunc:
                done[i], final[i] = True, info
    return (np.array([f["distance"] for f in final], float),
            sum(bool(f["diverged"]) for f in final))


def run_sb3(preset: str, budget_s: float, pairs: int, eval_every: int, seed: int = 0) -> dict:
    """SB3 SAC with the settings of ``preset`` on the Gymnasium task, scored like :func:`run`."""
    import gymnasium
    import torch

    from bgcb_jax.env.gym import ENV_ID

    cfg = config_lib.preset(preset)
    env = startup.start(cfg, jax.devices()[:1]).env  # checks, before the clock starts
    clock = Clock(budget_s)
    starts, targets = (np.asarray(a) for a in eval_pairs(env, pairs, seed=HELD_OUT_SEED))
    model = sb3_sac(cfg, seed=seed, threads=1)
    eval_envs = [gymnasium.make(ENV_ID, cfg=cfg.env) for _ in range(pairs)]
    spent = {"eval_s": 0.0, "diverged": 0}

    def score() -> float:
        t = time.perf_counter()
        errors, diverged = score_sb3(model, eval_envs, starts, targets)
        spent["diverged"] += diverged
        spent["eval_s"] += time.perf_counter() - t
        return float(np.mean(errors)) * 1e3

    def learn(steps: int) -> tuple[int, float]:
        model.learn(total_timesteps=eval_every, reset_num_timesteps=False, progress_bar=False)
        return model.num_timesteps, score()

    def record(c, steps, r, elapsed):
        clock.record(*r, elapsed=elapsed)
        clock.curve[-1].update(eval_s=round(spent["eval_s"], 2), diverged=spent["diverged"])

    runner.chunk_loop(learn, 0, None, to_row=lambda c, steps, err: (steps, err), t0=clock.t0,
                      on_chunk=record, should_stop=clock.stop)
    hw = f"torch {torch.__version__} on 1 CPU thread, host {cpu_name()}"
    res = clock.result(f"SB3 SAC ({preset} settings)", pairs, hw)
    return {**res, "seed": seed, "sb3_not_carried": sb3_settings(cfg)["not_carried"]}


def main(argv: list[str] | None = None) -> dict:
    args = parse(TimeToAccuracyArgs, argv, "python -m experiments.baselines.time_to_accuracy",
                 __doc__)
    taken = checkpoint.all_steps(args.run_dir) if args.run_dir is not None else []
    if taken:
        # Checked before training: the final save would otherwise fail after the whole budget.
        raise ConfigError(f"run_dir: {args.run_dir!r} already holds checkpoints {taken}; "
                          "allowed: a new or empty directory")
    if args.score_run:
        res = score_run(args.score_run, args.pairs)
    elif args.system == "sb3":
        res = run_sb3(args.sb3_preset, args.budget_s, args.pairs, args.sb3_eval_every,
                      seed=args.train.seed)
    else:
        res = run(args.train, args.budget_s, args.pairs, args.run_dir)
    print("\n| preset | hardware | budget s | best mm | "
          + " | ".join(f"< {t:g} mm at s" for t in THRESHOLDS_MM) + " |")
    print("| --- | --- | ---: | ---: |" + " ---: |" * len(THRESHOLDS_MM))
    cells = " | ".join("not reached" if v is None else f"{v:.0f}"
                       for v in res["reached_s"].values())
    best = "n/a" if res["best_mm"] is None else f"{res['best_mm']:.1f}"
    print(f"| {res['preset']} | {res['hardware']} | {res['budget_s']:.0f} | {best} | {cells} |")
    return report(res, args.out)


if __name__ == "__main__":
    cli(main)
