"""The tiny learner config shared by the reliability and sharding tests (one compiled chunk
program serves both through the persistent compilation cache), and other shared test helpers."""

import functools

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


def tiny_flags(cfg: TrainConfig = TINY) -> list[str]:
    """The train command's flags that set ``cfg``'s learner (:data:`TINY`, or a
    ``dataclasses.replace`` of it) over the default preset: what a test passes to
    ``train.main`` or a child process to train the tiny learner."""
    a = cfg.agent
    flags = {"num-envs": cfg.num_envs, "updates-per-iter": cfg.updates_per_iter,
             "learning-starts": cfg.learning_starts, "total-env-steps": cfg.total_env_steps,
             "iters-per-chunk": cfg.iters_per_chunk, "eval-pairs": cfg.eval_pairs,
             "checkpoint-every": cfg.checkpoint_every, "agent.hidden": a.hidden,
             "agent.batch-size": a.batch_size, "agent.buffer-size": a.buffer_size,
             "agent.recent-size": a.recent_size}
    return [x for k, v in flags.items() for x in (f"--{k}", str(v))]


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


@functools.cache
def _roll_fn(env):
    import jax

    from bgcb_jax import env as E

    @jax.jit
    def roll(state, acts):
        def body(s, a):
            s, tr = E.step(env, s, a)
            return s, (tr.next_obs, tr.reward, tr.done)

        return jax.lax.scan(body, state, acts)

    return roll


def mjx_rollout(env, start, target, actions):
    """MJX: reset_to the pair, then step the actions under lax.scan (one compile per env and
    actions shape): (s_0, [s_1 … s_T], rewards, done flags) as numpy arrays."""
    import jax
    import numpy as np

    from bgcb_jax import env as E

    roll = _roll_fn(env)
    state = E.reset_to(env, np.float32(start), np.float32(target), jax.random.PRNGKey(0))
    obs0 = E.observe(env, state.data, state.target)
    _, (obs, rew, done) = roll(state, actions)
    return np.asarray(obs0), np.asarray(obs), np.asarray(rew), np.asarray(done)


def gl_ok() -> bool:
    """Whether MuJoCo's renderer has a GL backend here (the video tests need one)."""
    from bgcb_jax.env import render

    try:
        render.probe()
    except render.NoGLError:
        return False
    return True
