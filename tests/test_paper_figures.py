"""``experiments.figures.paper_figures`` on the committed results: every figure and the table, the
table's numbers read back from the inputs, a missing input skipped with a note, and the
script run as a file as well as a module."""

import json
import re
from pathlib import Path

import numpy as np
import pytest

from experiments.figures import paper_figures as pf

ROOT = Path(__file__).resolve().parents[1]
R = "experiments/results/"


def test_figures_and_table_from_committed_results(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(ROOT)
    table = tmp_path / "t.md"
    res = pf.main(["--out-dir", str(tmp_path), "--table", str(table),
                   "--baselines", "SB3=" + R + "tta_sb3_cpu_long.json", R + "missing.json",
                   "--accuracy", "cpu=" + R + "cpu_lr_seed0.eval.json",
                   "cpu=" + R + "cpu_lr_seed2.eval.json"])
    for n in (6, 7, 8, 9, 10, 11):
        assert (tmp_path / f"paper_fig{n}.png").stat().st_size > 20_000, n
    out = capsys.readouterr().out
    assert "note: experiments/results/missing.json is missing" in out
    # Fig. 8 ran the published G3 policy on the eval command's 20 pairs: its own score
    g3 = json.loads((ROOT / R / "g3.eval.json").read_text())["pairs_20"]
    assert f"20 pairs: {g3['mean_mm']:.3f} ± {g3['std_mm']:.3f} mm" in out
    text = table.read_text()
    assert text == res["table"]
    # the paper's numbers, as section 4.2 and 4.4 print them
    assert "| paper | 1 | | 2.147 ± 0.176 (over pairs) |" in text
    assert ("| paper (Fig. 11) | | | | 2.372 ± 0.123 | 2.271 ± 0.014 | 3.148 ± 0.818 | "
            "2.368 ± 0.144 | 4.706 ± 2.295 | 5.547 ± 2.347 |") in text
    # ours: the mean ± std over the two seeds' 20-pair means
    means = [json.loads((ROOT / R / f).read_text())["pairs_20"]["mean_mm"]
             for f in ("cpu_lr_seed0.eval.json", "cpu_lr_seed2.eval.json")]
    assert f"| cpu | 2 | cpu | {np.mean(means):.3f} ± {np.std(means):.3f} |" in text
    # the noise table: P7, std reading, random window, pooled over the noise draws
    rob = json.loads((ROOT / R / "robustness_cpu_2026-12-17.json").read_text())
    (p7,) = [p for p in rob["policies"] if p["run"].endswith("p7_run")]
    draws = [pr["levels"]["2"] for pr in p7["protocols"]
             if (pr["reading"], pr["window"]) == ("std", "random")]
    m = np.mean([d["mean_mm"] for d in draws])
    row = next(line for line in text.splitlines()
               if line.startswith("| p7_run (cpu) | std | random |"))
    assert row.split("|")[-2].strip().startswith(f"{m:.3f} ± ")
    assert re.search(r"`experiments/results/robustness_cpu_2026-12-17\.json`", text)


def test_a_figure_without_inputs_is_skipped(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(ROOT)
    pf.main(["--out-dir", str(tmp_path), "--table", str(tmp_path / "t.md"),
             "--baselines", R + "baselines_absent.json", "--noise", R + "absent.json",
             "--curves", "x=" + R + "study_cpu_bonus.json#bonus10",
             "--trajectories", R + "absent_run"])
    out = capsys.readouterr().out
    assert "no input for paper_fig9.png; skipped" in out
    assert "no robustness input for paper_fig11.png; skipped" in out
    assert "absent_run is missing; Fig. 8 left out" in out
    assert not (tmp_path / "paper_fig9.png").exists()
    assert (tmp_path / "paper_fig6.png").exists() and (tmp_path / "paper_fig10.png").exists()
    assert "No robustness input." in (tmp_path / "t.md").read_text()


def test_fig11_pools_evaluations_of_one_label_over_seeds(tmp_path, monkeypatch):
    """``LABEL=PATH`` evaluations of one protocol become one row: at each level the mean of the
    seeds' means ± their spread, level 0 the clean score of the same pairs; a file evaluated
    under another protocol is refused, not pooled."""
    monkeypatch.chdir(ROOT)
    files = [R + "cpu_nstep3_2026-12-18/" + f for f in ("seed2.eval.json", "seed4.eval.json")]
    res = pf.main(["--out-dir", str(tmp_path), "--table", str(tmp_path / "t.md"),
                   "--noise", *("two=" + f for f in files), "--trajectories", "-"])
    assert (tmp_path / "paper_fig11.png").stat().st_size > 20_000
    data = [json.loads((ROOT / f).read_text()) for f in files]
    row = next(line for line in res["table"].splitlines()
               if line.startswith("| two (2 seeds) | std | random | 1 × 200 |"))
    cells = [c.strip() for c in row.split("|")[5:-1]]
    for x, cell in zip(pf.PAPER_SIGMAS, cells, strict=True):
        key = "pairs_200" if x == 0 else f"noise_{x:g}"
        means = [d[key]["mean_mm"] for d in data]
        assert cell == f"{np.mean(means):.3f} ± {np.std(means):.3f}", (x, cell)
    other = json.loads((ROOT / files[0]).read_text())
    other["noise_protocol"]["window"] = "fixed"
    (tmp_path / "fixed.json").write_text(json.dumps(other))
    with pytest.raises(ValueError, match="different protocols.*fixed"):
        pf.noise_rows(["two=" + files[1], "two=" + str(tmp_path / "fixed.json")])
