"""Where a policy fails: its evaluation pairs split by outcome, start and target sector.

Runs the deterministic policy of a checkpoint on the 1000-pair protocol (the evaluation seed
of ``python -m bgcb_jax.eval``) and sorts the pairs into three classes by final error:
success (≤ the task's threshold, 3 mm), near miss (up to ``--far-mm``) and far off. For each
class it prints the share of pairs, its part of the mean error, where its starts and targets
lie (relative to the circle, in radii: x forward, y up), how far the path rises, and the
median distance to the target along the episode; then the failure rates by the start's and
the target's angular sector around the circle's centre.

    python -m experiments.failure_modes experiments/results/p5_run --out p5_failures.json
"""

from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np
import tyro

from bgcb_jax.eval import evaluate_checkpoint
from experiments.common import cli, parse

SECTORS_DEG = 45
TIMES = (0, 50, 100, 200, 300, 400, 500)


@dataclass(frozen=True)
class FailureModesArgs:
    """Options of ``python -m experiments.failure_modes``."""

    run: tyro.conf.Positional[str]
    """A run directory (its newest checkpoint) or RUN/checkpoints/STEP."""
    pairs: int = 1000
    """Evaluation pairs (those of ``python -m bgcb_jax.eval``)."""
    far_mm: float = 20.0
    """Near miss up to this error, mm; far off beyond."""
    out: str | None = None
    """Write the analysis as JSON here."""


def classify(error_mm: np.ndarray, threshold_mm: float, far_mm: float) -> dict[str, np.ndarray]:
    return {"success": error_mm <= threshold_mm,
            "near_miss": (error_mm > threshold_mm) & (error_mm <= far_mm),
            "far": error_mm > far_mm}


def sector_rates(rel: np.ndarray, fail: np.ndarray, far: np.ndarray) -> list[dict]:
    """Failure and far-off rates per angular sector of ``rel`` (positions in radii)."""
    ang = np.degrees(np.arctan2(rel[:, 1], rel[:, 0]))
    rows = []
    for lo in range(-180, 180, SECTORS_DEG):
        m = (ang >= lo) & (ang < lo + SECTORS_DEG)
        rows.append({"sector_deg": [lo, lo + SECTORS_DEG], "pairs": int(m.sum()),
                     "fail": float(fail[m].mean()) if m.any() else None,
                     "far": float(far[m].mean()) if m.any() else None})
    return rows


def _class_stats(m: np.ndarray, err, rel_s, rel_t, start_target_mm, top_rel, dist,
                 times) -> dict:
    """One class's share, part of the mean error and, when it has pairs, where they lie."""
    stats = {"share": float(m.mean()), "part_of_mean_mm": float(err[m].sum() / err.size)}
    if not m.any():
        return {**stats, "start_rel_mean": None, "target_rel_mean": None,
                "start_target_mm": None, "path_top_rel": None, "median_dist_mm_at_ms": None}
    return {**stats,
            "start_rel_mean": rel_s[m].mean(0).round(3).tolist(),
            "target_rel_mean": rel_t[m].mean(0).round(3).tolist(),
            "start_target_mm": float(start_target_mm[m].mean()),
            "path_top_rel": float(top_rel[m].mean()),
            "median_dist_mm_at_ms": {k: float(np.median(dist[k, m])) for k in times}}


def analyse(run: str, pairs: int = 1000, far_mm: float = 20.0) -> dict:
    results, paths = evaluate_checkpoint(run, pairs=(pairs,))
    err = paths["error"] * 1e3
    path, s, t = paths["wrist"], paths["starts"], paths["targets"]
    c, r = np.asarray(paths["center"]), paths["radius"]
    rel_s, rel_t = (s - c) / r, (t - c) / r
    dist = np.linalg.norm(path - t[None], axis=2) * 1e3  # (T + 1, P) mm
    times = [k for k in TIMES if k < dist.shape[0]]
    start_target_mm = np.linalg.norm(s - t, axis=1) * 1e3
    top_rel = (path[..., 1].max(0) - c[1]) / r
    classes = classify(err, paths["threshold"] * 1e3, far_mm)
    out = {"checkpoint": run, "step": results["step"], "env_steps": results["env_steps"],
           "pairs": pairs, "mean_mm": float(err.mean()), "median_mm": float(np.median(err)),
           "far_mm": far_mm,
           "classes": {name: _class_stats(m, err, rel_s, rel_t, start_target_mm, top_rel, dist,
                                          times) for name, m in classes.items()}}
    fail = ~classes["success"]
    out["by_start_sector"] = sector_rates(rel_s, fail, classes["far"])
    out["by_target_sector"] = sector_rates(rel_t, fail, classes["far"])
    return out


def report(out: dict) -> str:
    lines = [f"{out['checkpoint']} (step {out['step']}, {out['env_steps']:,} env steps), "
             f"{out['pairs']} pairs: mean {out['mean_mm']:.2f} mm, median {out['median_mm']:.2f}",
             "", "| class | share | part of mean mm | start (radii) | target (radii) | "
             "start–target mm | path top (radii) | median distance mm at "
             + ", ".join(f"{k}" for k in TIMES) + " ms |",
             "| --- | ---: | ---: | --- | --- | ---: | ---: | --- |"]
    for name, c in out["classes"].items():
        if c["start_rel_mean"] is None:
            lines.append(f"| {name} | 0 % | 0 | | | | | |")
            continue
        d = ", ".join(f"{v:.1f}" for v in c["median_dist_mm_at_ms"].values())
        lines.append(f"| {name} | {100 * c['share']:.1f} % | {c['part_of_mean_mm']:.2f} | "
                     f"{c['start_rel_mean']} | {c['target_rel_mean']} | "
                     f"{c['start_target_mm']:.0f} | {c['path_top_rel']:.2f} | {d} |")
    for key in ("by_start_sector", "by_target_sector"):
        lines += ["", f"| {key.replace('_', ' ')} (deg) | pairs | failed | far off |",
                  "| --- | ---: | ---: | ---: |"]
        for row in out[key]:
            lo, hi = row["sector_deg"]
            f = "" if row["fail"] is None else f"{100 * row['fail']:.0f} %"
            g = "" if row["far"] is None else f"{100 * row['far']:.0f} %"
            lines.append(f"| {lo}..{hi} | {row['pairs']} | {f} | {g} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> dict:
    args = parse(FailureModesArgs, argv, "python -m experiments.failure_modes", __doc__)
    out = analyse(args.run, args.pairs, args.far_mm)
    print(report(out))
    if args.out:
        with open(args.out, "w") as f:
            json.dump(out, f, indent=1)
    return out


if __name__ == "__main__":
    cli(main)
