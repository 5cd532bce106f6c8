"""The policies behind the README's accuracy claims still score them.

``experiments/results/policies/`` holds one file per published policy (the actor's parameters
and the checkpoint's meta, ``policy_file.export_policy``), named by preset, what differs, seed
and date: ``cpu_seed0_2026-12-21`` and ``gpu_seed0_2026-12-21`` (the presets as they are,
trained on an H200 and an H100), ``cpu_no_average_seed0_2026-12-21`` (the ``cpu`` preset
before the actor average, H100), ``cpu_onestep_seed0_2026-12-14`` (an earlier ``cpu`` preset
with one-step targets), ``cpu_nstep3_seed0_2026-12-18`` and ``cpu_nstep3_seed3_2026-12-18``
(the ``cpu`` preset with 3-step returns; seed 3 stopped at 30 minutes on a 2.0 GHz Xeon),
``gpu_tta_seed0_2026-12-15`` and ``gpu_tta_seed1_2026-12-15`` (``time_to_accuracy gpu`` on an
H200, stopped below 3 mm), ``paper_seed0_2026-12-24`` (the `paper` preset, its 10⁶ steps on
an H200), ``wide_cb0.001_seed0_2026-12-25`` (the `wide` preset as it is, its cerebellar
step bounded at 0.001, on an H200), ``wide_bounded_seed0_2026-12-25`` (the `wide` preset with
the bound at 0.1, on an H100), ``wide_8x2048_seed0_2026-12-24`` (the `wide` preset before its
cerebellar step was bounded, on an H100) and ``wide_seed0_2026-12-24`` (an earlier `wide`
preset: four updates of 8192 a step, one-step targets, 41 M steps, on an H100).
``experiments/results/evals.csv`` holds what ``python -m
bgcb_jax.eval`` gave for each on the 2-core CPU (docs/results.md). This restores each as the
CLI does and re-runs the paper's 20-pair protocol (and, marked slow, the 1000 pairs). The
evaluation is deterministic, but a 500-step closed loop amplifies float differences between
CPUs, so the comparison allows a little slack.
"""

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from bgcb_jax import config as config_lib
from bgcb_jax.config import ConfigError
from bgcb_jax.eval import abstract_policy, evaluate_checkpoint, main
from bgcb_jax.training import checkpoint, policy_file
from experiments.baselines import time_to_accuracy as tta
from experiments.studies import failure_modes as fm
from experiments.tools import results_data

RESULTS = Path(__file__).resolve().parents[1] / "experiments" / "results"
POLICIES = RESULTS / "policies"
# policy file, its name in evals.csv, (step, env steps) of its checkpoint
PUBLISHED = {
    "cpu": ("cpu_seed0_2026-12-21.msgpack", "cpu", (150, 2_400_000)),
    "cpu_no_average": ("cpu_no_average_seed0_2026-12-21.msgpack", "levers", (150, 2_400_000)),
    "gpu": ("gpu_seed0_2026-12-21.msgpack", "gpu", (125, 4_000_000)),
    "gpu_tta_seed0": ("gpu_tta_seed0_2026-12-15.msgpack", "g2", (64, 2_048_000)),
    "gpu_tta_seed1": ("gpu_tta_seed1_2026-12-15.msgpack", "g3", (78, 2_496_000)),
    "cpu_onestep": ("cpu_onestep_seed0_2026-12-14.msgpack", "cpu_lr_seed0", (150, 2_400_000)),
    "cpu_nstep3_seed0": ("cpu_nstep3_seed0_2026-12-18.msgpack", "p9", (150, 2_400_000)),
    "cpu_nstep3_seed3": ("cpu_nstep3_seed3_2026-12-18.msgpack", "cpu_nstep3_2026-12-18/seed3",
                         (71, 1_136_000)),
    "paper": ("paper_seed0_2026-12-24.msgpack", "paper_seed0_2026-12-24", (200, 1_000_000)),
    "wide": ("wide_cb0.001_seed0_2026-12-25.msgpack", "wide_cb0.001_seed0_2026-12-25",
             (16, 16_384_000)),
    "wide_bound0.1": ("wide_bounded_seed0_2026-12-25.msgpack", "wide_bounded_seed0_2026-12-25",
                      (16, 16_384_000)),
    "wide_8x2048": ("wide_8x2048_seed0_2026-12-24.msgpack", "wide_8x2048_seed0_2026-12-24",
                    (16, 16_384_000)),
    "wide_4x8192": ("wide_seed0_2026-12-24.msgpack", "wide_seed0_2026-12-24", (40, 40_960_000)),
}
NOT_PRECISE = {"paper"}
"""Published to be checked, not for their precision: the `paper` preset's seed 0 at the last
checkpoint of its 10⁶-step run (docs/results.md §6), ≈ 70 mm off on average."""
POLICY = POLICIES / PUBLISHED["gpu_tta_seed1"][0]


def _orbax_run(tmp_path: Path, policy: Path = POLICY, elapsed_s: float = 100.0,
               *earlier: tuple[Path, float], started: float | None = None) -> Path:
    """A run directory with one policy-only orbax step holding ``policy``'s parameters, its
    config.json and a timing.jsonl line for that step (``elapsed_s``, and ``process_s`` that
    much later where ``started``, the seconds from the process's start to the chunk loop's, is
    given); each of ``earlier`` (policy, elapsed s), whose step must come before, adds its step
    and line first."""
    run = tmp_path / "run"
    mngr = checkpoint.manager(run)
    lines = []
    for path, elapsed in (*earlier, (policy, elapsed_s)):
        params, meta, _ = policy_file.load_policy(path, abstract_policy)
        cfg = config_lib.from_dict(meta["config"])
        checkpoint.save_policy(mngr, meta["step"], params, meta["iteration"], cfg)
        times = {"elapsed_s": elapsed} | ({} if started is None
                                          else {"process_s": round(started + elapsed, 3)})
        lines.append(json.dumps({"chunk": meta["step"], "env_steps": meta["env_steps"],
                                 **times}) + "\n")
    checkpoint.close(mngr)
    config_lib.save(cfg, run / "config.json")
    (run / "timing.jsonl").write_text("".join(lines))
    return run


def _recorded(run: str, n: int) -> dict:
    (row,) = [r for r in results_data.read_csv(RESULTS / "evals.csv")
              if r["name"] == PUBLISHED[run][1] and r["protocol"] == "pairs"
              and r["pairs"] == n]
    return row


def _check(got: dict, want: dict) -> None:
    assert got["pairs"] == want["pairs"]
    assert got["median_mm"] == pytest.approx(want["median_mm"], rel=0.05)
    assert got["success_rate"] == pytest.approx(want["success_rate"], abs=0.02)
    assert got["mean_mm"] < 1.25 * want["mean_mm"]


@pytest.mark.parametrize("run", sorted(PUBLISHED))
def test_published_policy_scores_the_20_pair_protocol(run, tmp_path):
    folder, _, (step, env_steps) = PUBLISHED[run]
    assert main([str(POLICIES / folder), "--pairs", "20", "--out", str(tmp_path)]) == 0
    got = json.loads((tmp_path / "results.json").read_text())
    assert got["step"] == step and got["env_steps"] == env_steps
    _check(got["pairs_20"], _recorded(run, 20))
    if run not in NOT_PRECISE:
        assert got["pairs_20"]["mean_mm"] < 5.0 and got["pairs_20"]["success_rate"] >= 0.8
    # As evals.csv rows: the protocol, its scores and the checkpoint it came from.
    (row,) = results_data.eval_rows(tmp_path / "results.json", "probe", run, "n", seed=0)
    assert (row["protocol"], row["pairs"], row["chunk"], row["seed"]) == ("pairs", 20, step, 0)
    assert row["mean_mm"] == got["pairs_20"]["mean_mm"]


def test_the_paper_policy_is_the_paper_preset_as_run():
    """The published `paper` policy's meta: the preset, its reading of eq 15, seed 0, and the
    steps of the checkpoint it came from."""
    _, meta, _ = policy_file.load_policy(POLICIES / PUBLISHED["paper"][0], abstract_policy)
    cfg = config_lib.from_dict(meta["config"])
    assert (cfg.preset, cfg.seed, cfg.agent.cerebellum_step) == ("paper", 0, "sgd")
    assert (cfg.num_envs, cfg.updates_per_iter, cfg.agent.hidden) == (1, 1, 256)
    assert (meta["step"], meta["env_steps"], meta["variant"]) == (200, 1_000_000, "base")


def test_the_wide_policy_is_the_wide_preset_as_run():
    """The published `wide` policy's meta: the preset, its 1024 environments, 256 units,
    eight 2048-sample updates a step and the cerebellar step bounded at 0.001, seed 0, and the
    last checkpoint of the preset's whole budget."""
    _, meta, _ = policy_file.load_policy(POLICIES / PUBLISHED["wide"][0], abstract_policy)
    cfg = config_lib.from_dict(meta["config"])
    assert (cfg.preset, cfg.seed, cfg.num_envs, cfg.agent.hidden) == ("wide", 0, 1024, 256)
    assert (cfg.updates_per_iter, cfg.agent.batch_size, cfg.agent.n_step) == (8, 2048, 3)
    assert cfg.agent.cerebellum_max_step == 0.001
    # The preset as it is, but for the run's kept checkpoints (every one, to score them all).
    assert cfg == dataclasses.replace(config_lib.preset("wide"), seed=0, keep_checkpoints=20)
    assert (meta["step"], meta["env_steps"]) == (16, cfg.total_env_steps)


@pytest.mark.slow
@pytest.mark.parametrize("run", sorted(PUBLISHED))
def test_published_policy_scores_the_1000_pair_protocol(run):
    results, _ = evaluate_checkpoint(POLICIES / PUBLISHED[run][0], pairs=(1000,))
    _check(results["pairs_1000"], _recorded(run, 1000))


def test_exported_policy_evaluates_bit_identically_to_its_orbax_step(tmp_path):
    """``export_policy`` of an orbax step writes one file that ``load_policy`` reads back to
    the same leaves, and the eval protocol on the real arm gives bit-identical episodes."""
    run = _orbax_run(tmp_path)
    out = tmp_path / "pol" / "gpu_tta_seed1_2026-12-15.msgpack"
    meta = policy_file.export_policy(run, out)
    assert out.is_file() and not list(out.parent.glob("*.tmp"))
    a, pa = evaluate_checkpoint(run, pairs=(20,))
    b, pb = evaluate_checkpoint(out, pairs=(20,))
    assert (a["step"], a["env_steps"]) == (b["step"], b["env_steps"]) == (
        meta["step"], meta["env_steps"])
    assert np.array_equal(pa["error"], pb["error"]) and np.array_equal(pa["wrist"], pb["wrist"])
    assert a["pairs_20"] == b["pairs_20"]


def test_export_policy_leaves_a_complete_file_or_none(tmp_path, monkeypatch):
    """A write that fails before the rename leaves neither the file nor its temporary."""
    import os

    def fail(*_):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "replace", fail)
    with pytest.raises(OSError):
        policy_file.export_policy(POLICY, tmp_path / "p.msgpack")
    assert list(tmp_path.iterdir()) == []


def test_a_file_that_is_not_a_policy_is_refused(tmp_path):
    bad = tmp_path / "x.msgpack"
    bad.write_bytes(b"not msgpack")
    with pytest.raises(ConfigError, match="not a policy file"):
        policy_file.load_policy(bad)
    assert main([str(bad), "--pairs", "2", "--out", str(tmp_path / "o")]) == 2


def test_time_to_accuracy_scores_a_finished_run(tmp_path):
    """``time_to_accuracy --score-run``: each checkpoint on held-out pairs, at the run's own
    wall-clock (its timing.jsonl), thresholds from those scores; the share within 3 mm on the
    eval command's pairs is the one evals.csv holds for that policy (gpu_tta_seed0: 17 of 20,
    gpu_tta_seed1: all 20), and the time to 99 % is that of the first checkpoint that has it
    (gpu_tta_seed1's here)."""
    run = _orbax_run(tmp_path, POLICIES / PUBLISHED["gpu_tta_seed1"][0], 162.02,
                     (POLICIES / PUBLISHED["gpu_tta_seed0"][0], 118.5), started=10.0)
    res = tta.score_run(str(run), pairs=8, success_pairs=20)
    g2, g3 = res["curve"]
    assert [p["env_steps"] for p in res["curve"]] == [2_048_000, 2_496_000]
    # The times count from the process's start where timing.jsonl has them (process_s).
    assert [p["elapsed_s"] for p in res["curve"]] == pytest.approx([128.5, 172.02])
    assert res["clock"] == "from the process's start"
    assert all(0 < p["error_mm"] < 500 for p in res["curve"])
    assert res["best_mm"] == min(g2["error_mm"], g3["error_mm"])
    # evals.csv holds the float32 share
    for p, label in ((g2, "gpu_tta_seed0"), (g3, "gpu_tta_seed1")):
        assert p["success_rate"] == pytest.approx(_recorded(label, 20)["success_rate"]), label
    assert (g2["success_rate"], g3["success_rate"]) == (0.85, 1.0)
    assert res["reached_s"]["99pct"] == pytest.approx(172.02)
    assert (res["success_pairs"], res["success_threshold_mm"]) == (20, pytest.approx(3.0))
    for t in tta.THRESHOLDS_MM:
        first = next((p["elapsed_s"] for p in res["curve"] if p["error_mm"] < t), None)
        assert res["reached_s"][f"{t:g}mm"] == first, t
    (tmp_path / "tta.json").write_text(json.dumps(res))
    rows = results_data.tta_rows(tmp_path / "tta.json", "R", "n", "cmd", "2026-12-21")
    assert [(r["point"], r["env_steps"], r["pairs"]) for r in rows] == [
        (1, 2_048_000, 8), (2, 2_496_000, 8)]
    assert [r["error_mm"] for r in rows] == [g2["error_mm"], g3["error_mm"]]
    assert [r["success_rate"] for r in rows] == [0.85, 1.0]
    assert {(r["success_pairs"], r["reached_99pct_s"], r["best_mm"]) for r in rows} == {
        (20, res["reached_s"]["99pct"], res["best_mm"])}


def test_add_run_puts_a_trainer_seed_beside_the_others(tmp_path):
    """``results_data.add_run``: a trainer run's eval results and its scored curve become
    evals.csv and tta.csv rows of that seed; the run's other seeds stay, and adding the seed
    again replaces its rows instead of doubling them."""
    import shutil

    run = _orbax_run(tmp_path, elapsed_s=172.02)
    assert main([str(run), "--pairs", "8", "--out", str(tmp_path / "ev")]) == 0
    res = tta.score_run(str(run), pairs=8, success_pairs=20)
    assert res["clock"] == "from the chunk loop's start"  # a timing.jsonl of elapsed_s alone
    (tmp_path / "tta.json").write_text(json.dumps(res))
    tables = tmp_path / "results"
    tables.mkdir()
    for t in ("evals.csv", "tta.csv"):
        shutil.copy(RESULTS / t, tables / t)
    before = results_data.read_csv(tables / "evals.csv")
    others = results_data.matching(before, {"study": "baselines_cpu30", "run": "BG-CB30"})
    assert {r["seed"] for r in others} >= {0, 1}
    cells = {"wall_s": 172, "device": "cpu", "date": "2026-12-21", "command": "train"}
    n = results_data.add_run([tmp_path / "ev" / "results.json"], tmp_path / "tta.json",
                             "baselines_cpu30", "BG-CB30", "probe", 9, cells, "score",
                             "the run's", results=tables)
    assert n == (1, 1)
    # The command line's --trainer mode adds the same rows, in place of the function's, and
    # the run's per-chunk log beside them.
    (run / "metrics.jsonl").write_text("".join(json.dumps({"chunk": c, "eval_error_mm": e})
                                               + "\n" for c, e in ((1, 9.5), (2, 4.25))))
    n = results_data.main([str(tmp_path / "ev" / "results.json"), "--trainer", "--seed", "9",
                           "--study", "baselines_cpu30", "--run", "BG-CB30", "--name", "probe",
                           "--date", "2026-12-21", "--command", "train", "--wall-s", "172",
                           "--tta", str(tmp_path / "tta.json"), "--tta-command", "score",
                           "--tta-hardware", "the run's", "--curves", str(run),
                           "--device", "GPU X", "--results", str(tables)])
    assert n == (1, 1, 2)
    curves = results_data.matching(results_data.read_csv(tables / "curves.csv.gz"),
                                   {"study": "baselines_cpu30", "run": "BG-CB30", "seed": 9})
    assert [(r["chunk"], r["eval_error_mm"], r["variant"], r["device"]) for r in curves] == [
        (1, 9.5, "base", "GPU X"), (2, 4.25, "base", "GPU X")]
    evals = results_data.read_csv(tables / "evals.csv")
    assert len(evals) == len(before) + 1
    mine = results_data.matching(evals, {"study": "baselines_cpu30", "run": "BG-CB30"})
    (row,) = [r for r in mine if r["seed"] == 9]
    assert (row["pairs"], row["chunk"], row["wall_s"], row["name"]) == (8, 78, 172, "probe")
    # The run trained on the card it names; the eval command ran where its results say.
    assert (row["device"], row["eval_device"]) == ("GPU X", "cpu")
    assert [r for r in mine if r["seed"] != 9] == others
    (point,) = results_data.matching(results_data.read_csv(tables / "tta.csv"),
                                     {"run": "BG-CB30-s9"})
    assert (point["hardware"], point["command"]) == ("the run's", "score")
    assert point["clock"] == "from the chunk loop's start"
    assert point["elapsed_s"] == pytest.approx(172.02) and point["env_steps"] == 2_496_000
    # gpu_tta_seed1 has all 20 of the eval command's pairs within 3 mm: its time to 99 % is its own.
    assert (point["success_pairs"], point["success_rate"]) == (20, 1.0)
    assert point["reached_99pct_s"] == pytest.approx(172.02)
    # The rows measured before the share was recorded read as not recorded.
    assert all(r["reached_99pct_s"] is None and r["success_pairs"] is None
               for r in results_data.matching(results_data.read_csv(tables / "tta.csv"),
                                              {"run": "G2"}))
    # Without --tta only evals.csv gains the seed's rows; tta.csv is not rewritten.
    tta_bytes = (tables / "tta.csv").read_bytes()
    n = results_data.main([str(tmp_path / "ev" / "results.json"), "--trainer", "--seed", "8",
                           "--study", "baselines_cpu30", "--run", "BG-CB30", "--name", "probe",
                           "--date", "2026-12-21", "--results", str(tables)])
    assert n == (1, 0, 0) and (tables / "tta.csv").read_bytes() == tta_bytes
    evals = results_data.read_csv(tables / "evals.csv")
    assert len(evals) == len(before) + 2
    # Without --curves the config's difference is read from the run the eval command named.
    (eight,) = results_data.matching(evals, {"run": "BG-CB30", "seed": 8})
    assert eight["config_diff"] == row["config_diff"] == results_data.trainer_diff(run)
    assert row["config_diff"]


def test_results_data_trainer_mode_refuses_a_missing_seed_or_file(tmp_path):
    """``results_data --trainer`` names the missing field, or the input file that is not
    there, before it writes a table."""
    base = ["--trainer", "--study", "s", "--run", "r", "--name", "n", "--results", str(tmp_path)]
    with pytest.raises(ConfigError, match="seed: missing"):
        results_data.main([str(tmp_path / "results.json"), *base, "--date", "2026-12-24"])
    with pytest.raises(ConfigError, match="prefix: .* is not a file"):
        results_data.main([str(tmp_path / "results.json"), *base, "--seed", "0", "--date",
                           "2026-12-24"])
    (tmp_path / "results.json").write_text("{}")
    with pytest.raises(ConfigError, match="curves: .*metrics.jsonl' is not a file"):
        results_data.main([str(tmp_path / "results.json"), *base, "--seed", "0", "--date",
                           "2026-12-24", "--curves", str(tmp_path / "run")])
    assert [p.name for p in tmp_path.iterdir()] == ["results.json"]  # no table written


def test_time_to_accuracy_refuses_a_run_dir_that_holds_checkpoints(capsys, monkeypatch,
                                                                   tmp_path):
    """A ``--run-dir`` with checkpoints is refused before training (exit 2, the directory
    named), not after the budget, when the final save would collide with step 1."""
    import sys

    from experiments.common import cli

    run = _orbax_run(tmp_path)
    argv = ["cpu", "--budget-s", "1", "--run-dir", str(run)]
    with pytest.raises(ConfigError, match="already holds checkpoints"):
        tta.main(argv)
    monkeypatch.setattr(sys, "argv", ["time_to_accuracy", *argv])
    with pytest.raises(SystemExit) as e:
        cli(tta.main)
    err = capsys.readouterr().err
    assert e.value.code == 2
    assert "run_dir" in err and str(run) in err and "already holds checkpoints" in err


def test_failure_modes_splits_the_pairs_of_a_real_policy():
    """``failure_modes``: the three classes partition the pairs, their parts add up to the
    mean error, and the success share equals the evaluation's success rate on those pairs."""
    import numpy as np

    out = fm.analyse(str(POLICY), pairs=20, far_mm=20.0)
    classes = out["classes"]
    assert sum(c["share"] for c in classes.values()) == pytest.approx(1.0)
    assert sum(c["part_of_mean_mm"] for c in classes.values()) == pytest.approx(out["mean_mm"])
    want = _recorded("gpu_tta_seed1", 20)
    assert classes["success"]["share"] == pytest.approx(want["success_rate"], abs=0.051)
    assert out["mean_mm"] == pytest.approx(want["mean_mm"], rel=0.25)
    for key in ("by_start_sector", "by_target_sector"):
        assert sum(r["pairs"] for r in out[key]) == 20
    for c in classes.values():
        if c["share"]:
            d = c["median_dist_mm_at_ms"]
            assert list(d) == list(fm.TIMES) and np.isfinite(list(d.values())).all()
    assert "| success |" in fm.report(out)
