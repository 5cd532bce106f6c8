"""The one command-line style of the commands and the experiment scripts: tyro over a frozen
dataclass, a preset chosen as a subcommand.

A command's options are the fields of one frozen dataclass (each with its docstring, which
``--help`` shows), parsed by :func:`parse`. A command that trains has a field of type
:data:`Presets` (or :func:`presets` of its own defaults): the preset is its first argument,
``paper``, ``cpu`` or ``gpu``, and may be left out for the field's default; every TrainConfig
field can then be overridden under the train command's names::

    python -m bgcb_jax.train                      # the cpu preset
    python -m bgcb_jax.train gpu --num-envs 8192  # the gpu preset, N = 8192
    python -m bgcb_jax.train --num-envs 32        # the cpu preset, N = 32

Options of the command itself (``--run-dir``, ``--resume``, ...) may come before or after the
preset (tyro's ``CascadeSubcommandArgs``). Bad input exits with code 2 before anything
compiles: tyro's own message for a value of the wrong type, a ``ConfigError`` naming the
field, the value and what is allowed for everything :func:`bgcb_jax.config.validate` checks.

The docstrings are written for the source and its RST-reading tools; ``--help`` shows them
through :func:`to_terminal` (the markup dropped, each paragraph one line that the help boxes
wrap), applied to every field by a tyro constructor rule (:data:`REGISTRY`) and to the
description, so no docstring is written twice.
"""

from __future__ import annotations

import contextlib
import dataclasses
import inspect
import io
import re
import sys
import typing
from collections.abc import Callable, Sequence
from typing import Annotated, TypeVar, Union

import tyro
from tyro.constructors import ConstructorRegistry, StructConstructorSpec, StructTypeInfo

from bgcb_jax import config as config_lib
from bgcb_jax.config import ConfigError, TrainConfig

T = TypeVar("T")

DESCRIPTIONS = {
    "paper": "the paper's settings (Tables 1-4): N = 1, one update per step, 1 M steps",
    "cpu": "N = 16, a 64-unit agent, 3-step returns, muscle activations in s_t, a graded "
           "bonus, the actor average evaluated, 2.4 M steps: about 30 min on 2 idle CPU cores",
    "gpu": "the cpu preset's agent and task with one-step targets and 4 M steps",
    "wide": "the gpu preset at one GPU's scale: N = 1024, 8 updates of 2048 a step, 256 units, "
            "3-step returns, 16 M steps",
}
"""One line per preset (``config.PRESETS``) for ``--help``; design.md §10 has the details."""

CONFIG = (tyro.conf.CascadeSubcommandArgs,)
"""tyro's settings for every command: options may come before or after the preset, and
options of the default preset select it without naming it."""


_ROLE = re.compile(r":[\w:+.-]+:`([^`]+)`")  # :class:`x`, :func:`~a.b`, :ref:`text <target>`
_LITERAL = re.compile(r"``(.+?)``")
_INTERPRETED = re.compile(r"(?<![\w`])`([^`\n]+)`(?![\w`])")  # `x`, RST's default role
_STRONG = re.compile(r"\*\*(.+?)\*\*")
_ITEM = re.compile(r"(?:[-*•]|\d+\.) ")


def _role(m: re.Match) -> str:
    text = re.sub(r"\s*<[^>]*>$", "", m[1])  # `text <target>`: the text
    return text.rsplit(".", 1)[-1] if text.startswith("~") else text


def to_terminal(text: str | None) -> str | None:
    """A docstring as ``--help`` shows it. RST's literals in double backquotes, names in
    single ones, roles (``:func:`name```, with ``~`` the last part of the name only) and
    strong text become plain text, a paragraph's closing double colon one colon, and each
    paragraph one line: tyro keeps a docstring's line breaks, and its help boxes wrap the
    text themselves. Indented lines (examples) and list items keep lines of their own."""
    if text is None:
        return None
    out: list[str] = []
    for line in inspect.cleandoc(text).splitlines():
        line = line.rstrip()
        if out and out[-1] and line and not line.startswith("    ") \
                and not out[-1].startswith("    ") and not _ITEM.match(line.lstrip()):
            out[-1] += " " + line.strip()
        else:
            out.append(line)
    out = [x[:-2] + ":" if x.endswith("::") else x for x in out]  # before a literal block
    joined = _ROLE.sub(_role, "\n".join(out))  # markup may span a docstring's line break
    return _STRONG.sub(r"\1", _INTERPRETED.sub(r"\1", _LITERAL.sub(r"\1", joined)))


REGISTRY = ConstructorRegistry()
"""tyro's rules for the commands: the default ones, each struct's field helptexts through
:func:`to_terminal`."""
_building: list[StructTypeInfo] = []


@REGISTRY.struct_rule
def _terminal_helptext(info: StructTypeInfo) -> StructConstructorSpec | None:
    if any(info is b for b in _building):  # asked again from inside: tyro's own rules
        return None
    _building.append(info)
    try:
        spec = ConstructorRegistry.get_struct_spec(info)
    finally:
        _building.pop()
    if not isinstance(spec, StructConstructorSpec):
        return spec
    return dataclasses.replace(spec, fields=tuple(
        dataclasses.replace(f, helptext=_lazy(f.helptext, f.type)) for f in spec.fields))


def _lazy(helptext, tp):
    """:func:`to_terminal` of a field's helptext, which tyro may hand over as a function to
    call later (it reads docstrings only when ``--help`` needs them). A dataclass field
    without one gets its class's docstring, as tyro would show it, converted too."""
    def text():
        h = helptext() if callable(helptext) else helptext
        cls = typing.get_args(tp)[0] if typing.get_origin(tp) is Annotated else tp
        doc = inspect.getdoc(cls) if dataclasses.is_dataclass(cls) else None
        if h is None and doc and not doc.startswith(f"{cls.__name__}("):  # not dataclass's own
            h = doc
        return to_terminal(h)

    return text


def presets(adjust: Callable[[TrainConfig], TrainConfig] | None = None) -> object:
    """The type of a training config chosen by preset: a union of TrainConfig, one tyro
    subcommand per preset named as in ``config.PRESETS``, whose defaults are that preset's
    (passed through ``adjust`` first, for a script that changes some before the command line
    may override them). Its options carry no prefix (``--num-envs``, ``--agent.batch-size``).
    A field of this type takes ``default(name, adjust)`` as its default."""
    members = tuple(
        Annotated[TrainConfig, tyro.conf.subcommand(
            name, default=default(name, adjust), description=DESCRIPTIONS.get(name, ""))]
        for name in config_lib.PRESETS)
    return Annotated[Union[members], tyro.conf.arg(name="")]  # noqa: UP007 (built at run time)


def default(name: str, adjust: Callable[[TrainConfig], TrainConfig] | None = None
            ) -> TrainConfig:
    """Preset ``name`` (through ``adjust``): the default of a :func:`presets` field."""
    cfg = config_lib.preset(name)
    return adjust(cfg) if adjust is not None else cfg


Presets = presets()
"""A training config chosen by preset, at the presets' own defaults."""


def check_preset(argv: Sequence[str], prog: str = "python -m bgcb_jax.train") -> None:
    """Refuse, naming what is allowed, a first argument that looks like a preset but is none,
    and the ``--preset NAME`` option (the preset is the first argument)."""
    if "--preset" in argv or any(a.startswith("--preset=") for a in argv):
        raise ConfigError("preset: the option --preset NAME is gone; allowed: the preset as "
                          f"the first argument, one of {sorted(config_lib.PRESETS)} (e.g. "
                          f"{prog} gpu --num-envs 8192)")
    if argv and not argv[0].startswith("-") and argv[0] not in config_lib.PRESETS:
        raise ConfigError(f"preset: unknown value {argv[0]!r}; allowed: "
                          f"{sorted(config_lib.PRESETS)}")


def one_line(box: str) -> str:
    """tyro's framed error message as one line: the text of its first part, before the
    help excerpt it adds (anything else, as it is, on one line)."""
    body = []
    for line in box.splitlines():
        inner = line.strip().strip("│").strip()
        if line.strip().startswith("╭"):
            continue
        if inner.startswith("─") or line.strip().startswith("╰"):
            break
        body.append(inner)
    text = " ".join(b for b in body if b)
    return text[0].lower() + text[1:] if text.startswith("Error ") else text


def has_presets(cls: type) -> bool:
    """Whether the dataclass ``cls`` has a field ``train`` (a :func:`presets` field)."""
    return any(f.name == "train" for f in dataclasses.fields(cls))


def parse(cls: type[T], argv: Sequence[str], prog: str, description: str | None,
          default: T | None = None) -> T:
    """``cls`` (a frozen dataclass whose fields all have defaults) from ``argv`` with tyro
    (:data:`CONFIG`), each option not given taking its value in ``default`` (an instance of
    ``cls``; None: the fields' own defaults), as ``--help`` shows them. With a field ``train``
    (:func:`presets`), the preset is checked first (:func:`check_preset`) and the chosen config
    validated after (``config.validate``): a ``ConfigError`` either way. tyro itself exits with
    code 2 on an option it does not know or a value of the wrong type."""
    argv = list(argv)
    train = has_presets(cls)
    if train:
        check_preset(argv, prog)
    errors = io.StringIO()
    try:
        with contextlib.redirect_stderr(errors):
            args = tyro.cli(cls, args=argv, prog=prog, description=to_terminal(description),
                            config=CONFIG, registry=REGISTRY, default=default)
    except SystemExit as e:
        text = errors.getvalue()
        if e.code not in (0, None) and text:
            print(f"error: {one_line(text)} ({prog} --help lists the options)",
                  file=sys.stderr)
        elif text:
            sys.stderr.write(text)
        raise
    if train:
        config_lib.validate(args.train)
    return args
