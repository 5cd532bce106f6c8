"""Wall-clock until the mean final error on 100 held-out pairs falls below 10, 5 and 3 mm,
and until 99 % of the eval command's 1000 pairs end within the task's threshold.

The clock starts before the first compile (compile time included), after the start-up checks;
the result's ``startup_s`` is the seconds from the process's start to the clock's (imports and
start-up, left out of every time; ``rundir.process_age_s``). After every chunk the
deterministic policy is evaluated on ``--pairs`` pairs drawn from a seed disjoint from the
training and logging pairs (evaluation time is inside the clock). Prints a table with the
hardware named and writes JSON. ``--run-dir`` also saves the final train state as a run
directory that ``python -m bgcb_jax.eval RUN_DIR`` reads.

**Time to 99 %.** The same evaluation also scores the policy on the ``--success-pairs`` pairs
(default 1000) of the eval command's protocol (``evaluation.eval_pairs(env, N)``, the fixed
evaluation seed: the pairs of ``python -m bgcb_jax.eval --pairs N`` and of ``sweep.py``'s
held-out evaluations, so the share is the one evals.csv reports), in one program with the
held-out pairs, and records the first evaluation at which at least 99 % of them end within
the task's threshold (``cfg.env.threshold``; an error equal to it counts, as in the eval
command's share): ``reached_s["99pct"]`` beside the thresholds' times, and each curve point's
``success_rate``. Its evaluation is inside the clock like the held-out pairs', so every
threshold's time includes it; each curve point records the evaluations' seconds so far
(``eval_s``, their compile included). ``--success-pairs 0`` leaves it out (the evaluations are
then the held-out pairs' alone, as in the rows timed before it was recorded). A run stopped by
it saves the first policy that passed on those pairs: the eval command's score of that policy
on the same pairs is then chosen by the stop, not an independent measurement.

``--score-run RUN_DIR`` scores a run the trainer already made (``python -m bgcb_jax.train``,
on any machine): every checkpoint's policy on the same pairs, at the wall-clock its
``timing.jsonl`` gives for that chunk: from the process's start (``process_s``: imports,
start-up and the first compile included) where every scored chunk has it, else from the start
of the chunk loop (``elapsed_s``, the first compile included); the result's ``clock`` says
which. A threshold's time (99 % on ``--success-pairs`` of them included) is then that of
the first checkpoint that reaches it, an upper bound on the crossing (checkpoints are kept every
``checkpoint_every`` chunks, the last 3 only), with the threshold of the run's own config.

``--system sb3`` times Stable-Baselines3 SAC instead (:func:`experiments.common.sb3_sac`), at
the paper's settings by default (as in ``bench_train``: 2 × 256, lr 3e-4, batch 256, one update
per step, automatic α with target −9) or, with ``--sb3-preset cpu``, with the ``cpu`` preset's
departures that SB3 can take (:func:`experiments.common.sb3_settings`: observation scaling,
bonus 10, lr 1e-3, 2 × 64, 16 environments with 2 updates per batched step, 3-step returns;
not the critics' LayerNorm), on the Gymnasium version of the task and its EnvConfig, evaluated
every ``--sb3-eval-every`` steps on the same held-out pairs with MuJoCo C, all pairs stepped
together (:func:`score_sb3`); each curve point also records the evaluations' seconds so far
(``eval_s``), which are inside the clock, and the diverged episodes so far, each scored as an
infinite error (needs the ``baselines`` extra). The time to 99 % is not recorded for SB3
(``--success-pairs`` has no effect there; its result's ``success_pairs`` is None).

Both systems run through :func:`bgcb_jax.training.runner.chunk_loop`, the stop rule being the
budget or every recorded threshold reached (the 99 % one included where it is recorded). Every
option of ``python -m bgcb_jax.train`` sets the config (the preset as the first argument,
``--num-envs``, ``--agent.lr-actor``, ...); ``--total-env-steps`` does not bound the run, the
budget does.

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
import jax.numpy as jnp
import numpy as np

from bgcb_jax import config as config_lib
from bgcb_jax.config import ConfigError
from bgcb_jax.env import make_env
from bgcb_jax.training import checkpoint, policy_file, rundir, runner, startup
from bgcb_jax.training.evaluation import eval_pairs, evaluate, summary
from bgcb_jax.training.learner import init_state, make_chunk
from experiments.common import (
    HELD_OUT_SEED,
    SUCCESS_KEY,
    SUCCESS_PERCENT,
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

SUCCESS_PAIRS = 1000
"""Default pairs of the time to 99 %: the eval command's 1000-pair protocol."""


@dataclass(frozen=True)
class TimeToAccuracyArgs:
    """Options of ``python -m experiments.baselines.time_to_accuracy``."""

    train: Train = field(default_factory=lambda: config_lib.preset("cpu"))
    """The config trained (``--system bgcb``; the train command's options)."""
    budget_s: float = 600.0
    """Wall-clock budget in seconds, compile included; at least one chunk runs."""
    pairs: int = 100
    """Held-out (start, target) pairs each evaluation scores."""
    success_pairs: int = SUCCESS_PAIRS
    """Pairs of the eval command's protocol each evaluation also scores for the time to 99 %
    within the task's threshold (0: not recorded; no effect with ``--system sb3``)."""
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


def check_pairs(pairs: int, success_pairs: int) -> None:
    """Refuse pair counts no evaluation can score (ConfigError naming the option)."""
    if pairs < 1:
        raise ConfigError(f"pairs: got {pairs}; allowed: an integer ≥ 1 (the held-out pairs "
                          "whose mean error is timed)")
    if success_pairs < 0:
        raise ConfigError(f"success_pairs: got {success_pairs}; allowed: an integer ≥ 0 (0: the "
                          f"time to {SUCCESS_PERCENT} % within the threshold is not recorded)")


class Clock:
    """Wall-clock since construction and the first time each threshold was reached.

    With ``success_pairs`` > 0 each evaluation also brings the final errors (m) on that many
    pairs (or the count of them within the threshold, ``success_within``), and the clock
    records the first time at least ``SUCCESS_PERCENT`` % of them ended within ``threshold``
    (m; the eval command's success, error ≤ threshold) as ``reached[SUCCESS_KEY]``; the stop
    rule then waits for it too."""

    def __init__(self, budget_s: float, success_pairs: int = 0, threshold: float | None = None):
        if success_pairs and threshold is None:
            raise ValueError("Clock: success_pairs needs the threshold they are scored at")
        self.t0, self.budget_s = time.perf_counter(), budget_s
        self.success_pairs, self.threshold = success_pairs, threshold
        self.reached: dict[str, float | None] = {f"{t:g}mm": None for t in THRESHOLDS_MM}
        if success_pairs:
            self.reached[SUCCESS_KEY] = None
        self.curve: list[dict] = []

    def elapsed(self) -> float:
        return time.perf_counter() - self.t0

    def stop(self, c, state, row, elapsed: float) -> bool:
        """The stop rule of :func:`runner.chunk_loop`: budget spent or every recorded threshold
        reached."""
        return elapsed >= self.budget_s or all(v is not None for v in self.reached.values())

    def _within(self, success_errors, success_within: int | None) -> int | None:
        """How many of the clock's success pairs one evaluation put within the threshold (None
        where the clock scores none), from their errors or the evaluator's count; refuses
        either input that does not fit the clock."""
        if success_within is not None and success_errors is not None:
            raise ValueError("Clock.record: give success_errors or success_within, not both")
        if not self.success_pairs:
            return None
        n = self.success_pairs
        if success_within is not None:
            if not 0 <= success_within <= n:
                raise ValueError(f"Clock.record: {success_within} pairs within the threshold "
                                 f"of the {n} the clock scores")
            return success_within
        got = 0 if success_errors is None else len(success_errors)
        if got != n:
            raise ValueError(f"Clock.record: got {got} success errors; the clock scores {n} "
                             "pairs")
        # The eval command's share (evaluation.summary), as a count of pairs: exact to compare.
        return round(summary(success_errors, self.threshold)["success_rate"] * n)

    def record(self, env_steps: int, err_mm: float, elapsed: float | None = None,
               success_errors=None, success_within: int | None = None) -> None:
        """One evaluation; ``elapsed`` defaults to now on this clock. ``success_errors``: the
        final errors (m) on the clock's ``success_pairs`` pairs, when it has any; or, from an
        evaluator that reports only the count, ``success_within``: how many of them ended
        within the threshold. A refused evaluation changes nothing on the clock."""
        within = self._within(success_errors, success_within)
        elapsed = self.elapsed() if elapsed is None else elapsed
        point = {"elapsed_s": round(elapsed, 2), "env_steps": env_steps, "error_mm": err_mm}
        line = f"{elapsed:8.1f} s  {env_steps:>13,} env steps  {err_mm:8.2f} mm"
        for t in THRESHOLDS_MM:
            if self.reached[f"{t:g}mm"] is None and err_mm < t:
                self.reached[f"{t:g}mm"] = elapsed
        if within is not None:
            n = self.success_pairs
            point["success_rate"] = within / n
            line += f"  {within / n:6.1%} ≤ {self.threshold * 1e3:g} mm"
            if self.reached[SUCCESS_KEY] is None and 100 * within >= SUCCESS_PERCENT * n:
                self.reached[SUCCESS_KEY] = elapsed
        self.curve.append(point)
        print(line, flush=True)

    def result(self, system: str, pairs: int, hw: str | None = None) -> dict:
        return {"preset": system, "hardware": hw or describe_hardware(),
                "budget_s": self.budget_s, "pairs": pairs,
                "success_pairs": self.success_pairs or None,
                "success_threshold_mm": self.threshold * 1e3 if self.success_pairs else None,
                "reached_s": self.reached, "curve": self.curve,
                "best_mm": min(c["error_mm"] for c in self.curve) if self.curve else None}


def scored_pairs(env, pairs: int, success_pairs: int) -> tuple:
    """(starts, targets): the ``pairs`` held-out pairs, then the eval command's
    ``success_pairs``, scored in one program."""
    starts, targets = eval_pairs(env, pairs, seed=HELD_OUT_SEED)
    if not success_pairs:
        return starts, targets
    s, t = eval_pairs(env, success_pairs)
    return jnp.concatenate([starts, s]), jnp.concatenate([targets, t])


def split_errors(errors, pairs: int, success_pairs: int) -> tuple[float, np.ndarray | None]:
    """(mean error on the held-out pairs in mm, the final errors on the success pairs or None)
    of one evaluation of :func:`scored_pairs`."""
    errors = np.asarray(errors)
    return (float(np.mean(errors[:pairs])) * 1e3,
            errors[pairs:] if success_pairs else None)


def run(cfg: config_lib.TrainConfig, budget_s: float, pairs: int,
        run_dir: str | None = None, success_pairs: int = SUCCESS_PAIRS) -> dict:
    check_pairs(pairs, success_pairs)
    env = startup.start(cfg, jax.devices()[:1]).env  # checks, before the clock starts
    clock = Clock(budget_s, success_pairs, cfg.env.threshold)
    age = rundir.process_age_s()
    starts, targets = scored_pairs(env, pairs, success_pairs)
    chunk = jax.jit(make_chunk(cfg, env, with_eval=False), donate_argnums=0)
    score = jax.jit(lambda p: evaluate(env, p, starts, targets).final_error)
    state = jax.jit(lambda k: init_state(cfg, env, k))(jax.random.PRNGKey(cfg.seed))
    spent = {"eval_s": 0.0}

    def step(state):
        state, _ = chunk(state)
        jax.block_until_ready(state)  # so that eval_s is the evaluation's alone
        t = time.perf_counter()
        errors = jax.block_until_ready(score(state.agent.policy))
        spent["eval_s"] += time.perf_counter() - t
        return state, errors

    def row(c, state, errors):
        return (int(state.iteration) * cfg.env_steps_per_iter,
                *split_errors(errors, pairs, success_pairs))

    def record(c, state, r, elapsed):
        steps, err_mm, success_errors = r
        clock.record(steps, err_mm, elapsed=elapsed, success_errors=success_errors)
        clock.curve[-1]["eval_s"] = round(spent["eval_s"], 2)

    state, chunks, _ = runner.chunk_loop(step, state, None, to_row=row, t0=clock.t0,
                                         should_stop=clock.stop, on_chunk=record)
    if run_dir is not None:
        Path(run_dir).mkdir(parents=True, exist_ok=True)
        config_lib.save(cfg, Path(run_dir) / "config.json")
        mngr = checkpoint.manager(run_dir)
        checkpoint.save(mngr, chunks, state, cfg, {"elapsed_s": clock.elapsed()})
        mngr.close()
    return {**clock.result(cfg.preset, pairs),
            "startup_s": None if age is None else round(age, 2)}


CLOCKS = {"process_s": "from the process's start", "elapsed_s": "from the chunk loop's start"}
"""What a scored run's seconds count from, by the timing.jsonl field they were read from."""


def score_run(run_dir: str, pairs: int, success_pairs: int = SUCCESS_PAIRS) -> dict:
    """Every checkpoint of a finished run directory on the held-out pairs and the eval
    command's ``success_pairs`` (module docstring)."""
    check_pairs(pairs, success_pairs)
    run_dir = Path(run_dir)
    steps = checkpoint.all_steps(run_dir)
    if not steps:
        raise ConfigError(f"score_run: {str(run_dir)!r} holds no checkpoint")
    timing = {r["chunk"]: r for r in rundir.read_jsonl(run_dir / rundir.TIMING)}
    cfg = config_lib.load(run_dir / "config.json")
    env = make_env(cfg.env)
    starts, targets = scored_pairs(env, pairs, success_pairs)
    score = jax.jit(lambda p: evaluate(env, p, starts, targets).final_error)
    clock = Clock(float("inf"), success_pairs, cfg.env.threshold)
    since = "process_s" if all("process_s" in timing[s] for s in steps) else "elapsed_s"
    for step in steps:
        params, _ = policy_file.restore_policy(run_dir / checkpoint.CKPT_DIR / str(step))
        err_mm, success_errors = split_errors(score(params), pairs, success_pairs)
        clock.record(timing[step]["env_steps"], err_mm, elapsed=timing[step][since],
                     success_errors=success_errors)
    clock.budget_s = timing[max(timing)].get(since, timing[steps[-1]][since])  # the run's end
    res = clock.result(f"{cfg.preset} (run {run_dir.name}, checkpoints {steps})", pairs,
                       hw="as the run's (see its log)")
    return {**res, "clock": CLOCKS[since]}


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
    """SB3 SAC with the settings of ``preset`` on the Gymnasium task, scored like :func:`run`
    on the held-out pairs (no time to 99 %: module docstring)."""
    import gymnasium
    import torch

    from bgcb_jax.env.gym import ENV_ID

    check_pairs(pairs, 0)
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
        res = score_run(args.score_run, args.pairs, args.success_pairs)
    elif args.system == "sb3":
        res = run_sb3(args.sb3_preset, args.budget_s, args.pairs, args.sb3_eval_every,
                      seed=args.train.seed)
    else:
        res = run(args.train, args.budget_s, args.pairs, args.run_dir, args.success_pairs)
    heads = [f"< {t:g} mm at s" for t in THRESHOLDS_MM]
    if SUCCESS_KEY in res["reached_s"]:
        heads.append(f"{SUCCESS_PERCENT} % of {res['success_pairs']} ≤ "
                     f"{res['success_threshold_mm']:g} mm at s")
    print("\n| preset | hardware | budget s | best mm | " + " | ".join(heads) + " |")
    print("| --- | --- | ---: | ---: |" + " ---: |" * len(heads))
    cells = " | ".join("not reached" if v is None else f"{v:.0f}"
                       for v in res["reached_s"].values())
    best = "n/a" if res["best_mm"] is None else f"{res['best_mm']:.1f}"
    print(f"| {res['preset']} | {res['hardware']} | {res['budget_s']:.0f} | {best} | {cells} |")
    if "clock" in res:
        print(f"seconds {res['clock']}")
    return report(res, args.out)


if __name__ == "__main__":
    cli(main)
