"""Learning curves of every agent of a sweep (``experiments.studies.sweep``'s OUT.json).

Five panels against environment steps per agent: mean and median final error on the fixed
evaluation pairs (log scale, 3 mm line), success rate, critic loss (log scale), α. One colour
per variant (and file, when several sweeps are given), one line style per seed.

    python -m experiments.figures.plot_sweep sweep_results.json \\
        --out curves.png
    python -m experiments.figures.plot_sweep A.json B.json --x updates --out curves.png
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import tyro  # noqa: E402

from experiments.common import at_least_one, cli, parse  # noqa: E402

PANELS = (("eval_error_mm", "mean final error, mm", "log"),
          ("eval_median_mm", "median final error, mm", "log"),
          ("eval_success_rate", "success ≤ 3 mm", "linear"),
          ("critic_loss", "critic loss", "log"),
          ("alpha_state", "α", "log"))
STYLES = ("-", "--", ":", "-.")


@dataclass(frozen=True)
class PlotSweepArgs:
    """Options of ``python -m experiments.figures.plot_sweep``."""

    sweep_json: tyro.conf.Positional[tuple[str, ...]]
    """OUT.json files written by ``python -m experiments.studies.sweep``."""
    out: str = "sweep_curves.png"
    """Output image."""
    title: str | None = None
    """Figure title (default: the sweep's agents, preset, device and run time)."""
    x: Literal["env_steps", "updates"] = "env_steps"
    """Horizontal axis, per agent."""


def _x_per_chunk(info: dict, x: str) -> int:
    """Environment steps or updates (every iteration's n_g, learning starts ignored) per
    agent and chunk."""
    repeat = info.get("config", {}).get("env", {}).get("action_repeat", 1)
    steps = info["iters_per_chunk"] * info["num_envs"] * repeat
    return steps if x == "env_steps" else info["iters_per_chunk"] * info["updates_per_iter"]


def plot(paths: list[str], out: str, title: str | None = None, x: str = "env_steps") -> None:
    """One sweep's agents, or several sweeps' (labelled by file stem, coloured per variant
    and file) on one axis: environment steps or updates per agent."""
    runs = [(Path(p).stem, json.loads(Path(p).read_text())) for p in paths]
    colours = list(dict.fromkeys((name, r["variant"]) for name, d in runs for r in d["rows"]))
    seeds = list(dict.fromkeys(r["seed"] for _, d in runs for r in d["rows"]))
    fig, axes = plt.subplots(len(PANELS), 1, figsize=(7, 2.2 * len(PANELS)), sharex=True)
    for name, data in runs:
        per_chunk = _x_per_chunk(data["info"], x)
        for r in data["rows"]:
            colour = f"C{colours.index((name, r['variant'])) % 10}"
            style = STYLES[seeds.index(r["seed"]) % len(STYLES)]
            label = f"{r['variant']} (seed {r['seed']})"
            label = label if len(runs) == 1 else f"{name}: {label}"
            for ax, (key, _, _) in zip(axes, PANELS, strict=True):
                y = np.asarray(r["curves"].get(key, []), float)
                ax.plot(per_chunk * np.arange(1, len(y) + 1), y, style, color=colour, lw=1.2,
                        label=label)
    for ax, (key, label, scale) in zip(axes, PANELS, strict=True):
        ax.set_ylabel(label)
        ax.set_yscale(scale)
        ax.grid(alpha=0.3)
        if key in ("eval_error_mm", "eval_median_mm"):
            ax.axhline(3.0, color="k", lw=0.8, ls=":")
    axes[0].legend(fontsize=7, ncol=2)
    axes[-1].set_xlabel("environment steps per agent" if x == "env_steps"
                        else "updates per agent")
    info = runs[0][1]["info"]
    hw = info["hardware"]
    default = (f"sweep: {info['agents']} agents, preset {info['preset']}, {hw['jax_device']}, "
               f"{info['run_s']:.0f} s" if len(runs) == 1
               else f"{len(runs)} sweeps, {hw['jax_device']}")
    fig.suptitle(title or default, fontsize=10)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    print(f"wrote {out}")


def main(argv: list[str] | None = None) -> None:
    args = parse(PlotSweepArgs, argv, "python -m experiments.figures.plot_sweep", __doc__)
    at_least_one("sweep_json", args.sweep_json)
    plot(list(args.sweep_json), args.out, args.title, args.x)


if __name__ == "__main__":
    cli(main)
