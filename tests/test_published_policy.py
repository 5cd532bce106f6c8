"""The policies behind the README's accuracy claims still score them.

``experiments/results/g1_run`` (G1, the ``gpu`` preset's agent at learning rates 3e-4, on an
H100), ``p5_run`` (P5, the ``cpu`` preset at learning rates 3e-4 on the 2-core development CPU),
``p7_run`` (P7, the ``cpu`` preset with its learning rates of 1e-3, the same CPU), ``p9_run``
(P9, P7's command with 3-step returns, ``--agent.n-step 3``, the same CPU), ``p12_run`` (P12,
the ``cpu`` preset with 3-step returns, seed 3, 30 minutes on a 2.0 GHz Xeon) and
``g2_run``/``g3_run`` (G2/G3, ``time_to_accuracy gpu`` on an H200, seeds 0 and 1,
stopped below 3 mm) hold each run's last checkpoint (policy and meta; the train state is left
out) with its config and logs; the ``*.eval.json`` files named below hold what ``python -m
bgcb_jax.eval`` gave for them on that CPU (docs/results.md). This restores each as the CLI
does and re-runs the paper's 20-pair protocol (and, marked slow, the 1000 pairs). The
evaluation is deterministic, but a 500-step closed loop amplifies float differences between
CPUs, so the comparison allows a little slack.
"""

import json
from pathlib import Path

import pytest

from bgcb_jax.config import ConfigError
from bgcb_jax.eval import evaluate_checkpoint, main
from experiments.baselines import time_to_accuracy as tta
from experiments.studies import failure_modes as fm

RESULTS = Path(__file__).resolve().parents[1] / "experiments" / "results"
# run folder, its recorded evaluation, (step, env steps) of its checkpoint
PUBLISHED = {
    "G1": ("g1_run", "gpu_small.eval.json", (48, 1_536_000)),
    "G2": ("g2_run", "g2.eval.json", (64, 2_048_000)),
    "G3": ("g3_run", "g3.eval.json", (78, 2_496_000)),
    "P5": ("p5_run", "p5.eval.json", (148, 2_368_000)),
    "P7": ("p7_run", "cpu_lr_seed0.eval.json", (150, 2_400_000)),
    "P9": ("p9_run", "p9.eval.json", (150, 2_400_000)),
    "P12": ("p12_run", "cpu_nstep3_2026-12-18/seed3.eval.json", (71, 1_136_000)),
}
RUN = RESULTS / PUBLISHED["G1"][0]


def _recorded(run: str, n: int) -> dict:
    return json.loads((RESULTS / PUBLISHED[run][1]).read_text())[f"pairs_{n}"]


def _check(got: dict, want: dict) -> None:
    assert got["pairs"] == want["pairs"]
    assert got["median_mm"] == pytest.approx(want["median_mm"], rel=0.05)
    assert got["success_rate"] == pytest.approx(want["success_rate"], abs=0.02)
    assert got["mean_mm"] < 1.25 * want["mean_mm"]


@pytest.mark.parametrize("run", sorted(PUBLISHED))
def test_published_policy_scores_the_20_pair_protocol(run, tmp_path):
    folder, _, (step, env_steps) = PUBLISHED[run]
    assert main([str(RESULTS / folder), "--pairs", "20", "--out", str(tmp_path)]) == 0
    got = json.loads((tmp_path / "results.json").read_text())
    assert got["step"] == step and got["env_steps"] == env_steps
    _check(got["pairs_20"], _recorded(run, 20))
    assert got["pairs_20"]["mean_mm"] < 5.0 and got["pairs_20"]["success_rate"] >= 0.8


@pytest.mark.slow
@pytest.mark.parametrize("run", sorted(PUBLISHED))
def test_published_policy_scores_the_1000_pair_protocol(run):
    results, _ = evaluate_checkpoint(RESULTS / PUBLISHED[run][0], pairs=(1000,))
    _check(results["pairs_1000"], _recorded(run, 1000))


def test_time_to_accuracy_scores_a_finished_run():
    """``time_to_accuracy --score-run``: each checkpoint on held-out pairs, at the run's own
    wall-clock (its timing.jsonl), thresholds from those scores."""
    res = tta.score_run(str(RUN), pairs=8)
    (point,) = res["curve"]
    assert point["env_steps"] == 1_536_000 and point["elapsed_s"] == pytest.approx(172.02)
    assert 0 < point["error_mm"] < 500 and res["best_mm"] == point["error_mm"]
    for t, when in res["reached_s"].items():
        if point["error_mm"] < float(t[:-2]):
            assert when == pytest.approx(172.02, abs=0.01), t
        else:
            assert when is None, t


def test_time_to_accuracy_refuses_a_run_dir_that_holds_checkpoints(capsys, monkeypatch):
    """A ``--run-dir`` with checkpoints is refused before training (exit 2, the directory
    named), not after the budget, when the final save would collide with step 1."""
    import sys

    from experiments.common import cli

    argv = ["cpu", "--budget-s", "1", "--run-dir", str(RUN)]
    with pytest.raises(ConfigError, match="already holds checkpoints"):
        tta.main(argv)
    monkeypatch.setattr(sys, "argv", ["time_to_accuracy", *argv])
    with pytest.raises(SystemExit) as e:
        cli(tta.main)
    err = capsys.readouterr().err
    assert e.value.code == 2
    assert "run_dir" in err and str(RUN) in err and "already holds checkpoints" in err


def test_failure_modes_splits_the_pairs_of_a_real_policy():
    """``failure_modes``: the three classes partition the pairs, their parts add up to the
    mean error, and the success share equals the evaluation's success rate on those pairs."""
    import numpy as np

    out = fm.analyse(str(RUN), pairs=20, far_mm=20.0)
    classes = out["classes"]
    assert sum(c["share"] for c in classes.values()) == pytest.approx(1.0)
    assert sum(c["part_of_mean_mm"] for c in classes.values()) == pytest.approx(out["mean_mm"])
    want = _recorded("G1", 20)
    assert classes["success"]["share"] == pytest.approx(want["success_rate"], abs=0.051)
    assert out["mean_mm"] == pytest.approx(want["mean_mm"], rel=0.25)
    for key in ("by_start_sector", "by_target_sector"):
        assert sum(r["pairs"] for r in out[key]) == 20
    for c in classes.values():
        if c["share"]:
            d = c["median_dist_mm_at_ms"]
            assert list(d) == list(fm.TIMES) and np.isfinite(list(d.values())).all()
    assert "| success |" in fm.report(out)
