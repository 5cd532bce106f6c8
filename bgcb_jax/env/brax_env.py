"""The reaching task (design.md §2) as a Brax environment, for Brax's PPO and SAC.

:class:`BraxArmReach` is a ``brax.envs.Env`` whose ``step`` is the task's own
:func:`bgcb_jax.env.task.step` (same physics, observation and reward, eqs 33–34, with the
``EnvConfig`` as given: ``obs_scaling``, ``bonus``, ``graded_bonus``). Its ``pipeline_state`` is
the task's :class:`~bgcb_jax.env.task.EnvState`.

How an episode ends. The task ends episodes by time limit only and starts each new one at a
fresh start and target drawn from the environment's own key (:func:`task.step` resets itself).
Brax's ``AutoResetWrapper`` would instead put every environment back at the state of its first
reset, so a batch of N environments would see only N (start, target) pairs in the whole run;
:func:`wrap` therefore stacks ``VmapWrapper`` and ``EpisodeWrapper`` with
:class:`TaskAutoReset`, which keeps the wrapper's bookkeeping and lets the task's own reset
stand. The flags a learner sees:

- at the time limit (step ``episode_steps``) ``done = 1`` and ``info["truncation"] = 1``
  (``EpisodeWrapper``): a truncation, which Brax's PPO and SAC leave out of their losses
  (that transition's next observation is the next episode's first);
- a step whose physics is not finite (the task's ``valid = False``, numbers zeroed) ends the
  episode with ``done = 1``, ``truncation = 0``: a termination; ``metrics["diverged"]`` counts
  it;
- ``obs`` after a done step is the first observation of the next episode (Brax's convention).

``metrics["final_distance"]`` is ‖x* − x‖ on the step that ends an episode by time limit and 0
on every other step, so its episode sum (Brax's ``episode_final_distance``) is the final error;
``metrics["success"]`` is 1 on that step when the error is within the threshold δ.

:class:`PairsVmapWrapper` runs a fixed list of (start, target) pairs, one environment each, in
place of ``VmapWrapper``; :func:`wrap` uses it for an adapter made with ``pairs``, so that
Brax's evaluator (``eval_env`` of Brax's ``train``) scores held-out pairs.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from brax.envs.base import Env as BraxEnv
from brax.envs.base import State, Wrapper
from brax.envs.wrappers.training import EpisodeWrapper, VmapWrapper

from bgcb_jax.env import task
from bgcb_jax.env.task import Env, EnvState


class BraxArmReach(BraxEnv):
    """One environment of the task (batch it with :func:`wrap`)."""

    def __init__(self, env: Env, pairs: tuple[jax.Array, jax.Array] | None = None):
        """``pairs`` = (starts, targets): an evaluation environment of those pairs, one
        environment each, once batched by :func:`wrap`."""
        self.task = env
        self.pairs = None if pairs is None else tuple(jnp.asarray(p) for p in pairs)

    @property
    def episode_steps(self) -> int:
        return self.task.cfg.episode_steps

    @property
    def observation_size(self) -> int:
        return self.task.obs_dim

    @property
    def action_size(self) -> int:
        return self.task.action_dim

    @property
    def backend(self) -> str:
        return "mjx"

    def _state(self, s: EnvState, reward, done, metrics) -> State:
        return State(pipeline_state=s, obs=task.observe(self.task, s.data, s.target),
                     reward=reward, done=done, metrics=metrics)

    def _zero_metrics(self) -> dict:
        zero = jnp.zeros(())
        return {"final_distance": zero, "success": zero, "diverged": zero}

    def reset(self, rng: jax.Array) -> State:
        """A new episode, start and target uniform by area in the circle (:func:`task.reset`)."""
        return self._state(task.reset(self.task, rng), jnp.zeros(()), jnp.zeros(()),
                           self._zero_metrics())

    def reset_to(self, start: jax.Array, target: jax.Array, rng: jax.Array) -> State:
        """An episode from a given start and target (:func:`task.reset_to`)."""
        return self._state(task.reset_to(self.task, start, target, rng), jnp.zeros(()),
                           jnp.zeros(()), self._zero_metrics())

    def step(self, state: State, action: jax.Array) -> State:
        """:func:`task.step` on ``state.pipeline_state`` (module docstring: the flags)."""
        s, tr = task.step(self.task, state.pipeline_state, action)
        at_limit = tr.done & tr.valid
        final = jnp.where(at_limit, tr.final_distance, 0.0)
        metrics = {
            "final_distance": final,
            "success": (at_limit & (tr.final_distance <= self.task.cfg.threshold))
            .astype(jnp.float32),
            "diverged": (~tr.valid).astype(jnp.float32),
        }
        state.metrics.update(metrics)  # other keys (and info) are the wrappers'
        return state.replace(pipeline_state=s, obs=task.observe(self.task, s.data, s.target),
                             reward=tr.reward, done=(~tr.valid).astype(jnp.float32))


class TaskAutoReset(Wrapper):
    """``AutoResetWrapper``'s bookkeeping (the step count restarts and ``done`` clears after a
    done step) without its return to the first state: the task has already begun a new episode
    at a fresh start and target."""

    def step(self, state: State, action: jax.Array) -> State:
        steps = jnp.where(state.done, jnp.zeros_like(state.info["steps"]), state.info["steps"])
        state.info.update(steps=steps)
        return self.env.step(state.replace(done=jnp.zeros_like(state.done)), action)


class PairsVmapWrapper(Wrapper):
    """One environment per (start, target) pair of ``env.pairs``: ``reset`` takes a batch of
    as many keys as there are pairs; ``step`` is the vmapped step."""

    def reset(self, rng: jax.Array) -> State:
        starts, targets = self.env.pairs
        if rng.shape[0] != starts.shape[0]:
            raise ValueError(f"PairsVmapWrapper: {rng.shape[0]} keys for {starts.shape[0]} "
                             "pairs; pass num_eval_envs = the number of pairs")
        return jax.vmap(self.env.reset_to)(starts, targets, rng)

    def step(self, state: State, action: jax.Array) -> State:
        return jax.vmap(self.env.step)(state, action)


def wrap(env: BraxArmReach, episode_length: int, action_repeat: int = 1,
         randomization_fn=None) -> Wrapper:
    """The batched environment, Brax's ``wrap_env_fn``: a stand-in for
    ``brax.envs.training.wrap`` with the task's own resets (module docstring), over
    :class:`PairsVmapWrapper` when ``env`` was made with ``pairs``.

    ``episode_length`` must be the task's ``episode_steps`` (the task resets itself there) and
    ``action_repeat`` 1; domain randomisation is not supported. Raises ValueError otherwise."""
    if episode_length != env.episode_steps:
        raise ValueError(f"episode_length: got {episode_length}; allowed: the task's "
                         f"env.episode_steps = {env.episode_steps}")
    if action_repeat != 1:
        raise ValueError(f"action_repeat: got {action_repeat}; allowed: 1")
    if randomization_fn is not None:
        raise ValueError("randomization_fn: not supported by the arm task; allowed: None")
    batched = VmapWrapper(env) if env.pairs is None else PairsVmapWrapper(env)
    return TaskAutoReset(EpisodeWrapper(batched, episode_length, action_repeat))
