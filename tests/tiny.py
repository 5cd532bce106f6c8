"""The tiny learner config shared by the reliability and sharding tests (one compiled chunk
program serves both through the persistent compilation cache)."""

from bgcb_jax.config import AgentConfig, TrainConfig

TINY = TrainConfig(
    num_envs=2,
    updates_per_iter=1,
    learning_starts=16,
    total_env_steps=2 * 10 * 4,
    iters_per_chunk=10,
    eval_pairs=0,
    checkpoint_every=1,
    agent=AgentConfig(hidden=16, batch_size=8, buffer_size=256, recent_size=128),
)


def random_batch(batch: int, obs_dim: int, act_dim: int, seed: int, terminal: bool = False):
    """A synthetic replay minibatch: normal observations and rewards, tanh-squashed actions."""
    import jax
    import jax.numpy as jnp

    from bgcb_jax.agent.replay import Transition

    k = jax.random.split(jax.random.PRNGKey(seed), 4)
    return Transition(
        obs=jax.random.normal(k[0], (batch, obs_dim)),
        action=jnp.tanh(jax.random.normal(k[1], (batch, act_dim))),
        reward=jax.random.normal(k[2], (batch,)),
        next_obs=jax.random.normal(k[3], (batch, obs_dim)),
        terminal=jnp.full((batch,), terminal),
    )
