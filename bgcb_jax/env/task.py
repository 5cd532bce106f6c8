"""The reaching task (design.md §2) as pure JAX functions over one environment.

Batch with ``jax.vmap``: :func:`reset_batch` and :func:`step_batch` do that. The
environment knows nothing of the learner: it maps (state, action) to (state, transition).

Decisions where the paper is silent:
- The reward r(s_t, a_t) is taken on the state reached by the step (x_{t+1}, v_{t+1}) with the
  command u_t just applied.
- x is the wrist position from the arm's kinematics of q in the plane's 2-D coordinates
  (:mod:`bgcb_jax.env.arm`; equal to MuJoCo's site position projected into the plane; tested),
  and v = J(q)·q̇. After ``mj_step`` MuJoCo's ``site_xpos`` still describes the pre-step pose,
  so kinematics of the new q is the correct x_{t+1}.
- The circle O is ``cfg.center`` / ``cfg.radius``; :func:`make_env` binds the config with
  both resolved to numbers (computed from the arm's reach where they are None).
- A reset costs no physics call: q from inverse kinematics, q̇ = 0, activation and control 0;
  the next step's forward pass recomputes everything else from those.
"""

from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp
from flax import struct

from bgcb_jax.config import EnvConfig
from bgcb_jax.env.arm import (
    Arm,
    ArmCheck,
    forward_kinematics,
    inverse_kinematics,
    load_arm,
    mjx,
    wrist_velocity,
)

OBS_DIM = 11
"""Size of the paper's s_t; :func:`obs_dim` adds what the observation switches append."""


def obs_dim(cfg: EnvConfig, num_act: int) -> int:
    """Size of s_t under ``cfg``: the paper's 11 numbers, then the arm's ``num_act``
    activation states (MuJoCo's ``na``, one per muscle; ``obs_activations``)."""
    return OBS_DIM + (num_act if cfg.obs_activations else 0)


@struct.dataclass
class EnvState:
    """One environment (a leading batch axis when vmapped)."""

    data: object  # mjx.Data
    target: jnp.ndarray  # (2,) x*
    start: jnp.ndarray  # (2,) the episode's start point (the wrist at t = 0)
    t: jnp.ndarray  # int32 step within the episode
    ep_return: jnp.ndarray  # float32 return so far
    key: jnp.ndarray  # PRNG key for this environment's resets


@struct.dataclass
class Transition:
    """What one step hands the learner. ``next_obs`` is s_{t+1} before any reset."""

    obs: jnp.ndarray
    action: jnp.ndarray
    reward: jnp.ndarray
    next_obs: jnp.ndarray
    terminal: jnp.ndarray  # always False: the time limit is a truncation (design.md §2)
    valid: jnp.ndarray  # False when the physics diverged; never stored or learned from
    done: jnp.ndarray  # episode ended at this step (time limit or divergence)
    final_distance: jnp.ndarray  # ‖x* − x‖ at this step (the final error when done)
    wrist: jnp.ndarray  # x_{t+1}, before any reset
    ep_return: jnp.ndarray  # return of the episode, meaningful when done


@dataclass(frozen=True, eq=False)
class Env:
    """A task bound to a loaded arm: hashable by identity so jit can close over it."""

    cfg: EnvConfig
    arm: Arm

    @property
    def obs_dim(self) -> int:
        return obs_dim(self.cfg, self.arm.mj_model.na)

    @property
    def action_dim(self) -> int:
        return self.arm.action_dim


def make_env(cfg: EnvConfig, check: ArmCheck | None = None) -> Env:
    """Load the arm; ``env.cfg`` is ``cfg`` with the task circle resolved to numbers.
    ``check``: ``arm.check_arm(cfg)`` where the caller has run it (see ``arm.load_arm``)."""
    arm = load_arm(cfg, check)
    return Env(cfg=arm.cfg, arm=arm)


def sample_in_circle(key: jnp.ndarray, center, radius: float) -> jnp.ndarray:
    """A point uniform by area in the circle: r = R·√u keeps the density flat."""
    k_r, k_th = jax.random.split(key)
    r = radius * jnp.sqrt(jax.random.uniform(k_r))
    th = 2.0 * jnp.pi * jax.random.uniform(k_th)
    return jnp.asarray(center, jnp.float32) + r * jnp.stack([jnp.cos(th), jnp.sin(th)])


def wrist(env: Env, data) -> jnp.ndarray:
    return forward_kinematics(env.arm.geometry, _q(env, data))


def _q(env: Env, data):
    return data.qpos[jnp.asarray(env.arm.qpos_adr)]


def _qdot(env: Env, data):
    return data.qvel[jnp.asarray(env.arm.dof_adr)]


def observation(cfg: EnvConfig, q, qd, x, target, energy, xp=jnp, act=None):
    """s_t from its pieces: q, q̇, x*, x, x* − x, ‖u_{t−1}‖² (11 numbers), optionally scaled
    (config switch), then the activations ``act`` (``obs_activations``). ``xp`` is the array
    module (``numpy`` for the Gymnasium env)."""
    if cfg.obs_scaling:
        c = xp.asarray(cfg.center, target.dtype)
        r = cfg.radius
        parts = [q, qd / 10.0, (target - c) / r, (x - c) / r, (target - x) * 30.0, energy / 9.0]
    else:
        parts = [q, qd, target, x, target - x, energy]
    if cfg.obs_activations:
        parts.append(act)
    return xp.concatenate(parts).astype(xp.float32)


def reward_terms(cfg: EnvConfig, dist, speed, u, bonus=None, xp=jnp, graded_bonus=None):
    """Eqs 33–34 from the distance, the wrist speed and the command:
    −w_d‖x* − x‖ − w_v‖v‖ − w_e‖u‖² − ζ, ζ = −bonus inside δ, else 0 (unscaled); inside δ
    also ``graded_bonus``·(1 − ‖x* − x‖/δ) when that is not 0 (``env.graded_bonus``).

    ``bonus`` and ``graded_bonus`` (floats or traced scalars) override the config's, so a
    vmapped sweep can give each agent its own. ``xp`` is the array module (``numpy`` for the
    Gymnasium env)."""
    bonus = cfg.bonus if bonus is None else bonus
    graded = cfg.graded_bonus if graded_bonus is None else graded_bonus
    inside = dist <= cfg.threshold
    hit = xp.where(inside, bonus, 0.0)
    r = -cfg.w_distance * dist - cfg.w_velocity * speed - cfg.w_energy * xp.sum(u**2) + hit
    if isinstance(graded, (int, float)) and graded == 0:
        return r  # the paper's reward, not one op more
    return r + xp.where(inside, graded * (1.0 - dist / cfg.threshold), 0.0)


def observe(env: Env, data, target: jnp.ndarray) -> jnp.ndarray:
    """s_t of one environment (:func:`observation` of its MJX data)."""
    q, qd = _q(env, data), _qdot(env, data)
    x = forward_kinematics(env.arm.geometry, q)
    return observation(env.cfg, q, qd, x, target, jnp.sum(data.ctrl**2)[None], act=data.act)


def reward(env: Env, data, target: jnp.ndarray, u: jnp.ndarray, bonus=None,
           graded_bonus=None) -> jnp.ndarray:
    """r(s_t, a_t) on the MJX data the step reached (:func:`reward_terms`)."""
    q, qd = _q(env, data), _qdot(env, data)
    dist = jnp.linalg.norm(target - forward_kinematics(env.arm.geometry, q))
    speed = jnp.linalg.norm(wrist_velocity(env.arm.geometry, q, qd))
    return reward_terms(env.cfg, dist, speed, u, bonus, graded_bonus=graded_bonus)


def _initial_data(env: Env, start: jnp.ndarray):
    """Zero-velocity, zero-activation data with the wrist at ``start`` (IK, elbow flexed)."""
    m = env.arm.mj_model
    q = inverse_kinematics(env.arm.geometry, start)
    qpos = jnp.asarray(m.qpos0, jnp.float32).at[jnp.asarray(env.arm.qpos_adr)].set(q)
    template = mjx.make_data(env.arm.mjx_model)
    return template.replace(qpos=qpos)


def reset(env: Env, key: jnp.ndarray) -> EnvState:
    """A new episode: start and target uniform by area in the circle O."""
    key, k_start, k_target = jax.random.split(key, 3)
    c = env.cfg
    start = sample_in_circle(k_start, c.center, c.radius)
    target = sample_in_circle(k_target, c.center, c.radius)
    return reset_to(env, start, target, key)


def reset_to(env: Env, start: jnp.ndarray, target: jnp.ndarray, key: jnp.ndarray) -> EnvState:
    """An episode from a given start and target (evaluation protocols use this)."""
    return EnvState(
        data=_initial_data(env, start),
        target=jnp.asarray(target, jnp.float32),
        start=jnp.asarray(start, jnp.float32),
        t=jnp.zeros((), jnp.int32),
        ep_return=jnp.zeros((), jnp.float32),
        key=key,
    )


def _finite(data) -> jnp.ndarray:
    leaves = (data.qpos, data.qvel, data.act)
    return jnp.all(jnp.stack([jnp.all(jnp.isfinite(x)) for x in leaves]))


def step(env: Env, state: EnvState, action: jnp.ndarray, bonus=None,
         graded_bonus=None) -> tuple[EnvState, Transition]:
    """Apply a ∈ [−1, 1]^|A| as u = (a + 1)/2 for one 1 ms physics step.

    ``bonus`` and ``graded_bonus`` override the config's (per-agent values in a sweep).

    Auto-resets at the time limit and whenever the new physics state is not finite; a
    diverged step is marked ``valid = False`` and its numbers are zeroed so nothing
    non-finite leaves this function.
    """
    obs = observe(env, state.data, state.target)
    u = jnp.clip((action + 1.0) * 0.5, 0.0, 1.0)
    t = state.t + 1
    new_data = mjx.step(env.arm.mjx_model, state.data.replace(ctrl=u))
    valid = _finite(new_data)
    r = reward(env, new_data, state.target, u, bonus, graded_bonus)
    next_obs = observe(env, new_data, state.target)
    valid = (valid & jnp.all(jnp.isfinite(obs)) & jnp.all(jnp.isfinite(next_obs))
             & jnp.isfinite(r) & jnp.all(jnp.isfinite(action)))
    obs = jnp.where(valid, obs, 0.0)
    action = jnp.where(valid, action, 0.0)
    next_obs = jnp.where(valid, next_obs, 0.0)
    r = jnp.where(valid, r, 0.0)
    x_next = jnp.where(valid, wrist(env, new_data), 0.0)
    dist = jnp.where(valid, jnp.linalg.norm(state.target - x_next), 0.0)
    ep_return = state.ep_return + r
    deadline = t >= env.cfg.episode_steps
    done = deadline | ~valid

    fresh = reset(env, state.key)
    continued = EnvState(data=new_data, target=state.target, start=state.start, t=t,
                         ep_return=ep_return, key=fresh.key)
    new_state = jax.tree.map(lambda a, b: jnp.where(done, a, b), fresh, continued)
    tr = Transition(
        obs=obs,
        action=action,
        reward=r,
        next_obs=next_obs,
        terminal=jnp.zeros((), bool),
        valid=valid,
        done=done,
        final_distance=dist,
        wrist=x_next,
        ep_return=ep_return,
    )
    return new_state, tr


def reset_batch(env: Env, key: jnp.ndarray, n: int) -> EnvState:
    return jax.vmap(lambda k: reset(env, k))(jax.random.split(key, n))


def step_batch(env: Env, state: EnvState, action: jnp.ndarray, bonus=None,
               graded_bonus=None) -> tuple[EnvState, Transition]:
    return jax.vmap(lambda s, a: step(env, s, a, bonus, graded_bonus))(
        state, action)


def observe_batch(env: Env, state: EnvState) -> jnp.ndarray:
    return jax.vmap(lambda d, x: observe(env, d, x))(state.data, state.target)
