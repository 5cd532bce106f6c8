import os

# Tests run on the host CPU; keep XLA from grabbing every core's worth of threads twice.
os.environ.setdefault("XLA_PYTHON_CLIENT_PREALLOCATE", "false")

import pytest  # noqa: E402

from bgcb_jax.config import EnvConfig  # noqa: E402


@pytest.fixture(scope="session")
def env():
    from bgcb_jax.env import make_env

    return make_env(EnvConfig())
