import os

# Tests run on the host CPU; keep XLA from grabbing every core's worth of threads twice.
os.environ.setdefault("XLA_PYTHON_CLIENT_PREALLOCATE", "false")
# Tests (and the CLI subprocesses they start) compile the same programs more than once; a
# persistent compilation cache turns the repeats into disk reads.
os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", "/tmp/bgcb_jax_test_xla_cache")
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "1")

import pytest  # noqa: E402

from bgcb_jax.config import EnvConfig  # noqa: E402


@pytest.fixture(scope="session")
def env():
    from bgcb_jax.env import make_env

    return make_env(EnvConfig())
