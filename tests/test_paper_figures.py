"""``experiments.figures.paper_figures`` on the committed results: every figure and the table, the
table's numbers read back from the inputs, a missing input skipped with a note, and the
script run as a file as well as a module."""

import json
import re
from pathlib import Path

import numpy as np
import pytest

from experiments.figures import paper_figures as pf
from experiments.tools import results_data

ROOT = Path(__file__).resolve().parents[1]
R = "experiments/results/"


def _eval(name: str, pairs: int) -> dict:
    (row,) = results_data.matching(results_data.read_csv(ROOT / R / "evals.csv"),
                                   {"name": name, "protocol": "pairs", "pairs": pairs})
    return row


def test_figures_and_table_from_committed_results(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(ROOT)
    table = tmp_path / "t.md"
    res = pf.main(["--out-dir", str(tmp_path), "--table", str(table),
                   "--baselines", "SB3=" + R + "tta.csv#run=SB3-long", R + "missing.json",
                   "--accuracy", "cpu=" + R + "evals.csv#name=cpu_lr_seed0",
                   "cpu=" + R + "evals.csv#name=cpu_lr_seed2"])
    for n in (6, 7, 8, 9, 10, 11):
        assert (tmp_path / f"paper_fig{n}.png").stat().st_size > 20_000, n
    out = capsys.readouterr().out
    assert "note: experiments/results/missing.json is missing" in out
    # Fig. 8 ran the published G3 policy on the eval command's 20 pairs: its own score, with
    # the slack test_published_policy allows (a 500-step closed loop amplifies float
    # differences between CPUs)
    g3 = _eval("g3", 20)
    mean, std = map(float, re.search(r"20 pairs: ([\d.]+) ± ([\d.]+) mm", out).groups())
    assert mean == pytest.approx(g3["mean_mm"], rel=0.05)
    assert std == pytest.approx(g3["std_mm"], rel=0.25)
    text = table.read_text()
    assert text == res["table"]
    # the paper's numbers, as section 4.2 and 4.4 print them
    assert "| paper | 1 | | 2.147 ± 0.176 (over pairs) |" in text
    assert ("| paper (Fig. 11) | | | | 2.372 ± 0.123 | 2.271 ± 0.014 | 3.148 ± 0.818 | "
            "2.368 ± 0.144 | 4.706 ± 2.295 | 5.547 ± 2.347 |") in text
    # ours: the mean ± std over the two seeds' 20-pair means
    means = [_eval(n, 20)["mean_mm"] for n in ("cpu_lr_seed0", "cpu_lr_seed2")]
    assert f"| cpu | 2 | cpu | {np.mean(means):.3f} ± {np.std(means):.3f} |" in text
    # the noise table: P7, std reading, random window, pooled over the noise draws
    draws = results_data.matching(results_data.read_csv(ROOT / R / "robustness.csv"), {
        "policy": "P7", "reading": "std", "window": "random", "sigma": 2.0})
    assert len(draws) == 3
    m = np.mean([d["mean_mm"] for d in draws])
    row = next(line for line in text.splitlines()
               if line.startswith("| P7 (cpu) | std | random | 3 × 20 |"))
    assert row.split("|")[-2].strip().startswith(f"{m:.3f} ± ")
    assert re.search(r"`experiments/results/robustness\.csv`", text)


def test_a_figure_without_inputs_is_skipped(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(ROOT)
    pf.main(["--out-dir", str(tmp_path), "--table", str(tmp_path / "t.md"),
             "--baselines", R + "baselines_absent.json", "--baselines-gpu", R + "absent.json",
             "--noise", R + "absent.json",
             "--curves", "x=" + R + "curves.csv.gz#run=S1,variant=bonus10",
             "--trajectories", R + "absent_run"])
    out = capsys.readouterr().out
    assert "no input for paper_fig9.png; skipped" in out
    assert "no robustness input for paper_fig11.png; skipped" in out
    assert "absent_run is missing; Fig. 8 left out" in out
    assert not (tmp_path / "paper_fig9.png").exists()
    assert (tmp_path / "paper_fig6.png").exists() and (tmp_path / "paper_fig10.png").exists()
    assert "No robustness input." in (tmp_path / "t.md").read_text()


def test_fig9_draws_the_gpu_panel_beside_the_cpu_one(tmp_path, monkeypatch):
    """The committed GPU sources (the `wide` preset's three seeds on one H200, then Brax PPO's
    and SAC's on the same card, then SAC's seed 2 and the `wide` seed beside it on one H100) go
    in a panel of their own beside the CPU's; with none left, the CPU's panel alone."""
    import matplotlib.pyplot as plt

    monkeypatch.chdir(ROOT)
    gpu = pf.PaperFiguresArgs().baselines_gpu
    assert all("on one H200-s" in s for s in gpu[:3])
    assert {s.partition("=")[0] for s in gpu[3:]} == {"Brax PPO, one H200", "Brax SAC, one H200",
                                                      "BG-CB wide preset, one H100",
                                                      "Brax SAC, one H100"}
    cpu = ("SB3=" + R + "tta.csv#run=SB3-long",)
    shown = []
    monkeypatch.setattr(plt.Figure, "savefig", lambda fig, *a, **k: shown.append(
        [ax.get_title() for ax in fig.axes]))
    assert pf.wallclock_figure(cpu, tmp_path / "f.png", gpu) == [*cpu, *gpu]
    assert pf.wallclock_figure(cpu, tmp_path / "f.png", (R + "absent.json",)) == list(cpu)
    assert shown == [["(a) on the 2-core CPU", "(b) on one GPU"], ["(a) on the 2-core CPU"]]


def test_fig11_pools_evaluations_of_one_label_over_seeds(tmp_path, monkeypatch):
    """``LABEL=PATH`` evaluations of one protocol become one row: at each level the mean of the
    seeds' means ± their spread, level 0 the clean score of the same pairs; a file evaluated
    under another protocol is refused, not pooled."""
    monkeypatch.chdir(ROOT)
    names = [f"cpu_nstep3_2026-12-18/seed{s}" for s in (2, 4)]
    files = [R + "evals.csv#name=" + n for n in names]
    res = pf.main(["--out-dir", str(tmp_path), "--table", str(tmp_path / "t.md"),
                   "--noise", *("two=" + f for f in files), "--trajectories", "-"])
    assert (tmp_path / "paper_fig11.png").stat().st_size > 20_000
    rows = results_data.read_csv(ROOT / R / "evals.csv")
    data = [pf._eval_results(results_data.matching(rows, {"name": n})) for n in names]
    row = next(line for line in res["table"].splitlines()
               if line.startswith("| two (2 seeds) | std | random | 1 × 200 |"))
    cells = [c.strip() for c in row.split("|")[5:-1]]
    for x, cell in zip(pf.PAPER_SIGMAS, cells, strict=True):
        key = "pairs_200" if x == 0 else f"noise_{x:g}"
        means = [d[key]["mean_mm"] for d in data]
        assert cell == f"{np.mean(means):.3f} ± {np.std(means):.3f}", (x, cell)
    other = data[0]
    other["noise_protocol"]["window"] = "fixed"
    (tmp_path / "fixed.json").write_text(json.dumps(other))
    with pytest.raises(ValueError, match="different protocols.*fixed"):
        pf.noise_rows(["two=" + files[1], "two=" + str(tmp_path / "fixed.json")])


def test_the_sources_list_names_only_sources_that_give_rows(monkeypatch):
    """paper_figures.md's list of inputs leaves out a table whose filter selects no row, as the
    figure itself does, and a file that is missing."""
    monkeypatch.chdir(ROOT)
    hit = "PPO=" + R + "tta.csv#run=PPO-paper-s0"
    assert pf._present([hit, R + "tta.csv#run=no-such-run", R + "absent.json"]) == [hit]


def test_fig7_target_of_a_sweep_that_logged_only_rho(tmp_path):
    """A sweep that kept ρ but not H* is drawn with H*(ρ) of the trainer's own schedule (eq 26,
    ``agent.entropy_max = "uniform"``), and the source says it was derived."""
    from bgcb_jax.agent.entropy import target_entropy

    rho = [0.01, 0.1, 0.5, 1.0]
    data = {"info": {"iters_per_chunk": 10, "num_envs": 2},
            "rows": [{"variant": "base", "curves": {"rho_state": rho,
                                                   "policy_entropy": [5.0, 3.0, 0.0, -8.0]}}]}
    path = tmp_path / "sweep.json"
    path.write_text(json.dumps(data))
    ((label, series),) = pf.load_source(f"{path}#base")
    assert label == "base" and series["h_star_from_rho"]
    np.testing.assert_allclose(series["steps"], [20, 40, 60, 80])
    np.testing.assert_allclose(series["target_entropy"], target_entropy(np.array(rho), 9),
                               rtol=1e-6)
