"""Time-to-accuracy curves: mean final error on the held-out pairs against wall-clock.

Reads ``experiments.baselines.time_to_accuracy``'s OUT.json files (a live run's curve, or the
checkpoints of ``--score-run``), or the runs of the committed table ``tta.csv`` as
``PATH#run=RUN``, and draws them on one log-log axis with the 10, 5 and 3 mm thresholds; each
curve's label is the file's stem (the table's run) unless given as ``LABEL=PATH``.

    python -m experiments.figures.plot_tta "gpu H200=experiments/results/tta.csv#run=G2" \\
        "SB3 CPU=experiments/results/tta.csv#run=SB3-paper" --out docs/time_to_accuracy.png
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import tyro  # noqa: E402

from bgcb_jax.config import ConfigError  # noqa: E402
from experiments.common import THRESHOLDS_MM, at_least_one, cli, parse  # noqa: E402
from experiments.tools import results_data  # noqa: E402


@dataclass(frozen=True)
class PlotTTAArgs:
    """Options of ``python -m experiments.figures.plot_tta``."""

    files: tyro.conf.Positional[tuple[str, ...]]
    """``[LABEL=]PATH`` of each time_to_accuracy output drawn."""
    out: str = "time_to_accuracy.png"
    """Output image."""
    title: str | None = None
    """Figure title (default: none)."""


def load(spec: str) -> tuple[str, list[dict]]:
    """``LABEL=PATH`` or ``PATH`` → (label, curve), each point with the number of held-out
    pairs it scored (``pairs``) where the source records it; refuses a file with no curve."""
    head, _, where = spec.partition("#")
    label, sep, path = head.partition("=")
    if not sep:
        label, path = Path(head).stem, head
    if path.endswith((".csv", ".csv.gz")):
        rows = results_data.matching(results_data.read_csv(path),
                                     results_data.parse_filter(where))
        if not sep and rows:
            label = str(rows[0]["run"])
        curve = [{k: r.get(k) for k in ("elapsed_s", "env_steps", "error_mm", "pairs")}
                 for r in rows]
    else:
        res = json.loads(Path(path).read_text())
        curve = [{"pairs": res.get("pairs"), **c} for c in res.get("curve") or []]
    if not curve:
        raise ConfigError(f"files: {path!r} has no curve; allowed: a time_to_accuracy output")
    return label, curve


def plot(specs: list[str], out: str, title: str | None = None) -> None:
    plot_curves([load(spec) for spec in specs], out, title)


def plot_curves(curves: list[tuple[str, list[dict]]], out: str, title: str | None = None) -> None:
    """Draw ``[(label, curve)]`` (as :func:`load` returns them) to ``out``."""
    _save(figure(curves, title), out)


def plot_panels(named: list[tuple[str, list[tuple[str, list[dict]]]]], out: str,
                title: str | None = None) -> None:
    """Draw :func:`panels` of ``named`` to ``out``."""
    _save(panels(named, title), out)


def _save(fig: plt.Figure, out: str) -> None:
    fig.savefig(out, dpi=120)
    plt.close(fig)


def figure(curves: list[tuple[str, list[dict]]], title: str | None = None) -> plt.Figure:
    """The figure of :func:`plot_curves`: one panel of :func:`draw`."""
    return panels([(title or "", curves)])


def panels(named: list[tuple[str, list[tuple[str, list[dict]]]]],
           title: str | None = None) -> plt.Figure:
    """One panel of :func:`draw` for each ``(panel title, curves)`` of ``named``, side by side
    with their own axes (each machine's wall-clock its own), under ``title``."""
    fig, axes = plt.subplots(1, len(named), figsize=(7.5 * len(named), 4.5), squeeze=False)
    for ax, (name, curves) in zip(axes[0], named, strict=True):
        draw(ax, curves, name)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return fig


def draw(ax, curves: list[tuple[str, list[dict]]], title: str = "") -> None:
    """``[(label, curve)]`` on ``ax``, log-log with the thresholds: curves that share a label
    (a system's seeds) share its colour and its one legend entry. The axis names the number
    of held-out pairs where the curves share one, else each legend entry names its own (where
    its source records it)."""
    counts: dict[str, set] = {}
    for label, curve in curves:
        counts.setdefault(label, set()).update(c.get("pairs") for c in curve)
    shared = set().union(*counts.values())
    if len(shared) > 1:
        curves = [(label if None in counts[label] else f"{label} ({_pairs(counts[label])})",
                   curve) for label, curve in curves]
    colours: dict[str, str] = {}
    for label, curve in curves:
        first = label not in colours
        colour = colours.setdefault(label, f"C{len(colours) % 10}")
        t = [c["elapsed_s"] for c in curve]
        e = [c["error_mm"] for c in curve]
        ax.plot(t, e, marker="o" if len(t) < 10 else None, ms=4, lw=1.2, color=colour,
                label=label if first else None)
    for thr in THRESHOLDS_MM:
        ax.axhline(thr, color="grey", lw=0.7, ls=":")
        ax.text(1.0, thr, f"{thr:g} mm ", transform=ax.get_yaxis_transform(), ha="right",
                va="bottom", fontsize=7, color="grey", zorder=5,  # above the curves
                bbox={"facecolor": "white", "edgecolor": "none", "alpha": 0.8, "pad": 0.5})
    ax.set(xscale="log", yscale="log", xlabel="wall-clock, s (compile included)",
           ylabel=f"mean final error, {_pairs(shared)} (mm)", title=title)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3, which="both")


def _pairs(counts: set) -> str:
    """"N held-out pairs" for one known count, else "held-out pairs"."""
    (n,) = counts if len(counts) == 1 else (None,)
    return f"{n} held-out pairs" if n is not None else "held-out pairs"


def main(argv: list[str] | None = None) -> None:
    args = parse(PlotTTAArgs, argv, "python -m experiments.figures.plot_tta", __doc__)
    at_least_one("files", args.files)
    plot(list(args.files), args.out, args.title)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    cli(main)
