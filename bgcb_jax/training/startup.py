"""A training job's start-up, done once: the config checked, the environment built, the state's
shapes laid out over the devices and their memory checked, all before anything compiles.

:func:`start` is what the train command (``runner.prepare``), the sweep and the benchmarks
build their runs on: every refusal it makes (a bad field, an arm the task cannot use, a
layout the devices cannot split, a config that does not fit memory) is a ``ConfigError``
raised before a compile or an allocation.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import jax
from jax.sharding import Mesh, NamedSharding

from bgcb_jax import config as config_lib
from bgcb_jax.config import TrainConfig
from bgcb_jax.env import make_env
from bgcb_jax.env.arm import check_arm
from bgcb_jax.env.task import Env
from bgcb_jax.training import memory, sharding
from bgcb_jax.training.learner import init_state


@dataclass(frozen=True)
class Startup:
    """What :func:`start` found and built; nothing in it is compiled or allocated yet."""

    cfg: TrainConfig
    """The validated config."""
    env: Env
    """The environment of ``cfg.env`` (``bgcb_jax.env.make_env``)."""
    mesh: Mesh
    """The 1-D data-parallel mesh over the devices the run spans."""
    n_devices: int
    """How many devices that is."""
    abstract: Any
    """The train state's shapes and dtypes (``jax.eval_shape`` of ``init_state``)."""
    shardings: Any
    """The state's layout over ``mesh`` (``sharding.state_shardings``)."""
    replay_bytes: int
    """Bytes of one agent's replay buffer, all devices together."""

    @property
    def replicated(self) -> NamedSharding:
        """A sharding that gives every device of the mesh the whole array."""
        return sharding.replicated(self.mesh)

    def init_state(self):
        """The initial train state of ``cfg.seed``, built in place, already laid out over the
        mesh (no host copy, no inputs to place)."""
        cfg, env = self.cfg, self.env
        return jax.jit(lambda: init_state(cfg, env, jax.random.PRNGKey(cfg.seed)),
                       out_shardings=self.shardings)()


def start(cfg: TrainConfig, devices=None, agents: int = 1) -> Startup:
    """Check ``cfg`` (``config.validate``, the arm's model file and names), count the devices
    (``devices``, default every device: N and the minibatch must split evenly over them), build
    the environment, shape the state, lay it out over a mesh of those devices and refuse a
    config whose start-up memory (``agents`` of them on each device, for a sweep) does not fit
    (``memory.check``). Starts the JAX backend; compiles nothing."""
    config_lib.validate(cfg)
    checked = check_arm(cfg.env)  # model file, MJCF, joint and site names: before any compile
    n_dev = sharding.check_devices(cfg, None if devices is None else len(devices))
    env = make_env(cfg.env, checked)
    abstract = jax.eval_shape(lambda: init_state(cfg, env, jax.random.PRNGKey(cfg.seed)))
    mesh = sharding.make_mesh(devices)
    shardings = sharding.state_shardings(abstract, mesh, cfg.num_envs)
    nbytes = memory.check(abstract, shardings, cfg, agents)
    return Startup(cfg, env, mesh, n_dev, abstract, shardings, nbytes)
