"""The paper-reading study: its table is what the committed per-chunk logs give, and
docs/results.md shows that table as it is."""

from pathlib import Path

import pytest

from bgcb_jax.config import ConfigError
from experiments.studies import paper_reading

ROOT = Path(__file__).resolve().parents[1]


def test_results_page_shows_the_table_of_the_committed_runs(monkeypatch):
    monkeypatch.chdir(ROOT)
    text = paper_reading.main([])
    lines = text.splitlines()
    # 2 cerebellar steps × (2 readings of H*_max with the clip, the soft bound) × 3 seeds
    assert len(lines) == 2 + 18
    readings = {ln.split("|")[1].strip() for ln in lines[2:]}
    assert readings == {"adam/uniform", "adam/squashed", "sgd/uniform", "sgd/squashed",
                        "adam/uniform/soft", "sgd/uniform/soft"}
    assert text in (ROOT / "docs" / "results.md").read_text()


def test_an_add_without_its_run_directory_is_refused():
    with pytest.raises(ConfigError, match="add: got 'adam'"):
        paper_reading.main(["--add", "adam"])
