"""Milliseconds per video frame of ``bgcb_jax.env.render`` on this host's GL backend.

Records two episodes of a published policy (the evaluation rollout, as ``python -m
bgcb_jax.eval --video`` does), then renders the first one at 10 ms per frame several times
and reports min and median ms per frame: whole frames (MuJoCo scene, markers, text) with and
without MuJoCo's shadow pass, and the text overlay alone.

    python -m experiments.bench.bench_render                       # 320x240, the G3 policy
    MUJOCO_GL=egl python -m experiments.bench.bench_render --width 640 --height 480 --out r.json
    python -m experiments.bench.bench_render --tidy experiments/results/throughput.csv
"""

from __future__ import annotations

import dataclasses
import os
import statistics
import time
from functools import partial
from pathlib import Path

from bgcb_jax.config import RenderConfig
from bgcb_jax.env import render
from bgcb_jax.eval import evaluate_checkpoint
from experiments import common

REPO = Path(__file__).resolve().parents[2]


def _per_frame(fn, n: int, repeats: int) -> list[float]:
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        out.append(1e3 * (time.perf_counter() - t0) / n)
    return out


@dataclasses.dataclass(frozen=True)
class Args:
    run: str = str(REPO / "experiments" / "results" / "policies"
                   / "gpu_tta_seed1_2026-12-15.msgpack")
    """Run directory whose policy is rendered."""
    width: int = RenderConfig.width
    """Frame width in pixels."""
    height: int = RenderConfig.height
    """Frame height in pixels."""
    repeats: int = 5
    """Timed repetitions of each measurement."""
    out: str | None = None
    """JSON file to write (default: print only)."""
    tidy: str | None = None
    """Write the rows into this tidy table (throughput.csv's columns, study render), in place of
    earlier rows of the same name."""
    name: str | None = None
    """The tidy rows' name (default render_<GL backend>_<date>)."""


STUDY = "render"
CASES = ("frame", "frame_shadows", "text_only")
"""The measurements of a result, each a dict of min_ms, median_ms (and frames)."""


def tidy_rows(res: dict, name: str) -> list[dict]:
    """``throughput.csv`` rows of a result: one per measurement × quantity, with the result's
    hardware (the first JAX device, the host's CPU and cores)."""
    from experiments.tools.results_data import throughput_cells

    note = (f"{res['what']}; {res['size']}, {res['gl']}; policy {res['run']}; load average "
            f"{res['load_average_1min_at_end']:.2f} at end")
    cells = throughput_cells(STUDY, name, res["hardware"], res["date"], res["command"], note)
    return [{**cells, "case": case, "quantity": q, "value": v}
            for case in CASES for q, v in res[case].items()]


def main(argv=None) -> dict:
    args = common.parse(Args, argv, "python -m experiments.bench.bench_render",
                        __doc__.split("\n")[0])

    _, paths = evaluate_checkpoint(args.run, pairs=(2,), record_states=True)
    st = paths["states"]
    env = st["env"]
    base = RenderConfig(width=args.width, height=args.height, frame_ms=10, hold_frames=0)
    res = {"what": "ms per frame of ArmRenderer.episode (one 500 ms episode, a frame per 10 ms)",
           "run": Path(args.run).name, "size": f"{args.width}x{args.height}",
           "gl": render.backend(), "MUJOCO_GL": os.environ.get("MUJOCO_GL"),
           "cores": os.cpu_count(), "date": time.strftime("%Y-%m-%d"),
           "hardware": common.hardware(),
           "command": " ".join(["python -m experiments.bench.bench_render", *(argv or [])])}
    q, a, target = st["qpos"][0], st["act"][0], st["targets"][0]
    lines = ("g3_run", "episode 1/1", "t = 0 ms", "error 1.0 mm")
    for name, rcfg in (("frame", base), ("frame_shadows", dataclasses.replace(base, shadows=True))):
        with render.ArmRenderer(env.arm, env.cfg, rcfg) as r:
            n = len(r.episode(q, a, target))  # warm-up; also the frame count
            ms = _per_frame(partial(r.episode, q, a, target, title=lines[:2]), n, args.repeats)
            res[name] = {"min_ms": min(ms), "median_ms": statistics.median(ms), "frames": n}
            if name == "frame":
                px = r.frame(q[0], a[0], target)

                def texts(r=r, px=px, n=n):
                    for _ in range(n):
                        r.overlay(px, lines, False)

                t = _per_frame(texts, n, args.repeats)
                res["text_only"] = {"min_ms": min(t), "median_ms": statistics.median(t)}
    res["load_average_1min_at_end"] = os.getloadavg()[0]
    for k in CASES:
        print(f"{k:14s} min {res[k]['min_ms']:6.1f} ms  median {res[k]['median_ms']:6.1f} ms")
    print(f"({res['size']}, GL backend {res['gl']}, load {res['load_average_1min_at_end']:.1f})")
    if args.tidy:
        from experiments.tools.results_data import replace_named

        name = args.name or f"{STUDY}_{res['gl']}_{res['date']}"
        replace_named(args.tidy, tidy_rows(res, name))
        print(f"wrote rows {name} into {args.tidy}")
    return common.report(res, args.out)


if __name__ == "__main__":
    common.cli(main)
