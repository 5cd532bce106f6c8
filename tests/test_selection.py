"""Checkpoint selection on validation pairs (``select_pairs``): the pairs lie apart from the
evaluation and held-out pairs; a real run on the arm keeps, beside its newest checkpoint, the
policy of the kept checkpoint that scored best, which evaluates to the score it was chosen on,
and a resumed run goes on from that best."""

import dataclasses
import json

import chex
import numpy as np
import pytest
from tiny import TINY

from bgcb_jax.config import ConfigError, validate
from bgcb_jax.env import make_env
from bgcb_jax.training import checkpoint, policy_file, runner, selection
from bgcb_jax.training.evaluation import eval_pairs, evaluate

CFG = dataclasses.replace(TINY, select_pairs=6)


def test_validation_pairs_are_apart_from_the_evaluation_and_held_out_pairs():
    env = make_env(CFG.env)
    val = np.concatenate([np.asarray(a) for a in selection.validation_pairs(env, 500)], 1)
    for seed in (None, 777):
        other = eval_pairs(env, 1000) if seed is None else eval_pairs(env, 1000, seed=seed)
        other = np.concatenate([np.asarray(a) for a in other], 1)
        assert not (val[:, None, :] == other[None, :, :]).all(-1).any()


def test_better_counts_successes_first_then_the_mean():
    a = {"select_success_rate": 0.5, "select_error_mm": 9.0}
    b = {"select_success_rate": 0.25, "select_error_mm": 1.0}
    assert selection.better(a, None) and selection.better(a, b) and not selection.better(b, a)
    assert selection.better({**a, "select_error_mm": 8.0}, a)


def test_negative_select_pairs_is_refused():
    with pytest.raises(ConfigError, match="select_pairs"):
        validate(dataclasses.replace(CFG, select_pairs=-1))


def test_a_run_keeps_the_best_kept_checkpoint_beside_the_newest(tmp_path):
    run = tmp_path / "run"
    runner.run(CFG, run, progress=False, tensorboard=False, max_chunks=3)
    rows = [json.loads(x) for x in (run / "metrics.jsonl").read_text().splitlines()]
    assert [r["chunk"] for r in rows] == [1, 2, 3]
    scored = [r for r in rows if "select_error_mm" in r]
    assert len(scored) == 3  # checkpoint_every = 1: every chunk is kept
    best_row = max(scored, key=lambda r: (r["select_success_rate"], -r["select_error_mm"]))
    info = json.loads((run / selection.BEST_INFO).read_text())
    assert info["step"] == best_row["chunk"] and info["pairs"] == CFG.select_pairs
    assert rows[-1]["select_best_step"] == info["step"]
    assert checkpoint.latest_step(run) == 3  # the newest stays the run's checkpoint

    params, meta = policy_file.restore_policy(run / selection.BEST_POLICY)
    assert meta["step"] == info["step"] and meta["selected_on"]["step"] == info["step"]
    env = make_env(CFG.env)
    starts, targets = selection.validation_pairs(env, CFG.select_pairs)
    err = 1e3 * np.asarray(evaluate(env, params, starts, targets).final_error, np.float64)
    assert err.mean() == pytest.approx(info["select_error_mm"], rel=1e-6)

    # the best step's own checkpoint holds the same policy, leaf for leaf
    step_params, _ = policy_file.restore_policy(run / "checkpoints" / str(info["step"]))
    chex.assert_trees_all_equal(params, step_params)

    # a resume scores on and keeps the best across both parts
    runner.run(None, run, resume=True, progress=False, tensorboard=False, max_chunks=1)
    rows = [json.loads(x) for x in (run / "metrics.jsonl").read_text().splitlines()]
    scored = [r for r in rows if "select_error_mm" in r]
    best_row = max(scored, key=lambda r: (r["select_success_rate"], -r["select_error_mm"]))
    assert json.loads((run / selection.BEST_INFO).read_text())["step"] == best_row["chunk"]
