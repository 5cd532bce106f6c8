"""docs/results.md is what ``python -m experiments.tools.results_page`` writes from its template
and the committed tidy tables: a table edited by hand, or rows added without regenerating the
page, fail here."""

from pathlib import Path

import pytest

from experiments.tools import results_page

ROOT = Path(__file__).resolve().parents[1]


def test_results_page_is_what_the_tidy_tables_give():
    text = results_page.render((ROOT / results_page.TEMPLATE).read_text())
    page = (ROOT / results_page.PAGE).read_text()
    assert page == text, ("docs/results.md is out of date (or edited by hand): edit "
                          "docs/results.template.md, then run "
                          "python -m experiments.tools.results_page")


def test_every_placeholder_of_the_template_names_a_table():
    lines = (ROOT / results_page.TEMPLATE).read_text().splitlines()
    names = [ln.strip()[2:-2].strip() for ln in lines if ln.strip().startswith("{{")]
    assert names and set(names) <= set(results_page.TABLES)
    assert len(names) == len(set(names))


def test_check_exits_nonzero_when_the_page_differs(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(results_page, "ROOT", tmp_path)
    (tmp_path / "docs").mkdir()
    (tmp_path / results_page.TEMPLATE).write_text("# Results\n")
    (tmp_path / results_page.PAGE).write_text("# Results, by hand\n")
    with pytest.raises(SystemExit) as e:
        results_page.main(["--check"])
    assert e.value.code == 1
    assert "python -m experiments.tools.results_page" in capsys.readouterr().err
    results_page.main([])
    assert results_page.main(["--check"]) == (tmp_path / results_page.PAGE).read_text()


def test_the_page_and_the_readme_stay_short():
    """The current state in at most 300 lines (the log is docs/history.md), the README in 150."""
    assert len((ROOT / results_page.PAGE).read_text().splitlines()) <= 300
    assert len((ROOT / "README.md").read_text().splitlines()) <= 150


def test_the_flops_table_takes_a_run_without_parts_and_lines_up_the_scorings(monkeypatch):
    """A newer machine's run of the wide learner alone (no parts) with its -score1 case: the
    table shows its learners, not the -score1 case, beside the committed machines' rows; the
    scoring line gets a line for it, with both scorings' counts."""
    committed = results_page._throughput(results_page.BENCH_FLOPS)
    cpu_rows = [r for r in committed if r["name"] == "bench_flops_cpu_daer_scoring_2026-12-24"]
    gpu = [{**r, "name": "probe_gpu", "device": "NVIDIA Probe", "date": "2027-01-01"}
           for r in cpu_rows if r["case"].startswith("wide")]
    monkeypatch.setattr(results_page, "_throughput", lambda where: committed + gpu)
    table = "\n".join(x for x in results_page.bench_flops() if x.startswith("|"))
    assert "| 2027-01-01, NVIDIA Probe: wide |" in table
    assert "score1" not in table
    assert "AMD EPYC, 2 cores: wide -DAER" in table  # the CPU's run with the parts stays
    lines = results_page.bench_daer_scoring()
    assert lines[0].startswith("2026-12-24, AMD EPYC, 2 cores: small")
    assert lines[-2].startswith("2027-01-01, NVIDIA Probe: wide 82 → 71 GFLOP")
    assert lines[-1].startswith("*Rows: ")


def test_a_study_scored_every_chunk_reads_its_last_five_at_the_kept_chunks():
    """wide_levers scored every chunk; its table reads the last five at the chunks a `wide` run
    keeps (8, 10, …, 16). The bound-0.01 seed 0 fell to 0 % at chunk 7 and 72.7 % at chunk 15,
    neither kept: its lowest of the last five is 99.7 %, and its variant meets the target on
    every seed."""
    lines = results_page.components("wide_levers")
    row = next(x for x in lines if x.startswith("| cerebellar bound 0.01 |"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[1] == "3 of 3"
    assert cells[4] == "99.7 / 100.0 / 100.0 %"
    # it selected no checkpoint, so its table has no column for one; a study that did keeps it
    assert len(cells) == 6 and "selected checkpoint" not in lines[0]
    assert "selected checkpoint" in results_page.components("components_full")[0]


def test_a_comparison_reads_each_systems_seeds_from_its_own_study():
    """The GPU comparison takes BG–CB's rows from the wide preset's study and Brax's from its
    own: one row a system, its seeds in order; a bar not reached shows the curve's best share,
    a time from kept checkpoints is marked as an upper bound."""
    lines = results_page.baselines(results_page.BASELINES_GPU)
    rows = {c[0]: c for c in ([x.strip() for x in r.strip("|").split("|")]
                              for r in lines[2:] if r.startswith("|"))}
    assert list(rows) == ["BG–CB, `wide` preset, H200", "Brax PPO, H200", "Brax SAC, H200",
                          "BG–CB, `wide` preset, H100", "Brax SAC, H100"]
    assert rows["Brax SAC, H100"][1] == rows["BG–CB, `wide` preset, H100"][1] == "2"
    bgcb, ppo = rows["BG–CB, `wide` preset, H200"], rows["Brax PPO, H200"]
    assert bgcb[1] == ppo[1] == "0 / 1 / 2"
    assert bgcb[4] == "≤ 146 / ≤ 153 / ≤ 144" and bgcb[7] == "100.0 / 100.0 / 100.0"
    assert ppo[4].split(" / ")[1] == "– (best 98.8 %)"
    assert "study=wide_preset (run=wide preset (cerebellar bound 0.001) on one H200 / " \
           "wide preset (cerebellar bound 0.001) on one H100); " \
           "baselines_gpu (run=PPO-H200 / SAC-H200 / SAC-H100)" in lines[-1]
    # the CPU comparison keeps its best error where 3 mm was not reached
    cpu = results_page.baselines(results_page.BASELINES_CPU)
    assert "– (best 23.6 mm)" in next(r for r in cpu if r.startswith("| Brax PPO |"))
