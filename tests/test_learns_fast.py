"""Training improves the error, at CI speed: the real arm, the `cpu` preset's learner on a small
budget (a minute or two on 2 cores, compile included).

The problem is small but real: the same arm, task and agent as the preset (16 environments,
2 updates per iteration, learning from the 5,000th step, the muscles' activations in s_t and
the bonus graded inside 3 mm), on a budget of 48 k env steps (≈ 5,400 updates): the preset's
first three chunks. The untrained actor's error on the same 16 evaluation pairs is the
baseline (479 mm; 203 mm after training); training must cut it by more than a third. Without
the activations and the graded bonus, seed 0 is still at 413 mm after these chunks, so the
test would need several times the budget.
"""

import dataclasses

import jax
import numpy as np

from bgcb_jax.config import preset
from bgcb_jax.env import make_env
from bgcb_jax.training.learner import init_state, make_eval, make_train

_CPU = preset("cpu")
CFG = dataclasses.replace(_CPU, total_env_steps=3 * 1_000 * 16, eval_pairs=16)


def test_training_cuts_the_error_of_the_untrained_actor():
    env = make_env(CFG.env)
    key = jax.random.PRNGKey(0)
    untrained = init_state(CFG, env, key)
    before = float(jax.jit(make_eval(CFG, env))(untrained.agent.policy)["eval_error_mm"])
    _, metrics = jax.jit(make_train(CFG, env))(key)
    after = np.asarray(metrics["eval_error_mm"])
    assert np.all(np.isfinite(after)) and after.shape == (3,)
    assert after[-1] < 0.66 * before, (before, after.tolist())
