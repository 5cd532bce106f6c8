"""Learning curves of every agent of a sweep (``experiments/sweep.py``'s OUT.json).

Five panels against environment steps per agent: mean and median final error on the fixed
evaluation pairs (log scale, 3 mm line), success rate, critic loss (log scale), α. One colour
per variant, one line style per seed.

    python experiments/plot_sweep.py experiments/results/study_cpu_bonus.json --out curves.png
"""

from __future__ import annotations

import argparse
import json

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

PANELS = (("eval_error_mm", "mean final error, mm", "log"),
          ("eval_median_mm", "median final error, mm", "log"),
          ("eval_success_rate", "success ≤ 3 mm", "linear"),
          ("critic_loss", "critic loss", "log"),
          ("alpha_state", "α", "log"))
STYLES = ("-", "--", ":", "-.")


def plot(path: str, out: str, title: str | None = None) -> None:
    data = json.loads(open(path).read())
    info, rows = data["info"], data["rows"]
    steps_per_chunk = info["iters_per_chunk"] * info["num_envs"]
    variants = list(dict.fromkeys(r["variant"] for r in rows))
    seeds = list(dict.fromkeys(r["seed"] for r in rows))
    fig, axes = plt.subplots(len(PANELS), 1, figsize=(7, 2.2 * len(PANELS)), sharex=True)
    for r in rows:
        colour = f"C{variants.index(r['variant'])}"
        style = STYLES[seeds.index(r["seed"]) % len(STYLES)]
        for ax, (key, _, _) in zip(axes, PANELS, strict=True):
            y = np.asarray(r["curves"].get(key, []), float)
            x = steps_per_chunk * np.arange(1, len(y) + 1)
            ax.plot(x, y, style, color=colour, lw=1.2,
                    label=f"{r['variant']} (seed {r['seed']})")
    for ax, (key, label, scale) in zip(axes, PANELS, strict=True):
        ax.set_ylabel(label)
        ax.set_yscale(scale)
        ax.grid(alpha=0.3)
        if key in ("eval_error_mm", "eval_median_mm"):
            ax.axhline(3.0, color="k", lw=0.8, ls=":")
    axes[0].legend(fontsize=7, ncol=2)
    axes[-1].set_xlabel("environment steps per agent")
    hw = info["hardware"]
    fig.suptitle(title or f"sweep: {info['agents']} agents, preset {info['preset']}, "
                 f"{hw['jax_device']}, {info['run_s']:.0f} s", fontsize=10)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    print(f"wrote {out}")


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("sweep_json", help="OUT.json written by experiments/sweep.py")
    p.add_argument("--out", default="sweep_curves.png")
    p.add_argument("--title", default=None)
    args = p.parse_args(argv)
    plot(args.sweep_json, args.out, args.title)


if __name__ == "__main__":
    main()
