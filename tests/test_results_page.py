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
