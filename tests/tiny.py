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
