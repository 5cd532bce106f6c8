"""A short real training run on the arm beats the random policy clearly (slow: minutes).

Run by hand: ``pytest -m slow tests/test_learning.py``. Configuration: the BG–CB model with
cerebellum and DAER, hidden 64, N = 16, 2 updates per iteration, observation scaling and a
fixed target entropy of −9 (the schedule of the paper needs far more updates than a test has).
"""

import jax
import jax.numpy as jnp
import pytest

from bgcb_jax.config import AgentConfig, EnvConfig, TrainConfig
from bgcb_jax.env import make_env, reset_to, step
from bgcb_jax.training import runner
from bgcb_jax.training.evaluation import eval_pairs

CFG = TrainConfig(
    num_envs=16,
    updates_per_iter=2,
    learning_starts=5_000,
    total_env_steps=16 * 1000 * 20,
    iters_per_chunk=1000,
    eval_pairs=32,
    checkpoint_every=100,
    env=EnvConfig(obs_scaling=True),
    agent=AgentConfig(hidden=64, adaptive_entropy=False),
)


def random_policy_error(env, n=32, seed=0) -> float:
    """Mean final error (m) of uniform random muscle commands on the evaluation pairs."""
    starts, targets = eval_pairs(env, n)

    def one(s, t, key):
        st = reset_to(env, s, t, key)

        def body(st, k):
            a = jax.random.uniform(k, (env.action_dim,), minval=-1, maxval=1)
            st, tr = step(env, st, a)
            return st, tr.final_distance

        _, d = jax.lax.scan(body, st, jax.random.split(key, env.cfg.episode_steps))
        return d[-1]

    keys = jax.random.split(jax.random.PRNGKey(seed), n)
    return float(jnp.mean(jax.jit(jax.vmap(one))(starts, targets, keys)))


@pytest.mark.slow
def test_training_beats_random_policy(tmp_path):
    env = make_env(CFG.env)
    random_mm = 1e3 * random_policy_error(env, CFG.eval_pairs)
    best = float("inf")
    run = tmp_path / "run"
    row = runner.run(CFG, run, progress=False, tensorboard=False, max_chunks=1)
    for _ in range(19):
        best = min(best, row["eval_error_mm"])
        if best < 0.4 * random_mm:
            break
        row = runner.run(None, run, resume=True, progress=False, tensorboard=False,
                         max_chunks=1)
    best = min(best, row["eval_error_mm"])
    assert best < 0.4 * random_mm, (best, random_mm)
