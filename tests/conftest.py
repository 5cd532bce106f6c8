"""Shared setup of the suite.

Wall-clock bounds (tests/bounds.py): every wait and subprocess timeout of a test is a bound on an
idle 2-core machine times ``BGCB_TEST_TIMEOUT_SCALE`` (default 5); set it higher on a slower or
busier machine (``BGCB_TEST_TIMEOUT_SCALE=10 pytest``). Waits poll for their event and every
child process a test starts is killed when the test ends.
"""

import os

# Tests run on the host CPU; keep XLA from grabbing every core's worth of threads twice.
os.environ.setdefault("XLA_PYTHON_CLIENT_PREALLOCATE", "false")
# Tests (and the subprocesses they start) compile the same programs more than once; a
# persistent compilation cache turns the repeats into disk reads. JAX's own variable reaches
# every subprocess (the commands keep it: bgcb_jax.compile_cache); this process is configured
# as the commands configure themselves.
os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", "/tmp/bgcb_jax_test_xla_cache")

import bounds  # noqa: E402
import pytest  # noqa: E402

import bgcb_jax.env  # noqa: E402, F401  (first: it picks MUJOCO_GL before a test imports mujoco)
from bgcb_jax import compile_cache  # noqa: E402
from bgcb_jax.config import EnvConfig  # noqa: E402

compile_cache.configure()


def pytest_configure(config):
    try:  # a bad value stops the run here, not in the first wait
        bounds.scale()
    except ValueError as e:
        raise pytest.UsageError(str(e)) from None


def pytest_report_header(config):
    return f"wall-clock bounds: x{bounds.scale():g} ({bounds.ENV_VAR})"


@pytest.fixture(scope="session")
def env():
    from bgcb_jax.env import make_env

    return make_env(EnvConfig())
