"""plot_curves draws a run folder's metrics.jsonl and the committed per-chunk table alike."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from experiments.figures import plot_curves
from experiments.tools import results_data

CURVES = Path(__file__).resolve().parents[1] / "experiments" / "results" / "curves.csv.gz"


def _run_dir(tmp_path: Path, run: str) -> Path:
    """A run folder as the trainer writes it (metrics.jsonl, timing.jsonl) holding the chunks
    the table keeps of ``run``."""
    rows = results_data.matching(results_data.read_csv(CURVES), {"run": run})
    d = tmp_path / run
    d.mkdir()
    metrics = [{k: v for k, v in r.items() if v is not None and k not in
                ("study", "run", "agent", "variant", "seed", "device", "chunk", "elapsed_s")}
               for r in rows]
    (d / "metrics.jsonl").write_text("".join(json.dumps(m) + "\n" for m in metrics))
    (d / "timing.jsonl").write_text("".join(
        json.dumps({"chunk": r["chunk"], "elapsed_s": r["elapsed_s"]}) + "\n" for r in rows))
    return d


def test_a_run_folder_and_its_table_rows_give_the_same_curves(tmp_path):
    folder = plot_curves.load(str(_run_dir(tmp_path, "P5")))
    table = plot_curves.load(f"{CURVES}#run=P5")
    assert len(folder) == len(table) == 1
    (a,), (b,) = folder, table
    assert (a["label"], b["label"]) == ("P5", "P5")
    assert a["elapsed_s"] == b["elapsed_s"] == pytest.approx(1793.03)
    for key in ("steps", "episode_return", "eval_error_mm", "policy_entropy", "rho", "alpha"):
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)


def test_a_table_filter_gives_one_curve_per_agent_and_the_figure_draws(tmp_path, capsys):
    agents = plot_curves.load(f"off={CURVES}#run=levers off")
    assert [r["label"] for r in agents] == ["off, levers off: base (seed 1)",
                                            "off, levers off: base (seed 2)"]
    out = tmp_path / "c.png"
    plot_curves.main([f"{CURVES}#run=P9", str(_run_dir(tmp_path, "P7") / "metrics.jsonl"),
                      "--labels", "P9 (table)", "P7 (folder)", "--out", str(out), "--smooth", "3"])
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 20_000
    printed = capsys.readouterr().out
    assert "P9 (table): 150 chunks" in printed and "P7 (folder): 150 chunks" in printed
    with pytest.raises(SystemExit, match="selects no row"):
        plot_curves.load(f"{CURVES}#run=nosuch")
