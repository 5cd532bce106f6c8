"""The Gymnasium (MuJoCo C) task equals the MJX task: same observations, rewards, time limit."""

import numpy as np
import pytest
from tiny import mjx_rollout

gymnasium = pytest.importorskip("gymnasium")

from bgcb_jax.env.gym import ENV_ID, ArmReachEnv  # noqa: E402

T = 50


@pytest.mark.parametrize("pair", [((0.10, 0.50), (0.25, 0.40)), ((0.20, 0.55), (0.12, 0.38))])
def test_gym_matches_mjx(env, pair):
    start, target = pair
    actions = np.random.default_rng(1).uniform(-1, 1, (T, env.action_dim)).astype(np.float32)
    obs0_j, obs_j, rew_j, done_j = mjx_rollout(env, start, target, actions)

    g = ArmReachEnv(env.cfg)
    obs0, info = g.reset(seed=0, options={"start": start, "target": target})
    np.testing.assert_allclose(obs0, obs0_j, atol=1e-4)
    assert np.allclose(info["target"], target)
    obs_g, rew_g = [], []
    for a in actions:
        o, r, term, trunc, _ = g.step(a)
        assert not term and not trunc
        obs_g.append(o)
        rew_g.append(r)
    assert not done_j.any()
    np.testing.assert_allclose(np.stack(obs_g), obs_j, atol=1e-3, rtol=1e-3)
    np.testing.assert_allclose(np.array(rew_g), rew_j, rtol=1e-3, atol=1e-3)


@pytest.mark.filterwarnings("ignore:.*Box observation space m:UserWarning")
def test_check_env():
    # Unbounded observation space (joint velocities have no bound): the checker warns only.
    from gymnasium.utils.env_checker import check_env

    check_env(ArmReachEnv(), skip_render_check=True)


def test_registered_and_truncates_at_time_limit():
    g = gymnasium.make(ENV_ID)
    obs, _ = g.reset(seed=3)
    c = g.unwrapped.cfg
    assert obs.shape == (11,) and obs.dtype == np.float32
    # obs = q (0:2), q̇ (2:4), x* (4:6), x (6:8), x* − x (8:10), ‖u‖² (10)
    assert np.linalg.norm(obs[4:6] - np.asarray(c.center)) <= c.radius + 1e-6
    assert np.linalg.norm(obs[6:8] - np.asarray(c.center)) <= c.radius + 1e-4
    assert np.allclose(obs[2:4], 0) and obs[10] == 0
    a = np.zeros(9, np.float32)
    for t in range(1, c.episode_steps + 1):
        obs, r, term, trunc, info = g.step(a)
        assert not term
        assert trunc == (t == c.episode_steps), t
        assert np.isfinite(r) and np.all(np.isfinite(obs)) and not info["diverged"]


def test_a_diverged_step_ends_the_episode_as_a_failure():
    """A non-finite command diverges the step: the episode ends, and its distance is infinite
    (a failure), never the 0 m of a perfect hit."""
    g = ArmReachEnv()
    g.reset(seed=0)
    obs, r, term, trunc, info = g.step(np.full(9, np.nan, np.float32))
    assert info["diverged"] and trunc and not term and r == 0.0
    assert info["distance"] == np.inf and not info["is_success"]
    assert np.all(obs == 0)


def test_reset_is_seeded():
    g = ArmReachEnv()
    o1, _ = g.reset(seed=7)
    o2, _ = g.reset(seed=7)
    o3, _ = g.reset(seed=8)
    np.testing.assert_array_equal(o1, o2)
    assert not np.allclose(o1, o3)
    # Fixing only the target keeps the seeded start.
    o4, _ = g.reset(seed=7, options={"target": (0.2, 0.5)})
    np.testing.assert_array_equal(o4[:2], o1[:2])
    np.testing.assert_allclose(o4[4:6], (0.2, 0.5), atol=1e-7)
