"""The `paper` preset's readings at short budget: the table of docs/results.md §6, "Why the Adam
reading diverges", from the committed per-chunk logs.

The runs are the train command's, one per reading and seed (a CPU runs them one after
another; the sweep would run every update of ``learning_starts`` too under ``jax.vmap``):

    for step in adam sgd; do for hmax in uniform squashed; do for s in 0 1 2; do
      python -m bgcb_jax.train paper --agent.cerebellum-step $step --agent.entropy-max $hmax \\
        --seed $s --total-env-steps 13000 --iters-per-chunk 200 --eval-pairs 2 \\
        --checkpoint-every 1000 --run-dir runs/mech/$step-$hmax-s$s
    done; done; done

and the soft log σ bound under each cerebellar step (variants ``adam/uniform/soft``,
``sgd/uniform/soft``): the same with ``--agent.log-std-bound soft`` and H*_max uniform.

The bounded-step runs (study ``paper_reading_bounded``, docs/history.md §6) are the same
commands with ``--agent.cerebellum-max-step B`` (B from 0.1 to 0.001), and for the plain step
``--agent.lambda-nu L`` in place of ``--agent.cerebellum-step adam``; some at 23 000 steps.

``--add VARIANT=RUN_DIR ...`` writes such runs into ``experiments/results/curves.csv.gz`` (study
``--study``, run ``--run``); without it the command prints the table of the committed rows:
per reading and seed, the policy's entropy H(π), the share of log σ at its clip, the share of
saturated actions (|a| > 0.999), α and ρ after given numbers of updates (``COLUMNS``), and the
largest critic loss.

    python -m experiments.studies.paper_reading --add adam-uniform=runs/mech/adam-uniform-s0 ...
    python -m experiments.studies.paper_reading
"""

from __future__ import annotations

from dataclasses import dataclass

from bgcb_jax.config import ConfigError
from experiments.common import cell, cli, parse
from experiments.tools import results_data

COLUMNS = (("H(π) @200", "policy_entropy", 200, ".1f"), ("H(π) @600", "policy_entropy", 600, ".1f"),
           ("H(π) @3000", "policy_entropy", 3000, ".1f"),
           ("log σ at clip @600", "log_std_at_bound", 600, ".0%"),
           ("saturated @600", "saturated_actions", 600, ".0%"),
           ("α @3000", "alpha_state", 3000, ".2f"), ("ρ @3000", "rho_state", 3000, ".4f"))
"""The table's columns: (heading, logged metric, the update after which it is read, format)."""


@dataclass(frozen=True)
class ReadingArgs:
    """Options of ``python -m experiments.studies.paper_reading``."""

    add: tuple[str, ...] = ()
    """``VARIANT=RUN_DIR`` pairs: write these trainer runs' logs to curves.csv.gz first."""
    study: str = "paper_reading"
    """The study the rows belong to."""
    run: str = "paper readings, 13 k steps"
    """The run's label in the table."""
    device: str = "cpu (2-core AMD EPYC)"
    """The device the added runs ran on."""


def _at(rows: list[dict], updates: int) -> dict | None:
    """The first chunk whose log ends at or past update ``updates`` (its means are over that
    chunk's updates)."""
    past = [r for r in rows if (r.get("updates") or 0) >= updates]
    return past[0] if past else None


def _cell(value, fmt: str) -> str:
    return cell(value, fmt, "–")


def table(rows: list[dict]) -> str:
    """The markdown table of one study's runs: a row per reading and seed."""
    head = ["reading (cerebellar step, H*_max[, log σ bound if not the clip])", "seed",
            *(c[0] for c in COLUMNS), "largest critic loss"]
    out = ["| " + " | ".join(head) + " |",
           "| --- | " + " | ".join(["---:"] * (len(head) - 1)) + " |"]
    for (variant, seed), items in results_data.groups(rows, ("variant", "seed")).items():
        cells = [variant, str(seed)]
        for _, key, updates, fmt in COLUMNS:
            cells.append(_cell((_at(items, updates) or {}).get(key), fmt))
        losses = [r["critic_loss"] for r in items if r.get("critic_loss") is not None]
        cells.append(_cell(max(losses) if losses else None, ".3g"))
        out.append("| " + " | ".join(cells) + " |")
    return "\n".join(out)


def main(argv: list[str] | None = None) -> str:
    args = parse(ReadingArgs, argv, "python -m experiments.studies.paper_reading", __doc__)
    bad = [a for a in args.add if "=" not in a]
    if bad:
        raise ConfigError(f"add: got {bad[0]!r}; allowed: VARIANT=RUN_DIR")
    if args.add:
        pairs = [a.split("=", 1) for a in args.add]
        n = results_data.add_runs([d for _, d in pairs], [v for v, _ in pairs], args.study,
                                  args.run, args.device)
        print(f"{n} curves rows for {args.study} / {args.run}")
    rows = results_data.matching(results_data.read_csv(results_data.RESULTS / "curves.csv.gz"),
                                 {"study": args.study, "run": args.run})
    text = table(rows)
    print(text)
    return text


if __name__ == "__main__":
    cli(main)
