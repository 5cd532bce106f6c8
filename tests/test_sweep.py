"""The sweep CLI: variant parsing and per-agent HParams (no compile), saved policies (a tiny
sweep on the real arm)."""

import dataclasses
import json
from pathlib import Path

import jax
import numpy as np
import pytest

from bgcb_jax import config as config_lib
from bgcb_jax.config import ConfigError, preset
from experiments.common import parse
from experiments.figures import plot_sweep
from experiments.studies import sweep


def test_variants_listed_then_grid_product():
    v = sweep.build_variants(("lambda_nu=0,1e-3", "gamma=0.9,0.99"),
                             ("base", "b10:bonus=10,rho_init=1"))
    assert [x["name"] for x in v[:2]] == ["base", "b10"]
    assert v[0]["set"] == {} and v[1]["set"] == {"bonus": 10.0, "rho_init": 1.0}
    grid = [x["set"] for x in v[2:]]
    assert grid == [{"lambda_nu": a, "gamma": g} for a in (0.0, 1e-3) for g in (0.9, 0.99)]
    # Neither given: the λ_ν example grid.
    assert [x["set"]["lambda_nu"] for x in sweep.build_variants((), ())] == [0.0, 3e-4, 3e-3]


@pytest.mark.parametrize("bad", ["bonus", "nosuch=1", "bonus=ten"])
def test_bad_variant_names_the_problem(bad):
    with pytest.raises(ConfigError, match="variant: got"):
        sweep.build_variants((), (f"x:{bad}",))


def test_options_are_the_train_commands_over_the_preset():
    """The preset (first argument) picks the defaults, TrainConfig options keep the train
    command's names, repeated --variant / --grid collect, and a bad value is refused before
    any compile."""
    args = parse(sweep.SweepArgs, [
        "gpu", "--num-envs", "4", "--agent.hidden", "32", "--env.no-obs-scaling",
        "--variant", "base", "--variant", "b:bonus=1", "--grid", "gamma=0.9",
        "--seeds", "3", "4", "--max-seconds", "5"], "sweep", None)
    gpu = preset("gpu")
    assert args.train.preset == "gpu" and args.train.total_env_steps == gpu.total_env_steps
    assert (args.train.num_envs, args.train.agent.hidden) == (4, 32)
    assert args.train.env.obs_scaling is False and args.train.env.bonus == gpu.env.bonus
    assert args.variant == ("base", "b:bonus=1") and args.grid == ("gamma=0.9",)
    assert args.seeds == (3, 4) and args.max_seconds == 5.0
    with pytest.raises(ConfigError, match="agent.gamma"):
        sweep.main(["--agent.gamma", "1.5"])
    with pytest.raises(ConfigError, match="seed: got 2"):
        sweep.main(["--seed", "2"])
    with pytest.raises(ConfigError, match="preset: unknown value 'nosuch'"):
        sweep.main(["nosuch"])
    # a bound the program would not compile (the config's is 0) is refused, not ignored
    with pytest.raises(ConfigError, match="cerebellum_max_step=0.1 with the config's 0"):
        sweep.main(["--variant", "b:cerebellum_max_step=0.1"])
    with pytest.raises(ConfigError, match="use_daer=1 with the config's 0, which compiles none"):
        sweep.main(["cpu", "--agent.no-use-daer", "--variant", "d:use_daer=1"])
    with pytest.raises(ConfigError, match="agent.cerebellum_max_step: got -1"):
        sweep.main(["wide", "--variant", "b:cerebellum_max_step=-1"])


def test_config_diff_names_what_differs_from_the_preset():
    cfg = preset("cpu")
    changed = dataclasses.replace(cfg, num_envs=4, env=dataclasses.replace(cfg.env,
                                                                          solver_iterations=2))
    assert config_lib.diff_from_preset(config_lib.to_dict(cfg)) == {}
    assert config_lib.diff_from_preset(config_lib.to_dict(changed)) == {
        "num_envs": 4, "env.solver_iterations": 2}


def test_batched_hparams_variant_major_with_config_defaults():
    cfg = preset("cpu")
    v = sweep.build_variants((), ("base", "b1000:bonus=1000,lr_actor=1e-3"))
    hp = sweep.batched_hparams(cfg, v, n_seeds=2)
    np.testing.assert_allclose(np.asarray(hp.bonus), [cfg.env.bonus] * 2 + [1000.0] * 2)
    np.testing.assert_allclose(np.asarray(hp.lr_actor), [cfg.agent.lr_actor] * 2 + [1e-3] * 2)
    np.testing.assert_allclose(np.asarray(hp.gamma), [cfg.agent.gamma] * 4)
    assert all(np.asarray(leaf).shape == (4,) for leaf in vars(hp).values())


def _sweep_json(results: Path, name: str, run: str, out: Path) -> Path:
    """A sweep's OUT.json rebuilt from the committed tables: its info from throughput.csv, its
    agents' curves from curves.csv.gz."""
    import json

    from experiments.tools import results_data

    tp = results_data.matching(results_data.read_csv(results / "throughput.csv"),
                               {"study": "sweep", "name": name})
    info = {r["quantity"]: r["value"] for r in tp}
    info.update(preset="cpu", hardware={"jax_device": tp[0]["device"]})
    chunks = results_data.matching(results_data.read_csv(results / "curves.csv.gz"), {"run": run})
    rows = [{"variant": variant, "seed": seed,
             "curves": {k: [r[k] for r in items] for k in ("eval_error_mm", "eval_median_mm",
                                                           "eval_success_rate", "critic_loss",
                                                           "alpha_state", "policy_entropy")}}
            for (variant, seed), items in results_data.groups(chunks, ("variant", "seed")).items()]
    out.write_text(json.dumps({"info": info, "rows": rows}))
    return out


def test_plot_sweep_overlays_committed_sweeps_against_updates(tmp_path):
    """Two recorded sweeps of different N on one updates axis (docs/history.md §3, N128)."""
    results = Path(__file__).resolve().parents[1] / "experiments" / "results"
    files = [_sweep_json(results, name, run, tmp_path / f"{name}.json") for name, run in (
        ("study_cpu_n128", "N128"), ("study_cpu_n128_lr1e-3", "N128-lr"))]
    info = json.loads(files[0].read_text())["info"]
    assert plot_sweep._x_per_chunk(info, "updates") == 1000 * 2
    assert plot_sweep._x_per_chunk(info, "env_steps") == 1000 * 128
    out = tmp_path / "curves.png"
    plot_sweep.main([*map(str, files), "--x", "updates", "--out", str(out)])
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 20_000


def test_plot_sweep_reads_the_tidy_table_as_the_sweep_json(tmp_path):
    """``curves.csv.gz#run=RUN`` gives the same agents and x as the sweep's OUT.json: env steps
    from the table, updates from throughput.csv's iterations per chunk and updates per
    iteration."""
    results = Path(__file__).resolve().parents[1] / "experiments" / "results"
    table = plot_sweep.load(f"N = 128={results / 'curves.csv.gz'}#run=N128")
    from_json = plot_sweep.load(str(_sweep_json(results, "study_cpu_n128", "N128",
                                                tmp_path / "n128.json")))
    assert table["name"] == "N = 128" and table["device"] == "cpu"
    assert len(table["agents"]) == len(from_json["agents"]) == 1
    a, b = table["agents"][0], from_json["agents"][0]
    assert (a["variant"], a["seed"]) == (b["variant"], b["seed"]) == ("base", 0)
    np.testing.assert_array_equal(a["env_steps"], b["env_steps"])
    np.testing.assert_array_equal(a["updates"], b["updates"])
    np.testing.assert_array_equal(a["curves"]["eval_error_mm"], b["curves"]["eval_error_mm"])
    out = tmp_path / "table.png"
    plot_sweep.main([f"{results / 'curves.csv.gz'}#run=S2", "--out", str(out)])
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with pytest.raises(SystemExit, match="selects no row"):
        plot_sweep.load(f"{results / 'curves.csv.gz'}#run=nosuch")


# ≈ 70 s: a sweep, its saved policies and their evaluation; the sweep table itself is tested above
@pytest.mark.slow
def test_saved_policies_reproduce_the_sweep_table(tmp_path):
    """A two-agent sweep on the real arm with --save-policies: each saved run directory holds
    that agent's config (its variant applied) and policy, and evaluating it on the sweep's
    fixed pairs gives the table's final evaluation error."""
    from bgcb_jax.eval import evaluate_checkpoint
    from bgcb_jax.training import checkpoint, policy_file

    out = tmp_path / "sw"
    rows, info = sweep.main([
        "cpu", "--seeds", "3", "--variant", "base", "--variant", "fast:lr_actor=0.01",
        "--variant", "raw:actor_ema=0", "--actor-too",
        "--num-envs", "2", "--agent.hidden", "16", "--agent.batch-size", "8",
        "--agent.buffer-size", "256", "--agent.recent-size", "256", "--total-env-steps", "80",
        "--iters-per-chunk", "20", "--learning-starts", "16", "--eval-pairs", "2",
        "--final-pairs", "6", "--final-chunks", "2", "--pair-detail", "--select-pairs", "4",
        "--checkpoint-every", "1", "--out", str(out), "--save-policies", str(tmp_path / "pol")])
    assert info["chunks_done"] == 2
    # --pair-detail: per-pair results of both held-out chunks, and the flips read from them
    pairs = np.load(str(out) + ".pairs.npz")
    assert pairs["seeds"].tolist() == [3, 3, 3] and pairs["error_chunk2"].shape == (3, 6)
    assert ((pairs["arrival_ms_chunk2"] >= -1) & (pairs["arrival_ms_chunk2"] <= 500)).all()
    from experiments.studies import failure_modes
    flips = failure_modes.flip_analysis(str(out))
    ok = np.stack([pairs["error_chunk1"], pairs["error_chunk2"]], 1) <= 0.003
    for a, agent_ok in zip(flips["agents"], ok, strict=True):
        assert sum(g["pairs"] for g in a["groups"].values()) == 6
        assert a["groups"]["flipped"]["pairs"] == int((agent_ok[0] != agent_ok[1]).sum())
    assert "flips between success" in failure_modes.flip_report(flips)
    # the tidy file: one row per agent × held-out chunk, the command and the config diff in it
    import csv
    with open(str(out) + ".tidy.csv") as f:
        tidy = list(csv.DictReader(f))
    pairs_rows = [r for r in tidy if r["protocol"] == "pairs"]
    assert [(int(r["agent"]), int(r["chunk"])) for r in pairs_rows] == [
        (a, c) for a in range(3) for c in (1, 2)]
    # --actor-too: the actor itself beside the average at every held-out chunk. The average
    # changes only what is evaluated: base's actor is raw's (actor_ema 0) policy, the same seed
    # trained alike, and raw's actor is its own policy.
    base, raw = rows[0], rows[2]
    for c in (1, 2):
        assert base[f"held_out_actor_chunk{c}"]["mean_mm"] == pytest.approx(
            raw[f"held_out_chunk{c}"]["mean_mm"], rel=1e-5)
        assert raw[f"held_out_actor_chunk{c}"] == raw[f"held_out_chunk{c}"]
    actor_rows = [r for r in tidy if r["protocol"] == "pairs, the actor itself"]
    assert [(int(r["agent"]), int(r["chunk"])) for r in actor_rows] == [
        (a, c) for a in range(3) for c in (1, 2)]
    with pytest.raises(ConfigError, match="actor_too: set with final_pairs 0"):
        sweep.main(["--actor-too"])
    # --select-pairs: each agent's best of its two kept steps on the validation pairs, scored on
    # the held-out pairs beside the last; it is the held-out result of the chunk it names
    from bgcb_jax.training import selection
    for row in rows:
        sel = row["selected"]
        assert sel["chunk"] in (1, 2) and sel["pairs"] == 6
        assert sel["mean_mm"] == pytest.approx(row[f"held_out_chunk{sel['chunk']}"]["mean_mm"])
        assert [v["chunk"] for v in row["validation"]] == [1, 2]
        first, second = row["validation"]
        assert sel["chunk"] == (2 if selection.better(second, first) else 1)
        chosen = row["validation"][sel["chunk"] - 1]
        assert sel["select_success_rate"] == chosen["select_success_rate"]
        assert sel["select_error_mm"] == pytest.approx(chosen["select_error_mm"])
    assert info["selection"] == {"pairs": 4, "seed": selection.VALIDATION_SEED,
                                 "every_chunks": 1}
    sel_rows = [r for r in tidy if r["protocol"] == "pairs, selected checkpoint"]
    assert [int(r["agent"]) for r in sel_rows] == [0, 1, 2]
    cmd = "python -m experiments.studies.sweep cpu"
    assert all(r["command"].startswith(cmd) for r in tidy)
    assert json.loads(pairs_rows[2]["config_diff"])["lr_actor"] == 0.01
    assert float(pairs_rows[1]["mean_mm"]) == pytest.approx(rows[0]["held_out_chunk2"]["mean_mm"])
    # added to copies of the committed tables: its rows once, the other studies' unchanged
    import shutil

    from experiments.tools import results_data as rd
    tables = tmp_path / "tables"
    tables.mkdir()
    for t in ("evals.csv", "curves.csv.gz"):
        shutil.copy(rd.RESULTS / t, tables / t)
    before = len(rd.read_csv(tables / "evals.csv"))
    for _ in range(2):  # a second add replaces the first
        assert rd.add_sweep(out, "probe", "three agents", "sw", tables) == (15, 6)
    ev = rd.read_csv(tables / "evals.csv")
    assert len(ev) == before + 15
    mine = rd.matching(ev, {"study": "probe"})
    assert [r["mean_mm"] for r in mine] == pytest.approx([float(r["mean_mm"]) for r in tidy])
    curves = rd.matching(rd.read_csv(tables / "curves.csv.gz"), {"study": "probe"})
    assert [(r["agent"], r["chunk"]) for r in curves] == [(a, c) for a in range(3)
                                                          for c in (1, 2)]
    assert curves[1]["eval_error_mm"] == pytest.approx(rows[0]["eval_error_mm"])
    for row in rows:
        run_dir = tmp_path / "pol" / f"agent{row['agent']:03d}"
        params, meta = policy_file.restore_policy(run_dir)
        assert (meta["variant"], meta["seed"], meta["step"]) == (row["variant"], 3, 2)
        assert meta["env_steps"] == 80 and meta["config"]["seed"] == 3
        lr = meta["config"]["agent"]["lr_actor"]
        assert lr == (0.01 if row["variant"] == "fast" else preset("cpu").agent.lr_actor)
        assert checkpoint.latest_step(run_dir) == 2
        res, _ = evaluate_checkpoint(run_dir, pairs=(2,))
        np.testing.assert_allclose(res["pairs_2"]["mean_mm"], row["eval_error_mm"], rtol=1e-3)
        _, paths = evaluate_checkpoint(run_dir, pairs=(6,))
        # vmapped in the sweep, alone here: two compiled programs whose last float bits a
        # 500-step closed loop amplifies (up to ≈ 7e-4 relative on a pair, seen)
        np.testing.assert_allclose(paths["error"], pairs["error_chunk2"][row["agent"]],
                                   rtol=2e-3, atol=1e-6)
    # The two agents' policies differ (different learning rates from the same seed).
    p0, _ = policy_file.restore_policy(tmp_path / "pol" / "agent000")
    p1, _ = policy_file.restore_policy(tmp_path / "pol" / "agent001")
    diffs = [float(np.max(np.abs(a - b))) for a, b in
             zip(jax.tree.leaves(p0), jax.tree.leaves(p1), strict=True)]
    assert max(diffs) > 0
    # Saving again into the same directory is refused before any compile.
    with pytest.raises(ConfigError, match="already holds saved policies"):
        sweep.main(["--seeds", "0", "--variant", "base", "--out", str(out),
                    "--save-policies", str(tmp_path / "pol")])
