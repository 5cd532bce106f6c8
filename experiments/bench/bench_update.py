"""Where one learner update's time goes on a GPU, and what XLA's command buffers save.

Each case runs ``python -m experiments.bench.bench_train`` in a child process (XLA reads its flags
once, at start-up, so each flag set needs its own process) on the same learner: by default
the ``gpu`` preset's small agent (N = 16 environments, 64 units, batch 256), every iteration
updating. A case sets the updates per iteration n_g, parts of the update switched off, and
``XLA_FLAGS``. The per-update cost is the slope of the time per iteration over n_g (iterations
step the environments once, then run n_g updates), so the environment step's share falls out.
Every row also carries the launches the compiled chunk makes per iteration and per update,
counted from its optimised HLO (:mod:`experiments.bench.hlo_kernels`). The ``base`` case with
n_g = 2 is the ``gpu`` preset's own learner: the baseline every other row is read against,
measured in the same run. The ``nstep3`` cases train on 3-step transitions (``--agent.n-step
3``, design.md §12): what that precision lever costs per iteration and per update. The
``eigen1`` cases, for a CPU, keep XLA's matrix products on one thread
(``--xla_cpu_multi_thread_eigen=false``).

    python -m experiments.bench.bench_update --cases base base8 nstep3 nstep3_8   # also on a CPU
    python -m experiments.bench.bench_update --out bench_update.json
    python -m experiments.bench.bench_update --cases base base8 cmdbuf8 --reps 5
    python -m experiments.bench.bench_update --cases base base8 --baseline-ref 0fee37d

``--baseline-ref REV`` measures the same cases on the code of a git revision (exported with
``git archive`` into a temporary folder) in the same run, each case of the revision right
before the same case of this tree, so a host whose speed drifts affects both alike.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

from bgcb_jax.config import ConfigError
from experiments.common import cli, hardware, parse, report

CMDBUF_LOOPS = "--xla_gpu_enable_command_buffer=+WHILE,+CONDITIONAL"
CASES: dict[str, tuple[str, tuple[str, ...]]] = {
    # name: (XLA_FLAGS added, bench_train options)
    "base": ("", ("--updates-per-iter", "2")),
    "base8": ("", ("--updates-per-iter", "8")),
    "no_cerebellum8": ("", ("--updates-per-iter", "8", "--agent.no-use-cerebellum")),
    "no_daer8": ("", ("--updates-per-iter", "8", "--agent.no-use-daer")),
    "cmdbuf_off8": ("--xla_gpu_enable_command_buffer=", ("--updates-per-iter", "8")),
    "cmdbuf": (CMDBUF_LOOPS, ("--updates-per-iter", "2")),
    "cmdbuf8": (CMDBUF_LOOPS, ("--updates-per-iter", "8")),
    "deterministic": ("--xla_gpu_deterministic_ops=true", ("--updates-per-iter", "2")),
    "nstep3": ("", ("--updates-per-iter", "2", "--agent.n-step", "3")),
    "nstep3_8": ("", ("--updates-per-iter", "8", "--agent.n-step", "3")),
    # on a CPU: XLA's matrix products on one thread instead of all cores
    "eigen1": ("--xla_cpu_multi_thread_eigen=false", ("--updates-per-iter", "2")),
    "eigen1_8": ("--xla_cpu_multi_thread_eigen=false", ("--updates-per-iter", "8")),
}


@dataclass(frozen=True)
class BenchUpdateArgs:
    """Options of ``python -m experiments.bench.bench_update``."""

    cases: tuple[str, ...] = tuple(CASES)
    """Cases to run, each in its own process (default: all)."""
    preset: str = "gpu"
    """The learner's preset."""
    num_envs: int = 16
    """Environments N of the learner."""
    iters: int = 200
    """Iterations per timed chunk."""
    reps: int = 3
    """Timed chunks per case (the best is reported, with the median)."""
    timeout_s: float = 300.0
    """Give up on a case after this many seconds."""
    out: str | None = None
    """Write the rows, the per-update slopes and the hardware to this JSON file."""
    baseline_ref: str | None = None
    """Also run every case on this git revision's code, alternating with this tree's."""


ROOT = Path(__file__).resolve().parents[2]


def export_revision(ref: str, dest: Path) -> str:
    """The package and the experiments of git revision ``ref`` into ``dest``; its full hash."""
    try:
        sha = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--verify", f"{ref}^{{commit}}"],
                             capture_output=True, text=True, check=True).stdout.strip()
        archive = subprocess.run(["git", "-C", str(ROOT), "archive", sha, "bgcb_jax", "assets",
                                  "experiments/__init__.py", "experiments/bench/bench_train.py",
                                  "experiments/common/__init__.py",
                                  "experiments/bench/hlo_kernels.py"],
                                 capture_output=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError) as e:
        raise ConfigError(f"baseline_ref: got {ref!r}; allowed: a git revision of {ROOT} "
                          f"({getattr(e, 'stderr', b'') or e})") from None
    subprocess.run(["tar", "-x", "-C", str(dest)], input=archive, check=True)
    return sha


def run_case(name: str, args: BenchUpdateArgs, root: Path = ROOT) -> dict:
    """One case's bench_train row, with its flags, run on the code at ``root``;
    ``{"case", "error"}`` when it failed."""
    flags, opts = CASES[name]
    env = dict(os.environ)
    env["XLA_FLAGS"] = " ".join(f for f in (env.get("XLA_FLAGS", ""), flags) if f)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(root), env.get("PYTHONPATH")) if p)
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "row.json"
        cmd = [sys.executable, "-m", "experiments.bench.bench_train", args.preset,
               "--sizes", str(args.num_envs), "--iters-per-chunk", str(args.iters),
               "--reps", str(args.reps), "--no-c", "--no-sb3", "--out", str(out), *opts]
        try:
            p = subprocess.run(cmd, env=env, capture_output=True, text=True,
                               timeout=args.timeout_s, cwd=root)
        except subprocess.TimeoutExpired:
            return {"case": name, "xla_flags": flags, "error": f"timeout {args.timeout_s} s"}
        if p.returncode != 0 or not out.exists():
            return {"case": name, "xla_flags": flags,
                    "error": (p.stderr or p.stdout).strip()[-600:]}
        row = json.loads(out.read_text())["rows"][0]
    return {"case": name, "xla_flags": flags, "options": list(opts), **row}


def slopes(rows: list[dict]) -> dict:
    """ms per update from pairs of cases that differ only in n_g (2 → 8), per code measured
    (this tree's keyed by the case, a baseline revision's by ``case@rev``)."""
    by = {(r["case"], r.get("code")): r for r in rows if "error" not in r}
    out = {}
    for code in dict.fromkeys(r.get("code") for r in rows):
        for lo, hi in (("base", "base8"), ("cmdbuf", "cmdbuf8"), ("nstep3", "nstep3_8"),
                       ("eigen1", "eigen1_8")):
            if (lo, code) in by and (hi, code) in by:
                a, b = by[lo, code], by[hi, code]
                per_update = (b["ms_per_iter"] - a["ms_per_iter"]) / (b["n_g"] - a["n_g"])
                name = hi if code in (None, "tree") else f"{hi}@{code[:7]}"
                out[name] = {"ms_per_update": per_update,
                             "updates_per_s_from_slope": 1e3 / per_update,
                             "env_and_loop_ms_per_iter": a["ms_per_iter"] - a["n_g"] * per_update}
    return out


def table(rows: list[dict], slope: dict, hw: dict) -> str:
    lines = [f"Hardware: {hw['jax_device']} ({hw['jax_platform']}), {hw['cpu']}, {hw['cores']} "
             f"cores; JAX {hw['jax']}; {hw['date']}", "",
             "| case | code | XLA flags | n_g | updates/s | ms / iteration | launches / iteration "
             "| launches / update | compile s |", "| --- | --- | --- | ---: | ---: | ---: | ---: "
             "| ---: | ---: |"]
    for r in rows:
        if "error" in r:
            lines.append(f"| {r['case']} | {r.get('code', 'tree')[:7]} | `{r['xla_flags']}` | "
                         f"failed: {r['error'].splitlines()[-1][:120]} | | | | | |")
            continue
        lines.append(f"| {r['case']} | {r.get('code', 'tree')[:7]} | "
                     f"`{r['xla_flags'] or 'default'}` | {r['n_g']} | "
                     f"{r['updates_per_s']:,.0f} | {r['ms_per_iter']:.3f} | "
                     f"{r['launches_per_iter']} | {r['launches_per_update'] or ''} | "
                     f"{r['compile_s']:.1f} |")
    for name, s in slope.items():
        lines.append(f"\n{name}: {s['ms_per_update']:.3f} ms per update (slope over n_g), "
                     f"{s['updates_per_s_from_slope']:,.0f} updates/s; environment step and "
                     f"loop {s['env_and_loop_ms_per_iter']:.3f} ms per iteration")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> dict:
    args = parse(BenchUpdateArgs, argv, "python -m experiments.bench.bench_update", __doc__)
    bad = [c for c in args.cases if c not in CASES]
    if bad or not args.cases:
        raise ConfigError(f"cases: got {list(args.cases)}; allowed: one or more of "
                          f"{list(CASES)}")
    with tempfile.TemporaryDirectory() as tmp:
        codes = [("tree", ROOT)]
        if args.baseline_ref is not None:
            codes.insert(0, (export_revision(args.baseline_ref, Path(tmp)), Path(tmp)))
        hw = hardware()
        rows = []
        for name in args.cases:
            for code, root in codes:
                r = {**run_case(name, args, root), "code": code}
                rows.append(r)
                msg = r.get("error", "").splitlines()[-1:] if "error" in r else None
                print(f"{name:16s} {code[:7]:8s} " + (f"failed: {msg}" if msg is not None else
                      f"{r['updates_per_s']:9,.0f} updates/s  {r['ms_per_iter']:.3f} ms/iter  "
                      f"{r['launches_per_update'] or r['launches_per_iter']} launches"),
                      flush=True)
    slope = slopes(rows)
    print()
    print(table(rows, slope, hw))
    return report({"hardware": hw, "args": vars(args) | {"cases": list(args.cases)},
                   "rows": rows, "slopes": slope}, args.out)


if __name__ == "__main__":
    cli(main)
