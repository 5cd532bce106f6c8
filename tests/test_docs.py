"""The documents point at things that exist: design.md's equation table names functions the
code defines and covers every equation of the paper; the files, figures and result data that
README.md and docs/*.md name are in the repository."""

from __future__ import annotations

import ast
import itertools
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DESIGN = ROOT / "docs" / "design.md"
MODULE_ALIASES = {"losses": "bgcb_jax/agent/losses.py", "update": "bgcb_jax/agent/update.py",
                  "task": "bgcb_jax/env/task.py"}
PAPER_EQUATIONS = range(1, 35)


def _defined(path: Path) -> set[str]:
    """Top-level functions, classes and assignments of a module, and Class.method names."""
    names: set[str] = set()
    for node in ast.parse(path.read_text()).body:
        if isinstance(node, (ast.FunctionDef, ast.ClassDef)):
            names.add(node.name)
            if isinstance(node, ast.ClassDef):
                names |= {f"{node.name}.{n.name}" for n in node.body
                          if isinstance(n, ast.FunctionDef)}
        elif isinstance(node, ast.Assign):
            names |= {t.id for t in node.targets if isinstance(t, ast.Name)}
    return names


def _equation_rows() -> list[tuple[str, str]]:
    """(eq column, where column) of design.md's equation table."""
    rows = []
    for line in DESIGN.read_text().splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if line.startswith("|") and len(cells) >= 3 and re.fullmatch(r"[\d, –]+", cells[0]):
            rows.append((cells[0], cells[-1]))
    return rows


def _markdown(path: Path) -> str:
    return re.sub(r"```.*?```", "", path.read_text(), flags=re.S)  # code blocks are examples


def _docs() -> list[Path]:
    return [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]


def test_design_table_covers_every_equation_of_the_paper():
    covered = set()
    for eqs, _ in _equation_rows():
        for part in eqs.split(","):
            a, _, b = part.strip().partition("–")
            covered |= set(range(int(a), int(b or a) + 1))
    assert covered == set(PAPER_EQUATIONS)


def test_design_table_names_functions_the_code_defines():
    checked = 0
    for _, where in _equation_rows():
        for token in re.findall(r"`([^`]+)`", where):
            m = re.fullmatch(r"([\w/]+\.py):([\w.]+)", token)
            if m:
                path, name = ROOT / m.group(1), m.group(2)
            elif (m := re.fullmatch(r"(\w+)\.([\w.]+)", token)) and m.group(1) in MODULE_ALIASES:
                path, name = ROOT / MODULE_ALIASES[m.group(1)], m.group(2)
            else:
                continue
            assert path.is_file(), token
            assert name in _defined(path), f"{token}: {name} is not defined in {path.name}"
            checked += 1
    assert checked >= 30


NAMES_NO_FILES = {"README.md"}
"""Docs that name no repository file in backticks; every other doc's case must check one."""
NAMES_NO_RESULTS = {"arms.md", "design.md", "reliability.md"}
"""Docs that name no ``experiments/results/`` path; every other doc's case must check one."""


@pytest.mark.parametrize("doc", _docs(), ids=lambda p: p.name)
def test_named_repository_files_exist(doc):
    text = _markdown(doc)
    checked = 0
    for token in re.findall(r"`([^`\s]+)`", text):
        token = token.rstrip(".,;:")
        if re.match(r"(bgcb_jax|experiments|tests|assets)/[\w./-]+\.\w+$", token) or (
                token.startswith("docs/") and token.endswith(".png")):
            if "*" in token or "{" in token:
                continue
            assert (ROOT / token.split(":")[0]).exists(), f"{doc.name} names {token}"
            checked += 1
    for target in re.findall(r"\]\(([^)#]+\.png)\)", text):  # embedded and linked figures
        assert (doc.parent / target).is_file(), f"{doc.name} shows {target}"
        checked += 1
    assert (checked > 0) == (doc.name not in NAMES_NO_FILES), f"{doc.name}: {checked} checked"


def _expand(pattern: str) -> list[str]:
    m = re.search(r"\{([^}]*)\}", pattern)
    if not m:
        return [pattern]
    return list(itertools.chain.from_iterable(
        _expand(pattern[:m.start()] + option + pattern[m.end():])
        for option in m.group(1).split(",")))


@pytest.mark.parametrize("doc", _docs(), ids=lambda p: p.name)
def test_result_paths_named_in_the_docs_exist(doc):
    """Every ``experiments/results/...`` path a doc names (a table's ``#filter`` aside, a
    ``{a,b}`` pattern expanded) is in the repository."""
    checked = 0
    for token in re.findall(r"experiments/results/[^\s`'\")\]|,;]*(?:\{[^}]*\}[^\s`'\")\]|,;]*)*",
                            _markdown(doc)):
        token = token.split("#")[0].rstrip(".:")
        for path in _expand(token):
            assert (ROOT / path).exists(), f"{doc.name} names {path}"
            checked += 1
    assert (checked > 0) == (doc.name not in NAMES_NO_RESULTS), f"{doc.name}: {checked} checked"


def _flat(text: str) -> str:
    """Lower-case text with comment continuations and runs of white space made one space."""
    return re.sub(r"\s+", " ", re.sub(r"\n\s*#\s*", " ", text)).lower()


def _sections(doc: str) -> dict[int, str]:
    """Section number → its text (flattened) of docs/DOC.md: design.md's "## §N." and the
    other docs' "## N." headings."""
    text = (ROOT / "docs" / f"{doc}.md").read_text()
    marks = list(re.finditer(r"^## §?(\d+)\.", text, flags=re.M))
    return {int(m.group(1)): _flat(text[m.start():(marks[i + 1].start() if i + 1 < len(marks)
                                                      else len(text))])
            for i, m in enumerate(marks)}


def test_section_references_in_the_code_exist():
    """Every "DOC.md §N" (or §N–§M) the code cites is a section of that doc, and every
    '§N, "Title"' names text of its section (results.md's, unless design.md or history.md is
    named)."""
    sections = {d: _sections(d) for d in ("design", "results", "history")}
    checked = 0
    for path in [*ROOT.glob("bgcb_jax/**/*.py"), *ROOT.glob("experiments/**/*.py")]:
        text = path.read_text()
        for m in re.finditer(r"(design|results|history)\.md[^§\n]{0,12}§(\d+)(?:\s*–\s*§?(\d+))?",
                             text):
            for n in range(int(m.group(2)), int(m.group(3) or m.group(2)) + 1):
                assert n in sections[m.group(1)], f"{path.name}: {m.group(0)}"
                checked += 1
        for m in re.finditer(r"(?:(design|results|history)\.md )?§(\d+), \"([^\"]+)\"", text):
            body = sections[m.group(1) or "results"].get(int(m.group(2)), "")
            assert _flat(m.group(3)) in body, f"{path.name}: {_flat(m.group(0))}"
            checked += 1
    assert checked >= 50


def test_section_references_in_the_docs_exist():
    """Every "results.md §N", "history.md §N" or "design.md §N" that README.md and docs/*.md
    cite is a section of that doc, and a "Title" after it (or after the doc's name alone) is
    text of that section (of the doc)."""
    sections = {d: _sections(d) for d in ("design", "results", "history")}
    whole = {d: _flat((ROOT / "docs" / f"{d}.md").read_text()) for d in sections}
    checked = 0
    for doc in _docs():
        for m in re.finditer(r"(design|results|history)\.md`?(?: §(\d+))?(?:,? \"([^\"]+)\")?",
                             doc.read_text()):
            name, number, title = m.groups()
            if number:
                assert int(number) in sections[name], f"{doc.name}: {m.group(0)}"
            if title:
                body = sections[name][int(number)] if number else whole[name]
                assert _flat(title) in body, f"{doc.name}: {_flat(m.group(0))}"
            checked += bool(number or title)
    assert checked >= 20


def test_readme_opens_with_the_two_commands_and_ci_runs_its_test_command():
    """README's first block: set up and train, then the tests; .ci/run runs the same test
    command inside the same fresh .venv and installs the renderer the same way."""
    readme = (ROOT / "README.md").read_text()
    block = re.search(r"```bash\n(.*?)```", readme, flags=re.S)
    assert block and readme[:block.start()].strip() == "# bgcb_jax"
    setup, tests = block.group(1).strip().splitlines()
    # The renderer only when missing, without recommends, as .ci/run installs it.
    check, install = "ldconfig -p | grep -q 'libOSMesa\\.so' || ", "apt-get install -y -qq "
    assert check in setup and f"{install}--no-install-recommends libosmesa6" in setup
    assert setup.index(check) < setup.index(install)
    assert "&& python3 -m venv .venv && .venv/bin/pip install -e '.[test]' &&" in setup
    assert setup.endswith("&& .venv/bin/python -m bgcb_jax.train")
    assert tests == ".venv/bin/python -m pytest -q"
    ci = (ROOT / ".ci" / "run").read_text().splitlines()
    assert any("libOSMesa" in x for x in ci)
    assert any(f"{install}--no-install-recommends libosmesa6" in x for x in ci)
    assert "python3 -m venv .venv" in ci and ". .venv/bin/activate" in ci
    assert ci.index(". .venv/bin/activate") < ci.index("python -m pytest -q")
