"""The paper's Figs. 6–11 from saved results and a published policy, and our numbers beside the
paper's.

    python -m experiments.figures.paper_figures
    python -m experiments.figures.paper_figures --out-dir /tmp/figs --table /tmp/figs/table.md

Nothing is trained, and only Fig. 8 evaluates: it draws the 20-pair episodes of a published
policy (``--trajectories POLICY``, default the G3 policy file), run here on the eval command's
20 pairs. Every other figure is drawn from the tidy tables of ``experiments/results/``
(``experiments.tools.results_data``), named by options whose defaults are the committed ones
(``experiments/results/figures.csv``: a row per figure and source).
A source is ``LABEL=PATH#FILTER``: PATH a table, FILTER ``key=value,...`` selecting its rows
(a bare word is ``variant=WORD``):

- ``curves.csv.gz``: per-chunk logs; each (study, run, agent) is one seed, x its environment
  steps;
- ``tta.csv``: time-to-accuracy runs; each run is one seed, its held-out-pair error against
  environment steps;
- ``evals.csv``: evaluations (Fig. 11 and the accuracy table): each ``name`` (one evaluation of
  one checkpoint) is one seed;
- ``robustness.csv``: ``python -m experiments.studies.robustness`` rows;

and, as before, the JSON outputs themselves: a sweep's OUT.json (``PATH#VARIANT``), a run
directory or ``metrics.jsonl``, a ``time_to_accuracy`` output, a baselines file (JSON whose
``rows`` each carry ``method`` or ``variant``, ``seed`` and ``curves``), a ``python -m
bgcb_jax.eval`` results.json or a robustness output.

Sources with the same label pool their seeds: the figure draws their mean with a ± one
standard deviation band over seeds (each seed interpolated onto the first one's steps, up to
the shortest), or the one line of a single seed; the legend gives the count. A source whose
file is missing, or whose filter selects nothing, is skipped with a printed note, and a figure
with no source left is skipped the same way (exit status 0): the baselines figure waits for
``experiments/baselines/run.py``'s output.

Outputs: ``OUT_DIR/paper_fig{6,7,8,9,10,11}.png`` and the markdown ``--table`` with the inputs
used, the 20-pair accuracy and the noise table beside the paper's numbers. Fig. 11's paths
are ``python -m experiments.studies.robustness --plot``'s, linked when present.
"""

from __future__ import annotations

import functools  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import os  # noqa: E402
from dataclasses import dataclass  # noqa: E402
from pathlib import Path

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.ticker import FuncFormatter  # noqa: E402

from bgcb_jax.agent.entropy import target_entropy  # noqa: E402
from bgcb_jax.config import ConfigError  # noqa: E402
from experiments.common import cli, parse  # noqa: E402
from experiments.figures import plot_tta  # noqa: E402
from experiments.figures.plot_curves import _steps_fmt, load_run  # noqa: E402
from experiments.tools import results_data  # noqa: E402

R = "experiments/results/"
CURVES, TTA, EVALS = R + "curves.csv.gz", R + "tta.csv", R + "evals.csv"
PAPER_20_PAIRS = (2.147, 0.176)  # mean ± std final error in mm, 20 pairs (section 4.2, Fig. 8)
# Fig. 11 and section 4.4: the levels and the mean ± std final error in mm at each, its pairs.
PAPER_SIGMAS = (0.0, 0.5, 0.75, 1.0, 1.5, 2.0)
PAPER_NOISE_MM = ((2.372, 0.123), (2.271, 0.014), (3.148, 0.818), (2.368, 0.144),
                  (4.706, 2.295), (5.547, 2.347))
H_ACTIONS = 9  # |A| of the arm


def _h_star(rho: list[float]) -> np.ndarray:
    """H*(ρ) of the trainer's schedule (eq 26, ``entropy_max = "uniform"``), for a log that
    kept ρ but not the target."""
    return np.asarray(target_entropy(np.asarray(rho, float), H_ACTIONS), float)


FIGURES = Path(__file__).resolve().parents[2] / R / "figures.csv"
"""Which rows each figure draws by default: ``experiments/results/figures.csv``, one row per
figure × source (``figure``: the option below; ``label``: the legend's; ``table``: a file under
``experiments/results/``; ``filter``: its rows, ``key=value,...``). A new run goes into a
figure by a row there, not by code; an option on the command line replaces its rows."""


@functools.cache
def _selection() -> tuple[dict, ...]:
    return tuple(results_data.read_csv(FIGURES))


def _defaults(figure: str) -> tuple[str, ...]:
    """The ``[LABEL=]PATH[#FILTER]`` sources of one figure in ``FIGURES``, in its order."""
    out = []
    for r in _selection():
        if r["figure"] == figure:
            spec = R + str(r["table"]) + (f"#{r['filter']}" if r["filter"] else "")
            out.append(f"{r['label']}={spec}" if r["label"] else spec)
    return tuple(out)


@dataclass(frozen=True)
class PaperFiguresArgs:
    """Options of ``python -m experiments.figures.paper_figures`` (the defaults: ``FIGURES``)."""

    curves: tuple[str, ...] = _defaults("curves")
    """Figs. 6 and 7: reward, final error, H(π) with H*, ρ against environment steps."""
    ablation: tuple[str, ...] = _defaults("ablation")
    """Fig. 10: the ablation variants (the `cpu` preset's departures)."""
    ablation_paper: tuple[str, ...] = _defaults("ablation_paper")
    """Fig. 10's panel at the paper's settings: the `paper` preset and its ablations, drawn
    beside the departures' as ``paper_fig10_paper.png``."""
    baselines: tuple[str, ...] = _defaults("baselines")
    """Fig. 9: our model against the baselines (``tta.csv`` runs: each system's error on the
    100 held-out pairs against wall-clock, one curve a seed, a system's seeds in one colour)."""
    baselines_gpu: tuple[str, ...] = _defaults("baselines_gpu")
    """Fig. 9's GPU panel, beside the CPU's in ``paper_fig9.png``: the same on one GPU (the
    `wide` preset and, once measured, Brax's PPO and SAC with ``--settings brax-gpu``); no
    source left: the CPU's panel alone."""
    baselines_paper: tuple[str, ...] = _defaults("baselines_paper")
    """Fig. 9's panel at the paper's settings, drawn as ``paper_fig9_paper.png``: the `paper`
    preset and SAC (Table 4) from the sweep's per-chunk logs, the baselines at Tables 2–3 from
    their held-out curves (``tta.csv``), each against environment steps: the budget there is
    the paper's 10⁶ steps, not wall-clock."""
    noise: tuple[str, ...] = _defaults("noise")
    """Fig. 11's bars and the noise table: ``python -m experiments.studies.robustness`` rows, and
    ``LABEL=PATH`` to ``python -m bgcb_jax.eval --noise`` results (one ``name`` a seed)."""
    accuracy: tuple[str, ...] = _defaults("accuracy")
    """The accuracy table: ``python -m bgcb_jax.eval`` results (one ``name`` a seed)."""
    trajectories: str = _defaults("trajectories")[0]
    """Fig. 8: a published policy file, a run directory or a checkpoint step whose policy's
    20-pair episodes are drawn; left out with a note when missing."""
    paths_figure: str = "docs/robustness_trajectories.png"
    """Fig. 11's wrist paths (``python -m experiments.studies.robustness --plot``), linked when
    present."""
    out_dir: str = "docs"
    """Where the PNGs go."""
    table: str = "docs/paper_figures.md"
    """Where the markdown goes."""
    smooth: int = 1
    """Running mean over this many chunks before the bands (1: raw)."""


def _spec(spec: str) -> tuple[str | None, Path, str | None]:
    """(label, path, filter or variant) of ``[LABEL=]PATH[#FILTER]`` (a label may hold ``=``,
    a path does not)."""
    head, _, variant = spec.partition("#")
    label, sep, path = head.rpartition("=")
    return (label if sep else None), Path(path), (variant or None)


def _is_table(path: Path) -> bool:
    return path.name.endswith((".csv", ".csv.gz"))


@functools.cache
def _table_rows(path: Path, stamp: tuple[int, int]) -> tuple[dict, ...]:
    """Every row of the tidy table at ``path``, read once per version (``stamp``: its mtime
    and size) however many sources select from it; callers only read the rows."""
    return tuple(results_data.read_csv(path))


def _table(path: Path, where: str | None) -> list[dict]:
    st = path.stat()
    return results_data.matching(_table_rows(path.resolve(), (st.st_mtime_ns, st.st_size)),
                                 results_data.parse_filter(where))


def _eval_results(rows: list[dict]) -> dict:
    """The rows of one evaluation in ``evals.csv`` as the ``bgcb_jax.eval`` results.json
    they came from (``pairs_N`` and ``noise_X`` entries, the noise protocol, the device)."""
    keys = ("mean_mm", "std_mm", "median_mm", "success_rate", "pairs")
    out = {"step": rows[0]["chunk"], "env_steps": rows[0]["env_steps"],
           "device": rows[0]["eval_device"]}
    for r in rows:
        res = {k: r[k] for k in keys}
        if r["protocol"] == "pairs":
            out[f"pairs_{r['pairs']}"] = res
        else:
            out[f"noise_{float(r['protocol'].removeprefix('burst sigma ')):g}"] = res
            out["noise_protocol"] = {"reading": r["noise_reading"], "window": r["noise_window"],
                                     "pairs": r["pairs"]}
    return out


def _robustness_results(rows: list[dict]) -> dict:
    """``robustness.csv`` rows as the ``experiments.studies.robustness`` output they came from."""
    policies = {}
    for r in rows:
        pol = policies.setdefault(r["policy"], {"run": r["policy"], "preset": r["preset"],
                                                "protocols": {}})
        prot = pol["protocols"].setdefault((r["reading"], r["window"], r["noise_seed"]), {
            "reading": r["reading"], "window": r["window"], "levels": {}})
        prot["levels"][f"{r['sigma']:g}"] = {k: r[k] for k in ("mean_mm", "std_mm",
                                                               "success_rate")}
    r0 = rows[0]
    return {"pairs": r0["pairs"], "wall_s": r0["wall_s"],
            "hardware": {"jax_platform": r0["device"], "jax_device": r0["device"],
                         "cores": r0["cpu"].split(", ")[-1].split()[0],
                         "cpu": r0["cpu"].split(", ")[0], "loadavg_start": r0["loadavg_start"],
                         "date": r0["date"]},
            "policies": [{**p, "protocols": list(p["protocols"].values())}
                         for p in policies.values()]}


def _read(specs, left_out_of: str):
    """(label, path, JSON) of each ``[LABEL=]PATH`` whose file exists, one a seed (each
    evaluation ``name`` of ``evals.csv``; a robustness table whole); a missing one, or a
    filter that selects nothing, is left out with a printed note naming what it is left out
    of."""
    for spec in specs:
        label, path, where = _spec(spec)
        if not path.exists():
            print(f"note: {path} is missing; left out of {left_out_of}")
            continue
        if not _is_table(path):
            yield label, path, json.loads(path.read_text())
            continue
        rows = _table(path, where)
        if not rows:
            print(f"note: {path} has no rows of {where!r}; left out of {left_out_of}")
        elif "policy" in rows[0]:
            yield label, path, _robustness_results(rows)
        else:
            for (name,), items in results_data.groups(rows, ("name",)).items():
                yield label or name, path, _eval_results(items)


def _series(steps, **curves) -> dict:
    return {"steps": np.asarray(steps, float),
            **{k: np.asarray(v, float) for k, v in curves.items() if v is not None}}


def _from_rows(data: dict, variant: str | None, label: str | None) -> list[tuple[str, dict]]:
    """Seeds of a sweep OUT.json or a baselines file."""
    info = data.get("info", {})
    per_chunk = info.get("iters_per_chunk", 0) * info.get("num_envs", 0)
    out = []
    for r in data["rows"]:
        name = r.get("method") or r.get("variant")
        if variant is not None and name != variant:
            continue
        c = r["curves"]
        n = len(next(iter(c.values())))
        steps = c.get("env_steps") or [per_chunk * (i + 1) for i in range(n)]
        rho = c.get("rho_state", c.get("rho"))
        h_star = c.get("target_entropy")
        if h_star is None and rho is not None:
            h_star = _h_star(rho)
        out.append((label or name, {**_series(
            steps, episode_return=c.get("episode_return"), eval_error_mm=c.get("eval_error_mm"),
            policy_entropy=c.get("policy_entropy"), target_entropy=h_star, rho=rho),
            "device": r.get("device") or info.get("hardware", {}).get("jax_device", "?"),
            "h_star_from_rho": "target_entropy" not in c}))
    return out


def _from_table(path: Path, where: str | None, label: str | None) -> list[tuple[str, dict]]:
    """Seeds of ``curves.csv.gz`` (one a study, run and agent) or ``tta.csv`` (one a run)."""
    rows = _table(path, where)
    if not rows:
        print(f"note: {path} has no rows of {where!r}; left out")
        return []
    out = []
    if "error_mm" in rows[0]:  # tta.csv
        for (run,), items in results_data.groups(rows, ("run",)).items():
            out.append((label or run, {**_series([r["env_steps"] for r in items],
                                                 eval_error_mm=[r["error_mm"] for r in items]),
                                       "device": str(items[0]["hardware"])}))
        return out
    def col(items, key, keep=lambda r: True):
        got = [r.get(key) for r in items]
        if all(v is None for v in got):
            return None
        return [v if v is not None and keep(r) else math.nan
                for v, r in zip(got, items, strict=True)]

    def ended(r):  # chunks in which no training episode ended log a return of 0
        return r.get("train_episodes") is None or r["train_episodes"] > 0

    for (_, run, agent), items in results_data.groups(rows, ("study", "run", "agent")).items():
        rho = col(items, "rho_state")
        h_star = col(items, "target_entropy")
        from_rho = h_star is None or any(v is None for v in (r.get("target_entropy")
                                                             for r in items))
        if from_rho and rho is not None:
            h_star = _h_star(rho)
        name = run if agent is None else f"{run} agent {agent}"
        out.append((label or name, {**_series(
            [r["env_steps"] for r in items], episode_return=col(items, "episode_return", ended),
            eval_error_mm=col(items, "eval_error_mm"),
            policy_entropy=col(items, "policy_entropy"),
            target_entropy=h_star, rho=rho),
            "device": items[0].get("device") or "?", "h_star_from_rho": from_rho}))
    return out


def load_source(spec: str) -> list[tuple[str, dict]]:
    """[(label, series)] of one source; [] with a printed note when its file is missing."""
    label, path, variant = _spec(spec)
    if not path.exists():
        print(f"note: {path} is missing; {label or path.name} left out")
        return []
    if _is_table(path):
        return _from_table(path, variant, label)
    if path.is_dir() or path.suffix == ".jsonl":
        r = load_run(str(path))
        return [(label or r["label"], {**_series(
            r["steps"], episode_return=r["episode_return"], eval_error_mm=r["eval_error_mm"],
            policy_entropy=r["policy_entropy"], target_entropy=r["target_entropy"],
            rho=r["rho"]), "device": "train run (device not in its files)"})]
    data = json.loads(path.read_text())
    if "rows" in data:
        got = _from_rows(data, variant, label)
        if not got:
            print(f"note: {path} has no rows of variant {variant!r}; left out")
        return got
    if "curve" in data:
        c = data["curve"]
        return [(label or path.stem, {**_series([p["env_steps"] for p in c],
                                                eval_error_mm=[p["error_mm"] for p in c]),
                                      "device": str(data.get("hardware", "?"))})]
    print(f"note: {path} is neither a sweep, a run, a time_to_accuracy nor a baselines file; "
          "left out")
    return []


def pooled(specs) -> dict[str, list[dict]]:
    groups: dict[str, list[dict]] = {}
    for spec in specs:
        for label, s in load_source(spec):
            groups.setdefault(label, []).append(s)
    return groups


def band(seeds: list[dict], key: str, k: int = 1):
    """(x, mean, std, n) over the seeds that have ``key``: each seed's finite points
    interpolated onto the first seed's steps up to the shortest seed's last step."""
    from experiments.figures.plot_curves import smooth

    have = [s for s in seeds if key in s and np.isfinite(s[key]).any()]
    if not have:
        return None
    end = min(s["steps"][np.isfinite(s[key])][-1] for s in have)
    x = have[0]["steps"]
    x = x[x <= end]
    ys = []
    for s in have:
        ok = np.isfinite(s[key])
        ys.append(np.interp(x, s["steps"][ok], smooth(s[key], k)[ok]))
    ys = np.asarray(ys)
    return x, ys.mean(0), ys.std(0), len(have)


def _draw(ax, groups, key, k, log=False, ls="-", legend=True) -> bool:
    drawn = False
    for i, (label, seeds) in enumerate(groups.items()):
        b = band(seeds, key, k)
        if b is None:
            continue
        x, m, s, n = b
        c = f"C{i % 10}"
        ax.plot(x, m, ls, color=c, lw=1.3,
                label=f"{label} ({n} seed{'s' if n > 1 else ''})" if legend else None)
        if n > 1:
            lo = np.maximum(m - s, m * 0.05) if log else m - s
            ax.fill_between(x, lo, m + s, color=c, alpha=0.2, lw=0)
        drawn = True
    if log:
        ax.set_yscale("log")
    ax.grid(alpha=0.3, which="both" if log else "major")
    return drawn


def _finish(fig, axes, out: Path, title: str) -> None:
    axes[-1].set_xlabel("environment steps")
    axes[-1].xaxis.set_major_formatter(FuncFormatter(_steps_fmt))
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
    print(f"wrote {out}")


def reward_error_figure(groups, out: Path, title: str, k: int) -> bool:
    """Two panels, as Figs. 6, 9 and 10: (a) episode return, (b) final error."""
    if not groups:
        print(f"note: no input for {out.name}; skipped")
        return False
    fig, (a, b) = plt.subplots(2, 1, figsize=(7.5, 7), sharex=True)
    if not _draw(a, groups, "episode_return", k, legend=False):
        a.text(0.5, 0.5, "no episode return in these inputs", ha="center",
               transform=a.transAxes, fontsize=8)
    _draw(b, groups, "eval_error_mm", k, log=True)
    b.axhline(3.0, color="k", lw=0.8, ls=":")
    a.set_ylabel("(a) episode return")
    b.set_ylabel("(b) final distance error, mm")
    b.legend(fontsize=7)
    _finish(fig, (a, b), out, title)
    return True


def entropy_figure(groups, out: Path, k: int) -> bool:
    """Fig. 7: (a) H(π) solid and H* dashed, (b) ρ."""
    if not groups:
        print(f"note: no input for {out.name}; skipped")
        return False
    fig, (a, b) = plt.subplots(2, 1, figsize=(7.5, 6), sharex=True)
    _draw(a, groups, "policy_entropy", k)
    _draw(a, groups, "target_entropy", 1, ls="--", legend=False)
    _draw(b, groups, "rho", 1, legend=False)
    a.set_ylabel("(a) entropy, nats")
    a.text(0.99, 0.97, "solid: H(π)   dashed: target H*", transform=a.transAxes, ha="right",
           va="top", fontsize=7.5)
    a.legend(fontsize=7, loc="lower left")
    b.set_ylabel("(b) dopamine proportion ρ")
    _finish(fig, (a, b), out, "Fig. 7: adaptive target entropy (mean ± std over seeds)")
    return True


def _hardware(hw: dict) -> str:
    if hw.get("jax_platform") == "cpu":
        return f"{hw['cores']}-core CPU ({hw['cpu']}), load average {hw['loadavg_start']} at start"
    return hw["jax_device"]


def noise_rows(specs) -> list[dict]:
    """The rows of Fig. 11 and the noise table, from two kinds of input:

    - a ``python -m experiments.studies.robustness`` output: a row per policy, reading and
      window, each
      level's mean error and its spread pooled over the noise seeds (pairs × draws);
    - ``LABEL=PATH`` to a ``python -m bgcb_jax.eval --noise`` results.json, one file a seed:
      files of one label pool into one row (:func:`_seed_noise_row`)."""
    rows, evals = [], {}
    for label, p, data in _read(specs, "Fig. 11 and the noise table"):
        if "noise_protocol" in data:
            evals.setdefault(label or p.stem, []).append((p, data))
            continue
        for pol in data["policies"]:
            groups: dict = {}
            for prot in pol["protocols"]:
                groups.setdefault((prot["reading"], prot["window"]), []).append(prot["levels"])
            for (reading, window), draws in groups.items():
                levels = {}
                for x in draws[0]:
                    means = np.array([d[x]["mean_mm"] for d in draws])
                    stds = np.array([d[x]["std_mm"] for d in draws])
                    levels[float(x)] = {
                        "mean_mm": float(means.mean()),
                        "std_mm": float(np.sqrt(np.mean(stds ** 2) + means.var())),
                        "success_rate": float(np.mean([d[x]["success_rate"] for d in draws])),
                    }
                rows.append({"file": str(p), "policy": Path(pol["run"]).name,
                             "preset": pol.get("preset"), "reading": reading, "window": window,
                             "draws": len(draws), "pairs": data["pairs"],
                             "spread": "pairs and draws", "levels": levels,
                             "source": f"{_hardware(data['hardware'])}, "
                                       f"{data['hardware']['date']}, "
                                       f"{data.get('wall_s')} s for the file"})
    return rows + [_seed_noise_row(label, items) for label, items in evals.items()]


def _seed_noise_row(label: str, items: list[tuple[Path, dict]]) -> dict:
    """One row over seeds from ``bgcb_jax.eval`` results of one protocol: at each level the mean
    over seeds of each seed's mean error, ± the standard deviation of those means, and the mean
    share within 3 mm; level 0 is the clean score of the same pairs. Files evaluated under
    different protocols (reading, window, pairs) do not pool: ValueError names them."""
    protocols = {(d["noise_protocol"]["reading"], d["noise_protocol"]["window"],
                  d["noise_protocol"]["pairs"]) for _, d in items}
    if len(protocols) > 1:
        raise ValueError(f"noise: the files of {label!r} were evaluated under different "
                         f"protocols {sorted(protocols)}: {[str(p) for p, _ in items]}")
    ((reading, window, pairs),) = protocols
    levels = {}
    for x in PAPER_SIGMAS:
        key = f"pairs_{pairs}" if x == 0 else f"noise_{x:g}"
        if all(key in d for _, d in items):
            levels[x] = _over_seeds([d[key] for _, d in items])
    return {"file": ", ".join(str(p) for p, _ in items), "policy": label,
            "preset": f"{len(items)} seed{'s' if len(items) > 1 else ''}", "reading": reading,
            "window": window, "draws": 1, "pairs": pairs, "spread": "seeds", "levels": levels,
            "source": f"{items[0][1].get('device')} (`python -m bgcb_jax.eval` results of "
                      f"{label})"}


def _over_seeds(results: list[dict]) -> dict:
    """One protocol's results for the seeds of a label (``mean_mm`` and ``success_rate`` each):
    the mean over seeds of each seed's mean error, the standard deviation of those means, the
    means themselves and the mean share within 3 mm."""
    means = np.array([r["mean_mm"] for r in results])
    return {"mean_mm": float(means.mean()), "std_mm": float(means.std()),
            "per_seed": [float(m) for m in means],
            "success_rate": float(np.mean([r["success_rate"] for r in results]))}


def noise_figure(rows, out: Path) -> bool:
    if not rows:
        print(f"note: no robustness input for {out.name}; skipped")
        return False
    windows = list(dict.fromkeys(r["window"] for r in rows))
    fig, axes = plt.subplots(len(windows), 1, figsize=(9, 3.6 * len(windows)), squeeze=False)
    x = np.arange(len(PAPER_SIGMAS))
    for ax, window in zip(axes[:, 0], windows, strict=True):
        sel = [r for r in rows if r["window"] == window]
        w = 0.8 / (len(sel) + 1)
        pm, ps = zip(*PAPER_NOISE_MM, strict=True)
        ax.bar(x - 0.4 + w / 2, pm, w, yerr=ps, color="0.3", capsize=2, label="paper (Fig. 11)")
        for i, r in enumerate(sel, 1):
            m = [r["levels"].get(s, {}).get("mean_mm", np.nan) for s in PAPER_SIGMAS]
            s = [r["levels"].get(s, {}).get("std_mm", np.nan) for s in PAPER_SIGMAS]
            ax.bar(x - 0.4 + w / 2 + i * w, m, w, yerr=s, capsize=2, color=f"C{i - 1}",
                   label=f"{r['policy']} ({r['preset']}), {r['reading']}; ± over {r['spread']}")
        ax.set_xticks(x, [f"{s:g}" for s in PAPER_SIGMAS])
        ax.set_yscale("log")
        ax.axhline(3.0, color="k", lw=0.8, ls=":")
        ax.set_ylabel("final error, mm")
        ax.set_title(f"{window} burst window", fontsize=9)
        ax.grid(alpha=0.3, axis="y", which="both")
        ax.legend(fontsize=7, ncol=2)
    axes[-1, 0].set_xlabel("noise level x of N(0, x)")
    fig.suptitle("Fig. 11: final error under one burst of command noise (mean ± std; the "
                 "legend says over what)", fontsize=10)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
    print(f"wrote {out}")
    return True


def accuracy_rows(specs) -> list[dict]:
    groups: dict[str, list[tuple[Path, dict]]] = {}
    for label, path, data in _read(specs, "the accuracy table"):
        groups.setdefault(label or path.stem, []).append((path, data))
    rows = []
    for label, items in groups.items():
        row = {"label": label, "files": [p.name for p, _ in items], "seeds": len(items),
               "device": items[0][1].get("device")}
        for n in (20, 1000):
            got = [d[f"pairs_{n}"] for _, d in items if f"pairs_{n}" in d]
            if got:
                row[n] = _over_seeds(got)
        rows.append(row)
    return rows


def table(acc, noise, used: dict, figures: list[str], path: Path,
          sources: dict | None = None, notes: tuple[str, ...] = ()) -> str:
    sources = sources or {}
    lines = [
        "# The paper's figures from our results",
        "",
        "Written by `python -m experiments.figures.paper_figures` from saved results (nothing is "
        "trained or evaluated there); regenerate with the same command.",
        "",
        "## Accuracy (paper section 4.2, Fig. 8)",
        "",
        "Mean final error of the deterministic policy; over seeds, the mean ± std of the "
        "seeds' means (the paper: one policy, mean ± std over its 20 pairs).",
        "",
        "| policy | seeds | evaluated on | 20 pairs, mm | per seed | ≤ 3 mm | 1000 pairs, mm "
        "| ≤ 3 mm |",
        "| --- | ---: | --- | ---: | --- | ---: | ---: | ---: |",
        f"| paper | 1 | | {PAPER_20_PAIRS[0]:.3f} ± {PAPER_20_PAIRS[1]:.3f} (over pairs) | | "
        "| | |",
    ]
    for r in acc:
        a, b = r.get(20), r.get(1000)
        lines.append(
            f"| {r['label']} | {r['seeds']} | {r['device']} | "
            + (f"{a['mean_mm']:.3f} ± {a['std_mm']:.3f} | "
               f"{', '.join(f'{m:.3f}' for m in a['per_seed'])} | "
               f"{100 * a['success_rate']:.0f} % | "
               if a else "| | | ")
            + (f"{b['mean_mm']:.3f} ± {b['std_mm']:.3f} | {100 * b['success_rate']:.1f} % |"
               if b
               else " | |"))
    lines += ["", "## Command noise (paper section 4.4, Fig. 11)", ""]
    if noise:
        lines += ["Mean ± std final error in mm: over pairs and noise draws for a policy, over "
                  "seeds (of each seed's mean) for a row of several seeds; the paper's "
                  "column is its own pairs. Readings of N(0, x) and windows: "
                  "`docs/design.md` §11.", ""]
        lines += ["| policy | reading | window | draws × pairs | "
                  + " | ".join(f"x = {x:g}" for x in PAPER_SIGMAS) + " |",
                  "| --- | --- | --- | ---: |" + " ---: |" * len(PAPER_SIGMAS),
                  "| paper (Fig. 11) | | | | " + " | ".join(
                      f"{m:.3f} ± {sd:.3f}" for m, sd in PAPER_NOISE_MM) + " |"]
        for r in noise:
            cells = [f"{r['levels'][x]['mean_mm']:.3f} ± {r['levels'][x]['std_mm']:.3f}"
                     if x in r["levels"] else "" for x in PAPER_SIGMAS]
            lines.append(f"| {r['policy']} ({r['preset']}) | {r['reading']} | {r['window']} | "
                         f"{r['draws']} × {r['pairs']} | " + " | ".join(cells) + " |")
        lines += ["", "Evaluated on: " + "; ".join(sorted({r["source"] for r in noise})) + "."]
    else:
        lines.append("No robustness input.")
    lines += ["", "## Figures and their inputs", ""]
    for name in figures:
        lines.append(f"![{Path(name).stem}]({name})")
        lines.append("")
    for what, specs in used.items():
        lines.append(f"- {what}: " + "; ".join(f"`{s}`" for s in specs) if specs
                     else f"- {what}: none")
        for label, (n, devices) in sources.get(what, {}).items():
            lines.append(f"  - {label}: {n} seed{'s' if n > 1 else ''}, "
                         f"{', '.join(sorted(devices))}")
    lines += ["", *notes] if notes else []
    text = "\n".join(lines) + "\n"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    print(f"wrote {path}")
    return text


def wallclock_figure(specs, out: Path, gpu_specs=()) -> list[str]:
    """Fig. 9: each source's mean error on the held-out pairs against wall-clock
    (:func:`experiments.figures.plot_tta.draw`), the CPU's sources ``specs`` in one panel and,
    beside it where any is left, the GPU's ``gpu_specs`` in another; a source with no curve is
    left out. Returns the sources drawn (none: no figure)."""
    drawn: list[str] = []

    def curves(group) -> list:
        got = []
        for spec in group:
            try:
                got.append(plot_tta.load(spec))
            except (ConfigError, FileNotFoundError) as e:
                print(f"note: {spec} left out of {out.name}: {e}")
                continue
            drawn.append(spec)
        return got

    named = [(title, c) for title, c in (("(a) on the 2-core CPU", curves(specs)),
                                         ("(b) on one GPU", curves(gpu_specs))) if c]
    if not named:
        print(f"note: no input for {out.name}; skipped")
        return []
    plot_tta.plot_panels(named, str(out), "Fig. 9: against the baselines, equal wall-clock")
    print(f"wrote {out}")
    return drawn


def trajectories_figure(run: str, out: Path) -> bool:
    """Fig. 8: the wrist paths of a policy's 20-pair episodes (the eval command's pairs)."""
    if not Path(run).exists():
        print(f"note: {run} is missing; Fig. 8 left out")
        return False
    from bgcb_jax.eval import evaluate_checkpoint, plot_trajectories

    results, paths = evaluate_checkpoint(run, pairs=(20,))
    r = results["pairs_20"]
    print(f"Fig. 8: {run}, 20 pairs: {r['mean_mm']:.3f} ± {r['std_mm']:.3f} mm")
    name = Path(run).name.removesuffix(".msgpack")
    plot_trajectories(paths, out, f"Fig. 8: {name}, 20 pairs, {r['mean_mm']:.2f} ± "
                                  f"{r['std_mm']:.2f} mm (paper {PAPER_20_PAIRS[0]:.2f} ± "
                                  f"{PAPER_20_PAIRS[1]:.2f})")
    return True


def _present(specs) -> list[str]:
    """The specs whose file exists and, for a tidy table, whose filter selects a row."""
    out = []
    for s in specs:
        _, path, where = _spec(s)
        if path.exists() and (not _is_table(path) or _table(path, where)):
            out.append(s)
    return out


def main(argv: list[str] | None = None) -> dict:
    args = parse(PaperFiguresArgs, argv, "python -m experiments.figures.paper_figures", __doc__)
    out = Path(args.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    k = args.smooth
    made = []
    curves, baselines, ablation, ablation_paper, baselines_paper = (
        pooled(args.curves), pooled(args.baselines + args.baselines_gpu), pooled(args.ablation),
        pooled(args.ablation_paper), pooled(args.baselines_paper))
    if reward_error_figure(curves, out / "paper_fig6.png",
                           "Fig. 6: learning curves (mean ± std over seeds)", k):
        made.append(str(out / "paper_fig6.png"))
    if entropy_figure(curves, out / "paper_fig7.png", k):
        made.append(str(out / "paper_fig7.png"))
    if trajectories_figure(args.trajectories, out / "paper_fig8.png"):
        made.append(str(out / "paper_fig8.png"))
    drawn = wallclock_figure(args.baselines, out / "paper_fig9.png", args.baselines_gpu)
    if drawn:
        made.append(str(out / "paper_fig9.png"))
    if reward_error_figure(baselines_paper, out / "paper_fig9_paper.png",
                           "Fig. 9 at the paper's settings (mean ± std over seeds)", k):
        made.append(str(out / "paper_fig9_paper.png"))
    if reward_error_figure(ablation, out / "paper_fig10.png",
                           "Fig. 10: ablations (mean ± std over seeds)", k):
        made.append(str(out / "paper_fig10.png"))
    if reward_error_figure(ablation_paper, out / "paper_fig10_paper.png",
                           "Fig. 10 at the paper's settings (mean ± std over seeds)", k):
        made.append(str(out / "paper_fig10_paper.png"))
    noise = noise_rows(args.noise)
    if noise_figure(noise, out / "paper_fig11.png"):
        made.append(str(out / "paper_fig11.png"))
    used = {"Figs. 6 and 7": _present(args.curves), "Fig. 9": drawn,
            "Fig. 10": _present(args.ablation),
            "Fig. 10 at the paper's settings": _present(args.ablation_paper),
            "Fig. 9 at the paper's settings": _present(args.baselines_paper),
            "Fig. 8": [args.trajectories] if Path(args.trajectories).exists() else [],
            "Fig. 11 and the noise table":
            _present(args.noise),
            "accuracy table": _present(args.accuracy)}
    if Path(args.paths_figure).is_file():
        made.append(args.paths_figure)
    rel = [os.path.relpath(m, Path(args.table).parent) for m in made]
    summary = {what: {label: (len(seeds), {str(x["device"]) for x in seeds})
                      for label, seeds in groups.items()}
               for what, groups in (("Figs. 6 and 7", curves), ("Fig. 9", baselines),
                                    ("Fig. 10", ablation),
                                    ("Fig. 10 at the paper's settings", ablation_paper),
                                    ("Fig. 9 at the paper's settings", baselines_paper))}
    notes = ["Fig. 9's errors are on the held-out pairs of "
             "`python -m experiments.baselines.time_to_accuracy` (seed 777), against "
             "wall-clock with compilation: 100 of them, or as many as a legend entry names "
             "(the Brax runs on one GPU score 1000, `--pairs 1000`).",
             "Fig. 9 at the paper's settings: the BG–CB rows' errors are the sweep's per-chunk "
             "log pairs, the baselines' the same 100 held-out pairs, against environment steps."]
    if any(x.get("h_star_from_rho") for seeds in curves.values() for x in seeds):
        notes.append("Fig. 7's H* for a sweep that did not log it is eq 26 of its logged ρ.")
    text = table(accuracy_rows(args.accuracy), noise, used, rel, Path(args.table), summary,
                 tuple(notes))
    return {"figures": made, "table": text}


if __name__ == "__main__":
    cli(main)
