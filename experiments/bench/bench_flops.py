"""Where one learner update's time goes, as a fraction of the machine's matrix-product peak.

For each case the learner's own updates (``learner._updates``: the n_g updates of an iteration,
each on a minibatch sampled by DAER where the config has it, then ``agent.update``) are
compiled twice on a state from ``init_state`` whose replay buffer holds ``4·batch`` random
transitions (``bench_train.prefill``):

1. one iteration's n_g updates with their loop unrolled, for XLA's cost analysis (FLOPs, bytes
   accessed, transcendentals; per update: the iteration's over n_g, so that DAER's scoring,
   once an update or once an iteration by ``agent.daer_scoring``, counts as often as it runs)
   of the program as lowered, before XLA optimises it
   (``Lowered.cost_analysis()``), before the backend's passes, whereas the compiled
   program's count depends on them (on a GPU it leaves out some matrix products: a lone
   4096² float32 product counts −1 FLOP there). The lowered count is always taken on the
   host's CPU backend (:func:`lowered_cost`: the same function on the same shapes), since a
   GPU reached through a PJRT plugin has no cost analysis of a lowered program (JAX returns
   None there). The compiled count, the machine's own, is reported beside it
   (``compiled_flops_per_update``). XLA counts a while loop's body once, whatever
   its trip count, so the counted program is unrolled; the timed program's own count
   is reported beside it (``timed_program_flops``), which shows how XLA counts loops;
2. ``--updates`` updates (a multiple of n_g: the iterations' updates under ``jax.lax.scan``,
   as the learner runs them), timed: one warm-up call, then ``--reps`` calls, each ended by
   ``block_until_ready``. A row's ``compile_s`` is both programs' compile.
   Achieved FLOP/s = FLOPs per update × updates ÷ the median call's seconds (best call beside it).

In the same run, before the cases and after them, the matrix-product peak: a float32
``--matmul-size``² product repeated ``--matmul-products`` times in one jitted loop (each product
on the previous result, so none can be hoisted), its FLOPs from the same lowered count (on the
host's CPU backend), the median of ``--matmul-reps`` calls; the peak is the higher of the two
medians, and every case reads as its achieved FLOP/s over that peak. Both run at JAX's default
matmul precision (on a GPU that may be TF32 for the update and the peak alike).

Cases: ``small``, the ``cpu`` preset's learner (64 units, batch 256, DAER, cerebellum,
3-step returns); ``wide``, the ``wide`` preset's (the ``gpu`` preset with 1024 environments,
n_g = 8, batch 2048, 256 units and 3-step returns); ``wide-2x8192`` (on request), the same
learner with a quarter of the updates on four times the batch (n_g = 2, batch 8192: the same
samples an iteration), whose seconds an update against four times ``wide``'s say what fewer,
larger updates save an iteration;
``small-score1`` and ``wide-score1`` (on request), those learners with DAER's B_o scored once an
iteration (``agent.daer_scoring = "iteration"``), whose seconds an iteration against the case's
own say what the scorings it leaves out cost.

**Where the time goes.** With ``--parts`` (the default) each case is measured again with one
part of the update turned off, as ``CASE -DAER`` (``use_daer`` off: uniform minibatches, no
scoring of the newest 2·batch rows) and ``CASE -CB`` (``use_cerebellum`` off: no cerebellar
step on ψ and no second-order update of ω); 1 − its FLOPs (or seconds) over the full case's is
that part's share of the update.

    python -m experiments.bench.bench_flops --out bench_flops.json        # a CPU or a GPU
    python -m experiments.bench.bench_flops --cases small --reps 5
    python -m experiments.bench.bench_flops --tidy experiments/results/throughput.csv

``--tidy PATH`` writes the rows into that tidy table (``throughput.csv``'s columns, study
``bench_flops``), in place of earlier rows of the same name.
"""

from __future__ import annotations

import dataclasses
import math
import os
import statistics
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import jax
import jax.numpy as jnp

from bgcb_jax import config as config_lib
from bgcb_jax.env import make_env
from bgcb_jax.training import learner
from experiments.bench.bench_train import prefill
from experiments.common import cli, hardware, parse, report

STUDY = "bench_flops"
PROG = "python -m experiments.bench.bench_flops"


CASES = {"small": ("cpu", {}), "wide": ("wide", {}),
         "wide-2x8192": ("wide", {"updates_per_iter": 2, "batch_size": 8192}),
         "small-score1": ("cpu", {"daer_scoring": "iteration"}),
         "wide-score1": ("wide", {"daer_scoring": "iteration"})}
"""The preset of each case's learner and what the case changes in it (``updates_per_iter``, the
config's; anything else, the agent's)."""
UPDATES = {"small": {"cpu": 20, "gpu": 200}, "wide": {"cpu": 8, "gpu": 384},
           "wide-2x8192": {"cpu": 2, "gpu": 96}}
"""Updates per timed call by learner and platform (a call of a few tenths of a second or more; a
multiple of the case's n_g); a ``-score1`` case times as many as its learner
(:func:`default_updates`)."""
MATMUL = {"cpu": (2048, 4), "gpu": (4096, 50)}
"""(size, products per timed call) of the peak's product by platform."""
PARTS = {"DAER": {"use_daer": False}, "CB": {"use_cerebellum": False}}
"""The update's parts that ``--parts`` turns off, one at a time: the agent fields off."""


@dataclass(frozen=True)
class BenchFlopsArgs:
    """Options of ``python -m experiments.bench.bench_flops``."""

    cases: tuple[Literal["small", "wide", "wide-2x8192", "small-score1", "wide-score1"],
                 ...] = ("small", "wide")
    """Learners to measure (:data:`CASES`)."""
    updates: int | None = None
    """Updates per timed call, a multiple of every case's n_g (default: small 20 on a CPU, 200
    on a GPU; wide 8 and 384; wide-2x8192 2 and 96; a ``-score1`` case as its learner's)."""
    reps: int = 3
    """Timed calls per case (the median is reported, with the best)."""
    matmul_size: int | None = None
    """Side of the peak's square float32 product (default 2048 on a CPU, 4096 on a GPU)."""
    matmul_products: int | None = None
    """Products per timed call of the peak (default 4 on a CPU, 50 on a GPU)."""
    parts: bool = True
    """Also measure each case with each part of :data:`PARTS` off (cases ``CASE -PART``)."""
    matmul_reps: int = 5
    """Timed calls of the peak, before the cases and again after them."""
    out: str | None = None
    """Write the rows, the peak and the hardware to this JSON file."""
    tidy: str | None = None
    """Write the rows into this tidy table (``experiments/results/throughput.csv``)."""
    name: str | None = None
    """The tidy rows' name (default ``bench_flops_PLATFORM_DATE``)."""
    note: str | None = None
    """Added to the tidy rows' note (what else ran on the host, say)."""


def _platform() -> str:
    return "gpu" if jax.default_backend() == "gpu" else "cpu"


def cost(stage) -> dict:
    """FLOPs, bytes accessed and transcendentals of a lowered or compiled program from XLA's
    cost analysis; ``cost_analysis()`` returns a dict in newer JAX, a list of one dict per
    program in older ones (the first, this device's, is read). A quantity XLA does not report
    is None."""
    ca = stage.cost_analysis()
    if isinstance(ca, (list, tuple)):
        ca = ca[0] if ca else None
    if not ca or "flops" not in ca:
        raise RuntimeError(f"XLA's cost analysis gave no FLOPs on {jax.default_backend()}: "
                           f"{ca!r}")
    get = lambda k: float(ca[k]) if k in ca else None  # noqa: E731
    return {"flops": get("flops"), "bytes_accessed": get("bytes accessed"),
            "transcendentals": get("transcendentals")}


def lowered_cost(fn: Callable, *args) -> dict:
    """:func:`cost` of ``jax.jit(fn)`` lowered for the host's CPU backend on the shapes and
    dtypes of ``args`` (arrays anywhere, or ``jax.ShapeDtypeStruct``): the program's own count
    before any backend's passes, the same whichever device runs it. The CPU backend must be
    loaded (JAX loads it unless ``JAX_PLATFORMS`` leaves it out)."""
    shapes = jax.tree.map(lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype), args)
    try:
        cpu = jax.devices("cpu")[0]
    except RuntimeError as e:
        raise RuntimeError("bench_flops counts FLOPs on the host's CPU backend, which this "
                           f"process has not loaded (JAX_PLATFORMS="
                           f"{os.environ.get('JAX_PLATFORMS')!r}: add cpu): {e}") from None
    with jax.default_device(cpu):
        return cost(jax.jit(fn).lower(*shapes))


def learner_state(cfg: config_lib.TrainConfig, seed: int = 0, abstract: bool = False):
    """The learner's state for ``cfg`` with ``4·batch`` random transitions in its buffer; with
    ``abstract``, only its shapes and dtypes (``jax.eval_shape``: enough to compile for, and
    nothing computed)."""
    env = make_env(cfg.env)

    def make(key):
        return prefill(learner.init_state(cfg, env, key), 4 * cfg.agent.batch_size,
                       env.obs_dim, env.action_dim)

    key = jax.random.PRNGKey(seed)
    return jax.eval_shape(make, key) if abstract else jax.jit(make)(key)


KEY = 2
"""Seed of the key the measured updates draw from."""


def updates_fn(cfg: config_lib.TrainConfig, n: int, unroll: bool = False) -> Callable:
    """n of the learner's updates, as n / n_g of its iterations run them (a scan over the
    iterations, each :func:`learner._updates`; ``unroll``: both loops unrolled),
    ``f(state, buffer, key) -> (agent, mean metrics)``."""
    g = cfg.updates_per_iter
    if n < 1 or n % g:
        raise config_lib.ConfigError(f"updates: got {n}; allowed: a multiple of the case's "
                                     f"updates_per_iter = {g}")

    def run(state, buf, key):
        def it(agent, k):
            return learner._updates(cfg, state.replace(agent=agent), buf, k, unroll=unroll)

        agent, metrics = jax.lax.scan(it, state.agent, jax.random.split(key, n // g),
                                      unroll=unroll)
        return agent, jax.tree.map(jnp.mean, metrics)

    return run


def lower_updates(cfg: config_lib.TrainConfig, state, n: int, unroll: bool = False):
    """:func:`updates_fn` lowered for ``state`` (its values or only its shapes) on its device."""
    return jax.jit(updates_fn(cfg, n, unroll)).lower(state, state.buffer,
                                                     jax.random.PRNGKey(KEY))


def count_updates(cfg: config_lib.TrainConfig, state, n: int, unroll: bool = False) -> dict:
    """:func:`lowered_cost` of :func:`updates_fn` for ``state`` (its values or its shapes)."""
    return lowered_cost(updates_fn(cfg, n, unroll), state, state.buffer,
                        jax.random.PRNGKey(KEY))


def compile_updates(cfg: config_lib.TrainConfig, state, n: int, unroll: bool = False):
    """:func:`lower_updates` compiled, with the seconds of both."""
    t0 = time.perf_counter()
    compiled = lower_updates(cfg, state, n, unroll).compile()
    return compiled, time.perf_counter() - t0


def per_update(c: dict, cfg: config_lib.TrainConfig) -> dict:
    """A count of one iteration's n_g updates, :func:`cost`'s, as a count per update."""
    return {k: None if v is None else v / cfg.updates_per_iter for k, v in c.items()}


def update_cost(cfg: config_lib.TrainConfig, state=None) -> dict:
    """XLA's cost analysis of one update as lowered, nothing compiled: one iteration's n_g
    updates, unrolled, over n_g; ``state``: the learner's state or its shapes (default: those
    of :func:`learner_state`)."""
    state = learner_state(cfg, abstract=True) if state is None else state
    return per_update(count_updates(cfg, state, cfg.updates_per_iter, unroll=True), cfg)


def _timed(fn: Callable[[], object], reps: int) -> list[float]:
    """Seconds of ``reps`` calls of ``fn`` after one warm-up, each ended by block_until_ready."""
    jax.block_until_ready(fn())
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        jax.block_until_ready(fn())
        times.append(time.perf_counter() - t0)
    return times


def time_updates(cfg: config_lib.TrainConfig, compiled, state, n: int, reps: int) -> dict:
    """Seconds per call of a program of :func:`compile_updates` (n updates), the FLOPs XLA
    counts for it as lowered (:func:`count_updates`), and the updates its non-finite guard
    skipped."""
    key = jax.random.PRNGKey(KEY)
    times = _timed(lambda: compiled(state, state.buffer, key), reps)
    agent, _ = compiled(state, state.buffer, key)
    skipped = int(agent.skipped_updates) - int(state.agent.skipped_updates)
    return {"times": times, "timed_program_flops": count_updates(cfg, state, n)["flops"],
            "skipped_updates": skipped}


def matmul_peak(size: int, products: int, reps: int, seed: int = 0) -> dict:
    """FLOP/s of a float32 ``size``² product, ``products`` of them in one jitted loop, each on
    the previous result (scaled by 1/√size to keep it finite); FLOPs per product from XLA's
    cost analysis of one as lowered."""
    k1, k2 = jax.random.split(jax.random.PRNGKey(seed))
    a = jax.random.normal(k1, (size, size), jnp.float32)
    c = jax.random.normal(k2, (size, size), jnp.float32)
    scale = 1.0 / math.sqrt(size)

    def step(a, c):
        return jnp.dot(a, c) * scale

    flops = lowered_cost(step, a, c)["flops"]
    run = jax.jit(lambda a, c: jax.lax.fori_loop(0, products, lambda i, c: step(a, c), c))
    times = _timed(lambda: run(a, c), reps)
    med = statistics.median(times)
    return {"size": size, "products": products, "flops_per_product": flops, "times": times,
            "flops_per_s": flops * products / med,
            "flops_per_s_best": flops * products / min(times)}


def default_updates(case: str, platform: str) -> int:
    """Updates per timed call of ``case`` on ``platform`` when ``--updates`` is not given:
    :data:`UPDATES` of its learner (a ``-score1`` case's, its base case's)."""
    return UPDATES[case.removesuffix("-score1")][platform]


def case_config(case: str) -> config_lib.TrainConfig:
    """The config of a case of :data:`CASES`: its preset with the case's changes."""
    name, changes = CASES[case]
    cfg = config_lib.preset(name)
    agent = {k: v for k, v in changes.items() if k != "updates_per_iter"}
    return dataclasses.replace(
        cfg, updates_per_iter=changes.get("updates_per_iter", cfg.updates_per_iter),
        agent=dataclasses.replace(cfg.agent, **agent))


def without(cfg: config_lib.TrainConfig, part: str) -> config_lib.TrainConfig:
    """``cfg`` with the update's ``part`` (a key of :data:`PARTS`) turned off."""
    return dataclasses.replace(cfg, agent=dataclasses.replace(cfg.agent, **PARTS[part]))


def bench_case(cfg: config_lib.TrainConfig, updates: int, reps: int, peak_flops_per_s: float,
               state=None) -> dict:
    """One learner's row: cost of one update, achieved FLOP/s over ``updates`` updates (one
    program of them, timed ``reps`` times) and the fraction of ``peak_flops_per_s`` it reaches.
    ``state``: the learner's state for ``cfg`` (default :func:`learner_state`)."""
    cfg = config_lib.validate(cfg)
    updates_fn(cfg, updates)  # a multiple of n_g, before anything compiles
    state = learner_state(cfg) if state is None else state
    g = cfg.updates_per_iter
    counted, one_s = compile_updates(cfg, state, g, unroll=True)
    one = update_cost(cfg, state)
    compiled_flops = per_update(cost(counted), cfg)["flops"]
    compiled, timed_s = compile_updates(cfg, state, updates)
    t = time_updates(cfg, compiled, state, updates, reps)
    med, best = statistics.median(t["times"]), min(t["times"])
    achieved = one["flops"] * updates / med
    a = cfg.agent
    return {
        "preset": cfg.preset, "num_envs": cfg.num_envs, "batch": a.batch_size,
        "hidden": a.hidden, "use_daer": a.use_daer, "daer_scoring": a.daer_scoring,
        "use_cerebellum": a.use_cerebellum,
        "n_step": a.n_step, "updates_per_iter": cfg.updates_per_iter, "updates": updates,
        "reps": reps,
        "flops_per_update": one["flops"], "compiled_flops_per_update": compiled_flops,
        "bytes_per_update": one["bytes_accessed"],
        "transcendentals_per_update": one["transcendentals"],
        "flops_per_byte": (one["flops"] / one["bytes_accessed"]
                           if one["bytes_accessed"] else None),
        "timed_program_flops": t["timed_program_flops"],
        "s_per_update": med / updates, "s_per_update_best": best / updates,
        "s_per_iteration": med / updates * cfg.updates_per_iter,
        "flops_per_s": achieved, "flops_per_s_best": one["flops"] * updates / best,
        "peak_flops_per_s": peak_flops_per_s, "fraction_of_peak": achieved / peak_flops_per_s,
        "compile_s": one_s + timed_s, "times": t["times"],
        "skipped_updates": t["skipped_updates"],
    }


TIDY = ("flops_per_update", "compiled_flops_per_update", "bytes_per_update",
        "transcendentals_per_update", "flops_per_byte",
        "timed_program_flops", "batch", "hidden", "num_envs", "updates_per_iter", "updates", "reps",
        "s_per_update", "s_per_update_best", "s_per_iteration", "flops_per_s", "flops_per_s_best",
        "peak_flops_per_s", "fraction_of_peak", "compile_s", "skipped_updates")
"""A case's quantities in the tidy table."""
SHARES = ("flops_share", "time_share")
"""A ``CASE -PART`` row's quantities beside :data:`TIDY`: the part's share of the full case's
FLOPs and seconds per update (:func:`add_shares`)."""


def add_shares(rows: dict[str, dict]) -> dict[str, dict]:
    """Each ``CASE -PART`` row of ``rows`` with :data:`SHARES` added: 1 − its FLOPs (seconds)
    per update over those of its ``CASE`` row, where that row was measured."""
    for label, r in rows.items():
        full = rows.get(label.split(" -")[0]) if " -" in label else None
        if full is not None:
            r["flops_share"] = 1 - r["flops_per_update"] / full["flops_per_update"]
            r["time_share"] = 1 - r["s_per_update"] / full["s_per_update"]
    return rows


def tidy_rows(res: dict, name: str, note: str | None = None) -> list[dict]:
    """``throughput.csv`` rows of a result: one per case × quantity, and the peak's; ``note``
    is added to each row's note."""
    from experiments.tools.results_data import throughput_cells

    hw = res["hardware"]
    cells = throughput_cells(
        STUDY, name, hw, hw["date"], res["command"],
        f"JAX {hw['jax']} ({hw['jax_platform']}), matmul precision {res['matmul_precision']}; "
        f"FLOPs and bytes per update from XLA's cost analysis of the lowered program; 1-min "
        f"load average {hw['loadavg_start']} at start, {res['loadavg_end']} at end"
        + (f" ({note})" if note else ""))
    rows = []
    for case, r in res["rows"].items():
        rows += [{**cells, "case": case, "quantity": q, "value": r[q]}
                 for q in (*TIDY, *SHARES) if q in r]
    for when in ("before", "after"):
        p = res["matmul"][when]
        case = f"matmul {p['size']}x{p['size']} float32 ({when})"
        rows += [{**cells, "case": case, "quantity": q, "value": p[q]}
                 for q in ("flops_per_product", "products", "flops_per_s", "flops_per_s_best")]
    return rows


def _g(v: float) -> str:
    return f"{v / 1e9:,.2f}"


def _shares(r: dict) -> str:
    if "flops_share" not in r:
        return ""
    return f"{100 * r['flops_share']:.0f} %, {100 * r['time_share']:.0f} %"


def table(res: dict) -> str:
    hw, peak = res["hardware"], res["peak_flops_per_s"]
    lines = [f"Hardware: {hw['jax_device']} ({hw['jax_platform']}), {hw['cpu']}, "
             f"{hw['cores']} cores; JAX {hw['jax']}; {hw['date']}; 1-min load average "
             f"{hw['loadavg_start']} at start, {res['loadavg_end']} at end",
             f"Matmul peak: {_g(peak)} GFLOP/s ({res['matmul']['before']['size']}² float32; "
             f"before {_g(res['matmul']['before']['flops_per_s'])}, after "
             f"{_g(res['matmul']['after']['flops_per_s'])})", "",
             "| case | batch | hidden | GFLOP / update | MB accessed / update | FLOP / byte "
             "| ms / update | GFLOP/s | fraction of peak | part's share: FLOPs, time |",
             "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for case, r in res["rows"].items():
        mb = "" if r["bytes_per_update"] is None else f"{r['bytes_per_update'] / 1e6:,.1f}"
        fb = "" if r["flops_per_byte"] is None else f"{r['flops_per_byte']:.2f}"
        lines.append(f"| {case} | {r['batch']} | {r['hidden']} | {r['flops_per_update'] / 1e9:.3f}"
                     f" | {mb} | {fb} | {1e3 * r['s_per_update']:.2f} | {_g(r['flops_per_s'])} "
                     f"| {r['fraction_of_peak']:.3f} | {_shares(r)} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> dict:
    argv = sys.argv[1:] if argv is None else argv
    args = parse(BenchFlopsArgs, argv, PROG, __doc__)
    platform = _platform()
    size, products = MATMUL[platform]
    size, products = args.matmul_size or size, args.matmul_products or products
    for case in args.cases:  # the updates a multiple of each n_g, before anything compiles
        updates_fn(case_config(case), args.updates or default_updates(case, platform))
    hw = hardware()
    before = matmul_peak(size, products, args.matmul_reps)
    print(f"matmul {size}² before: {_g(before['flops_per_s'])} GFLOP/s", flush=True)
    rows = {}
    for case in args.cases:
        updates = args.updates or default_updates(case, platform)
        cfg = case_config(case)
        cases = {case: cfg} | ({f"{case} -{p}": without(cfg, p) for p in PARTS}
                               if args.parts else {})
        for label, c in cases.items():
            r = bench_case(c, updates, args.reps, before["flops_per_s"])
            rows[label] = r
            print(f"{label}: {r['flops_per_update'] / 1e9:.3f} GFLOP/update, "
                  f"{1e3 * r['s_per_update']:.2f} ms/update, {_g(r['flops_per_s'])} GFLOP/s",
                  flush=True)
    after = matmul_peak(size, products, args.matmul_reps)
    print(f"matmul {size}² after: {_g(after['flops_per_s'])} GFLOP/s", flush=True)
    peak = max(before["flops_per_s"], after["flops_per_s"])
    add_shares(rows)
    for r in rows.values():
        r["peak_flops_per_s"] = peak
        r["fraction_of_peak"] = r["flops_per_s"] / peak
    res = {"hardware": hw, "loadavg_end": round(os.getloadavg()[0], 2),
           "command": " ".join([PROG, *argv]),
           "matmul_precision": str(jax.config.jax_default_matmul_precision or "default"),
           "args": dataclasses.asdict(args), "matmul": {"before": before, "after": after},
           "peak_flops_per_s": peak, "rows": rows}
    print()
    print(table(res))
    if args.tidy:
        name = args.name or f"{STUDY}_{platform}_{hw['date']}"
        from experiments.tools.results_data import replace_named

        replace_named(args.tidy, tidy_rows(res, name, args.note))
        print(f"wrote rows {name} into {args.tidy}")
    return report(res, args.out)


if __name__ == "__main__":
    cli(main)
