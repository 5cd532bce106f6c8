"""The precision levers of the learner (each off by default): the learning-rate schedule,
per-environment exploration scales and noise-burst training, on the real arm."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from bgcb_jax.agent.hparams import HParams
from bgcb_jax.config import AgentConfig, TrainConfig
from bgcb_jax.env import make_env
from bgcb_jax.training.learner import (
    budget_updates,
    explore_scales,
    init_state,
    iteration,
    lr_scale,
)

CFG = TrainConfig(num_envs=4, updates_per_iter=2, learning_starts=30, total_env_steps=4 * 40,
                  iters_per_chunk=20, eval_pairs=0,
                  agent=AgentConfig(hidden=16, batch_size=8, buffer_size=512, recent_size=256))


def test_budget_updates_is_the_updates_a_run_makes():
    # learning starts in iteration 7 (its insertion brings 32 ≥ 30 transitions): 33 × 2 updates
    assert budget_updates(CFG) == 2 * (40 - 7)
    one = dataclasses.replace(CFG, num_envs=1, learning_starts=0, total_env_steps=10)
    assert budget_updates(one) == 2 * 10


def test_lr_schedule_and_exploration_scales():
    hp = HParams.from_config(CFG.agent, CFG.env)
    n = budget_updates(CFG)
    assert float(lr_scale(CFG, hp, 0)) == 1.0 and float(lr_scale(CFG, hp, n)) == 1.0
    hp = hp.replace(lr_decay_final=jnp.float32(0.1))
    assert float(lr_scale(CFG, hp, 0)) == 1.0
    np.testing.assert_allclose(float(lr_scale(CFG, hp, n // 2)), 0.55, rtol=0.05)
    np.testing.assert_allclose(float(lr_scale(CFG, hp, 10 * n)), 0.1, rtol=1e-6)
    np.testing.assert_array_equal(explore_scales(4, jnp.float32(1.0)), np.ones(4))
    np.testing.assert_allclose(explore_scales(5, 0.2), [1.0, 0.8, 0.6, 0.4, 0.2], rtol=1e-6)
    np.testing.assert_array_equal(explore_scales(1, 0.2), [1.0])


def test_burst_noise_reaches_the_stored_command_only_inside_the_window():
    cfg = dataclasses.replace(CFG, learning_starts=0)
    env = make_env(cfg.env)
    state = init_state(cfg, env, jax.random.PRNGKey(0))
    step = jax.jit(lambda s: iteration(cfg, env, s)[0])
    # envs 0 and 1 are inside a burst at their current step, envs 2 and 3 are not
    t = state.env_state.t
    state = state.replace(burst_start=jnp.where(jnp.arange(4) < 2, t, t + 1),
                          burst_len=jnp.full((4,), 10, jnp.int32))
    quiet = step(state)
    loud = step(state.replace(hparams=state.hparams.replace(burst_sigma=jnp.float32(2.0))))
    a_quiet, a_loud = np.asarray(quiet.buffer.action[:4]), np.asarray(loud.buffer.action[:4])
    assert np.all(np.abs(a_loud) <= 1.0)
    assert np.all(np.any(a_loud[:2] != a_quiet[:2], axis=1))
    np.testing.assert_array_equal(a_loud[2:], a_quiet[2:])
    # smaller exploration scales shrink the noise around the same mean: env 3 moves the most
    narrow = step(state.replace(hparams=state.hparams.replace(
        explore_scale_min=jnp.float32(0.0))))
    a_narrow = np.asarray(narrow.buffer.action[:4])
    np.testing.assert_array_equal(a_narrow[0], a_quiet[0])
    assert not np.array_equal(a_narrow[3], a_quiet[3])
