"""The presets by name: ``wide`` is the ``gpu`` preset at one GPU's scale, and it trains on the
real arm (one chunk on the CPU, the learner updating)."""

import dataclasses

import jax
import numpy as np

from bgcb_jax import config as config_lib
from bgcb_jax.training import startup
from bgcb_jax.training.learner import make_chunk

SCALE = {"num_envs": 1024, "updates_per_iter": 8, "total_env_steps": 16_384_000,
         "iters_per_chunk": 1_000, "checkpoint_every": 2, "preset": "wide",
         "agent.hidden": 256, "agent.batch_size": 2048, "agent.n_step": 3,
         "agent.cerebellum_max_step": 0.001}


def _flat(d, prefix=""):
    out = {}
    for k, v in d.items():
        out |= _flat(v, f"{prefix}{k}.") if isinstance(v, dict) else {prefix + k: v}
    return out


def test_wide_is_gpu_at_scale_with_its_replay_ratio():
    wide, gpu = (_flat(config_lib.to_dict(config_lib.preset(n))) for n in ("wide", "gpu"))
    assert {k: v for k, v in wide.items() if gpu[k] != v} == SCALE
    ratio = {n: (c.updates_per_iter * c.agent.batch_size / c.num_envs)
             for n, c in ((n, config_lib.preset(n)) for n in ("wide", "gpu"))}
    assert (ratio["wide"], ratio["gpu"]) == (16, 32)  # samples drawn per stored transition
    assert config_lib.validate(config_lib.preset("wide")).env.threshold == 0.003


def test_wide_trains_a_chunk_on_the_arm():
    """Past learning_starts within the chunk: the 2048-sample updates of 256-unit nuclei run,
    the losses are finite and every environment steps."""
    cfg = config_lib.preset("wide")
    first = max(cfg.learning_starts, cfg.agent.batch_size) // cfg.num_envs + 1  # 5 iterations
    cfg = dataclasses.replace(cfg, iters_per_chunk=first + 2, eval_pairs=2)
    started = startup.start(cfg, jax.devices()[:1])
    state = started.init_state()
    chunk = jax.jit(make_chunk(cfg, started.env), donate_argnums=0)
    state, m = chunk(state)
    m = jax.device_get(m)
    assert int(state.iteration) == cfg.iters_per_chunk
    assert m["learning_fraction"] > 0 and np.isfinite(m["critic_loss"])
    assert np.isfinite(m["policy_entropy"]) and m["skipped_updates"] == 0
    assert m["cerebellar_step"] > 0  # the cerebellar step's norm is logged
    assert state.agent.policy["DS"]["kernel"].shape[-1] == 256
