"""Learning curves of every agent of a sweep (``experiments.studies.sweep``'s OUT.json, or the
committed per-chunk table ``experiments/results/curves.csv.gz``).

Five panels against environment steps per agent: mean and median final error on the fixed
evaluation pairs (log scale, 3 mm line), success rate, critic loss (log scale), α. One colour
per variant (and source, when several are given), one line style per seed.

A source is a sweep's OUT.json or ``[LABEL=]TABLE#key=value,...``: TABLE a per-chunk table, the
filter selecting its rows (``experiments.tools.results_data``); each (study, run, agent) it
selects is one agent, its x the table's ``env_steps`` (or ``updates``: the column where the
run logged it, else the chunk times the iterations per chunk and updates per iteration that
``throughput.csv`` beside the table holds for that sweep, rows with study=sweep, case=RUN).

    python -m experiments.figures.plot_sweep sweep_results.json \\
        --out curves.png
    python -m experiments.figures.plot_sweep A.json B.json --x updates --out curves.png
    python -m experiments.figures.plot_sweep "N = 128=experiments/results/curves.csv.gz#run=N128" \\
        "N = 16=experiments/results/curves.csv.gz#run=N16-lr" --x updates --out curves.png
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import tyro  # noqa: E402

from experiments.common import at_least_one, cli, parse  # noqa: E402
from experiments.tools import results_data  # noqa: E402

PANELS = (("eval_error_mm", "mean final error, mm", "log"),
          ("eval_median_mm", "median final error, mm", "log"),
          ("eval_success_rate", "success ≤ 3 mm", "linear"),
          ("critic_loss", "critic loss", "log"),
          ("alpha_state", "α", "log"))
STYLES = ("-", "--", ":", "-.")


@dataclass(frozen=True)
class PlotSweepArgs:
    """Options of ``python -m experiments.figures.plot_sweep``."""

    sweeps: tyro.conf.Positional[tuple[str, ...]]
    """OUT.json files written by ``python -m experiments.studies.sweep``, or
    ``[LABEL=]curves.csv.gz#key=value,...``."""
    out: str = "sweep_curves.png"
    """Output image."""
    title: str | None = None
    """Figure title (default: the sweep's agents, preset, device and run time)."""
    x: Literal["env_steps", "updates"] = "env_steps"
    """Horizontal axis, per agent."""


def _x_per_chunk(info: dict, x: str) -> int:
    """Environment steps or updates (every iteration's n_g, learning starts ignored) per
    agent and chunk."""
    steps = info["iters_per_chunk"] * info["num_envs"]
    return steps if x == "env_steps" else info["iters_per_chunk"] * info["updates_per_iter"]


def _from_json(path: str) -> dict:
    """A sweep OUT.json as a source: its agents' curves, x from its info."""
    data = json.loads(Path(path).read_text())
    info = data["info"]
    agents = []
    for r in data["rows"]:
        n = len(next(iter(r["curves"].values()), []))
        chunks = np.arange(1, n + 1)
        agents.append({"variant": r["variant"], "seed": r["seed"], "curves": r["curves"],
                       "env_steps": _x_per_chunk(info, "env_steps") * chunks,
                       "updates": _x_per_chunk(info, "updates") * chunks})
    hw = info["hardware"]
    return {"name": Path(path).stem, "agents": agents, "device": hw["jax_device"],
            "title": f"sweep: {info['agents']} agents, preset {info['preset']}, "
                     f"{hw['jax_device']}, {info['run_s']:.0f} s"}


def _updates_per_chunk(table: Path, run) -> float | None:
    """Updates per agent and chunk of a sweep in the ``throughput.csv`` beside ``table``."""
    path = table.with_name("throughput.csv")
    if not path.is_file():
        return None
    got = {r["quantity"]: r["value"] for r in results_data.matching(
        results_data.read_csv(path), {"study": "sweep", "case": run})}
    if "iters_per_chunk" not in got or "updates_per_iter" not in got:
        return None
    return got["iters_per_chunk"] * got["updates_per_iter"]


def _from_table(spec: str) -> dict:
    """``[LABEL=]TABLE#FILTER`` as a source: each (study, run, agent) selected is an agent."""
    head, _, where = spec.partition("#")
    label, sep, path = head.rpartition("=")
    rows = results_data.matching(results_data.read_csv(path), results_data.parse_filter(where))
    if not rows:
        raise SystemExit(f"plot_sweep: {spec!r}: the filter {where!r} selects no row")
    agents, runs = [], []
    for (_, run, _), items in results_data.groups(rows, ("study", "run", "agent")).items():
        items = sorted(items, key=lambda r: r["env_steps"])
        runs.append(run)
        keys = {k for r in items for k, v in r.items() if v is not None}
        curves = {k: [math.nan if r.get(k) is None else r[k] for r in items]
                  for k, _, _ in PANELS if k in keys}
        if "updates" in keys:
            updates = np.array([math.nan if r.get("updates") is None else r["updates"]
                                for r in items], float)
        else:
            per_chunk = _updates_per_chunk(Path(path), run)
            updates = (np.array([r["chunk"] for r in items], float) * per_chunk
                       if per_chunk is not None else None)
        agents.append({"variant": items[0].get("variant") or run,
                       "seed": items[0].get("seed"), "curves": curves,
                       "env_steps": np.array([r["env_steps"] for r in items], float),
                       "updates": updates})
    device = rows[0].get("device") or "?"
    name = label if sep else ", ".join(map(str, dict.fromkeys(runs)))
    return {"name": name, "agents": agents, "device": device,
            "title": f"{name}: {len(agents)} agent{'s' if len(agents) > 1 else ''}, {device}"}


def load(spec: str) -> dict:
    """One source: a sweep OUT.json or a table with a filter."""
    is_table = spec.partition("#")[0].endswith((".csv", ".csv.gz"))
    return _from_table(spec) if is_table else _from_json(spec)


def plot(paths: list[str], out: str, title: str | None = None, x: str = "env_steps") -> None:
    """One sweep's agents, or several sweeps' (labelled by file stem or LABEL, coloured per
    variant and source) on one axis: environment steps or updates per agent."""
    runs = [load(p) for p in paths]
    colours = list(dict.fromkeys((r["name"], a["variant"]) for r in runs for a in r["agents"]))
    seeds = list(dict.fromkeys(a["seed"] for r in runs for a in r["agents"]))
    fig, axes = plt.subplots(len(PANELS), 1, figsize=(7, 2.2 * len(PANELS)), sharex=True)
    for run in runs:
        for a in run["agents"]:
            if a[x] is None:
                raise SystemExit(f"plot_sweep: {run['name']}: no {x} for its agents")
            colour = f"C{colours.index((run['name'], a['variant'])) % 10}"
            style = STYLES[seeds.index(a["seed"]) % len(STYLES)]
            label = f"{a['variant']} (seed {a['seed']})"
            label = label if len(runs) == 1 else f"{run['name']}: {label}"
            for ax, (key, _, _) in zip(axes, PANELS, strict=True):
                y = np.asarray(a["curves"].get(key, []), float)
                ax.plot(a[x][:len(y)], y, style, color=colour, lw=1.2, label=label)
    for ax, (key, label, scale) in zip(axes, PANELS, strict=True):
        ax.set_ylabel(label)
        ax.set_yscale(scale)
        ax.grid(alpha=0.3)
        if key in ("eval_error_mm", "eval_median_mm"):
            ax.axhline(3.0, color="k", lw=0.8, ls=":")
    axes[0].legend(fontsize=7, ncol=2)
    axes[-1].set_xlabel("environment steps per agent" if x == "env_steps"
                        else "updates per agent")
    default = (runs[0]["title"] if len(runs) == 1
               else f"{len(runs)} sweeps, {', '.join(dict.fromkeys(r['device'] for r in runs))}")
    fig.suptitle(title or default, fontsize=10)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
    print(f"wrote {out}")


def main(argv: list[str] | None = None) -> None:
    args = parse(PlotSweepArgs, argv, "python -m experiments.figures.plot_sweep", __doc__)
    at_least_one("sweeps", args.sweeps)
    plot(list(args.sweeps), args.out, args.title, args.x)


if __name__ == "__main__":
    cli(main)
