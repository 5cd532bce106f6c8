"""Kernels an XLA program launches, read from its optimised HLO text.

``kernel_counts(compiled.as_text())`` walks the computations a program runs as its own steps:
the entry computation, while-loop bodies and conditions, conditional branches and ``call``
targets, but not the computations fused into a kernel or applied by a reduction. Every
instruction of those, except the ones that launch nothing (parameters, constants, tuples and
their elements, bitcasts, and the control-flow instructions themselves), counts as one launch:
a fusion, a cuBLAS ``custom-call``, a copy or a lone elementwise op. Each while loop is reported
with its body's launches and XLA's known trip count, so the body of a scan of n updates is the
loop whose trip count is n.
"""

from __future__ import annotations

import re
from collections import Counter

_HEADER = re.compile(r"^(ENTRY\s+)?%?([\w.\-]+)\s.*\{\s*$")
_INSTR = re.compile(r"^\s*(ROOT\s+)?%?[\w.\-]+\s*=\s*.*?\s([a-z][\w\-]*)\(")
_REFS = {
    "while": re.compile(r"(?:body|condition)=%?([\w.\-]+)"),
    "conditional": re.compile(r"(?:branch_computations=\{([^}]*)\}|true_computation=%?([\w.\-]+)"
                              r"|false_computation=%?([\w.\-]+))"),
    "call": re.compile(r"to_apply=%?([\w.\-]+)"),
}
_TRIP = re.compile(r'"known_trip_count":\{"n":"(\d+)"')
_BODY = re.compile(r"body=%?([\w.\-]+)")
_FREE = {"parameter", "constant", "tuple", "get-tuple-element", "bitcast", "while",
         "conditional", "call", "after-all", "partition-id", "replica-id"}


def _computations(text: str) -> tuple[dict[str, list[str]], str | None]:
    comps: dict[str, list[str]] = {}
    entry, name = None, None
    for line in text.splitlines():
        if name is None:
            m = _HEADER.match(line)
            if m and "=" not in line.split("{")[0].split("(")[0]:
                name = m.group(2)
                comps[name] = []
                if m.group(1):
                    entry = name
        elif line.strip() == "}":
            name = None
        else:
            comps[name].append(line)
    return comps, entry


def _opcode(line: str) -> str | None:
    m = _INSTR.match(line)
    return m.group(2) if m else None


def kernel_counts(text: str) -> dict:
    """``{"total": launches in the program's own computations, "by_opcode": {...},
    "loops": [{"body", "trip_count", "launches"}...]}`` (loops largest body first). A loop's
    launches are its body's and those of what the body runs, once per trip."""
    comps, entry = _computations(text)
    if entry is None:
        raise ValueError("no ENTRY computation in the HLO text")

    def children(name: str) -> list[str]:
        out = []
        for line in comps.get(name, []):
            op = _opcode(line)
            if op in _REFS:
                for m in _REFS[op].finditer(line):
                    for g in m.groups():
                        if g:
                            out += [s.strip().lstrip("%") for s in g.split(",")]
        return [c for c in out if c in comps]

    def own(name: str) -> Counter:
        return Counter(op for line in comps[name]
                       if (op := _opcode(line)) is not None and op not in _FREE)

    def launches(name: str, seen: frozenset = frozenset()) -> int:
        if name in seen:
            return 0
        return sum(own(name).values()) + sum(launches(c, seen | {name}) for c in children(name))

    reached, pending = set(), [entry]
    while pending:
        c = pending.pop()
        if c not in reached:
            reached.add(c)
            pending += children(c)
    by_op = Counter()
    loops = []
    for c in reached:
        by_op += own(c)
        for line in comps[c]:
            if _opcode(line) == "while" and (b := _BODY.search(line)):
                trip = _TRIP.search(line)
                loops.append({"body": b.group(1), "trip_count": int(trip.group(1)) if trip
                              else None, "launches": launches(b.group(1))})
    loops.sort(key=lambda r: -r["launches"])
    return {"total": sum(by_op.values()), "by_opcode": dict(by_op.most_common()),
            "loops": loops}


def loop_launches(counts: dict, trip_count: int) -> int | None:
    """Launches per trip of the largest loop body with this known trip count (None: none)."""
    hits = [r["launches"] for r in counts["loops"] if r["trip_count"] == trip_count]
    return max(hits) if hits else None
