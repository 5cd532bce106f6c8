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

:class:`Watch` tells what the cache did for a stretch of compiling (the train command's
"compiled the training program" line): the programs JAX read from it and wrote to it, as its
``jax.monitoring`` events count them.
"""

from __future__ import annotations

import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import tyro

from bgcb_jax.config import ConfigError

ENV_VAR = "BGCB_COMPILE_CACHE"
HIT_EVENT = "/jax/compilation_cache/cache_hits"
WRITE_EVENT = "/jax/compilation_cache/cache_misses"
"""The ``jax.monitoring`` events JAX records for a program it reads from the persistent cache
instead of compiling, and for one it compiled and is writing there (it names that a miss;
``jax._src.compiler.compile_or_get_cached``, ``compilation_cache.put_executable_and_time``)."""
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


def current_dir() -> Path | None:
    """The directory JAX's persistent cache is using now, or None when it is off."""
    import jax

    if not jax.config.jax_enable_compilation_cache or not jax.config.jax_compilation_cache_dir:
        return None
    return Path(jax.config.jax_compilation_cache_dir)


class Watch:
    """``with Watch() as w:`` around compiles: ``w.seconds`` they took (from ``w.t0``, a
    ``time.perf_counter()``), ``w.hits`` programs this process read from the persistent
    cache and ``w.written`` it wrote there (:data:`HIT_EVENT`, :data:`WRITE_EVENT`: JAX's own
    count, where the directory's files would also count other processes sharing it);
    :meth:`summary` says it in words."""

    def __init__(self):
        self.dir = current_dir()
        self.hits = self.written = 0
        self.t0 = self.seconds = 0.0

    def _on_event(self, event: str, **_) -> None:
        self.hits += event == HIT_EVENT
        self.written += event == WRITE_EVENT

    def __enter__(self) -> Watch:
        import jax

        jax.monitoring.register_event_listener(self._on_event)
        self.t0 = time.perf_counter()
        return self

    def __exit__(self, *exc) -> None:
        import jax

        self.seconds = time.perf_counter() - self.t0
        jax.monitoring.unregister_event_listener(self._on_event)

    def summary(self) -> str:
        """E.g. "compile cache hit (2 read, 0 written in ~/.cache/bgcb_jax/jax)"; a miss is
        a stretch that read nothing."""
        if self.dir is None:
            return "compile cache off"
        return (f"compile cache {'hit' if self.hits else 'miss'} ({self.hits} read, "
                f"{self.written} written in {self.dir})")
