"""The policy behind the README's accuracy claim (G1, trained on an H100) still scores it.

``experiments/results/g1_run`` holds the last checkpoint of G1 (policy and meta; the train
state is left out) with the run's config and logs; ``gpu_small.eval.json`` holds what
``python -m bgcb_jax.eval`` gave for it on the development CPU. This restores it as the CLI
does and re-runs the paper's 20-pair protocol (and, marked slow, the 1000 pairs). The
evaluation is deterministic, but a 500-step closed loop amplifies float differences between
CPUs, so the comparison allows a little slack.
"""

import json
from pathlib import Path

import pytest

from bgcb_jax.eval import evaluate_checkpoint, main

RESULTS = Path(__file__).resolve().parents[1] / "experiments" / "results"
RUN = RESULTS / "g1_run"


def _recorded(n: int) -> dict:
    return json.loads((RESULTS / "gpu_small.eval.json").read_text())[f"pairs_{n}"]


def _check(got: dict, want: dict) -> None:
    assert got["pairs"] == want["pairs"]
    assert got["median_mm"] == pytest.approx(want["median_mm"], rel=0.05)
    assert got["success_rate"] == pytest.approx(want["success_rate"], abs=0.02)
    assert got["mean_mm"] < 1.25 * want["mean_mm"]


def test_g1_policy_scores_the_20_pair_protocol(tmp_path):
    assert main([str(RUN), "--pairs", "20", "--out", str(tmp_path)]) == 0
    got = json.loads((tmp_path / "results.json").read_text())
    assert got["step"] == 48 and got["env_steps"] == 1_536_000
    _check(got["pairs_20"], _recorded(20))
    assert got["pairs_20"]["mean_mm"] < 5.0 and got["pairs_20"]["success_rate"] >= 0.8


@pytest.mark.slow
def test_g1_policy_scores_the_1000_pair_protocol():
    results, _ = evaluate_checkpoint(RUN, pairs=(1000,))
    _check(results["pairs_1000"], _recorded(1000))


def test_time_to_accuracy_scores_a_finished_run():
    """``time_to_accuracy.py --score-run``: each checkpoint on held-out pairs, at the run's own
    wall-clock (its timing.jsonl), thresholds from those scores."""
    import sys

    sys.path.insert(0, str(RESULTS.parent))
    import time_to_accuracy as tta

    res = tta.score_run(str(RUN), pairs=8)
    (point,) = res["curve"]
    assert point["env_steps"] == 1_536_000 and point["elapsed_s"] == pytest.approx(172.02)
    assert 0 < point["error_mm"] < 500 and res["best_mm"] == point["error_mm"]
    for t, when in res["reached_s"].items():
        if point["error_mm"] < float(t[:-2]):
            assert when == pytest.approx(172.02, abs=0.01), t
        else:
            assert when is None, t
