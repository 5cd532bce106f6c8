"""The task-side switches of design.md §17 on the real arm, each neutral when off: the muscles'
activations in s_t (env.obs_activations) and a bonus graded inside δ (env.graded_bonus)."""

import dataclasses
import sys

import bounds
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from tiny import TINY

from bgcb_jax import config as config_lib
from bgcb_jax.config import ConfigError, EnvConfig
from bgcb_jax.env import make_env, observe, reset_to, step
from bgcb_jax.env.task import OBS_DIM, reward_terms
from bgcb_jax.training.learner import init_state, make_chunk

START, TARGET = jnp.asarray([0.15, 0.45]), jnp.asarray([0.20, 0.50])
ALL_ON = {"obs_activations": True}


def _with(env, **kw):
    """The same loaded arm with other task fields (no reload)."""
    return dataclasses.replace(env, cfg=dataclasses.replace(env.cfg, **kw))


def test_switches_default_off_and_the_presets_that_take_them():
    e = EnvConfig()
    assert not e.obs_activations and e.graded_bonus == 0
    paper = config_lib.preset("paper").env
    assert paper == dataclasses.replace(paper, obs_activations=False, graded_bonus=0.0)
    for name in ("cpu", "gpu"):
        env = config_lib.preset(name).env
        assert env.obs_activations and env.graded_bonus == 10.0
    with pytest.raises(ConfigError, match="env.graded_bonus"):
        config_lib.validate(dataclasses.replace(TINY, env=EnvConfig(graded_bonus=-1.0)))
    config_lib.validate(dataclasses.replace(TINY, env=EnvConfig(**ALL_ON)))


def test_bad_switch_exits_2_before_compiling():
    p = bounds.run([sys.executable, "-m", "bgcb_jax.train", "--env.graded-bonus", "-1",
                    "--run-dir", "/tmp/never-written"], 120)
    assert p.returncode == 2 and "env.graded_bonus" in p.stderr


def test_observation_gains_the_activations(env):
    on = _with(env, obs_activations=True)
    assert env.obs_dim == OBS_DIM and on.obs_dim == OBS_DIM + 9
    s = reset_to(on, START, TARGET, jax.random.PRNGKey(0))
    s1, tr = jax.jit(lambda s: step(on, s, jnp.full(9, 0.6)))(s)
    base_obs = observe(env, s.data, s.target)
    np.testing.assert_allclose(tr.obs[:OBS_DIM], base_obs, atol=1e-6)  # the paper's part
    np.testing.assert_array_equal(tr.obs[OBS_DIM:], 0.0)  # activations start at 0
    # after one 1 ms step under a command of 0.8 the activations have risen
    np.testing.assert_array_equal(tr.next_obs[OBS_DIM:], s1.data.act)
    assert (s1.data.act > 0).all()


def test_graded_bonus_pays_for_margin_inside_the_threshold():
    cfg = EnvConfig(bonus=10.0, threshold=0.003)
    u = np.zeros(9)
    flat = [float(reward_terms(cfg, d, 0.0, u)) for d in (0.0005, 0.0029, 0.004)]
    graded_cfg = dataclasses.replace(cfg, graded_bonus=20.0)
    graded = [float(reward_terms(graded_cfg, d, 0.0, u)) for d in (0.0005, 0.0029, 0.004)]
    np.testing.assert_allclose(np.subtract(graded, flat),
                               [20 * (1 - 0.5 / 3), 20 * (1 - 2.9 / 3), 0.0], rtol=1e-6)
    # a traced value overrides the config's, as a sweep passes it
    traced = jax.jit(lambda g: reward_terms(cfg, 0.0005, 0.0, u, graded_bonus=g))(20.0)
    np.testing.assert_allclose(float(traced), graded[0], rtol=1e-6)


def test_gym_env_sees_the_same_switched_observation(env):
    import gymnasium

    from bgcb_jax.env import gym as arm_gym  # noqa: F401  (registers the env)

    cfg = dataclasses.replace(env.cfg, episode_steps=4, **ALL_ON)
    g = gymnasium.make(arm_gym.ENV_ID, cfg=cfg).unwrapped
    obs, _ = g.reset(seed=0, options={"start": np.asarray(START), "target": np.asarray(TARGET)})
    assert obs.shape == (OBS_DIM + 9,) == g.observation_space.shape
    np.testing.assert_array_equal(obs[OBS_DIM:], 0.0)
    ends = [g.step(np.zeros(9, np.float32))[2:4] for _ in range(4)]
    assert ends == [(False, False)] * 3 + [(False, True)]  # the deadline truncates


def test_learner_trains_with_every_switch_on(env):
    cfg = dataclasses.replace(TINY, env=dataclasses.replace(TINY.env, episode_steps=10,
                                                            graded_bonus=5.0, **ALL_ON))
    tenv = make_env(cfg.env)
    state = init_state(cfg, tenv, jax.random.PRNGKey(0))
    state, m = jax.jit(make_chunk(cfg, tenv, with_eval=False))(state)
    assert state.buffer.obs.shape[-1] == OBS_DIM + 9
    n = int(state.buffer.size)
    # episodes of 10 steps end by truncation: no terminal transition
    assert int(state.episodes) > 0 and not state.buffer.terminal[:n].any()
    assert all(np.isfinite(float(v)) for v in jax.tree.leaves(m))
