import os

# Tests run on the host CPU; keep XLA from grabbing every core's worth of threads twice.
os.environ.setdefault("XLA_PYTHON_CLIENT_PREALLOCATE", "false")
# Tests (and the subprocesses they start) compile the same programs more than once; a
# persistent compilation cache turns the repeats into disk reads. JAX's own variable reaches
# every subprocess (the commands keep it: bgcb_jax.compile_cache); this process is configured
# as the commands configure themselves.
os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", "/tmp/bgcb_jax_test_xla_cache")

import pytest  # noqa: E402

import bgcb_jax.env  # noqa: E402, F401  (first: it picks MUJOCO_GL before a test imports mujoco)
from bgcb_jax import compile_cache  # noqa: E402
from bgcb_jax.config import EnvConfig  # noqa: E402

compile_cache.configure()


@pytest.fixture(scope="session")
def env():
    from bgcb_jax.env import make_env

    return make_env(EnvConfig())
