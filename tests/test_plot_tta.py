"""experiments.figures.plot_tta on the committed time-to-accuracy results."""

import json
from pathlib import Path

import pytest

from bgcb_jax.config import ConfigError
from experiments.figures import plot_tta

TTA = Path(__file__).resolve().parents[1] / "experiments" / "results" / "tta.csv"


def test_labels_and_curves_from_committed_runs(tmp_path):
    label, curve = plot_tta.load(f"G2 H200={TTA}#run=G2")
    assert label == "G2 H200" and len(curve) == 64
    assert curve[-1]["error_mm"] < 3.0 < min(c["error_mm"] for c in curve[:-1])
    assert plot_tta.load(f"{TTA}#run=SB3-paper")[0] == "SB3-paper"
    out = tmp_path / "tta.png"
    plot_tta.main([f"G2={TTA}#run=G2", f"{TTA}#run=SB3-paper", "--out", str(out)])
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 20_000


def test_seeds_of_one_system_share_a_colour_and_a_legend_entry():
    curves = [plot_tta.load(f"{label}={TTA}#run={run}")
              for label, run in (("T", "T2"), ("G", "G2"), ("T", "T3"))]
    fig = plot_tta.figure(curves)
    ax = fig.axes[0]
    lines = [ln for ln in ax.get_lines() if len(ln.get_xdata()) > 2]
    assert [ln.get_color() for ln in lines] == ["C0", "C1", "C0"]
    assert [t.get_text() for t in ax.get_legend().get_texts()] == ["T", "G"]
    assert ax.get_ylabel() == "mean final error, 100 held-out pairs (mm)"
    plot_tta.plt.close(fig)


def test_curves_on_different_numbers_of_pairs_say_so_in_the_legend():
    # The wide preset's kept checkpoints on 100 held-out pairs; Brax PPO's evaluations on the
    # card, on 1000.
    wide = "wide preset (cerebellar bound 0.001) on one H200"
    curves = [plot_tta.load(f"{label}={TTA}#run={run}")
              for label, run in (("BG-CB", f"{wide}-s0"), ("PPO", "PPO-H200-s0"),
                                 ("BG-CB", f"{wide}-s1"))]
    fig = plot_tta.figure(curves)
    ax = fig.axes[0]
    assert [t.get_text() for t in ax.get_legend().get_texts()] == [
        "BG-CB (100 held-out pairs)", "PPO (1000 held-out pairs)"]
    assert ax.get_ylabel() == "mean final error, held-out pairs (mm)"
    plot_tta.plt.close(fig)


def test_a_file_without_a_curve_is_refused(tmp_path):
    bad = tmp_path / "x.json"
    bad.write_text('{"info": {}}')
    with pytest.raises(ConfigError, match="has no curve"):
        plot_tta.load(str(bad))
    with pytest.raises(ConfigError, match="has no curve"):
        plot_tta.load(f"{TTA}#run=absent")
    with pytest.raises(ConfigError, match="files: none given"):
        plot_tta.main([])


def test_a_result_file_gives_its_pair_count_and_one_without_gets_no_count(tmp_path):
    """A time_to_accuracy output names its pairs once for its whole curve; beside a curve whose
    source names none, only the counted one says its count."""
    counted, bare = tmp_path / "counted.json", tmp_path / "bare.json"
    counted.write_text(json.dumps({"pairs": 100, "curve": [
        {"elapsed_s": 10.0, "env_steps": 0, "error_mm": 300.0},
        {"elapsed_s": 20.0, "env_steps": 1000, "error_mm": 30.0}]}))
    bare.write_text(json.dumps({"curve": [{"elapsed_s": 5.0, "env_steps": 0, "error_mm": 9.0}]}))
    label, curve = plot_tta.load(str(counted))
    assert label == "counted" and [c["pairs"] for c in curve] == [100, 100]
    fig = plot_tta.figure([plot_tta.load(str(counted)), plot_tta.load(str(bare))])
    ax = fig.axes[0]
    assert [t.get_text() for t in ax.get_legend().get_texts()] == [
        "counted (100 held-out pairs)", "bare"]
    assert ax.get_ylabel() == "mean final error, held-out pairs (mm)"
    plot_tta.plt.close(fig)
