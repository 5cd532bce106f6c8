"""bgcb_jax.threefry_cpu: the unrolled Threefry lowering on the CPU draws the very bits of
JAX's own (rolled) lowering, in fewer launches."""

import json
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np

from bgcb_jax import threefry_cpu
from experiments.bench.hlo_kernels import kernel_counts

# Draws of the kinds the learner makes (key splits, fold_in, normals, uniforms, integers),
# of odd sizes too (the hash pads odd counts), under jit and vmap.
DRAWS = """
import jax, jax.numpy as jnp

@jax.jit
def draws(seed):
    key = jax.random.PRNGKey(seed)
    k1, k2, k3 = jax.random.split(key, 3)
    keys = jax.random.split(jax.random.fold_in(k3, 7), 5)
    return {
        "split": jax.random.split(k1, 4),
        "normal": jax.random.normal(k1, (257, 9)),
        "uniform": jax.random.uniform(k2, (3, 5), minval=-1.0, maxval=1.0),
        "randint": jax.random.randint(k3, (1023,), 0, 77),
        "vmapped": jax.vmap(lambda k: jax.random.normal(k, (7,)))(keys),
    }

out = {name: [jnp.asarray(v).tolist() for v in (draws(s)[name] for s in (0, 1, 12345))]
       for name in ("split", "normal", "uniform", "randint", "vmapped")}
"""


def _draws_in_process() -> dict:
    scope: dict = {}
    exec(DRAWS, scope)
    return scope["out"]


def test_installed_when_the_package_is_imported():
    assert threefry_cpu.INSTALLED and threefry_cpu.install()


def test_bits_equal_jax_own_lowering():
    # A fresh interpreter that never imports bgcb_jax uses JAX's rolled CPU lowering.
    code = DRAWS + "\nimport json, sys\njson.dump(out, sys.stdout)\n"
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       check=True, env={"JAX_PLATFORMS": "cpu", "PATH": "/usr/bin:/bin"})
    reference = json.loads(p.stdout)
    mine = _draws_in_process()
    assert set(mine) == set(reference)
    for name in reference:
        np.testing.assert_array_equal(np.asarray(mine[name]), np.asarray(reference[name]),
                                      err_msg=name)


def test_a_draw_compiles_to_no_loop():
    text = jax.jit(lambda k: jax.random.normal(k, (256, 9))).lower(
        jax.random.PRNGKey(0)).compile().as_text()
    counts = kernel_counts(text)
    assert counts["loops"] == []
    assert counts["total"] <= 3
    assert jnp.isfinite(jax.jit(lambda k: jax.random.normal(k, (4,)))(
        jax.random.PRNGKey(0))).all()
