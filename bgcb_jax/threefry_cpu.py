"""The Threefry-2x32 hash on the CPU as straight-line code instead of a rolled loop.

JAX lowers its default PRNG's hash for the CPU as a ``fori_loop`` of five trips (to compile
faster), and for every other backend as the same rounds unrolled. The rolled loop is a while
loop of its own in every random draw: a dozen launches and loop-carried copies each time, of
which one BG–CB update has about ten (minibatch and DAER indices, the policy noise ε, ε′, key
splits). Unrolled, each hash is a single elementwise fusion. The rounds are the same uint32
arithmetic in the same order, so every random bit is unchanged: :func:`install` changes the
program's launches, never its numbers (``tests/test_threefry_cpu.py`` compares the bits with
and without it, and ``experiments/bench/bench_update.py`` counts the launches).

:func:`install` runs when :mod:`bgcb_jax` is imported and is a no-op if the JAX in use no
longer has the primitive or the unrolled rule it reads (then the CPU keeps JAX's own).
"""

from __future__ import annotations

INSTALLED = False
"""Whether the unrolled lowering is registered for the CPU in this process."""


def install() -> bool:
    """Register JAX's unrolled Threefry lowering for the CPU platform (idempotent); return
    whether it is in place."""
    global INSTALLED
    if INSTALLED:
        return True
    try:
        from jax._src.random import threefry2x32 as threefry
        from jax.interpreters import mlir
        prim, rule = threefry.threefry2x32_p, threefry._threefry2x32_lowering_rule
    except (ImportError, AttributeError):
        return False
    mlir.register_lowering(prim, rule, platform="cpu")
    INSTALLED = True
    return True
