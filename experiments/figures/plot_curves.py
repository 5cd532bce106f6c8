"""Learning curves of one or more runs, like the paper's Figs. 6, 7, 9 and 10.

Five panels against environment steps, read from each run's ``metrics.jsonl`` (one line per
chunk) or from the committed per-chunk table ``experiments/results/curves.csv.gz``: episode
return (mean over the training episodes that ended in the chunk; chunks where none ended are
left out; the mean reward per step on a twin axis for a run with no finished episode); final
distance error in mm on the fixed evaluation pairs (``eval_error_mm``, log scale) with the
3 mm success line and the training episodes' error dotted; policy entropy H(π) solid with the
target entropy H* dashed; the dopamine proportion ρ; the temperature α. Several runs overlay,
one colour each. The legend gives each run's wall-clock where it was recorded.

A RUN is

- a run directory (holding ``metrics.jsonl``; the wall-clock from ``timing.jsonl`` beside it),
- a metrics file itself (for ``metricsX.jsonl`` the timing is read from ``timingX.jsonl``), or
- ``[LABEL=]TABLE#key=value,...``: TABLE a per-chunk table (``curves.csv.gz``), the filter
  selecting its rows (``experiments.tools.results_data``); each (study, run, agent) it selects
  is one curve, the wall-clock its ``elapsed_s`` column.

    python -m experiments.figures.plot_curves runs/probe2 runs/cpu-probe --out curves.png
    python -m experiments.figures.plot_curves A/metrics.jsonl B/metrics.jsonl --labels paper scaled
    python -m experiments.figures.plot_curves "experiments/results/curves.csv.gz#run=P9" \\
        "experiments/results/curves.csv.gz#run=P13" runs/mine --out curves.png
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import tyro  # noqa: E402
from matplotlib.ticker import FuncFormatter  # noqa: E402

from bgcb_jax.config import ConfigError  # noqa: E402
from bgcb_jax.training.rundir import read_jsonl  # noqa: E402
from experiments.common import at_least_one, cli, parse  # noqa: E402
from experiments.tools import results_data  # noqa: E402


@dataclass(frozen=True)
class PlotCurvesArgs:
    """Options of ``python -m experiments.figures.plot_curves``."""

    runs: tyro.conf.Positional[tuple[str, ...]]
    """Run directories, metrics .jsonl files or ``[LABEL=]curves.csv.gz#key=value,...``."""
    labels: tuple[str, ...] | None = None
    """One legend label per RUN (default: each run's name; a table's curves add theirs)."""
    out: str = "curves.png"
    """Output image (png, pdf, svg)."""
    title: str | None = None
    """Figure title (default: none)."""
    threshold_mm: float = 3.0
    """Success line, mm."""
    dpi: int = 110
    """Resolution of the image."""
    smooth: int = 1
    """Running mean over this many chunks (raw drawn faint); 1 = raw."""


def resolve(run: str) -> tuple[Path, Path | None, str]:
    """(metrics file, timing file or None, default label) of a run dir or metrics file."""
    p = Path(run)
    if p.is_dir():
        metrics, timing, label = p / "metrics.jsonl", p / "timing.jsonl", p.name
    else:
        metrics = p
        name = p.name
        timing = p.with_name(name.replace("metrics", "timing", 1)) if "metrics" in name else None
        stem = p.stem
        label = (stem if stem != "metrics" else p.parent.name) or str(p)
    if not metrics.is_file():
        raise SystemExit(f"plot_curves: {run!r}: no metrics file at {metrics}")
    if timing is not None and not timing.is_file():
        timing = None
    return metrics, timing, label


def column(rows: list[dict], key: str, mask: np.ndarray | None = None) -> np.ndarray:
    """``key`` of every row as floats (NaN where a row lacks it or holds None)."""
    v = np.array([math.nan if r.get(key) is None else float(r[key]) for r in rows], dtype=float)
    if mask is not None:
        v = np.where(mask, v, math.nan)
    return v


def _series(rows: list[dict], label: str) -> dict:
    """The panels' series of one run's chunks (metrics lines or table rows)."""
    rows = sorted(rows, key=lambda r: r["env_steps"])
    # Chunks in which no training episode ended log episode_return = 0: leave them out.
    episodes = column(rows, "train_episodes")
    ended = episodes > 0 if np.isfinite(episodes).any() else None
    return {
        "label": label,
        "steps": column(rows, "env_steps"),
        "episode_return": column(rows, "episode_return", ended),
        "reward_mean": column(rows, "reward_mean"),
        "eval_error_mm": column(rows, "eval_error_mm"),
        "train_final_error_mm": column(rows, "train_final_error_mm", ended),
        "eval_success_rate": column(rows, "eval_success_rate"),
        "policy_entropy": column(rows, "policy_entropy"),
        "target_entropy": column(rows, "target_entropy"),
        "rho": column(rows, "rho_state"),
        "alpha": column(rows, "alpha_state"),
        "elapsed_s": None,
    }


def load_run(run: str, label: str | None = None) -> dict:
    """The series of a run directory or metrics file."""
    mpath, tpath, default = resolve(run)
    rows = read_jsonl(mpath)
    if not rows:
        raise SystemExit(f"plot_curves: {mpath} is empty")
    run_d = _series(rows, label or default)
    if tpath is not None:
        t = read_jsonl(tpath)
        if t:
            run_d["elapsed_s"] = float(t[-1]["elapsed_s"])
    return run_d


def is_table(spec: str) -> bool:
    """Whether ``spec`` names a tidy table (``[LABEL=]PATH.csv[.gz][#FILTER]``)."""
    return spec.partition("#")[0].endswith((".csv", ".csv.gz"))


def load_table(spec: str, label: str | None = None) -> list[dict]:
    """The series of each (study, run, agent) that ``[LABEL=]TABLE#key=value,...`` selects;
    labelled by LABEL (or ``label``), else by the run (a sweep agent's variant and seed
    added), with a suffix where one label covers several curves."""
    head, _, where = spec.partition("#")
    given, sep, path = head.rpartition("=")
    label = label or (given if sep else None)
    if not Path(path).is_file():
        raise SystemExit(f"plot_curves: {spec!r}: no table at {path}")
    rows = results_data.matching(results_data.read_csv(path), results_data.parse_filter(where))
    if not rows:
        raise SystemExit(f"plot_curves: {spec!r}: the filter {where!r} selects no row")
    runs = results_data.groups(rows, ("study", "run", "agent"))
    out = []
    for (_, run, agent), items in runs.items():
        name = str(run) if agent is None else (
            f"{run}: {items[0].get('variant')} (seed {items[0].get('seed')})")
        name = name if label is None else label if len(runs) == 1 else f"{label}, {name}"
        r = _series(items, name)
        elapsed = [x["elapsed_s"] for x in items if x.get("elapsed_s") is not None]
        r["elapsed_s"] = float(max(elapsed)) if elapsed else None
        out.append(r)
    return out


def load(spec: str, label: str | None = None) -> list[dict]:
    """The curves of one RUN: a run directory, a metrics file or a table with a filter."""
    return load_table(spec, label) if is_table(spec) else [load_run(spec, label)]


def _steps_fmt(v, _pos) -> str:
    for div, suf in ((1e9, "G"), (1e6, "M"), (1e3, "k")):
        if abs(v) >= div:
            return f"{v / div:g}{suf}"
    return f"{v:g}"


def smooth(y: np.ndarray, k: int) -> np.ndarray:
    """Centred running mean over ``k`` points (NaN-aware, shrinking at the ends)."""
    if k <= 1:
        return y
    ok = np.isfinite(y)
    kern = np.ones(k)
    num = np.convolve(np.where(ok, y, 0.0), kern, mode="same")
    den = np.convolve(ok.astype(float), kern, mode="same")
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(den > 0, num / den, math.nan)


def _line(ax, x, y, k: int, **kw) -> None:
    """Finite points joined (sparse series such as episode return stay visible); with
    ``k`` > 1 the raw series is drawn faint under its running mean."""
    ok = np.isfinite(y)
    if not ok.any():
        return
    x, y = x[ok], y[ok]
    if k > 1:
        raw = {**kw, "lw": 0.6, "alpha": 0.22, "label": None}
        ax.plot(x, y, **raw)
        y = smooth(y, k)
    ax.plot(x, y, **kw)


def plot(runs: list[dict], out: str, title: str | None = None, threshold_mm: float = 3.0,
         dpi: int = 110, k: int = 1) -> None:
    fig, axes = plt.subplots(5, 1, figsize=(8.5, 13), sharex=True,
                             gridspec_kw={"height_ratios": [1.2, 1.4, 1.2, 1, 1]})
    ax_ret, ax_err, ax_ent, ax_rho, ax_alpha = axes
    # Mean reward per step on a twin axis only where a run has no episode returns (e.g. a
    # run shorter than one episode); it otherwise just repeats the return, more noisily.
    need_rew = [not np.isfinite(r["episode_return"]).any() for r in runs]
    ax_rew = ax_ret.twinx() if any(need_rew) else None
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for i, r in enumerate(runs):
        c = colors[i % len(colors)]
        x = r["steps"]
        lab = r["label"]
        if r["elapsed_s"] is not None:
            lab += f" ({r['elapsed_s'] / 60:.1f} min, {x[-1]:,.0f} steps)"
        # Episode returns exist only for chunks where episodes ended: smooth over episodes,
        # not chunks, so the same window means the same thing for every series.
        ke = max(1, round(k * np.isfinite(r["episode_return"]).mean()))
        _line(ax_ret, x, r["episode_return"], ke, color=c, lw=1.3, marker="." if ke == 1
              and len(x) < 60 else None, label=lab)
        if need_rew[i]:
            _line(ax_rew, x, r["reward_mean"], k, color=c, lw=0.9, ls=":")
        _line(ax_err, x, r["eval_error_mm"], k, color=c, lw=1.3)
        _line(ax_err, x, r["train_final_error_mm"], ke, color=c, lw=0.9, ls=":")
        _line(ax_ent, x, r["policy_entropy"], k, color=c, lw=1.3)
        _line(ax_ent, x, r["target_entropy"], 1, color=c, lw=1.0, ls="--", alpha=0.9)
        _line(ax_rho, x, r["rho"], 1, color=c, lw=1.3)
        _line(ax_alpha, x, r["alpha"], k, color=c, lw=1.3)

    ax_ret.set_ylabel("episode return")
    if ax_rew is not None:
        ax_rew.set_ylabel("mean reward / step (dotted)")
    ax_ret.legend(loc="best", fontsize=8, framealpha=0.85)
    sub = f" (running mean over {k} chunks)" if k > 1 else ""
    ax_ret.set_title((title or "Learning curves") + sub, fontsize=11)

    ax_err.set_yscale("log")
    ax_err.axhline(threshold_mm, color="k", lw=0.9, ls="--")
    ax_err.text(0.01, threshold_mm, f" {threshold_mm:g} mm", transform=ax_err.get_yaxis_transform(),
                va="bottom", fontsize=8)
    ax_err.set_ylabel("final distance error, mm")
    ax_err.text(0.99, 0.3, "solid: eval pairs (deterministic policy)\n"
                "dotted: training episodes (stochastic)", transform=ax_err.transAxes,
                ha="right", va="bottom", fontsize=7.5)
    lo = np.nanmin([np.nanmin(r["eval_error_mm"]) for r in runs])
    if np.isfinite(lo):
        ax_err.set_ylim(bottom=min(threshold_mm / 2, lo / 1.5))

    ax_ent.set_ylabel("entropy, nats")
    ax_ent.text(0.99, 0.03, "solid: H(π)   dashed: target H*", transform=ax_ent.transAxes,
                ha="right", va="bottom", fontsize=7.5)
    ax_rho.set_ylabel("dopamine proportion ρ")
    ax_alpha.set_ylabel("temperature α")
    ax_alpha.set_xlabel("environment steps")
    ax_alpha.xaxis.set_major_formatter(FuncFormatter(_steps_fmt))
    for ax in axes:
        ax.grid(True, alpha=0.3, which="both" if ax is ax_err else "major")
    fig.tight_layout()
    fig.savefig(out, dpi=dpi)
    plt.close(fig)


def main(argv: list[str] | None = None) -> None:
    args = parse(PlotCurvesArgs, argv, "python -m experiments.figures.plot_curves", __doc__)
    at_least_one("runs", args.runs)
    if args.labels is not None and len(args.labels) != len(args.runs):
        raise ConfigError(f"labels: got {len(args.labels)} labels; allowed: one per run "
                          f"({len(args.runs)})")
    labels = args.labels or [None] * len(args.runs)
    runs = [c for r, lab in zip(args.runs, labels, strict=True) for c in load(r, lab)]
    plot(runs, args.out, args.title, args.threshold_mm, args.dpi, args.smooth)
    for r in runs:
        last = np.flatnonzero(np.isfinite(r["eval_error_mm"]))
        err = f"{r['eval_error_mm'][last[-1]]:.1f} mm" if last.size else "n/a"
        print(f"{r['label']}: {len(r['steps'])} chunks, {r['steps'][-1]:,.0f} env steps, "
              f"last eval error {err}, ρ {r['rho'][-1]:.4f}")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    cli(main)
