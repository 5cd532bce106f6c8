"""The committed results as tables: readers of the tidy files under ``experiments/results/``.

Each file is one table, one row per observation (CSV; ``.csv.gz`` for the per-chunk logs):

- ``evals.csv``: one row per policy × checkpoint × protocol, from ``python -m bgcb_jax.eval``
  of a trainer run and from a sweep's held-out evaluations (``sweep.py``'s ``TIDY_FIELDS``,
  with the study, the run's label and the name of the evaluation in front);
- ``curves.csv.gz``: one row per run (or sweep agent) × chunk, every value its
  ``metrics.jsonl`` (or a sweep's curves) logged after that chunk, with the chunk's
  wall-clock where it was recorded;
- ``tta.csv``: one row per time-to-accuracy run × held-out evaluation;
- ``throughput.csv``: one row per benchmark case × quantity;
- ``failures.csv``, ``flips.csv``, ``robustness.csv``: ``experiments.studies.failure_modes`` and
  ``experiments.studies.robustness`` outputs, one row per run × group (× level).

A cell that is empty reads as None, a number as int or float, anything else as the string.
"""

from __future__ import annotations

import csv
import gzip
import io
from pathlib import Path

RESULTS = Path("experiments") / "results"


def _value(text: str):
    if text == "":
        return None
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text


def open_text(path: str | Path) -> io.TextIOBase:
    """A text stream of ``path``, gzip-decompressed when its name ends in ``.gz``."""
    path = Path(path)
    if path.suffix == ".gz":
        return gzip.open(path, "rt", newline="")
    return open(path, newline="")


def read_csv(path: str | Path) -> list[dict]:
    """Every row of a tidy CSV (or ``.csv.gz``) with typed cells."""
    with open_text(path) as f:
        return [{k: _value(v) for k, v in row.items()} for row in csv.DictReader(f)]


def matching(rows: list[dict], where: dict) -> list[dict]:
    """The rows whose cells equal ``where``'s values (compared as text)."""
    return [r for r in rows if all(str(r.get(k)) == str(v) for k, v in where.items())]


def parse_filter(text: str | None) -> dict:
    """``key=value,key=value`` → a dict; a bare word is ``variant=word`` (a sweep's spec)."""
    out = {}
    for part in filter(None, (text or "").split(",")):
        key, sep, value = part.partition("=")
        out.update({key: value} if sep else {"variant": key})
    return out


def groups(rows: list[dict], keys: tuple[str, ...]) -> dict[tuple, list[dict]]:
    """Rows grouped by the cells of ``keys``, in first-seen order."""
    out: dict[tuple, list[dict]] = {}
    for r in rows:
        out.setdefault(tuple(r.get(k) for k in keys), []).append(r)
    return out
