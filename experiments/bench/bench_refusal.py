"""How fast a bad command is refused: wall-clock from process start to exit 2.

Each case is a new process of a command with one bad input; each is run ``--reps`` times and
must exit 2 with one line on stderr. The baseline, in the same run, is the interpreter alone
(``python -c pass``) and the import of the command's module, so the table shows what the
refusal adds. The target is a refusal in under 3 s on 2 idle cores.

    python -m experiments.bench.bench_refusal
    python -m experiments.bench.bench_refusal --reps 5 --out refusal_cpu.json
"""

from __future__ import annotations

import dataclasses
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

from experiments import common

REPO = Path(__file__).resolve().parents[2]
CASES = {
    "train --num-envs 0": ["-m", "bgcb_jax.train", "--num-envs", "0"],
    "train --num-envs abc": ["-m", "bgcb_jax.train", "--num-envs", "abc"],
    "train nope": ["-m", "bgcb_jax.train", "nope"],
    "eval /nonexistent": ["-m", "bgcb_jax.eval", "/nonexistent"],
    "sweep --agent.gamma 1.5": ["-m", "experiments.studies.sweep", "--agent.gamma", "1.5"],
}
"""The refused commands: name → the interpreter's arguments."""
BASELINES = {
    "python -c pass": ["-c", "pass"],
    "import bgcb_jax.train": ["-c", "import bgcb_jax.train"],
}
"""The same run's baselines: the interpreter, and the train command's imports."""


@dataclasses.dataclass(frozen=True)
class Args:
    reps: int = 3
    """Timed processes of each case."""
    out: str | None = None
    """JSON file to write (default: print only)."""


def _time(argv: list[str], want_rc: int) -> tuple[float, str]:
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, *argv], env=env, capture_output=True, text=True,
                       timeout=600, cwd=REPO)
    dt = time.perf_counter() - t0
    if r.returncode != want_rc:
        raise SystemExit(f"{argv}: exit {r.returncode}, wanted {want_rc}:\n{r.stderr[-2000:]}")
    return dt, r.stderr


def main(argv=None) -> dict:
    args = common.parse(Args, argv, "python -m experiments.bench.bench_refusal",
                        __doc__.split("\n")[0])
    load = os.getloadavg()[0]
    rows = {}
    for name, cmd in {**BASELINES, **CASES}.items():
        refusal = name in CASES
        times, lines = [], set()
        for _ in range(args.reps):
            dt, err = _time(cmd, 2 if refusal else 0)
            times.append(dt)
            lines.add(len(err.strip().splitlines()))
        rows[name] = {"kind": "refusal" if refusal else "baseline", "min_s": min(times),
                      "median_s": statistics.median(times), "all_s": times,
                      "stderr_lines": sorted(lines)}
        print(f"{name:28s} {min(times):6.2f} s min  {statistics.median(times):6.2f} s median"
              + (f"  stderr lines {sorted(lines)}" if refusal else ""), flush=True)
    res = {"what": "wall-clock seconds from process start to exit of a refused command "
                   "(exit 2) and of the baselines (exit 0)",
           "cases": rows, "hardware": {"cpu": common.cpu_name(), "cores": os.cpu_count()},
           "load_average_1min_at_start": load, "python": sys.version.split()[0],
           "date": time.strftime("%Y-%m-%d")}
    return common.report(res, args.out)


if __name__ == "__main__":
    common.cli(main)
