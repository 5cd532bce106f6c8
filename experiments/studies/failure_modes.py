"""Where a policy fails: its evaluation pairs split by outcome, start and target sector.

Runs the deterministic policy of a checkpoint on the 1000-pair protocol (the evaluation seed
of ``python -m bgcb_jax.eval``) and sorts the pairs into three classes by final error:
success (≤ the task's threshold, 3 mm), near miss (up to ``--far-mm``) and far off. For each
class it prints the share of pairs, its part of the mean error, where its starts and targets
lie (relative to the circle, in radii: x forward, y up), how far the path rises, and the
median distance to the target along the episode; then the failure rates by the start's and
the target's angular sector around the circle's centre.

    python -m experiments.studies.failure_modes \\
        experiments/results/policies/cpu_onestep_seed0_2026-12-14.msgpack \\
        --out failures.json

``--flips OUT`` reads instead what
``python -m experiments.studies.sweep --final-pairs N --pair-detail
--out OUT`` wrote (OUT.json and OUT.pairs.npz: every agent's per-pair results after each of
its last chunks) and reports the pairs that flip between success and failure from one chunk
to the next: how many, how far apart and in which direction their start and target lie, when
the wrist arrives within the threshold and how fast it still moves at the end, against the
pairs that always succeed or always fail; and whether the same pairs flip for every seed
(their overlap against the overlap of independent draws of the same sizes).

    python -m experiments.studies.failure_modes --flips sweep_results
"""

from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np
import tyro

from bgcb_jax.config import ConfigError
from bgcb_jax.eval import evaluate_checkpoint
from experiments.common import cli, parse

SECTORS_DEG = 45
TIMES = (0, 50, 100, 200, 300, 400, 500)


@dataclass(frozen=True)
class FailureModesArgs:
    """Options of ``python -m experiments.studies.failure_modes``."""

    run: tyro.conf.Positional[str | None] = None
    """A run directory (its newest checkpoint) or RUN/checkpoints/STEP."""
    flips: str | None = None
    """Instead of a run: a sweep's --out prefix, whose per-pair results are analysed."""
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


def _group(m: np.ndarray, start_target_mm, direction_deg, arrival, speed, err) -> dict:
    """A group of pairs: its size and the medians that tell its moves apart (arrival and speed
    at the last chunk; the final error's median and 10–90 % range over all chunks)."""
    if not m.any():
        return {"pairs": 0}
    arrived = m & (arrival >= 0)
    e = err[:, m]
    return {"pairs": int(m.sum()),
            "final_mm_median": float(np.median(e)),
            "final_mm_p10_p90": np.percentile(e, [10, 90]).round(2).tolist(),
            "start_target_mm": float(np.median(start_target_mm[m])),
            "direction_deg_mean": float(np.degrees(np.angle(
                np.exp(1j * np.radians(direction_deg[m])).mean()))),
            "arrived": float(arrived.sum() / m.sum()),
            "arrival_ms": float(np.median(arrival[arrived])) if arrived.any() else None,
            "end_speed_mm_per_ms": float(np.median(speed[m]))}


def flip_analysis(prefix: str) -> dict:
    """Pairs that flip between success and failure over a sweep's held-out chunks."""
    from bgcb_jax import config as config_lib
    from bgcb_jax.env import make_env
    from bgcb_jax.training.evaluation import eval_pairs

    with open(prefix + ".json") as f:
        info = json.load(f)["info"]
    data = np.load(prefix + ".pairs.npz")
    chunks = sorted(int(k.removeprefix("error_chunk")) for k in data.files
                    if k.startswith("error_chunk"))
    if len(chunks) < 2:
        raise ValueError(f"{prefix}.pairs.npz: {len(chunks)} held-out chunk(s); flips need 2")
    cfg = config_lib.from_dict(info["config"])
    env = make_env(cfg.env)
    err = np.stack([data[f"error_chunk{c}"] for c in chunks], 1) * 1e3  # [agents, chunks, P]
    arrival = np.stack([data[f"arrival_ms_chunk{c}"] for c in chunks], 1)
    speed = np.stack([data[f"speed_chunk{c}"] for c in chunks], 1)  # m/s, i.e. mm per ms
    starts, targets = (np.asarray(x) for x in eval_pairs(env, err.shape[-1]))
    d = targets - starts
    start_target_mm = np.linalg.norm(d, axis=1) * 1e3
    direction_deg = np.degrees(np.arctan2(d[:, 1], d[:, 0]))
    ok = err <= cfg.env.threshold * 1e3
    flipped = (ok[:, 1:] != ok[:, :-1]).any(1)  # [agents, P]
    always, never = ok.all(1), (~ok).all(1)
    agents = []
    for i, seed in enumerate(data["seeds"].tolist()):
        a, s = arrival[i, -1], speed[i, -1]
        agents.append({
            "agent": i, "seed": int(seed), "chunks": chunks,
            "success_rate": ok[i].mean(1).round(4).tolist(),
            "flips_per_step": (ok[i, 1:] != ok[i, :-1]).sum(1).tolist(),
            "groups": {name: _group(m, start_target_mm, direction_deg, a, s, err[i])
                       for name, m in
                       (("always_success", always[i]), ("flipped", flipped[i]),
                        ("always_fail", never[i]))}})
    overlap = []
    for i in range(len(agents)):
        for j in range(i + 1, len(agents)):
            both = int((flipped[i] & flipped[j]).sum())
            chance = float(flipped[i].mean() * flipped[j].mean() * flipped.shape[1])
            overlap.append({"agents": [i, j], "flipped": [int(flipped[i].sum()),
                                                          int(flipped[j].sum())],
                            "both": both, "both_if_independent": round(chance, 1)})
    return {"sweep": prefix, "threshold_mm": cfg.env.threshold * 1e3, "agents": agents,
            "overlap": overlap}


def flip_report(out: dict) -> str:
    lines = [f"{out['sweep']}: flips between success (≤ {out['threshold_mm']:g} mm) and failure",
             "", "| agent | seed | ≤ 3 mm per chunk | flips per step | group | pairs | "
             "final mm (10–90 %) | start–target mm | direction ° | arrived | arrival ms "
             "| end speed mm/ms |",
             "| ---: | ---: | --- | --- | --- | ---: | --- | ---: | ---: | ---: | ---: | ---: |"]
    for a in out["agents"]:
        for name, g in a["groups"].items():
            head = (f"| {a['agent']} | {a['seed']} | {a['success_rate']} | "
                    f"{a['flips_per_step']} |") if name == "always_success" else "| | | | |"
            if not g["pairs"]:
                lines.append(f"{head} {name} | 0 | | | | | | |")
                continue
            arr = "" if g["arrival_ms"] is None else f"{g['arrival_ms']:.0f}"
            lo, hi = g["final_mm_p10_p90"]
            lines.append(f"{head} {name} | {g['pairs']} | {g['final_mm_median']:.2f} "
                         f"({lo:.2f}–{hi:.2f}) | {g['start_target_mm']:.0f} | "
                         f"{g['direction_deg_mean']:.0f} | {100 * g['arrived']:.0f} % | "
                         f"{arr} | {g['end_speed_mm_per_ms']:.3f} |")
    for o in out["overlap"]:
        lines.append(f"\nagents {o['agents']}: {o['flipped']} pairs flipped, {o['both']} by both "
                     f"({o['both_if_independent']} if independent)")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> dict:
    args = parse(FailureModesArgs, argv, "python -m experiments.studies.failure_modes", __doc__)
    if (args.run is None) == (args.flips is None):
        raise ConfigError(f"run / flips: got run={args.run!r}, flips={args.flips!r}; allowed: "
                          "exactly one of a run directory and --flips SWEEP_OUT")
    if args.flips is not None:
        out = flip_analysis(args.flips)
        print(flip_report(out))
        if args.out:
            with open(args.out, "w") as f:
                json.dump(out, f, indent=1)
        return out
    out = analyse(args.run, args.pairs, args.far_mm)
    print(report(out))
    if args.out:
        with open(args.out, "w") as f:
            json.dump(out, f, indent=1)
    return out


if __name__ == "__main__":
    cli(main)
