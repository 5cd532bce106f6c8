"""Checkpoint selection on validation pairs, as Stable-Baselines3's ``EvalCallback`` keeps its
best model beside the newest.

With ``select_pairs`` K > 0, every kept checkpoint's deterministic policy is scored on K
validation pairs drawn from their own seed (:data:`VALIDATION_SEED`, apart from the
evaluation seed of ``bgcb_jax.eval`` and from the experiments' held-out seed). The best so far
(most pairs within the task's threshold, then the lower mean error) is written beside the
checkpoints as one policy file, ``best.msgpack`` in the run directory, which ``bgcb_jax.eval``
reads as it reads a run directory; ``best.json`` says which step it is and its scores. The
newest checkpoint is kept as always, and results are claimed on it: the selected one is
reported beside it, labelled.
"""

from __future__ import annotations

import json
from pathlib import Path

import jax

from bgcb_jax.config import TrainConfig
from bgcb_jax.env import Env
from bgcb_jax.training import diskio, policy_file
from bgcb_jax.training.evaluation import eval_pairs
from bgcb_jax.training.learner import make_eval

VALIDATION_SEED = 5_550_123
"""Seed of the validation pairs: neither ``evaluation.EVAL_SEED`` nor the held-out seed 777."""
BEST_POLICY = "best.msgpack"
BEST_INFO = "best.json"


def validation_pairs(env: Env, n: int):
    """The K validation (start, target) pairs."""
    return eval_pairs(env, n, seed=VALIDATION_SEED)


def better(score: dict, best: dict | None):
    """Whether ``score`` beats ``best``: more pairs within the threshold, then a lower mean.
    Elementwise, so the same rule ranks floats (a bool) and arrays of many agents' scores (a
    boolean array, as the sweep's vmapped selection does)."""
    if best is None:
        return True
    s, b = score["select_success_rate"], best["select_success_rate"]
    return (s > b) | ((s == b) & (score["select_error_mm"] < best["select_error_mm"]))


class Selector:
    """Scores kept checkpoints on the validation pairs and keeps the best policy file.

    ``selector(step, state)`` returns the step's scores (``select_error_mm``,
    ``select_success_rate``, and ``select_best_step``, the best step so far) and, when it is
    the best so far, rewrites ``best.msgpack`` and ``best.json`` (each complete or absent). A
    resumed run continues from the ``best.json`` it finds."""

    def __init__(self, cfg: TrainConfig, env: Env, run_dir: str | Path, write: bool = True):
        self.cfg, self.run_dir, self.write = cfg, Path(run_dir), write
        self._eval = jax.jit(make_eval(cfg, env, validation_pairs(env, cfg.select_pairs)))
        info = self.run_dir / BEST_INFO
        self.best = json.loads(info.read_text()) if info.exists() else None

    def __call__(self, step: int, state) -> dict:
        policy = state.agent.policy
        m = jax.device_get(self._eval(policy))
        score = {"select_error_mm": float(m["eval_error_mm"]),
                 "select_success_rate": float(m["eval_success_rate"])}
        if better(score, self.best):
            self.best = {"step": int(step), **score, "pairs": self.cfg.select_pairs,
                         "seed": VALIDATION_SEED}
            if self.write:
                meta = policy_file.policy_meta(step, state.iteration, self.cfg,
                                               {"selected_on": self.best})
                policy_file.write_policy_file(self.run_dir / BEST_POLICY, policy, meta)
                diskio.write_atomic(self.run_dir / BEST_INFO,
                                    json.dumps(self.best, indent=1).encode())
        return {**score, "select_best_step": self.best["step"]}

