"""``--help`` of the train, eval and sweep commands reads as terminal text: no RST markup from
the docstrings, the choices of every ``Literal`` option listed, no paragraph of the
description broken mid-sentence (``bgcb_jax.cli.to_terminal``); and a bad command is refused
before JAX is imported."""

import dataclasses
import re
import sys
import typing

import bounds
import pytest

from bgcb_jax import cli, train
from bgcb_jax import eval as eval_cmd
from bgcb_jax.cli import to_terminal
from experiments.studies import sweep

COMMANDS = {
    "train": (train.TrainArgs, train.PROG, train.__doc__),
    "eval": (eval_cmd.EvalArgs, "python -m bgcb_jax.eval", eval_cmd.__doc__),
    "sweep": (sweep.SweepArgs, "python -m experiments.studies.sweep", sweep.__doc__),
}
RST = re.compile(r"``|`[^`]+`|:[a-z]+:`|::|\*\*")


def _help(name, capsys, monkeypatch) -> str:
    monkeypatch.setenv("COLUMNS", "100")
    cls, prog, doc = COMMANDS[name]
    with pytest.raises(SystemExit) as e:
        cli.parse(cls, ["--help"], prog, doc)
    assert e.value.code == 0
    return capsys.readouterr().out


def _literals(tp) -> set[tuple]:
    """The choices of every Literal reachable from the type ``tp`` (dataclass fields, unions,
    Annotated)."""
    if typing.get_origin(tp) is typing.Literal:
        return {typing.get_args(tp)}
    if typing.get_origin(tp) is typing.Annotated:
        return _literals(typing.get_args(tp)[0])
    if isinstance(tp, type) and dataclasses.is_dataclass(tp):
        hints = typing.get_type_hints(tp, include_extras=True)
        return set().union(*(_literals(hints[f.name]) for f in dataclasses.fields(tp)))
    return set().union(set(), *(_literals(a) for a in typing.get_args(tp)))


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_help_is_terminal_text_with_every_choice(name, capsys, monkeypatch):
    text = _help(name, capsys, monkeypatch)
    assert not RST.search(text), RST.search(text)
    choices = _literals(COMMANDS[name][0])
    assert ("sgd", "adam") in choices or name == "eval"
    for values in choices:
        assert "{" + ",".join(values) + "}" in text, values
    description = text.split("╭")[0].splitlines()[1:]  # below the usage line, above the boxes
    for line in description:
        if line and not line.startswith(" "):  # a paragraph, not an example
            assert line.endswith((".", ":", ")")), line
    assert "(default: None)" not in text.split("options")[0]  # no positional shows None
    assert "(default: )" not in text


def test_to_terminal():
    doc = """First line, ``code`` and :class:`~a.b.Klass`, :func:`x.y`, `field`
    continued here, **strong**; the names::

        python -m x --y   # `z`

    - an item that goes
      on
    - another
    """
    assert to_terminal(doc) == (
        "First line, code and Klass, x.y, field continued here, strong; the names:\n\n"
        "    python -m x --y   # z\n\n- an item that goes on\n- another")
    assert to_terminal(None) is None
    assert to_terminal(":ref:`the part <target>`") == "the part"


@pytest.mark.parametrize("argv, words", [
    (["--num-envs", "abc"], ("--num-envs", "'abc'")),
    (["--nosuch"], ("--nosuch",)),
    (["--agent.cerebellum-step", "foo"], ("'foo'", "sgd", "adam")),
])
def test_a_value_tyro_cannot_parse_is_refused_in_one_line(argv, words, capsys):
    """A value of the wrong type, an unknown option or a choice not listed: exit 2 with one
    line on stderr, as every other refusal, not tyro's framed box."""
    cls, prog, doc = COMMANDS["train"]
    with pytest.raises(SystemExit) as e:
        cli.parse(cls, argv, prog, doc)
    err = capsys.readouterr().err
    assert e.value.code == 2 and err.startswith("error: ") and err.count("\n") == 1, err
    assert all(w in err for w in words) and "│" not in err, err


@pytest.mark.parametrize("argv", [
    ["-m", "bgcb_jax.train", "--num-envs", "0"],
    ["-m", "bgcb_jax.eval", "/nonexistent"],
    ["-m", "experiments.studies.sweep", "--agent.gamma", "1.5"],
    ["-m", "experiments.studies.sweep", "--variant", "x:nope=1"],
])
def test_a_refusal_comes_before_jax_is_imported(argv):
    """Each command checks its typed input before it imports JAX (whose import takes seconds):
    the modules a refused command imported (``-X importtime``) include no ``jax``."""
    r = bounds.run([sys.executable, "-X", "importtime", *argv], 60)
    assert r.returncode == 2, r.stderr[-2000:]
    imported = {line.rsplit("|", 1)[-1].strip() for line in r.stderr.splitlines()
                if line.startswith("import time:")}
    assert "numpy" in imported or "tyro" in imported  # the listing is there
    assert not {m for m in imported if m == "jax" or m.startswith("jax.")}, argv
    assert [line for line in r.stderr.splitlines() if line.startswith("error: ")]
