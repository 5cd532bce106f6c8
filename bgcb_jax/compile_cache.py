"""JAX's persistent compilation cache, on by default for the commands.

``python -m bgcb_jax.train`` (a new run or ``--resume``) and ``python -m bgcb_jax.eval`` compile
the same XLA programs every time they start; with this cache a second start of the same
program (a resume after a stop, the eval of the next checkpoint) reads the executable from disk
instead (docs/startup.md has the measured difference). Where the cache lives, first match wins:

1. ``--no-compile-cache``: off; ``--compile-cache DIR``: DIR (:class:`CacheOptions`, fields of
   the commands' typed options).
2. ``BGCB_COMPILE_CACHE``: ``off`` (or ``0``, ``false``, ``no``, ``none``) turns it off; any
   other non-empty value is the directory.
3. JAX's own ``JAX_COMPILATION_CACHE_DIR``, if set, is kept as it is.
4. ``$XDG_CACHE_HOME/bgcb_jax/jax``, else ``~/.cache/bgcb_jax/jax``.

Programs that compile in under :data:`MIN_COMPILE_TIME_S` are not stored (JAX's default
threshold is 1 s); the learner chunk and the evaluation rollout take far longer. A directory
that cannot be created leaves the cache off with a warning, never stops a command. The cache
is chosen once per process, before the first compile: JAX reads the setting then.
"""

from __future__ import annotations

import os
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import tyro

from bgcb_jax.config import ConfigError

ENV_VAR = "BGCB_COMPILE_CACHE"
OFF_VALUES = ("off", "0", "false", "no", "none")
MIN_COMPILE_TIME_S = 0.5


def default_dir(environ=os.environ) -> Path:
    """``$XDG_CACHE_HOME/bgcb_jax/jax``, else ``~/.cache/bgcb_jax/jax``."""
    base = environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "bgcb_jax" / "jax"


def resolve(flag_dir: str | None = None, disabled: bool = False,
            environ=os.environ) -> Path | None:
    """The cache directory the rules of the module docstring pick, or None for off."""
    if disabled:
        return None
    if flag_dir:
        return Path(flag_dir)
    value = environ.get(ENV_VAR, "").strip()
    if value.lower() in OFF_VALUES:
        return None
    if value:
        return Path(value)
    if environ.get("JAX_COMPILATION_CACHE_DIR"):
        return Path(environ["JAX_COMPILATION_CACHE_DIR"])
    return default_dir(environ)


def configure(flag_dir: str | None = None, disabled: bool = False,
              environ=os.environ) -> Path | None:
    """Point JAX at the resolved directory (created if needed) or turn its cache off; returns
    the directory in use, or None."""
    import jax

    path = resolve(flag_dir, disabled, environ)
    if path is not None:
        try:
            path.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            print(f"warning: compilation cache off: cannot create {str(path)!r} ({e})",
                  file=sys.stderr)
            path = None
    if path is None:
        jax.config.update("jax_enable_compilation_cache", False)
        return None
    jax.config.update("jax_enable_compilation_cache", True)
    jax.config.update("jax_compilation_cache_dir", str(path))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", MIN_COMPILE_TIME_S)
    return path


@dataclass(frozen=True)
class CacheOptions:
    """The compilation cache options of ``python -m bgcb_jax.train`` and ``bgcb_jax.eval``."""

    compile_cache: str | None = None
    """JAX persistent compilation cache directory (default: $BGCB_COMPILE_CACHE, else
    $XDG_CACHE_HOME/bgcb_jax/jax or ~/.cache/bgcb_jax/jax)."""
    no_compile_cache: Annotated[bool, tyro.conf.FlagCreatePairsOff] = False
    """Compile everything afresh, with no cache (also: BGCB_COMPILE_CACHE=off)."""

    def configure(self) -> Path | None:
        """:func:`configure` from these options and the environment; both options at once
        are refused (``ConfigError``)."""
        if self.no_compile_cache and self.compile_cache is not None:
            raise ConfigError(f"compile_cache: got {self.compile_cache!r} with "
                              "--no-compile-cache; allowed: one of the two")
        return configure(self.compile_cache, self.no_compile_cache)
