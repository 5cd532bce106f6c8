"""The committed results as tables: readers of the tidy files under ``experiments/results/``.

Each file is one table, one row per observation (CSV; ``.csv.gz`` for the per-chunk logs):

- ``evals.csv``: one row per policy × checkpoint × protocol, from ``python -m bgcb_jax.eval``
  of a trainer run and from a sweep's held-out evaluations (``sweep.py``'s ``TIDY_FIELDS``,
  with the study, the run's label and the name of the evaluation in front);
- ``curves.csv.gz``: one row per run (or sweep agent) × chunk, every value its
  ``metrics.jsonl`` (or a sweep's curves) logged after that chunk, with the chunk's
  wall-clock where it was recorded;
- ``tta.csv``: one row per time-to-accuracy run × held-out evaluation: the run's times to
  each threshold (``reached_10mm_s`` ... ``reached_3mm_s``, and ``reached_99pct_s`` with its
  ``success_pairs`` where the run recorded the share of the eval command's pairs within the
  task's threshold, or for a Brax baseline the share of its held-out pairs themselves,
  ``success_pairs`` = ``pairs``; empty: not reached, or for ``reached_99pct_s`` with
  ``success_pairs`` empty, not recorded), then the evaluation's own cells (``error_mm``,
  ``success_rate``);
- ``throughput.csv``: one row per benchmark case × quantity;
- ``failures.csv``, ``flips.csv``, ``robustness.csv``: ``experiments.studies.failure_modes`` and
  ``experiments.studies.robustness`` outputs, one row per run × group (× level).
- ``figures.csv``: no results, a selection: one row per figure × source that
  ``experiments.figures.paper_figures`` draws by default (figure, label, table, filter).

A cell that is empty reads as None, a number as int or float, anything else as the string.
:func:`write_csv` writes such a table (None as an empty cell); a ``.gz`` one is compressed with
mtime 0 and no file name in its header, so the same rows always give the same bytes.
"""

from __future__ import annotations

import csv
import gzip
import io
import json
from dataclasses import dataclass
from pathlib import Path

import tyro

from bgcb_jax import config as config_lib
from bgcb_jax.config import ConfigError
from experiments.common import SUCCESS_KEY, THRESHOLDS_MM, cli, parse

RESULTS = Path("experiments") / "results"


def _value(text: str):
    if text == "":
        return None
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text


def open_text(path: str | Path) -> io.TextIOBase:
    """A text stream of ``path``, gzip-decompressed when its name ends in ``.gz``."""
    path = Path(path)
    if path.suffix == ".gz":
        return gzip.open(path, "rt", newline="")
    return open(path, newline="")


def write_text(path: str | Path, text: str) -> None:
    """Write ``text`` to ``path``, gzip-compressed when its name ends in ``.gz``: with mtime 0
    and no file name in the header, so the same text always gives the same bytes."""
    path = Path(path)
    data = text.encode()
    if path.suffix == ".gz":
        buf = io.BytesIO()
        with gzip.GzipFile(filename="", mode="wb", fileobj=buf, compresslevel=9, mtime=0) as f:
            f.write(data)
        data = buf.getvalue()
    path.write_bytes(data)


def write_csv(path: str | Path, rows: list[dict], fields: list[str] | None = None) -> None:
    """A tidy CSV (or ``.csv.gz``, byte-reproducible) of ``rows``: a cell that is None is
    written empty; the columns are ``fields`` or every key in first-seen order."""
    fields = fields or list(dict.fromkeys(k for r in rows for k in r))
    out = io.StringIO(newline="")
    w = csv.DictWriter(out, fields)
    w.writeheader()
    w.writerows({k: ("" if r.get(k) is None else r[k]) for k in fields} for r in rows)
    write_text(path, out.getvalue())


def read_csv(path: str | Path) -> list[dict]:
    """Every row of a tidy CSV (or ``.csv.gz``) with typed cells."""
    with open_text(path) as f:
        return [{k: _value(v) for k, v in row.items()} for row in csv.DictReader(f)]


def matching(rows: list[dict], where: dict) -> list[dict]:
    """The rows whose cells equal ``where``'s values (compared as text)."""
    return [r for r in rows if all(str(r.get(k)) == str(v) for k, v in where.items())]


def parse_filter(text: str | None) -> dict:
    """``key=value,key=value`` → a dict; a bare word is ``variant=word`` (a sweep's spec)."""
    out = {}
    for part in filter(None, (text or "").split(",")):
        key, sep, value = part.partition("=")
        out.update({key: value} if sep else {"variant": key})
    return out


def groups(rows: list[dict], keys: tuple[str, ...]) -> dict[tuple, list[dict]]:
    """Rows grouped by the cells of ``keys``, in first-seen order."""
    out: dict[tuple, list[dict]] = {}
    for r in rows:
        out.setdefault(tuple(r.get(k) for k in keys), []).append(r)
    return out


EVAL_NOTE = "sweep held-out evaluation on the eval command's pairs"


def sweep_rows(prefix: str | Path, study: str, run: str, name: str) -> tuple[list, list]:
    """(evals rows, curves rows) of one ``experiments.studies.sweep --out PREFIX``: its
    ``PREFIX.tidy.csv`` with the study, the run's label and the evaluation's name in front
    (and the burst protocol's reading and window from ``PREFIX.json``), and each agent's
    per-chunk curves with the chunk's wall-clock (its run totals of skipped updates and
    diverged resets on its last chunk)."""
    prefix = Path(prefix)
    info_rows = json.loads(Path(f"{prefix}.json").read_text())
    info, agents = info_rows["info"], info_rows["rows"]
    noise = info.get("noise_protocol") or {}
    evals = []
    for r in read_csv(f"{prefix}.tidy.csv"):
        burst = str(r["protocol"]).startswith("burst")
        evals.append({"study": study, "run": run, "name": name, **r,
                      "noise_reading": noise.get("reading") if burst else None,
                      "noise_window": noise.get("window") if burst else None,
                      "eval_device": r.get("device"), "note": EVAL_NOTE})
    ends = info.get("chunk_end_s") or []
    per_chunk = info["iters_per_chunk"] * info["num_envs"]
    curves = []
    for a in agents:
        c = a["curves"]
        for i in range(len(next(iter(c.values())))):
            curves.append({"study": study, "run": run, "agent": a["agent"],
                           "variant": a["variant"], "seed": a["seed"], "device": a["device"],
                           "chunk": i + 1, "env_steps": (i + 1) * per_chunk,
                           "elapsed_s": round(ends[i], 3) if i < len(ends) else None,
                           **{k: v[i] for k, v in c.items()}})
        for k in ("skipped_updates", "diverged_resets"):  # run totals, on the last chunk
            if k in a and curves:
                curves[-1][k] = a[k]
    return evals, curves


def add_sweep(prefix: str | Path, study: str, run: str, name: str,
              results: str | Path = RESULTS) -> tuple[int, int]:
    """Append a sweep's rows (:func:`sweep_rows`) to ``evals.csv`` and ``curves.csv.gz``,
    replacing any earlier rows of the same study and run; returns the rows added to each."""
    evals, curves = sweep_rows(prefix, study, run, name)
    results = Path(results)
    for table, new in (("evals.csv", evals), ("curves.csv.gz", curves)):
        replace_rows(results / table, new, lambda r: (r["study"], r["run"]) == (study, run))
    return len(evals), len(curves)


def run_curves(run_dir: str | Path, study: str, run: str, variant: str,
               device: str) -> list[dict]:
    """curves.csv.gz rows of one trainer run directory: every line of its ``metrics.jsonl``
    (one a chunk) with the study, the run's label, the variant, the seed of its
    ``config.json`` and the device it ran on."""
    run_dir = Path(run_dir)
    cfg = json.loads((run_dir / "config.json").read_text())
    from bgcb_jax.training.rundir import METRICS, read_jsonl  # JAX with it: only to add runs

    rows = read_jsonl(run_dir / METRICS)
    return [{"study": study, "run": run, "agent": None, "variant": variant,
             "seed": cfg["seed"], "device": device, **r} for r in rows]


def add_runs(run_dirs: list[str | Path], variants: list[str], study: str, run: str,
             device: str, results: str | Path = RESULTS) -> int:
    """Append trainer runs' per-chunk logs (:func:`run_curves`, one variant name each) to
    ``curves.csv.gz``, replacing any earlier rows of the same study and run; returns the rows
    added."""
    rows = [r for d, v in zip(run_dirs, variants, strict=True)
            for r in run_curves(d, study, run, v, device)]
    replace_rows(Path(results) / "curves.csv.gz", rows,
             lambda r: (r["study"], r["run"]) == (study, run))
    return len(rows)


def _tta_points(label: str, name: str, system: str, hardware: str, date: str, command: str,
                budget_s, pairs: int, reached: dict, best_mm, curve: list[dict],
                success_pairs: int | None = None, clock: str | None = None) -> list[dict]:
    """tta.csv rows of one run: one per held-out evaluation on its curve. Every threshold gets
    its column, None where the run did not reach it or (the 99 % share, with
    ``success_pairs`` None) did not record it; ``clock``: what a scored run's seconds count
    from (``time_to_accuracy.score_run``), None for a run timed by its own clock."""
    reached = {f"{t:g}mm": None for t in THRESHOLDS_MM} | {SUCCESS_KEY: None} | reached
    return [{"run": label, "name": name, "preset": system, "hardware": hardware, "date": date,
             "command": command, "budget_s": budget_s, "pairs": pairs,
             "success_pairs": success_pairs,
             **{f"reached_{k}_s": v for k, v in reached.items()}, "best_mm": best_mm,
             "point": i + 1, "elapsed_s": p["elapsed_s"], "env_steps": p["env_steps"],
             "error_mm": p["error_mm"], "success_rate": p.get("success_rate"), "clock": clock}
            for i, p in enumerate(curve)]


def _eval_row(study: str, run: str, name: str, protocol: str, summary: dict, **cells) -> dict:
    """One evals.csv row: a protocol's summary (``evaluation.summary``) and the given cells."""
    burst = protocol.startswith("burst")
    return {"study": study, "run": run, "name": name, "agent": None, "variant": None,
            "seed": None, "config_diff": None, "chunk": None, "env_steps": None,
            "protocol": protocol, "noise_reading": "std" if burst else None,
            "noise_window": "random" if burst else None, "pairs": summary["pairs"],
            **{k: summary[k] for k in ("mean_mm", "std_mm", "median_mm", "success_rate")},
            "p99_mm": None, **cells}


def baseline_rows(path: str | Path, study: str, run: str, name: str,
                  command: str | None = None) -> tuple[list, list]:
    """(tta rows, evals rows) of one ``experiments.baselines.run --out PATH``: each seed's
    held-out curve (wall-clock, env steps, error and, where recorded, share within the
    threshold on its ``--pairs`` held-out pairs) as tta.csv rows of run ``RUN-sSEED``, and its
    final policy's protocols (the eval command's pairs, the bursts) as evals.csv rows.
    ``command`` stands in for a result that did not record its own."""
    res = json.loads(Path(path).read_text())
    hw, command = res["hardware"], res.get("command") or command or ""
    system = res["algo"] if res["algo"] == "ddpg" else f"brax {res['algo']}"
    device = f"{hw['jax_device']} ({hw['jax_platform']}), host {hw['cpu']}, {hw['cores']} cores"
    # evals.csv's device: "cpu" on the host, else the card's name, as a trainer run's rows.
    card = hw["jax_platform"] if hw["jax_platform"] == "cpu" else hw["jax_device"]
    tta, evals = [], []
    for r in res["runs"]:
        tta += _tta_points(f"{run}-s{r['seed']}", name, system, device, hw["date"], command,
                           res.get("budget_s"), res["brax_settings"]["num_eval_envs"],
                           r["reached_s"], r["best_heldout_mm"], r["curve"],
                           r.get("success_pairs"))
        protocols = [("pairs", v) for v in r["final"].values()]
        protocols += [(f"burst sigma {s}", v) for s, v in r.get("noise", {}).items()]
        for protocol, v in protocols:
            evals.append(_eval_row(
                study, run, name, protocol, v, variant=system, seed=r["seed"],
                env_steps=r["env_steps"], wall_s=r["wall_clock_s"], device=card,
                cpu=hw["cpu"], date=hw["date"], command=command, eval_device=card,
                note=f"{system}, stopped by {r.get('stopped_by', 'steps')}"))
    return tta, evals


def tta_rows(path: str | Path, run: str, name: str, command: str, date: str,
             hardware: str | None = None) -> list[dict]:
    """tta.csv rows of one ``python -m experiments.baselines.time_to_accuracy --out PATH``
    (a run, or ``--score-run`` of a finished one): one per held-out evaluation, with the
    time to 99 % and each evaluation's share where the result has them (a result made before
    they were recorded reads as not recorded). ``hardware`` stands in for the result's own
    (``--score-run`` records none: the run's clock is the run's, not the scoring machine's)."""
    res = json.loads(Path(path).read_text())
    return _tta_points(run, name, res["preset"], hardware or res["hardware"], date, command,
                       res["budget_s"], res["pairs"], res["reached_s"], res["best_mm"],
                       res["curve"], res.get("success_pairs"), res.get("clock"))


def eval_rows(results_json: str | Path, study: str, run: str, name: str, **cells) -> list[dict]:
    """evals.csv rows of one ``python -m bgcb_jax.eval --out DIR`` (its ``results.json``): one
    per protocol (``pairs_N``, ``noise_S``), the given cells (seed, wall_s, hardware, command,
    ...) in each."""
    res = json.loads(Path(results_json).read_text())
    rows = []
    for key, v in res.items():
        if key.startswith("pairs_"):
            protocol = "pairs"
        elif key.startswith("noise_") and key != "noise_protocol":
            protocol = f"burst sigma {key.removeprefix('noise_')}"
        else:
            continue
        rows.append(_eval_row(study, run, name, protocol, v, chunk=res["step"],
                              env_steps=res["env_steps"], **cells))
    return rows


def replace_rows(path: str | Path, new: list[dict], old_of) -> None:
    """Rewrite the table at ``path`` without the rows ``old_of(row)`` picks, then ``new``; a
    table not there yet is written with ``new`` alone."""
    path = Path(path)
    if not path.exists():
        write_csv(path, new)
        return
    with open_text(path) as f:
        fields = next(csv.reader(f))
    kept = [r for r in read_csv(path) if not old_of(r)]
    extra = [k for k in dict.fromkeys(k for r in new for k in r) if k not in fields]
    write_csv(path, kept + new, fields + extra)


def throughput_cells(study: str, name: str, hw: dict, date: str, command: str,
                     note: str) -> dict:
    """The cells a benchmark's rows share in ``throughput.csv``: its study and name, the first
    JAX device and the host (``experiments.common.hardware``), the date, command and note."""
    return {"study": study, "name": name, "device": hw["jax_device"],
            "cpu": f"{hw['cpu']}, {hw['cores']} cores", "date": date, "command": command,
            "note": note}


def replace_named(path: str | Path, rows: list[dict]) -> None:
    """Rewrite the tidy table at ``path`` without its rows of the same study and name as
    ``rows``, then ``rows`` (a benchmark's rows in ``throughput.csv``)."""
    names = {(r["study"], r["name"]) for r in rows}
    replace_rows(path, rows, lambda r: (r["study"], r["name"]) in names)


def _add_seeds(results: str | Path, study: str, run: str, tta: list[dict], evals: list[dict],
               labels: set[str], seeds: set[str]) -> tuple[int, int]:
    """Write ``tta`` and ``evals`` into ``results``' tta.csv and evals.csv in place of the tta
    rows of runs ``labels`` and the evals rows of ``study``/``run`` with a seed in ``seeds``
    (compared as text); returns the rows added."""
    results = Path(results)
    if tta or labels:  # nothing to add or replace: tta.csv stays as it is
        replace_rows(results / "tta.csv", tta, lambda r: r["run"] in labels)
    replace_rows(results / "evals.csv", evals, lambda r: (r["study"], r["run"]) == (study, run)
             and str(r["seed"]) in seeds)
    return len(tta), len(evals)


def add_baseline(path: str | Path, study: str, run: str, name: str,
                 results: str | Path = RESULTS, command: str | None = None) -> tuple[int, int]:
    """Append a baseline result's rows (:func:`baseline_rows`) to ``tta.csv`` and
    ``evals.csv``, replacing any earlier rows of the same runs and seeds (a run's other seeds
    stay); returns the rows added."""
    tta, evals = baseline_rows(path, study, run, name, command)
    return _add_seeds(results, study, run, tta, evals, {r["run"] for r in tta},
                      {str(r["seed"]) for r in evals})


def add_run(eval_results: list[str | Path], tta_json: str | Path | None, study: str, run: str,
            name: str, seed: int, cells: dict, tta_command: str, tta_hardware: str | None,
            results: str | Path = RESULTS) -> tuple[int, int]:
    """Append one seed of a trainer run, the twin of :func:`add_baseline`: its final
    checkpoint's protocols (``bgcb_jax.eval --out DIR``, each ``DIR/results.json``,
    :func:`eval_rows` with ``seed`` and ``cells``: wall_s, device, cpu, date, command, ...) to
    ``evals.csv``, and its held-out curve (``time_to_accuracy --score-run RUN --out
    TTA_JSON``, :func:`tta_rows`) to ``tta.csv`` as run ``RUN-sSEED`` with ``cells["date"]``.
    Earlier rows of the same study, run and seed (and of ``RUN-sSEED``) are replaced; the
    run's other seeds stay; ``tta_json`` None adds the evals rows alone. Returns the rows
    added."""
    evals = [r for p in eval_results
             for r in eval_rows(p, study, run, name, seed=seed, **cells)]
    if tta_json is None:
        return _add_seeds(results, study, run, [], evals, set(), {str(seed)})
    label = f"{run}-s{seed}"
    tta = tta_rows(tta_json, label, name, tta_command, cells["date"], tta_hardware)
    return _add_seeds(results, study, run, tta, evals, {label}, {str(seed)})


@dataclass(frozen=True)
class AddSweepArgs:
    """Add a sweep's held-out rows and curves to evals.csv and curves.csv.gz; or (``--baseline``)
    a baseline's held-out curves and final scores to tta.csv and evals.csv; or (``--trainer``)
    one seed of a trainer run: its checkpoint's eval command results to evals.csv, with
    ``--tta`` its scored curve to tta.csv and with ``--curves`` its per-chunk log to
    curves.csv.gz.

        python -m experiments.tools.results_data PREFIX --study S --run LABEL --name NAME
        python -m experiments.tools.results_data base.json --baseline --study S --run R --name N
        python -m experiments.tools.results_data EVAL/results.json --trainer --seed 0 \\
            --study S --run R --name N --date 2026-12-24 --command "python -m bgcb_jax.train ..." \\
            --tta tta.json --tta-command "python -m experiments.baselines.time_to_accuracy ..." \\
            --curves RUN_DIR
    """

    prefix: tyro.conf.Positional[str]
    """The sweep's ``--out PREFIX`` (PREFIX.json and PREFIX.tidy.csv); with --baseline the
    ``experiments.baselines.run --out`` JSON; with --trainer the eval command's results.json
    (``python -m bgcb_jax.eval RUN --out DIR``: DIR/results.json)."""
    study: str
    """The study its rows belong to."""
    run: str
    """The run's label in the tables."""
    name: str
    """The evaluation's name in evals.csv."""
    baseline: bool = False
    """PREFIX is an ``experiments.baselines.run`` result."""
    command: str | None = None
    """With --baseline: the command, for a result that did not record it; with --trainer: the
    commands that made the run and its evaluation (evals.csv's command)."""
    trainer: bool = False
    """PREFIX is the eval command's results.json of one seed of a trainer run."""
    seed: int | None = None
    """With --trainer: the run's seed."""
    date: str | None = None
    """With --trainer: the date the run was made (YYYY-MM-DD)."""
    cpu: str | None = None
    """With --trainer: the host the run trained on (evals.csv's cpu), e.g. "Xeon, 16 cores"."""
    wall_s: float | None = None
    """With --trainer: the run's wall-clock in seconds (default: the last point of --tta)."""
    device: str | None = None
    """With --trainer: the device the run trained on (evals.csv's and curves.csv.gz's device;
    default: the device the eval command names, which is right where it ran on that card)."""
    eval_device: str | None = None
    """With --trainer: where the eval command ran (default: the device it names)."""
    note: str | None = None
    """With --trainer: evals.csv's note."""
    tta: str | None = None
    """With --trainer: ``time_to_accuracy --score-run RUN --out TTA`` of the run, added to
    tta.csv as run ``RUN-sSEED``."""
    tta_command: str = ""
    """With --tta: the scoring command (tta.csv's command)."""
    tta_hardware: str | None = None
    """With --tta: the hardware the run trained on (tta.csv's hardware; default: the device
    above)."""
    curves: str | None = None
    """With --trainer: the run directory (its config.json and metrics.jsonl), added to
    curves.csv.gz under the study, the run and --seed, variant ``base``."""
    results: str = str(RESULTS)
    """The folder of the tables."""


def trainer_diff(run_dir: str | Path) -> str | None:
    """evals.csv's ``config_diff`` of a trainer run: what its ``config.json`` sets apart from
    its preset (``config.diff_from_preset``; the seed has its own column) as sorted JSON, None
    where nothing differs. The config is read as the trainer reads it (``config.load``: an
    older run's removed fields dropped, as a resume drops them)."""
    cfg = config_lib.to_dict(config_lib.load(Path(run_dir) / "config.json"))
    diff = {k: v for k, v in config_lib.diff_from_preset(cfg).items() if k != "seed"}
    return json.dumps(diff, sort_keys=True) if diff else None


def _evaluated_diff(curves: str | None, checkpoint: str | None) -> str | None:
    """``config_diff`` of the run the eval command read: the --curves run directory, else the
    one its results name (a run directory or one of its checkpoints) where its ``config.json``
    is there; None for a policy file, which holds no run's config."""
    if curves:
        return trainer_diff(curves)
    if not checkpoint:
        return None
    path = Path(checkpoint)
    run_dir = next((d for d in (path, path.parent.parent) if (d / "config.json").is_file()), None)
    return trainer_diff(run_dir) if run_dir else None


def add_trainer(a: AddSweepArgs) -> tuple[int, int, int]:
    """Rows of one seed of a trainer run (``--trainer``): (evals rows, tta rows, curves rows)."""
    for field, value in (("seed", a.seed), ("date", a.date)):
        if value is None:
            raise ConfigError(f"{field}: missing; --trainer needs --seed and --date")
    files = [("prefix", a.prefix, "the eval command's results.json"),
             ("tta", a.tta, "time_to_accuracy --score-run's JSON")]
    files += [("curves", str(Path(a.curves) / name), f"a run directory's {name}")
              for name in ("metrics.jsonl", "config.json") if a.curves]
    for field, path, what in files:  # all read before any table is written
        if path is not None and not Path(path).is_file():
            raise ConfigError(f"{field}: {path!r} is not a file; allowed: {what}")
    res = json.loads(Path(a.prefix).read_text())
    evaluated_on = res.get("device")
    device = a.device or evaluated_on
    tta = json.loads(Path(a.tta).read_text()) if a.tta else None
    wall_s = a.wall_s if a.wall_s is not None or tta is None else tta["curve"][-1]["elapsed_s"]
    cells = {"variant": "base", "wall_s": wall_s, "device": device, "cpu": a.cpu,
             "date": a.date, "command": a.command,
             "eval_device": a.eval_device or evaluated_on,
             "note": a.note, "config_diff": _evaluated_diff(a.curves, res.get("checkpoint"))}
    results = Path(a.results)
    n_t, n_e = add_run([a.prefix], a.tta, a.study, a.run, a.name, a.seed, cells,
                       a.tta_command, a.tta_hardware or device, results)
    n_c = 0
    if a.curves:
        rows = [{**r, "seed": a.seed}
                for r in run_curves(a.curves, a.study, a.run, "base", device)]
        replace_rows(results / "curves.csv.gz", rows, lambda r: (r["study"], r["run"]) ==
                     (a.study, a.run) and str(r["seed"]) == str(a.seed))
        n_c = len(rows)
    return n_e, n_t, n_c


def main(argv: list[str] | None = None) -> tuple[int, ...]:
    """``python -m experiments.tools.results_data PREFIX --study S --run LABEL --name NAME``."""
    a = parse(AddSweepArgs, argv, "python -m experiments.tools.results_data", __doc__)
    if a.trainer:
        n = add_trainer(a)
        print(f"{n[0]} evals rows, {n[1]} tta rows and {n[2]} curves rows for {a.study} / "
              f"{a.run}, seed {a.seed}")
        return n
    if a.baseline:
        n_t, n_e = add_baseline(a.prefix, a.study, a.run, a.name, command=a.command,
                                results=a.results)
        print(f"{n_t} tta rows and {n_e} evals rows for {a.study} / {a.run}")
        return n_t, n_e
    n_e, n_c = add_sweep(a.prefix, a.study, a.run, a.name, results=a.results)
    print(f"{n_e} evals rows and {n_c} curves rows for {a.study} / {a.run}")
    return n_e, n_c


if __name__ == "__main__":
    cli(main)
