"""The tidy-table helpers: typed cells, filters, and byte-reproducible gzip."""

from __future__ import annotations

import gzip
from pathlib import Path

from experiments.tools import results_data

CURVES = Path(__file__).resolve().parents[1] / "experiments" / "results" / "curves.csv.gz"


def test_written_tables_read_back_typed_and_gzip_bytes_do_not_depend_on_time(tmp_path):
    rows = [{"run": "P9", "chunk": 1, "eval_error_mm": 12.5, "note": None},
            {"run": "P9", "chunk": 2, "eval_error_mm": 3.25, "note": "alone"}]
    a, b = tmp_path / "a.csv.gz", tmp_path / "b" / "c.csv.gz"
    b.parent.mkdir()
    results_data.write_csv(a, rows)
    results_data.write_csv(b, rows)  # another name, another moment: the same bytes
    assert a.read_bytes() == b.read_bytes()
    assert a.read_bytes()[4:8] == b"\0\0\0\0"  # gzip header mtime
    assert results_data.read_csv(a) == rows
    assert results_data.matching(results_data.read_csv(a),
                                 results_data.parse_filter("run=P9,chunk=2")) == rows[1:]


def test_committed_curves_are_written_reproducibly(tmp_path):
    """curves.csv.gz is what write_text makes of its own text: rewriting it changes no byte."""
    data = CURVES.read_bytes()
    assert data[3] & 0x08 == 0 and data[4:8] == b"\0\0\0\0"  # no file name, mtime 0
    results_data.write_text(tmp_path / "curves.csv.gz", gzip.decompress(data).decode())
    assert (tmp_path / "curves.csv.gz").read_bytes() == data


def test_trainer_runs_replace_their_own_rows_in_the_curves_table(tmp_path):
    """add_runs writes every metrics.jsonl line of each run directory as a curves row (with the
    run's seed and the variant named), and a second add of the same study and run replaces
    those rows while other runs' stay."""
    import json

    results_data.write_csv(tmp_path / "curves.csv.gz",
                           [{"study": "other", "run": "X", "chunk": 1, "eval_error_mm": 9.0}])
    dirs = []
    for seed in (0, 1):
        d = tmp_path / f"s{seed}"
        d.mkdir()
        (d / "config.json").write_text(json.dumps({"seed": seed}))
        (d / "metrics.jsonl").write_text("".join(
            json.dumps({"chunk": c, "eval_error_mm": 100.0 - c - seed}) + "\n" for c in (1, 2)))
        dirs.append(d)
    for _ in range(2):
        assert results_data.add_runs(dirs, ["adam", "sgd"], "mech", "M", "cpu", tmp_path) == 4
    rows = results_data.read_csv(tmp_path / "curves.csv.gz")
    assert [(r["run"], r["variant"], r["seed"], r["chunk"]) for r in rows] == [
        ("X", None, None, 1), ("M", "adam", 0, 1), ("M", "adam", 0, 2), ("M", "sgd", 1, 1),
        ("M", "sgd", 1, 2)]
    assert rows[4]["eval_error_mm"] == 97.0 and rows[4]["device"] == "cpu"


def test_a_trainer_runs_config_diff_names_what_it_sets_apart_from_its_preset(tmp_path):
    """``trainer_diff``: the fields of a run's config.json that differ from its preset, dotted
    and sorted, the seed left to its own column; None for the preset itself."""
    import dataclasses
    import json

    from bgcb_jax import config as config_lib

    wide = config_lib.preset("wide")
    config_lib.save(dataclasses.replace(wide, seed=3), tmp_path / "config.json")
    assert results_data.trainer_diff(tmp_path) is None
    changed = dataclasses.replace(wide, seed=3, total_env_steps=32_768_000,
                                  agent=dataclasses.replace(wide.agent, rho_init=1.0))
    config_lib.save(changed, tmp_path / "config.json")
    assert json.loads(results_data.trainer_diff(tmp_path)) == {
        "agent.rho_init": 1.0, "total_env_steps": 32_768_000}
